"""Session CSV (``NAME.csv``) with its optional YAML sidecar (``NAME.yaml``).

CSV: comma separated, one header line, each column ``channel[unit]``; the first column is
``t[s]`` (or ``t[ms]``), strictly increasing. An empty cell is a missing sample (NaN), never
an error. Channel names are the profile's: its rig's inputs (the commands, all required)
and its measured channels (any subset). A ``V`` column holds raw transducer volts and goes
through that channel's driver (``hil.config.channels``): engineering units, with the faults the
driver detects (open wire, over range, stuck) listed in the session and their samples NaN.

Missing command samples are held from the previous sample (zero-order hold; the plant needs
a command at every step); before the first given value the rig's safe input is used. A
command whose column is absent is an error unless the profile's ``defaults:`` section gives
it a value (``command_defaults``); then it is held at that value for the whole session.

Every defect is one line ``FILE: line N[, column 'name[unit]']: PROBLEM``: non-monotonic
time, unknown channel, unknown or mismatched unit, missing command column, text in a number
field, wrong number of cells, an unclosed quote or a cell longer than the csv module's field
limit, bytes that are no text encoding (hil.config.textfile: UTF-8 with or without a
byte-order mark, UTF-16 with one, else Windows-1252/latin-1 as a German rig PC writes it;
``meta["encoding"]`` says which was read).

Sidecar keys: ``profile`` (name), ``conditions`` (``{dotted.key: {value, unit}}``),
``description``.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import numpy as np
import yaml

from drivers.faults import moving
from hil.config.channels import build_channels
from hil.profiles import load_profile
from hil.config.units import SESSION_UNITS, UNITS, dimension, from_si, to_si
from hil.config.yamlfile import read_yaml
from hil.errors import HilError
from hil.config.textfile import decode_text
from hil.io.session import Session

_COL = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*\[\s*([^\]]*?)\s*\]\s*$")

# unit a column is written in, per SI dimension (the units people read on a rig: bar, mm, rpm)
DISPLAY_UNITS = {"Pa": "bar", "m": "mm", "rad/s": "rpm", "N*m": "N*m", "W": "W", "-": "-",
                 "m/s": "mm/s", "A": "A", "N": "N", "V": "V", "m^3/s": "L/min", "s": "s"}


def signal_units(profile) -> dict[str, str]:
    """SI unit of every measured channel (the rig's) and input (from the units of the DBC
    contract's command signals, ``bridge.frames``) of the profile's rig."""
    units = dict(profile.model.channel_units)
    frames = profile.bridge.frames or {}
    for fr in frames.values():           # hil.config.schema.FrameSpec, checked at load
        for sig in (fr.signals or {}).values():
            if sig.input is not None and sig.unit is not None:
                u = str(sig.unit)
                units.setdefault(sig.input, dimension(u) if u in UNITS else u)
    return units


def command_defaults(profile) -> dict[str, float]:
    """SI values of the commands the profile's ``defaults:`` section gives
    (``{input: {value, unit, source}}``): a session without that command's column runs with
    it held at this value (e.g. the wheel loader's ``pump_cmd``: its sessions command
    ``valve_cmd`` and ``ers_cmd`` only). Every other command column stays required."""
    return dict(getattr(profile, "defaults", None) or {})     # checked at load (hil.config.schema)


def read_sidecar(csv_path: Path) -> dict:
    side = csv_path.with_suffix(".yaml")
    if not side.exists():
        side = csv_path.with_suffix(".yml")
        if not side.exists():
            return {}
    data = read_yaml(side)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise HilError(f"{side}: -: the sidecar must be a mapping (profile, conditions, description)")
    if "profile" in data and not isinstance(data["profile"], (str, type(None))):
        raise HilError(f"{side}: profile: {data['profile']!r} is not a profile name")
    cond = data.get("conditions") or {}
    if not isinstance(cond, dict):
        raise HilError(f"{side}: conditions: expected a mapping {{dotted.key: {{value, unit}}}}")
    for k, v in cond.items():
        if not isinstance(v, dict) or "value" not in v or "unit" not in v:
            raise HilError(f"{side}: conditions.{k}: expected {{value, unit}}, got {v!r}")
    data["_path"] = str(side)
    return data


def load_csv(path, profile=None, channels=None) -> Session:
    """Load ``NAME.csv`` (+ ``NAME.yaml``) into a :class:`Session` (SI).

    ``profile``: a :class:`hil.profiles.Profile`, or None to load the sidecar's. ``channels``:
    the transducer drivers (default ``hil.config.channels.build_channels(profile)``, needed only for
    ``V`` columns)."""
    path = Path(path)
    sp = str(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise HilError(f"{sp}: -: cannot open ({e.strerror})") from None
    text, encoding = decode_text(raw, sp)
    del raw
    side = read_sidecar(path)
    if profile is None:
        if not side.get("profile"):
            raise HilError(f"{sp}: -: no --profile given and no 'profile:' in the sidecar {path.with_suffix('.yaml').name}")
        profile = load_profile(side["profile"])
    model = profile.model
    units_si = signal_units(profile)
    inputs = tuple(model.inputs)
    meas_names = tuple(model.channels)
    with io.StringIO(text, newline="") as fh:
        rd = csv.reader(fh, strict=True)
        try:
            header = next(rd)
        except StopIteration:
            raise HilError(f"{sp}: line 1: empty file, expected a header 't[s],...'") from None
        except csv.Error as e:
            raise HilError(f"{sp}: line 1: {_csv_problem(e)}") from None
        cols = []           # (name, unit, label)
        for j, cell in enumerate(header):
            m = _COL.match(cell)
            if not m:
                raise HilError(f"{sp}: line 1, column {j + 1} {cell.strip()!r}: expected 'name[unit]'")
            cols.append((m.group(1), m.group(2), cell.strip()))
        if not cols or cols[0][0] != "t":
            raise HilError(f"{sp}: line 1, column 1: the first column must be time 't[s]'")
        seen = set()
        for j, (name, unit, label) in enumerate(cols):
            where = f"{sp}: line 1, column '{label}'"
            if name in seen:
                raise HilError(f"{where}: channel '{name}' appears twice")
            seen.add(name)
            if j > 0 and name not in inputs and name not in meas_names:
                raise HilError(f"{where}: unknown channel '{name}' (profile '{profile.name}' has "
                               f"commands {', '.join(inputs)}; measurements {', '.join(meas_names)})")
            if unit not in SESSION_UNITS:
                raise HilError(f"{where}: unknown unit '{unit}' (accepted: {', '.join(SESSION_UNITS)})")
            want = "s" if j == 0 else units_si.get(name)
            if unit == "V" and j > 0:
                if name in inputs:
                    raise HilError(f"{where}: unit 'V' (raw volts) is for transducer channels, not the command '{name}'")
                continue
            if want is not None and dimension(unit) != want:
                raise HilError(f"{where}: unit '{unit}' is {dimension(unit)}, '{name}' is {want}")
        defaults = command_defaults(profile)
        for name in inputs:
            if name not in seen and name not in defaults:
                raise HilError(f"{sp}: line 1: missing command column '{name}[...]' "
                               f"(every command is required: {', '.join(inputs)})")
        ncol = len(cols)
        data: list[list[float]] = [[] for _ in range(ncol)]
        t_prev = -math.inf
        t_factor = UNITS[cols[0][1]][1]
        while True:
            first_line = rd.line_num + 1
            try:
                row = next(rd)
            except StopIteration:
                break
            except csv.Error as e:
                raise HilError(f"{sp}: line {first_line}: {_csv_problem(e)}") from None
            ln = rd.line_num
            if not row or (len(row) == 1 and not row[0].strip()):
                continue            # a blank line
            if len(row) != ncol:
                raise HilError(f"{sp}: line {ln}: {len(row)} cells, the header has {ncol}")
            for j, cell in enumerate(row):
                c = cell.strip()
                if not c:
                    if j == 0:
                        raise HilError(f"{sp}: line {ln}, column '{cols[0][2]}': time is empty")
                    data[j].append(math.nan)
                    continue
                try:
                    v = float(c)
                except ValueError:
                    raise HilError(f"{sp}: line {ln}, column '{cols[j][2]}': {c!r} is not a number") from None
                if j == 0:
                    if not math.isfinite(v):
                        raise HilError(f"{sp}: line {ln}, column '{cols[0][2]}': time {c!r} is not finite")
                    ts = v * t_factor
                    if ts <= t_prev:
                        raise HilError(f"{sp}: line {ln}, column '{cols[0][2]}': time {c} is not after "
                                       f"the previous sample (t must be strictly increasing)")
                    t_prev = ts
                data[j].append(v)
        if not data[0]:
            raise HilError(f"{sp}: line 2: no data rows")
    t = np.asarray(data[0]) * t_factor
    commands: dict[str, np.ndarray] = {}
    measurements: dict[str, np.ndarray] = {}
    volts: dict[str, np.ndarray] = {}
    for j in range(1, ncol):
        name, unit, label = cols[j]
        arr = np.asarray(data[j], dtype=float)
        if unit == "V":
            volts[name] = arr
            continue
        si = np.asarray(to_si(arr, unit), dtype=float)
        if name in inputs:
            commands[name] = si
        else:
            measurements[name] = si
    faults: list[dict] = []
    if volts:
        if channels is None:
            channels = build_channels(profile)
        every = {**{n: v for n, v in volts.items()}, **measurements, **commands}
        for name, v in volts.items():
            ch = channels.get(name)
            if ch is None:
                raise HilError(f"{sp}: line 1, column '{name}[V]': the profile has no transducer "
                               f"driver for '{name}' (channels: {', '.join(sorted(channels))})")
            # "stuck" needs the other channels to move: every other column of the file
            others = [o for n, o in every.items() if n != name]
            om = moving(others) if others else None
            x, segs = ch.inverse(v, om)
            measurements[name] = np.asarray(x, dtype=float)
            for f in segs:
                if f.code == "nan" and np.all(np.isnan(v[f.i_start:f.i_end])):
                    continue            # empty cells: missing samples, not a fault
                faults.append({"channel": name, "code": f.code, "t_start": float(t[f.i_start]),
                               "t_end": float(t[f.i_end - 1]), "i_start": int(f.i_start),
                               "i_end": int(f.i_end)})
    safe = dict(zip(inputs, model.safe_inputs))
    for name in inputs:
        if name not in commands:
            commands[name] = np.full(t.shape, float(defaults.get(name, safe.get(name, 0.0))))
            continue
        commands[name] = _hold(commands[name], float(safe.get(name, 0.0)))
    ordered_meas = {n: measurements[n] for n in meas_names if n in measurements}
    units = {n: units_si.get(n, "") for n in list(commands) + list(ordered_meas)}
    return Session(name=path.stem, t=t, commands={n: commands[n] for n in inputs},
                   measurements=ordered_meas, profile=side.get("profile") or profile.name,
                   conditions=dict(side.get("conditions") or {}),
                   description=str(side.get("description") or ""), faults=faults, source=sp,
                   units=units, meta={"rows": int(t.size), "volt_columns": sorted(volts),
                                      "encoding": encoding, "sidecar": side.get("_path")})


def _csv_problem(e: csv.Error) -> str:
    msg = str(e)
    if "field larger than field limit" in msg:
        return (f"a cell longer than {csv.field_size_limit()} characters (an unclosed quote "
                f"takes the rest of the file into one cell)")
    if "unexpected end of data" in msg or "EOF" in msg:
        return "an unclosed quote (the file ends inside a quoted cell of this row)"
    return f"not valid CSV ({msg})"


def _hold(x: np.ndarray, first: float) -> np.ndarray:
    """Zero-order hold over NaN (missing) samples; ``first`` before the first value."""
    bad = np.isnan(x)
    if not bad.any():
        return x
    idx = np.where(~bad, np.arange(x.size), -1)
    np.maximum.accumulate(idx, out=idx)
    out = np.where(idx >= 0, x[np.maximum(idx, 0)], first)
    return out


def write_csv(session: Session, path, profile=None, units: dict | None = None) -> Path:
    """Write ``session`` as ``path`` (CSV) + ``path.yaml`` sidecar, in the units a rig
    recording uses (bar, mm, rpm, N*m, W, -). Missing samples are empty cells. Returns the CSV path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    si = dict(session.units)
    if profile is not None:
        for k, v in signal_units(profile).items():
            si.setdefault(k, v)
    cols = [("t", "s", np.asarray(session.t, dtype=float))]
    for name, arr in list(session.commands.items()) + list(session.measurements.items()):
        dim = si.get(name, "-")
        unit = (units or {}).get(name) or DISPLAY_UNITS.get(dim, dim)
        if unit not in SESSION_UNITS:
            unit = "-" if dim == "-" else unit
        cols.append((name, unit, np.asarray(from_si(np.asarray(arr, dtype=float), unit), dtype=float)))
    with open(path, "w", newline="") as fh:
        fh.write(",".join(f"{n}[{u}]" for n, u, _ in cols) + "\n")
        arrs = [a for _, _, a in cols]
        n = len(arrs[0])
        lines = []
        for k in range(n):
            lines.append(",".join("" if a[k] != a[k] else repr(float(a[k])) for a in arrs))
            if len(lines) >= 4096:
                fh.write("\n".join(lines) + "\n")
                lines = []
        if lines:
            fh.write("\n".join(lines) + "\n")
    side = {"profile": session.profile, "conditions": session.conditions or {},
            "description": session.description or f"exported from {session.source or session.name}"}
    path.with_suffix(".yaml").write_text(yaml.safe_dump(side, sort_keys=False))
    return path
