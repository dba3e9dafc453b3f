"""``hil uds --profile P [--bus ... --channel ...] read-dtc | clear-dtc | read-did NAME |
session N``: a UDS tester (hil.contract.uds) against any ECU on the bus that answers on
the profile's ids (``diagnostics:``), decoded by its diagnostic description
(docs/diagnostics.md). A negative response or no answer is one line and exit 2.
"""

from __future__ import annotations

import logging
import math
import sys

from hil.profiles import load_profile
from hil.contract.diagnostics import description_of
from hil.errors import HilError

try:        # the diag extra (udsoncan, can-isotp)
    from hil.contract.uds import UdsTester, status_names, uds_error
    DIAG_MISSING = None
except ModuleNotFoundError as e:
    DIAG_MISSING = e.name
from hil.runtime.bus import bus_config, open_bus


def cmd_uds(args) -> int:
    if DIAG_MISSING is not None:
        raise HilError(f"uds: {DIAG_MISSING} is not installed (pip install "
                       f"'hil-bench-bridge[diag]')")
    # udsoncan logs each failure as well; the one line below says it
    logging.getLogger().addHandler(logging.NullHandler())
    prof = load_profile(args.profile)
    desc = description_of(prof)
    if desc is None:
        raise HilError(f"{prof.path}: diagnostics: missing (the profile has no UDS ids and "
                       f"no diagnostic description)")
    if args.uds_cmd == "read-did":
        desc.did(args.name)                 # an unknown name fails before the bus opens
    cfg = bus_config(prof.bridge, args.bus, args.channel, args.bus_opt, str(prof.path))
    bus, _ = open_bus(cfg)
    what = f"uds {args.uds_cmd} on {cfg.describe()}"
    try:
        with UdsTester(bus, prof.diagnostics, desc, timeout_s=args.timeout) as t:
            try:
                return _run(args, t, desc)
            except HilError:
                raise
            except Exception as e:          # udsoncan's exceptions: negative, timeout, ...
                raise uds_error(e, what) from None
    finally:
        bus.shutdown()


def _run(args, t: UdsTester, desc) -> int:
    c = t.client
    if args.uds_cmd == "session":
        r = c.change_session(args.session)
        print(f"session 0x{args.session:02X}: P2 {r.service_data.p2_server_max * 1e3:g} ms, "
              f"P2* {r.service_data.p2_star_server_max:g} s")
    elif args.uds_cmd == "read-did":
        did = desc.did(args.name)
        v = t.read_did(args.name)
        shown = f"{v:.6g}" if isinstance(v, float) and math.isfinite(v) else str(v)
        unit = "" if did.unit == "-" else f" {did.unit}"
        print(f"{did.name} (0x{did.id:04X}): {shown}{unit}")
    elif args.uds_cmd == "read-dtc":
        dtcs = t.dtcs(args.mask)
        for name, number, status in dtcs:
            print(f"{name} 0x{number:06X} status 0x{status:02X} {' '.join(status_names(status))}")
        print(f"{len(dtcs)} DTC(s) with status mask 0x{args.mask:02X}", file=sys.stderr)
    elif args.uds_cmd == "clear-dtc":
        c.clear_dtc(0xFFFFFF)
        print("cleared all DTCs")
    return 0
