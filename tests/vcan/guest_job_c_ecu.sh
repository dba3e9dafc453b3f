#!/bin/sh
# guest_job_c_ecu.sh - the C ECU and can-utils in the vcan guest (run_guest.sh JOB):
#   tests/vcan/run_guest.sh tests/vcan/guest_job_c_ecu.sh
# One step, "c_ecu": python -m pytest tests/test_c_ecu.py -rA with HIL_REQUIRE_VCAN=1: the C
# lift controller (cantools generate_c_source + a raw SocketCAN socket, compiled here with
# the system's C compiler) against hil run --fast over vcan0, candump -l, cansend, and
# hil replay of the candump log. Environment and step reporting as in guest_job.sh.
. "$VCAN_RUN/env.sh"
cd "$VCAN_REPO" || exit 2
PY=$VCAN_PYTHON
export HOME=/tmp PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 HIL_REQUIRE_VCAN=1 CI=${CI:-true}
export HIL_TEST_TIMEOUT_SCALE=${VCAN_TIMEOUT_SCALE:-4}
export NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR="$VCAN_SHARE/numba"
now() { cut -d' ' -f1 /proc/uptime; }
t0=$(now)
echo "VCAN_GUEST_STEP c_ecu start at $t0 s"
timeout -k 5 "${VCAN_TIMEOUT:-480}" "$PY" -m pytest tests/test_c_ecu.py -rA -p no:cacheprovider $VCAN_JOB_ARGS
rc=$?
echo "VCAN_GUEST_STEP c_ecu rc=$rc s=$(awk -v a="$t0" -v b="$(now)" 'BEGIN{printf "%.1f", b-a}')"
exit $rc
