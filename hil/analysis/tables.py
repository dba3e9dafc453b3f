"""The papers' tables, measured beside ours (``hil tables``, hil.commands.tables).

Each table comes from a provider module with ``build(calibrate=False) -> dict[str,
list[row]]`` where a row is ``{"name", "unit", "measured", "paper", "ours", ...}``; keys that
start with ``_`` carry a table's summary, not rows. :func:`build_tables` merges the wanted
tables (each provider built once) and, with ``calibrate``, the calibration machinery run on
the papers' measured tables (hil.analysis.tables_calibrate); :func:`write_tables` writes
``DIR/tables.json`` and ``DIR/tables.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

from hil.analysis import tables_calibrate, tables_forklift, tables_wheel_loader

# table key -> provider module
PROVIDERS = {
    "table_I": tables_forklift,
    "forklift_fig_8_9": tables_forklift,
    "table_4": tables_wheel_loader,
    "table_5": tables_wheel_loader,
}


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def to_markdown(tables: dict) -> str:
    out = []
    for key, rows in tables.items():
        if key.startswith("_"):
            continue
        out.append(f"## {key}\n")
        cols = ["name", "unit", "measured", "paper", "ours"]
        extra = [c for c in (rows[0].keys() if rows else []) if c not in cols]
        cols += extra
        out.append("| " + " | ".join(cols) + " |")
        out.append("|" + "---|" * len(cols))
        for r in rows:
            out.append("| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |")
        out.append("")
    return "\n".join(out)


def build_tables(wanted=None, calibrate: bool = False) -> dict:
    """The tables named in ``wanted`` (keys of PROVIDERS; default all) with their summaries,
    plus the calibration tables when ``calibrate``."""
    wanted = list(PROVIDERS) if not wanted else list(wanted)
    tables: dict = {}
    done: list = []
    for key in wanted:
        mod = PROVIDERS[key]
        if mod in done:
            continue
        done.append(mod)
        for k, rows in mod.build(calibrate=calibrate).items():
            if k in wanted or k.startswith("_"):
                tables[k] = rows
    if calibrate:
        tables.update(tables_calibrate.build())
    return tables


def write_tables(tables: dict, out: Path) -> str:
    """Write ``out/tables.json`` and ``out/tables.md``; returns the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "tables.json").write_text(json.dumps(tables, indent=2, default=float))
    md = to_markdown(tables)
    (out / "tables.md").write_text(md)
    return md
