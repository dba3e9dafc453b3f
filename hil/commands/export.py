"""``hil export RUN.mcap --to mf4|blf|asc [-o OUT]``: a bench log for colleagues' tools.

The bus frames of the log (``/can/rx``: from the ECU, ``/can/tx``: the bench's) go out in
time order with their id, extended and FD flags, data and direction (rx from the ECU, tx
from the bench):

- ``blf`` (Vector binary logging, CANoe/CANalyzer, the Vector log viewers) through
  python-can's ``can.BLFWriter``; time stamps to the nanosecond;
- ``asc`` (Vector ASCII) through ``can.ASCWriter``; time stamps to the microsecond,
  relative to the first frame;
- ``mf4`` (ASAM MDF 4.10: CANape, asammdfgui) through asammdf: the frames as an ASAM bus
  logging group ``CAN_DataFrame`` (the layout python-can's ``can.MF4Writer`` and
  ``can.MF4Reader`` use, so ``can.MF4Reader`` reads it back), the log's DBC attached to it,
  and beside them one channel group per decoded frame (``/can/signals/FRAME``: channels
  ``FRAME.SIGNAL`` with the DBC's units) and the plant's groups (``/plant/state``: the
  inputs as ``u.IN`` and the measured channels, SI with their units; ``/plant/energy``: the
  ledger ``E_*`` in J).

Time: the log's time (the bench's simulated time, from 0) after the run's wall start (the
log's metadata ``hil.wall_start``): MF4's header start time is the wall start and its
channels' time is the log's; BLF and ASC carry wall start + log time. The log records the
FD flag of each frame (``fd``; a log written before it had the flag: an FD frame is one of
more than 8 bytes) but not the bit-rate switch: FD frames are written without BRS.

A file that is not a readable MCAP log, or a log without CAN frames, is one line (exit 2);
a log cut off by a crash is exported as far as it reads, and says so on stderr."""

from __future__ import annotations

import base64
import calendar
import datetime
import hashlib
import json
import math
import sys
import time
from pathlib import Path

import can
import can.io.mf4 as can_mf4            # its ASAM bus-logging record (with asammdf installed)
import cantools
import numpy as np

from hil.errors import HilError
from hil.io.mcap_read import read_mcap

FORMATS = ("mf4", "blf", "asc")
FRAME_TOPICS = ("/can/rx", "/can/tx")


def wall_start_s(log) -> float:
    """The run's wall start (Unix seconds) from the log's metadata; 0 when it has none."""
    text = (log.metadata.get("hil") or {}).get("wall_start")
    if not text:
        return 0.0
    try:
        return float(calendar.timegm(time.strptime(text, "%Y-%m-%dT%H:%M:%SZ")))
    except ValueError:
        return 0.0


def log_frames(log, base_s: float = 0.0) -> list[can.Message]:
    """The raw frames of a log as ``can.Message`` in time order, ``timestamp = base_s +``
    the log time; ``is_rx`` for the ECU's (``/can/rx``)."""
    out = []
    for topic in FRAME_TOPICS:
        for t_ns, r in log.messages.get(topic, ()):
            try:
                data = base64.b64decode(r["data"])
                fd = bool(r.get("fd", len(data) > 8))
                out.append((int(t_ns), topic == "/can/tx", can.Message(
                    timestamp=base_s + t_ns * 1e-9, arbitration_id=int(r["id"]),
                    is_extended_id=bool(r["extended"]), is_fd=fd, data=data,
                    is_rx=topic == "/can/rx", channel=0)))
            except (KeyError, TypeError, ValueError) as e:
                raise HilError(f"{log.path}: {topic} at {t_ns * 1e-9:.6f} s: not a CAN frame "
                               f"record ({type(e).__name__}: {e})") from None
    # rx before tx at one time: the ECU's command of a cycle, then the bench's answer
    out.sort(key=lambda x: (x[0], x[1]))
    return [m for _t, _tx, m in out]


def _dbc_units(log) -> tuple[dict[str, dict[str, str]], list[tuple[str, bytes]], list[str]]:
    """``{frame: {signal: unit}}`` from the DBCs attached to the log, those DBCs, and the
    ones cantools could not read (their signals then have no unit)."""
    units: dict[str, dict[str, str]] = {}
    dbcs = [(n, d) for n, d in log.attachments.items() if n.lower().endswith(".dbc")]
    unread = []
    for name, data in dbcs:
        try:
            db = cantools.database.load_string(data.decode("utf-8", "replace"), "dbc",
                                               strict=False)
        except Exception as e:      # cantools' errors have no common base
            unread.append(f"{name} ({type(e).__name__}: {e})")
            continue
        for m in db.messages:
            units.setdefault(m.name, {}).update({s.name: s.unit or "" for s in m.signals})
    return units, dbcs, unread


def _numbers(msgs, key: str):
    """(t_s, values) of the messages that carry ``key`` as a number (None: NaN); None when
    one of its values is not a number (a named value)."""
    ts, vs = [], []
    for t_ns, rec in msgs:
        if key not in rec:
            continue
        v = rec[key]
        if v is None:
            v = math.nan
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            return None
        ts.append(t_ns * 1e-9)
        vs.append(float(v))
    return np.asarray(ts, dtype=np.float64), np.asarray(vs, dtype=np.float64)


def write_mf4(log, frames: list[can.Message], out: Path, base_s: float) -> dict:
    """The MF4 file (see the module docstring) of ``frames`` (:func:`log_frames`, the log's
    time) with the header's start time ``base_s``; the number of signals written and those
    left out (not numeric)."""
    try:                                    # the optional extra mf4
        from asammdf import MDF, Signal
        from asammdf.blocks.v4_blocks import SourceInformation
        from asammdf.blocks.v4_constants import BUS_TYPE_CAN, SOURCE_BUS, SOURCE_OTHER
    except ImportError:
        raise HilError("--to mf4: needs asammdf (pip install -e '.[mf4]')") from None
    STD_DTYPE = can_mf4.STD_DTYPE           # the ASAM bus-logging record python-can reads

    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.datetime.fromtimestamp(base_s, tz=datetime.timezone.utc)
    mdf.header.comment = f"hil export of {log.path}"
    units, dbcs, unread = _dbc_units(log)
    n = len(frames)
    rec = np.zeros(n, dtype=STD_DTYPE)
    for i, m in enumerate(frames):
        d = bytes(m.data)
        rec["CAN_DataFrame.BusChannel"][i] = 1
        rec["CAN_DataFrame.ID"][i] = m.arbitration_id
        rec["CAN_DataFrame.IDE"][i] = int(m.is_extended_id)
        rec["CAN_DataFrame.DLC"][i] = can.util.len2dlc(len(d))
        rec["CAN_DataFrame.DataLength"][i] = len(d)
        rec["CAN_DataFrame.DataBytes"][i, :len(d)] = np.frombuffer(d, dtype=np.uint8)
        rec["CAN_DataFrame.Dir"][i] = 0 if m.is_rx else 1
        rec["CAN_DataFrame.EDL"][i] = int(m.is_fd)
    # the log's time itself (from 0), not wall time less the wall start (float rounding)
    t = np.asarray([m.timestamp for m in frames], dtype=np.float64)
    att = None
    if dbcs:
        name, data = dbcs[0]
        att = (data, name, hashlib.md5(data).digest())
    mdf.append(Signal(name="CAN_DataFrame", samples=rec, timestamps=t, attachment=att,
                      source=SourceInformation(source_type=SOURCE_BUS, bus_type=BUS_TYPE_CAN)),
               acq_name="CAN1", comment="bus frames (rx: from the ECU, tx: from the bench)")
    n_sig = 0
    skipped = []
    other = SourceInformation(source_type=SOURCE_OTHER)
    for topic in sorted(log.messages):
        if not topic.startswith("/can/signals/"):
            continue
        frame = topic.removeprefix("/can/signals/")
        msgs = log.messages[topic]
        keys = list(dict.fromkeys(k for _t, r in msgs for k in r))
        sigs = []
        for key in keys:
            tv = _numbers(msgs, key)
            if tv is None:
                skipped.append(f"{frame}.{key}")
                continue
            sigs.append(Signal(tv[1], tv[0], name=f"{frame}.{key}",
                               unit=units.get(frame, {}).get(key, "")))
        # a multiplexed frame's signals are not all in every message: a group each
        for group in _by_time(sigs):
            mdf.append(group, acq_name=frame, comment=f"decoded signals of {frame} (DBC units)",
                       acq_source=other)
        n_sig += len(sigs)
    n_sig += _plant_groups(mdf, log, other)
    mdf.save(out, overwrite=True, compression=2)
    mdf.close()
    return {"signals": n_sig, "skipped": skipped, "dbc_unread": unread}


def _by_time(sigs):
    """Signals grouped by their time stamps (one channel group shares one time axis)."""
    groups: dict[bytes, list] = {}
    for s in sigs:
        groups.setdefault(s.timestamps.tobytes(), []).append(s)
    return list(groups.values())


def _plant_groups(mdf, log, source) -> int:
    """The plant's inputs and channels (``/plant/state``) and energy ledger
    (``/plant/energy``), SI, their units from the log's metadata."""
    from asammdf import Signal
    meta = log.metadata.get("hil") or {}
    try:
        ch_units = json.loads(meta.get("channel_units") or "{}")
        in_units = json.loads(meta.get("input_units") or "{}")
    except ValueError:
        ch_units, in_units = {}, {}
    n = 0
    state = log.messages.get("/plant/state") or []
    if state:
        t = np.asarray([t_ns * 1e-9 for t_ns, _r in state])
        for part, prefix, unit_of in (("inputs", "u.", in_units), ("channels", "", ch_units)):
            names = list(dict.fromkeys(k for _t, r in state for k in (r.get(part) or {})))
            sigs = []
            for k in names:
                v = np.asarray([_f((r.get(part) or {}).get(k)) for _t, r in state])
                sigs.append(Signal(v, t, name=f"{prefix}{k}", unit=str(unit_of.get(k, ""))))
            if sigs:
                mdf.append(sigs, acq_name=f"plant {part}", acq_source=source,
                           comment=f"/plant/state {part} (SI)")
                n += len(sigs)
    energy = log.messages.get("/plant/energy") or []
    if energy:
        t = np.asarray([t_ns * 1e-9 for t_ns, _r in energy])
        names = [k for k in dict.fromkeys(k for _t, r in energy for k in r) if k != "t"]
        sigs = [Signal(np.asarray([_f(r.get(k)) for _t, r in energy]), t, name=k, unit="J")
                for k in names]
        if sigs:
            mdf.append(sigs, acq_name="energy ledger", acq_source=source,
                       comment="/plant/energy (J)")
            n += len(sigs)
    return n


def _f(v) -> float:
    return math.nan if v is None or isinstance(v, (str, bool, dict, list)) else float(v)


def export(path, fmt: str, out=None) -> dict:
    """Export the MCAP log ``path`` as ``fmt`` (mf4, blf, asc) to ``out`` (default: beside
    it, its suffix changed); what was written."""
    if fmt not in FORMATS:
        raise HilError(f"--to: {fmt}: must be one of {', '.join(FORMATS)}")
    path = Path(path)
    out = Path(out) if out else path.with_suffix("." + fmt)
    log = read_mcap(path)
    base = wall_start_s(log)
    frames = log_frames(log)
    if not frames:
        raise HilError(f"{path}: /can/rx, /can/tx: no CAN frames in this log")
    res = {"out": str(out), "frames": len(frames), "complete": log.complete,
           "recovery": log.recovery.get("note") if log.recovery else None}
    if fmt == "mf4":
        res.update(write_mf4(log, frames, out, base))
    else:
        writer = can.BLFWriter(out) if fmt == "blf" else can.ASCWriter(out)
        try:
            for m in frames:
                m.timestamp += base
                writer.on_message_received(m)
        finally:
            writer.stop()
    return res


def cmd_export(args) -> int:
    res = export(args.mcap, args.to, args.output)
    if res["recovery"]:
        print(f"hil: {args.mcap}: recovery: {res['recovery']}; exported what was read",
              file=sys.stderr)
    extra = f", {res['signals']} signals" if "signals" in res else ""
    print(f"hil export: {res['out']}: {res['frames']} frames{extra}")
    for d in res.get("dbc_unread") or ():
        print(f"hil export: {args.mcap}: attachment {d}: its decoded signals have no units",
              file=sys.stderr)
    if res.get("skipped"):
        print(f"hil export: not numeric, left out: {', '.join(res['skipped'])}", file=sys.stderr)
    return 0
