"""``hil contract check --profile P``: the contract a profile maps (its own
``bridge.frames`` or an ECU's DBC, hil.contract), its bus load and every problem."""

from __future__ import annotations

from hil.profiles import load_profile
from hil.contract.dbc import contract_for, contract_warnings, ecu_frames_lines, profile_channels
from hil.contract.external import describe as external_describe
from hil.errors import HilError
from hil.fmu.mapping import mapping_lines as fmu_mapping_lines


def cmd_contract_check(args) -> int:
    """``hil contract check --profile P``: the mapped frame set, its bus load at the
    profile's bit rate, and every problem, one line each (exit 2 when there is one)."""
    prof = load_profile(args.profile)
    problems: list[str] = []
    warnings: list[str] = []
    try:
        c = contract_for(prof, warn=warnings.append, problems=problems)
    except HilError as e:           # the bus load refused: still a problem to show
        problems.append(str(e))
        c = None
    src = prof.contract.file if prof.contract is not None else f"{prof.path} (bridge.frames)"
    print(f"contract of {prof.name}: {src}")
    for line in fmu_mapping_lines(prof.model):     # an FMU plant: how its variables are bound
        print(line)
    if c is not None:
        for line in external_describe(c):
            print(line)
        bl = c.bus_load()
        print(bl.summary())
        for r in bl.rows:
            print(f"    {r['frame']:<18} {r['bits']:>7g} bits x {r['per_s']:>6g}/s = "
                  f"{r['bits_per_s'] / 1e3:8.2f} kbit/s{'  (FD)' if r.get('fd') else ''}")
    if c is not None:
        warnings += contract_warnings(c, prof, profile_channels(prof))
        for line in ecu_frames_lines(c):
            print(line)
    for w in warnings:
        print(w)
    for p in problems:
        print(f"problem: {p}")
    if problems:
        raise HilError(f"{prof.path}: contract: {len(problems)} problem"
                       f"{'s' if len(problems) > 1 else ''} (listed above)")
    print("no problem")
    return 0
