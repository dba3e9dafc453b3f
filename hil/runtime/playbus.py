"""A recorded bus played beside a running bench (``hil run --play-bus FILE``, a scenario's
``play_bus`` step): the traffic of other machines' nodes, at its own timing.

The trace (a candump log, .asc, .blf, .trc, .csv: python-can's readers, through
hil.io.cantrace.read_frames with its one-line errors) is read whole before the loop starts:
the loop never waits for a file. Its frames go on the bus at their recorded times relative
to its first frame, counted from the cycle the playing starts (``at``), each in the first
bench cycle at or after its time (after the bench's own frames of that cycle).

**Frames the contract owns are never taken from it**: a recorded frame with the id of a
command frame, a sensor frame, a frame the ECU sends that the DBC describes, or a restbus
frame is dropped when the trace is read and counted (``skipped_by_id``): a recording of
another bench's run cannot steer the plant nor stand in for the bench's sensors. Error and
remote frames are not played either. The start and the end are events (``play_bus``,
``play_bus_end``).
"""

from __future__ import annotations

import can

from pathlib import Path

from hil.errors import HilError
from hil.io.cantrace import TRACE_SUFFIXES, read_frames


class PlayBus:
    """The frames of one trace, to send from cycle ``at_k`` on (``send(k)`` each cycle)."""

    def __init__(self, bridge, path, at_k: int = 0):
        self.bridge = bridge
        self.path = str(path)
        c = bridge.contract
        owned = {f.frame_id for f in c.frames}
        owned |= {e.frame_id for e in (c.ecu_frames or ())}
        owned |= {r.frame_id for r in getattr(c, "restbus", ())}
        self.owned = owned
        p = Path(self.path)
        if p.suffix.lower() not in TRACE_SUFFIXES:
            raise HilError(f"{self.path}: -: not a CAN trace (a {', '.join(TRACE_SUFFIXES)} file)")
        if not p.is_file():
            raise HilError(f"{self.path}: -: no such file")
        frames = read_frames(self.path)
        t0 = frames[0].timestamp
        P = bridge.period_s
        self.skipped_by_id: dict[str, int] = {}
        self.plan: list[tuple[int, can.Message]] = []
        for m in frames:
            if m.arbitration_id in owned:
                key = f"0x{m.arbitration_id:X}"
                self.skipped_by_id[key] = self.skipped_by_id.get(key, 0) + 1
                continue
            # the first bench cycle at or after the frame's recorded time
            k = int(-(-round((m.timestamp - t0) / P * 1e6) // 1_000_000))
            self.plan.append((k, can.Message(arbitration_id=m.arbitration_id, data=m.data,
                                             is_extended_id=m.is_extended_id, is_fd=m.is_fd,
                                             bitrate_switch=m.bitrate_switch)))
        self.plan.sort(key=lambda x: x[0])
        self.at_k = int(at_k)
        self.i = 0
        self.sent = 0
        self.send_failed = 0
        self.started = False
        self.done = False

    def send(self, k: int) -> None:
        if self.done or k < self.at_k:
            return
        br = self.bridge
        if not self.started:
            self.started = True
            br.event("play_bus", path=self.path, frames=len(self.plan),
                     skipped_by_id=dict(self.skipped_by_id),
                     duration_s=round(self.plan[-1][0] * br.period_s, 6) if self.plan else 0.0)
        rel = k - self.at_k
        plan = self.plan
        bus = br.bus
        while self.i < len(plan) and plan[self.i][0] <= rel:
            if bus.send(plan[self.i][1]):
                self.sent += 1
            else:
                self.send_failed += 1
            self.i += 1
        if self.i >= len(plan):
            self.done = True
            br.event("play_bus_end", path=self.path, sent=self.sent, failed=self.send_failed)

    def report(self) -> dict:
        return {"path": self.path, "at_k": self.at_k, "frames": len(self.plan), "sent": self.sent,
                "send_failed": self.send_failed, "skipped_by_id": dict(self.skipped_by_id),
                "done": self.done}
