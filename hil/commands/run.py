"""``hil run``: the bridge from a profile, on a bus, until the duration or a signal
(hil.runtime.run; docs/runtime.md)."""

from __future__ import annotations

from hil.errors import HilError
from hil.runtime.run import run_from_args


def cmd_run(args) -> int:
    if getattr(args, "live", None) is None and (getattr(args, "live_write", False)
                                                or getattr(args, "live_allow_origin", None)):
        raise HilError("--live-write, --live-allow-origin: only with --live")
    return run_from_args(args)
