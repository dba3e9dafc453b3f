"""``hil tables [--only T,...] [--calibrate] [--out DIR]``: the papers' tables, measured
beside ours (hil.analysis.tables); prints the Markdown and writes DIR/tables.json and
DIR/tables.md."""

from __future__ import annotations

from pathlib import Path

from hil.analysis.tables import PROVIDERS, build_tables, write_tables
from hil.errors import HilError


def cmd_tables(args) -> int:
    wanted = list(PROVIDERS) if not args.only else [t.strip() for t in args.only.split(",")]
    for key in wanted:
        if key not in PROVIDERS:
            raise HilError(f"--only: {key}: unknown table (known: {', '.join(PROVIDERS)})")
    out = Path(args.out)
    md = write_tables(build_tables(wanted, args.calibrate), out)
    print(md)
    print(f"wrote {out / 'tables.json'} and {out / 'tables.md'}")
    return 0
