"""A stimulus table (hil.runtime.stimuli ``table``) from a CSV file: two columns, the time
[s] from the stimulus's start and the value, an optional header line, ``#`` comments."""

from __future__ import annotations

import math

from hil.errors import HilError


def read_table(path: str, where: str) -> tuple[list, list]:
    """A stimulus table from a CSV file: two columns, time [s] and value, an optional
    header line; each problem one line naming the file and the line."""
    try:
        with open(path, encoding="utf-8-sig") as fh:
            lines = fh.read().splitlines()
    except OSError as e:
        raise HilError(f"{path}: -: {e.strerror or e}") from None
    ts, vs = [], []
    for n, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != 2:
            raise HilError(f"{path}: line {n}: expected two columns t,value, got {len(cells)}")
        try:
            t, v = float(cells[0]), float(cells[1])
        except ValueError:
            if not ts and n == 1:
                continue                # the header
            raise HilError(f"{path}: line {n}: not two numbers: {line.strip()[:60]!r}") from None
        if not (math.isfinite(t) and math.isfinite(v)):
            raise HilError(f"{path}: line {n}: not finite: {line.strip()[:60]!r}")
        ts.append(t)
        vs.append(v)
    if len(ts) < 2:
        raise HilError(f"{path}: -: a table needs at least two rows")
    return ts, vs
