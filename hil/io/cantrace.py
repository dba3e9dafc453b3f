"""Sessions from CAN traces: python-can's ``can.LogReader`` (asc, blf, candump .log, trc, csv;
mf4 when asammdf is installed), decoded with the profile's DBC through cantools.

Which signal is what:
- with the profile's DBC contract (``hil.contract.dbc``, the ``bridge.frames`` section): each signal
  says whether it carries a plant input (a command), a plant output or a transducer channel;
  channel signals carry counts or volts and go through the channel's driver
  (``hil.config.channels``), so the session gets engineering units and the driver's fault
  detection (open wire, over range, stuck), as a CSV with V columns does;
- with a plain DBC (``dbc=`` path or text): a signal whose name is a rig input or measured
  channel is that quantity, in the signal's unit (converted to SI when it is a known unit).

Time base: the arrival times of the most frequent frame that carries measurements (the
sensor frame); every signal is sampled and held at those times, taking the newest value up
to half a period after each (the frames of one bench cycle arrive a fraction of a period
apart; commands before their first frame: the rig's safe inputs). Times are relative to
the first time-base frame.
"""

from __future__ import annotations

import math
from pathlib import Path

import can
import can.io.player
import cantools
import numpy as np

from drivers.faults import moving
from hil.config.units import UNITS
from hil.contract.dbc import build_contract, contract_for, profile_channels
from hil.contract.model import SignalKind
from hil.config.textfile import decode_text
from hil.errors import HilError
from hil.io.session import Session
from hil.io.session_csv import command_defaults, signal_units

TRACE_SUFFIXES = (".asc", ".blf", ".log", ".trc", ".csv", ".mf4")

MESSAGE_READERS = can.io.player.MESSAGE_READERS     # suffix -> reader class (python-can >= 4.5)


TEXT_SUFFIXES = (".asc", ".log", ".trc", ".csv")


class _Lines:
    """The lines of a text trace for a python-can reader, counting the lines it has taken:
    when the reader fails, ``n`` is the line it was parsing."""

    def __init__(self, lines: list[str]):
        self._it = iter(lines)
        self.n = 0

    def __iter__(self):
        return self

    def __next__(self) -> str:
        line = next(self._it)
        self.n += 1
        return line

    def close(self) -> None:
        pass


def _reader_class(suffix: str):
    """python-can's reader class for a trace suffix (``can.io.player.MESSAGE_READERS``)."""
    return MESSAGE_READERS[suffix]


def read_frames(path, notes: dict | None = None) -> list:
    """All frames of a trace as ``can.Message`` (python-can's reader for the suffix).

    Text traces (asc, candump log, trc, csv) are read as UTF-8, any byte that is not UTF-8
    replaced (frames are ASCII; only comments hold other text, often latin-1). A line the
    reader cannot parse is refused with its number; only a malformed *last* line (a logger
    stopped in the middle of writing it) is skipped, and ``notes["skipped_last_line"]``
    names it."""
    sp = str(path)
    suffix = Path(sp).suffix.lower()
    if suffix == ".mf4":
        try:
            import asammdf  # noqa: F401  (optional dependency: the mf4 extra)
        except ImportError:
            raise HilError(f"{sp}: -: MF4 traces need asammdf (pip install asammdf)") from None
    if Path(sp).stat().st_size == 0:
        raise HilError(f"{sp}: -: empty trace")
    frames: list = []
    if suffix in TEXT_SUFFIXES:
        with open(sp, encoding="utf-8-sig", errors="replace", newline=None) as fh:
            lines = fh.readlines()
        last = max((i + 1 for i, ln in enumerate(lines) if ln.strip()), default=0)
        src = _Lines(lines)
        try:
            for m in _reader_class(suffix)(src):
                if not m.is_error_frame and not m.is_remote_frame:
                    frames.append(m)
        except Exception as e:         # each reader raises its own kinds
            if src.n != last or not frames:
                raise HilError(f"{sp}: line {src.n}: not a {suffix} trace line "
                               f"({type(e).__name__}: {e}): {lines[src.n - 1].strip()[:60]!r}"
                               if 0 < src.n <= len(lines) else
                               f"{sp}: -: cannot read as a CAN trace ({type(e).__name__}: {e})") from None
            if notes is not None:
                notes["skipped_last_line"] = src.n
    else:
        try:
            with can.LogReader(sp) as reader:
                frames = [m for m in reader if not m.is_error_frame and not m.is_remote_frame]
        except HilError:
            raise
        except Exception as e:             # each reader raises its own kinds
            raise HilError(f"{sp}: -: cannot read as a CAN trace ({type(e).__name__}: {e})") from None
    if not frames:
        raise HilError(f"{sp}: -: no data frames in the trace")
    return frames


def _contract(profile):
    """(the profile's DBC contract, its transducer channels), or (None, None) without one.
    An external contract (``contract:``, the ECU's DBC) is read through its SI view."""
    if profile.contract is not None:
        channels = profile_channels(profile)
        return contract_for(profile, channels=channels, warn=None), channels
    if not profile.bridge.frames:
        return None, None
    channels = profile_channels(profile)
    c = build_contract(profile.name, profile.bridge, inputs=profile.model.inputs,
                       outputs=profile.model.outputs, channels=channels, source=str(profile.path))
    return c, channels


def _load_db(dbc):
    if dbc is None:
        return None
    text = dbc
    if isinstance(dbc, Path) or (isinstance(dbc, str) and "\n" not in dbc):
        try:
            text, _ = decode_text(Path(dbc).read_bytes(), str(dbc))   # CANdb++ writes cp1252
        except OSError as e:
            raise HilError(f"{dbc}: -: cannot read ({e.strerror})") from None
    try:
        return cantools.database.load_string(text, "dbc")
    except Exception as e:
        raise HilError(f"{dbc if len(str(dbc)) < 200 else 'DBC'}: -: not a valid DBC ({e})") from None


def signal_map(profile, contract=None, db=None, channels=None) -> tuple[object, dict]:
    """(cantools db, {frame_id: [(signal, role, name, how)]}) with role in
    "command"/"measurement" and how = ("si", factor, offset) | ("counts"|"volts", channel)."""
    model = profile.model
    inputs, chans = set(model.inputs), set(model.channels)
    out: dict[int, list] = {}
    if db is None and contract is not None:
        channels = channels or {}
        for fr in contract.frames:
            lst = []
            for s in fr.signals:
                if s.kind == SignalKind.INPUT and s.ref in inputs:
                    lst.append((s.name, "command", s.ref, ("si", 1.0, 0.0)))
                elif s.kind == SignalKind.OUTPUT and s.ref in chans:
                    lst.append((s.name, "measurement", s.ref, ("si", 1.0, 0.0)))
                elif s.kind == SignalKind.CHANNEL and s.ref in chans:
                    ch = channels.get(s.ref)
                    form = s.channel_form
                    lst.append((s.name, "measurement", s.ref,
                                ("si", 1.0, 0.0) if form == "value" else (form, ch)))
            if lst:
                out[fr.frame_id] = lst
        return contract.db, out
    if db is None:
        raise HilError(f"{profile.path}: bridge.frames: no DBC contract in the profile; give a DBC")
    for msg in db.messages:
        lst = []
        for s in msg.signals:
            role = "command" if s.name in inputs else "measurement" if s.name in chans else None
            if role is None:
                continue
            unit = (s.unit or "").strip()
            how = ("si", UNITS[unit][1], UNITS[unit][2]) if unit in UNITS else ("si", 1.0, 0.0)
            lst.append((s.name, role, s.name, how))
        if lst:
            out[msg.frame_id] = lst
    return db, out


def load_trace_session(path, profile, dbc=None) -> Session:
    """Decode a CAN trace into a :class:`Session` (SI) with the profile's DBC (or ``dbc``)."""
    sp = str(path)
    notes: dict = {}
    frames = read_frames(path, notes)
    db = _load_db(dbc)
    contract, channels = (None, None) if db is not None else _contract(profile)
    db, smap = signal_map(profile, contract, db, channels)
    model = profile.model
    # raw series per (role, name): times and values
    series: dict[tuple[str, str], tuple[list, list, tuple]] = {}
    meas_count: dict[int, int] = {}
    undecodable = 0
    for m in frames:
        sigs = smap.get(m.arbitration_id)
        if not sigs:
            continue
        try:
            dec = db.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False,
                                    scaling=True, allow_truncated=True)
        except Exception:
            undecodable += 1
            continue
        for sname, role, name, how in sigs:
            if sname not in dec:
                continue
            ts, vs, _ = series.setdefault((role, name), ([], [], how))
            ts.append(m.timestamp)
            vs.append(float(dec[sname]))
        if any(r == "measurement" for _, r, _, _ in sigs):
            meas_count[m.arbitration_id] = meas_count.get(m.arbitration_id, 0) + 1
    defaults = command_defaults(profile)
    for name in model.inputs:
        if ("command", name) not in series and name not in defaults:
            raise HilError(f"{sp}: -: no frame carries the command '{name}' "
                           f"(DBC frames decoded: {', '.join(hex(i) for i in sorted(smap))})")
    if not meas_count:
        raise HilError(f"{sp}: -: no frame carries a measured channel of '{profile.name}'")
    ref_id = max(meas_count, key=meas_count.get)
    grid = np.array(sorted({m.timestamp for m in frames if m.arbitration_id == ref_id}), dtype=float)
    t = grid - grid[0]
    # frames of one bench cycle arrive a fraction of a period apart: each row takes the
    # newest value up to half a period after its time-base frame
    half = 0.5 * float(np.median(np.diff(grid))) if grid.size > 1 else 0.0
    safe = dict(zip(model.inputs, model.safe_inputs))
    commands, measurements, faults = {}, {}, []
    held_all = {}
    for key, (ts, vs, how) in series.items():
        ts_a = np.asarray(ts, dtype=float)
        order = np.argsort(ts_a, kind="stable")
        ts_a, vs_a = ts_a[order], np.asarray(vs, dtype=float)[order]
        idx = np.searchsorted(ts_a, grid + half, side="right") - 1
        held_all[key] = np.where(idx >= 0, vs_a[np.maximum(idx, 0)], math.nan)
    for (role, name), (ts, vs, how) in series.items():
        held = held_all[(role, name)]
        if how[0] == "si":
            vals = held * how[1] + how[2]
        else:
            ch = how[1]
            if ch is None:
                continue
            volts = ch.counts_to_volts_array(held) if how[0] == "counts" else held
            others = [h for k, h in held_all.items() if k != (role, name)]
            om = moving(others) if others else None        # "stuck" needs the others to move
            vals, segs = ch.inverse(volts, om)
            for f in segs:
                if f.code == "nan" and np.all(np.isnan(held[f.i_start:f.i_end])):
                    continue
                faults.append({"channel": name, "code": f.code, "t_start": float(t[f.i_start]),
                               "t_end": float(t[f.i_end - 1]), "i_start": int(f.i_start),
                               "i_end": int(f.i_end)})
        if role == "command":
            vals = np.where(np.isnan(vals), float(safe.get(name, 0.0)), vals)
            commands[name] = vals
        else:
            measurements[name] = np.asarray(vals, dtype=float)
    for name in model.inputs:
        commands.setdefault(name, np.full(t.shape, float(defaults.get(name, safe.get(name, 0.0)))))
    units = signal_units(profile)
    return Session(name=Path(sp).stem, t=t, commands={n: commands[n] for n in model.inputs},
                   measurements={n: measurements[n] for n in model.channels if n in measurements},
                   profile=profile.name, conditions={}, description=f"CAN trace {Path(sp).name}",
                   faults=faults, source=sp, units={k: units.get(k, "") for k in list(model.inputs) + list(measurements)},
                   meta={"frames": len(frames), "undecodable": undecodable, "time_base_id": ref_id,
                         "t0": float(grid[0]), **notes,
                         **({"recovery": f"line {notes['skipped_last_line']}: a malformed last line "
                                         f"skipped (the logger stopped while writing it)"}
                            if "skipped_last_line" in notes else {})})


def sensor_frames(path, profile, dbc=None) -> list:
    """The recorded sensor frames of a trace (frames that carry measurements, not commands),
    for replay to a bus."""
    frames = read_frames(path)
    db = _load_db(dbc)
    contract, _ = (None, None) if db is not None else _contract(profile)
    if contract is not None and db is None:
        ids = {f.frame_id for f in contract.sensors}
    else:
        _, smap = signal_map(profile, None, db)
        ids = {i for i, sigs in smap.items() if all(s[1] == "measurement" for s in sigs)}
    return [m for m in frames if m.arbitration_id in ids]
