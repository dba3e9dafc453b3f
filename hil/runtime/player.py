"""Replay recorded sensor frames onto a bus, with the recorded timing or scaled.

The frames come from the recording itself, byte for byte:
- our MCAP log: the ``/can/tx`` frames (what the bench sent to the ECU);
- a CAN trace (asc, blf, candump .log, trc, csv, mf4): the frames of the profile's sensor
  messages (DBC contract: ``direction: sensor``; a plain DBC: frames whose signals are all
  measured channels). The ECU's own command frames are not replayed: the ECU under test
  sends its own.

Timing is python-can's :class:`can.MessageSync` (absolute schedule from the first frame,
no drift); ``speed`` scales the recorded time stamps first (2 = twice as fast). A session
CSV holds no frames and is refused (replay it to the plant instead).
"""

from __future__ import annotations

import base64
import time
from pathlib import Path

import can
import numpy as np

from hil.errors import HilError
from hil.io.cantrace import sensor_frames
from hil.io.mcap_read import read_mcap
from hil.io.sessions import csv_kind


def recorded_frames(path, profile=None, dbc=None) -> list[can.Message]:
    """The sensor frames of a recording, as ``can.Message`` with their recorded timestamps."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".mcap":
        log = read_mcap(p, topics=["/can/tx"])
        frames = []
        for t_ns, r in sorted(log.messages.get("/can/tx", ()), key=lambda m: m[0]):
            fd = bool(r.get("fd", False))       # absent in older logs: classic CAN
            frames.append(can.Message(timestamp=t_ns * 1e-9, arbitration_id=int(r["id"]),
                                      is_extended_id=bool(r["extended"]), dlc=int(r["dlc"]),
                                      data=base64.b64decode(r["data"]), is_fd=fd,
                                      bitrate_switch=fd))
        if not frames:
            raise HilError(f"{p}: /can/tx: no sensor frames in this log")
        return frames
    if suffix == ".csv":
        if csv_kind(p) == "session":
            raise HilError(f"{p}: line 1: a session CSV holds no CAN frames; replay it "
                           f"--to-plant, or replay an MCAP log or a CAN trace --to-bus")
    if profile is None:
        raise HilError(f"{p}: -: a CAN trace needs --profile (its DBC tells sensor frames from commands)")
    frames = sensor_frames(p, profile, dbc)
    if not frames:
        raise HilError(f"{p}: -: no sensor frames of profile '{profile.name}' in the trace")
    return frames


def scaled(frames, speed: float = 1.0) -> list[can.Message]:
    """Copies with time stamps relative to the first frame divided by ``speed``."""
    if not speed > 0:
        raise HilError(f"--speed: {speed} must be > 0")
    t0 = frames[0].timestamp
    out = []
    for m in frames:
        out.append(can.Message(timestamp=(m.timestamp - t0) / speed, arbitration_id=m.arbitration_id,
                               is_extended_id=m.is_extended_id, dlc=m.dlc, data=m.data,
                               is_fd=m.is_fd, bitrate_switch=m.bitrate_switch, channel=None))
    return out


def play(frames, bus, speed: float = 1.0, progress=None, skip: float = 60.0) -> dict:
    """Send ``frames`` on ``bus`` at their recorded times (scaled by ``speed``).

    Returns {"frames", "sent", "send_errors", "duration_s", "wall_s", "late_p50_ms",
    "late_p99_ms", "late_max_ms"}: lateness is the send time after the scheduled time."""
    msgs = scaled(frames, speed)
    n = len(msgs)
    late = np.zeros(n)
    sent = errors = 0
    t_start = None
    for i, msg in enumerate(can.MessageSync(msgs, timestamps=True, gap=0.0, skip=skip)):
        now = time.perf_counter()
        if t_start is None:
            t_start = now
        try:
            bus.send(msg)
            sent += 1
        except can.CanError:
            errors += 1
        late[i] = now - t_start - msg.timestamp
        if progress is not None and i % 5000 == 0:
            progress(i, n)
    wall = time.perf_counter() - (t_start or time.perf_counter())
    lm = late[:sent + errors] * 1e3
    return {"frames": n, "sent": sent, "send_errors": errors,
            "duration_s": float(msgs[-1].timestamp) if n else 0.0, "wall_s": wall,
            "late_p50_ms": float(np.percentile(lm, 50)) if n else 0.0,
            "late_p99_ms": float(np.percentile(lm, 99)) if n else 0.0,
            "late_max_ms": float(lm.max()) if n else 0.0}
