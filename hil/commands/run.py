"""``hil run``: the bridge from a profile, on a bus, until the duration or a signal
(hil.runtime.run; docs/runtime.md)."""

from __future__ import annotations

from hil.runtime.run import run_from_args


def cmd_run(args) -> int:
    return run_from_args(args)
