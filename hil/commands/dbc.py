"""``hil dbc --profile P [-o FILE]``: the bench's own contract (``bridge.frames``) as a
DBC for the ECU's tools, read back by cantools before it is written."""

from __future__ import annotations

import sys
from pathlib import Path

import cantools

from hil.profiles import load_profile
from hil.contract.dbc import contract_for
from hil.errors import HilError


def cmd_dbc(args) -> int:
    prof = load_profile(args.profile)
    if prof.contract is not None:
        raise HilError(f"{prof.path}: contract.file: the contract is the ECU's own "
                       f"({prof.contract.file}); hil dbc exports the bench's own contract "
                       f"(bridge.frames)")
    c = contract_for(prof, warn=lambda m: print(m, file=sys.stderr))
    text = c.dbc_text()
    # cantools must read back what it wrote
    cantools.database.load_string(text, "dbc")
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(text)
        print(f"wrote {args.output}: {len(c.frames)} frames, {c.bus_load().summary()}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
