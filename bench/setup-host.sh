#!/usr/bin/env bash
# What the by-hand benchmarks need on a Debian host beyond the Python package:
# cyclictest (rt-tests) for `hil bench --only floor`. Run as root.
set -euo pipefail
apt-get update -qq
apt-get install -y -qq rt-tests
