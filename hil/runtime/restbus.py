"""The restbus: the frames of the machine's other nodes, sent by the bench for them.

An ECU on a machine hears more than the bench's sensor frames: a display, an engine
controller, a joystick send their own frames, with their own alive counters and CRCs, and
an ECU may judge them (a missing display frame, a wrong counter). The DBC names those
nodes; the frames of every node that is neither the ECU under test (a sender of a mapped
command frame) nor the bench (``contract.bench_node``) are the restbus
(hil.contract.external.restbus_frames: :class:`hil.contract.model.RestbusFrame`).

The bench sends each at its cycle time (``GenMsgCycleTime``, whole bench cycles; the frames
of cycle k after the bench's own sensor frames), with its own alive counter and CRC where
the mapping's ``direction: restbus`` entry gives it an E2E scheme (hil.contract.e2e:
``ours``, AUTOSAR profile 2 or 5), and its signals' values from the DBC's initial values
(``GenSigStartValue``). A node can be switched off and on while the bench runs (the control
path's ``restbus`` request: ``hil ctl restbus NODE off``, ``hil_bench.restbus(NODE, False)``):
off, none of its frames; on again, its frames restart as a node powering up does, its
alive counters at 0. Each switch is an event ``restbus_node``.

:class:`Restbus` is also the sending side of a recorded bus played beside the run (hil.runtime.playbus).
"""

from __future__ import annotations

import can

from hil.contract import e2e
from hil.errors import HilError


class _Frame:
    __slots__ = ("rf", "every", "sender", "payload", "sent", "node")

    def __init__(self, rf, every):
        self.rf = rf
        self.every = every
        self.node = rf.node
        self.sender = e2e.SchemeSender(rf.scheme) if rf.scheme.name != "none" else None
        self.sent = 0
        self.payload = b""
        self.encode()

    def encode(self) -> None:
        """The frame's payload from its values (the E2E bits written per frame sent)."""
        vals = dict(self.rf.values)
        for n in self.rf.e2e_names:
            vals[n] = 0
        self.payload = bytes(self.rf.message.encode(vals, scaling=True, strict=False))


class Restbus:
    """The restbus of one bridge: ``send(k)`` every cycle (the bridge's transmit path)."""

    def __init__(self, bridge, frames):
        self.bridge = bridge
        period_ms = bridge.period_s * 1e3
        self.frames: list[_Frame] = []
        for rf in frames:
            every = rf.cycle_ms / period_ms
            n = max(1, int(round(every)))
            if abs(every - n) > 1e-9 * max(1.0, every):
                raise HilError(f"{bridge.contract.source}: {rf.name}: cycle time {rf.cycle_ms:g} ms "
                               f"is not a whole number of bench periods ({period_ms:g} ms)")
            self.frames.append(_Frame(rf, n))
        self.nodes = sorted({f.node for f in self.frames})
        self.off: set[str] = set()
        self.ids = {f.rf.frame_id for f in self.frames}
        self.send_failed = 0
        self._next = 0                  # the first cycle with a frame due

    def send(self, k: int) -> None:
        """Cycle k's restbus frames onto the bus (the nodes switched on)."""
        if k < self._next:              # none due (the next one's cycle: most cycles)
            return
        bus = self.bridge.bus
        off = self.off
        nxt = None
        for fr in self.frames:
            if k % fr.every:
                due = k + fr.every - k % fr.every
                nxt = due if nxt is None or due < nxt else nxt
                continue
            nxt = k + fr.every if nxt is None or k + fr.every < nxt else nxt
            if off and fr.node in off:
                continue
            data = fr.payload
            if fr.sender is not None:
                data = bytes(fr.sender.protect(bytearray(data)))
            rf = fr.rf
            if bus.send(can.Message(arbitration_id=rf.frame_id, data=data,
                                    is_extended_id=rf.extended, is_fd=rf.is_fd,
                                    bitrate_switch=rf.is_fd)):
                fr.sent += 1
            else:
                self.send_failed += 1

    def switch(self, k: int, node: str, on: bool) -> dict:
        """Switch ``node`` off or on at the boundary before cycle k (control ``restbus``)."""
        if node not in self.nodes:
            raise HilError(f"restbus: node {node!r}: not a restbus node (nodes: "
                           f"{', '.join(self.nodes) or 'none'})")
        was = node not in self.off
        if on:
            self.off.discard(node)
            if not was:                 # powering up: its alive counters start again
                for fr in self.frames:
                    if fr.node == node and fr.sender is not None:
                        fr.sender.counter = 0
        else:
            self.off.add(node)
        self.bridge.event("restbus_node", at_k=k, node=node, on=on, was_on=was)
        return {"node": node, "on": on, "was_on": was}

    def set_value(self, frame: str, signal: str, value: float) -> None:
        """A signal of a restbus frame takes ``value`` (the DBC's units) from the next frame."""
        for fr in self.frames:
            if fr.rf.name == frame:
                if signal not in fr.rf.values or signal in fr.rf.e2e_names:
                    raise HilError(f"restbus: {frame}.{signal}: not a value signal of the frame "
                                   f"(signals: {', '.join(n for n in fr.rf.values if n not in fr.rf.e2e_names)})")
                fr.rf.values[signal] = float(value)
                fr.encode()
                return
        raise HilError(f"restbus: frame {frame!r}: not a restbus frame (frames: "
                       f"{', '.join(f.rf.name for f in self.frames)})")

    def _frame(self, frame: str) -> _Frame:
        for fr in self.frames:
            if fr.rf.name == frame:
                return fr
        raise HilError(f"restbus: frame {frame!r}: not a restbus frame (frames: "
                       f"{', '.join(f.rf.name for f in self.frames)})")

    def value(self, frame: str, signal: str) -> float:
        fr = self._frame(frame)
        if signal not in fr.rf.values:
            raise HilError(f"restbus: {frame}.{signal}: no such signal")
        return float(fr.rf.values[signal])

    def signal(self, frame: str, signal: str):
        """The cantools signal ``signal`` of restbus frame ``frame``."""
        return next(s for s in self._frame(frame).rf.message.signals if s.name == signal)

    def report(self) -> dict:
        return {"nodes": self.nodes, "off": sorted(self.off), "send_failed": self.send_failed,
                "frames": {f.rf.name: {"node": f.node, "id": f"0x{f.rf.frame_id:X}",
                                       "cycle_ms": f.rf.cycle_ms, "e2e": f.rf.scheme.name,
                                       "sent": f.sent} for f in self.frames}}
