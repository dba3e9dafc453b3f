"""Network faults on the bench's own frames, per frame (``net_fault``): the bus misbehaving
on purpose, so that a test can see what the ECU under test does about it.

A fault is asked for through the control path (hil.runtime.control ``net_fault``: ``hil
ctl net-fault``, the pytest plugin's ``hil_bench.net_fault``, a scenario step) and applied
at the cycle boundary like every other request: it acts on the frames of the cycle it is
applied at. Its start and its end are events (``net_fault``, ``net_fault_end``: the frame,
the kind, its value, how many frames it touched, why it ended).

Kinds (``value`` in brackets; each lasts ``count`` frames of that frame or ``seconds``
simulated seconds, or until ``net_clear``):

==============  ============================================================================
drop            the frame is encoded (its alive counter moves on) and not sent: lost on
                the wire
delay           [s] each frame sent that much later (whole bench cycles), in order
jitter          [s] each frame sent 0..value later, a draw per frame (seeded: the
                request's ``seed``, default 0; the event gives it), never out of order
cycle           [s] the frame's cycle time is value instead of its own (whole bench cycles)
crc             the frame's E2E CRC is wrong (its bits inverted); E2E frames only
counter_freeze  the alive counter stays at its value (the CRC is right for it); E2E only
counter_jump    [n] the alive counter jumps by n once (the CRC right); E2E only; one frame
stale           the values stay what they were at the start (the tick and the alive
                counter run on, the CRC is right): stale data a counter does not reveal
dlc             [n] sent with n bytes (cut, or padded with zeros)
id_type         sent with the other id type (11-bit as 29-bit, 29-bit as 11-bit)
fd              sent as CAN FD (an FD frame: as classic CAN)
burst           [n] each frame sent n times in its cycle (copies: the same counter)
bus_off         (no frame) the bench's controller bus-off: none of its frames for
                ``seconds`` (default 0.1 s, a restart-ms of 100), then back; simulated
                (the interface's own error states are not driven)
==============  ============================================================================

The fault touches what the bench puts on the bus only: the plant, the transducers and the
values of ``read``/``history`` are those of a healthy frame; the log's ``/can`` records
the bytes sent (under the frame's own id type and DLC).
"""

from __future__ import annotations

import math
import random

from hil.contract.model import SignalKind
from hil.errors import HilError
from hil.runtime.control import check_bounds, si_value

KINDS = ("drop", "delay", "jitter", "cycle", "crc", "counter_freeze", "counter_jump", "stale",
         "dlc", "id_type", "fd", "burst", "bus_off")
E2E_KINDS = ("crc", "counter_freeze", "counter_jump")
VALUE_KINDS = {"delay": "s", "jitter": "s", "cycle": "s", "counter_jump": "", "dlc": "",
               "burst": ""}
MAX_COUNT = 10_000_000          # frames a fault may last at most
MAX_DELAY_S = 10.0              # the longest delay, jitter, cycle time
MAX_BURST = 64                  # copies of a frame in one cycle at most
BUS_OFF_DEFAULT_S = 0.1
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class NetFault:
    """One active fault of one frame (or of the bus, ``bus_off``)."""

    __slots__ = ("kind", "frame", "value", "count", "until_k", "start_k", "touched", "rng",
                 "seed", "frozen", "last_release", "start_every")

    def __init__(self, kind, frame, value, count, until_k, start_k, seed):
        self.kind = kind
        self.frame = frame              # the FrameDef (None: bus_off)
        self.value = value
        self.count = count              # frames left to touch (None: by time or until cleared)
        self.until_k = until_k          # the first cycle it no longer acts on (None: no end)
        self.start_k = start_k
        self.touched = 0
        self.seed = seed
        self.rng = random.Random(seed)
        self.frozen = None              # stale: the values; counter_freeze: the counter
        self.last_release = -1          # jitter: the last frame's release cycle (in order)

    def describe(self) -> dict:
        return {"frame": None if self.frame is None else self.frame.name, "fault": self.kind,
                "frame_cycle_ms": None if self.frame is None else self.frame.cycle_ms,
                "value": self.value, "count": self.count, "until_k": self.until_k,
                "start_k": self.start_k, "frames_touched": self.touched}


class NetFaults:
    """The network faults of one bridge. The bridge asks :attr:`active` (a bool, the one
    check of the healthy path) and, while a fault is active, hands each sensor frame's
    schedule, values and bytes through :meth:`due`, :meth:`values`, :meth:`counter` and
    :meth:`wire`; :meth:`release` gives the delayed frames due in a cycle."""

    def __init__(self, bridge):
        self.bridge = bridge
        self.faults: dict[tuple[str, str], NetFault] = {}
        self.held: list[tuple[int, int, object, bool, bool, bytes, dict | None]] = []
        self.active = False
        self.bus_off_until = -1
        self._seq = 0                   # the order of held-back frames

    # ---- requests (the loop thread, at a cycle boundary) -----------------------------
    def frame_named(self, name) -> object:
        return frame_named(self.bridge.contract.sensors, name)

    def start(self, k: int, kind: str, frame: str | None, value=None, count=None,
              seconds=None, seed: int = 0, run_s: float | None = None) -> dict:
        """Check (:func:`check_request`) and start one fault at cycle k; the event
        ``net_fault``."""
        br = self.bridge
        f, value, count, n = check_request(br.contract.sensors, br.period_s, kind, frame,
                                           value, count, seconds, run_s)
        until = None if n is None else k + n
        key = (None if f is None else f.name, kind)
        if key in self.faults:
            self._end(self.faults.pop(key), k, "replaced")
        nf = NetFault(kind, f, value, count, until, k, int(seed))
        if kind == "counter_freeze":
            nf.frozen = br.tx_ep[f.frame_id].sender.counter
        if kind == "bus_off":
            self.bus_off_until = until
        self.faults[key] = nf
        self.active = True
        ev = {**nf.describe(), "seconds": None if n is None else round(n * br.period_s, 9)}
        if kind == "jitter":
            ev["seed"] = nf.seed
        if kind == "bus_off":
            ev.update(simulated=True, interface=br.bus.cfg.describe(),
                      note="the bench sends none of its frames; the interface's own error "
                           "states are not driven")
        br.event("net_fault", at_k=k, **ev)
        return ev

    def clear(self, k: int, frame=None, kind=None) -> list[dict]:
        """End the faults of ``frame`` (a name; None: every frame) of ``kind`` (None: all)."""
        name = None if frame in (None, "", "*") else self.frame_named(frame).name
        if kind is not None and kind not in KINDS:
            raise HilError(f"net_clear: kind {kind!r}: unknown (kinds: {', '.join(KINDS)})")
        gone = [key for key in self.faults
                if (name is None or key[0] == name) and (kind is None or key[1] == kind)]
        out = []
        for key in gone:
            out.append(self._end(self.faults.pop(key), k, "cleared"))
        self._refresh()
        return out

    def _end(self, nf: NetFault, k: int, why: str) -> dict:
        if nf.kind == "bus_off":
            self.bus_off_until = -1
        ev = {**nf.describe(), "why": why}
        self.bridge.event("net_fault_end", at_k=k, **ev)
        return ev

    def _refresh(self) -> None:
        self.active = bool(self.faults) or bool(self.held)

    def report(self) -> list[dict]:
        return [nf.describe() for nf in self.faults.values()]

    # ---- the transmit path (the loop thread, while active) ---------------------------
    def begin(self, k: int) -> None:
        """Before cycle k's frames: end the faults whose time is up."""
        for key, nf in list(self.faults.items()):
            if nf.until_k is not None and k >= nf.until_k:
                del self.faults[key]
                self._end(nf, k, "time")
        self._refresh()

    def _touch(self, nf: NetFault, k: int) -> None:
        nf.touched += 1
        if nf.count is not None:
            nf.count -= 1
            if nf.count <= 0:
                del self.faults[(nf.frame.name, nf.kind)]
                self._end(nf, k + 1, "count")

    def silent(self, k: int) -> bool:
        """Bus-off: the bench sends nothing this cycle."""
        return k < self.bus_off_until

    def due(self, f, k: int, due: bool) -> bool:
        """Whether frame f goes in cycle k (``due``: by its own schedule)."""
        nf = self.faults.get((f.name, "cycle"))
        if nf is None:
            return due
        every = max(1, int(round(nf.value / self.bridge.period_s)))
        go = (k - nf.start_k) % every == 0
        if go:
            nf.touched += 1
        return go

    def values(self, f, k: int, data: dict) -> dict:
        """The values frame f sends (``stale``: those of the fault's first frame, the tick
        and the E2E bits running on)."""
        nf = self.faults.get((f.name, "stale"))
        if nf is None:
            return data
        if nf.frozen is None:
            nf.frozen = dict(data)
        out = dict(nf.frozen)
        for s in f.signals:
            if s.kind == SignalKind.TICK and s.name in data:
                out[s.name] = data[s.name]
        self._touch(nf, k)
        return out

    def counter(self, f, k: int) -> None:
        """Before frame f is encoded: its sender's alive counter frozen or jumped."""
        faults = self.faults
        sender = self.bridge.tx_ep[f.frame_id].sender
        nf = faults.get((f.name, "counter_freeze"))
        if nf is not None:
            sender.counter = nf.frozen
            self._touch(nf, k)
        nf = faults.get((f.name, "counter_jump"))
        if nf is not None:
            sender.counter = (sender.counter + nf.value - 1) % sender.scheme.mod
            self._touch(nf, k)

    def wire(self, f, k: int, payload: bytes) -> list[tuple[int, bool, bool, bytes]]:
        """What goes on the bus for frame f's payload of cycle k: a list of ``(release
        cycle, extended, fd, bytes)`` (empty: dropped; a release after k: held back)."""
        faults = self.faults
        ext, fd = bool(f.extended), bool(f.is_fd)
        nf = faults.get((f.name, "drop"))
        if nf is not None:
            self._touch(nf, k)
            return []
        data = payload
        nf = faults.get((f.name, "crc"))
        if nf is not None:
            start, length = f.e2e_scheme.signals[0]
            n = int.from_bytes(data, "little") ^ (((1 << length) - 1) << start)
            data = n.to_bytes(len(data), "little")
            self._touch(nf, k)
        nf = faults.get((f.name, "dlc"))
        if nf is not None:
            n = nf.value
            data = bytes(data[:n]) + bytes(max(0, n - len(data)))
            self._touch(nf, k)
        nf = faults.get((f.name, "id_type"))
        if nf is not None:
            ext = not ext
            self._touch(nf, k)
        nf = faults.get((f.name, "fd"))
        if nf is not None:
            fd = not fd
            self._touch(nf, k)
        release = k
        nf = faults.get((f.name, "delay"))
        if nf is not None:
            release = k + int(round(nf.value / self.bridge.period_s))
            self._touch(nf, k)
        nf = faults.get((f.name, "jitter"))
        if nf is not None:
            most = int(round(nf.value / self.bridge.period_s))
            r = max(k + nf.rng.randint(0, most), nf.last_release)
            nf.last_release = r
            release = max(release, r)
            self._touch(nf, k)
        copies = 1
        nf = faults.get((f.name, "burst"))
        if nf is not None:
            copies = nf.value
            self._touch(nf, k)
        return [(release, ext, fd, bytes(data))] * copies

    def hold(self, release: int, f, ext: bool, fd: bool, data: bytes, signals) -> None:
        self._seq += 1
        self.held.append((release, self._seq, f, ext, fd, data, signals))
        self.active = True

    def release(self, k: int) -> list:
        """The held-back frames due at cycle k, in the order they were held."""
        if not self.held:
            return []
        due = [h for h in self.held if h[0] <= k]
        if due:
            self.held = [h for h in self.held if h[0] > k]
            due.sort(key=lambda h: (h[0], h[1]))
        return [h[2:] for h in due]


def frame_named(sensors, name):
    """The bench's frame ``name`` (its name, or its id as ``0x...``)."""
    for f in sensors:
        if f.name == name or (isinstance(name, str) and name.lower().startswith("0x")
                              and f.frame_id == int(name, 16)):
            return f
    have = ", ".join(f.name for f in sensors)
    raise HilError(f"net_fault: frame {name!r}: not a frame the bench sends "
                   f"(its frames: {have})")


def check_request(sensors, period: float, kind: str, frame, value=None, count=None,
                  seconds=None, run_s: float | None = None):
    """One ``net_fault`` request checked (the control path, and a scenario at collection):
    ``(frame, value, count, cycles)``, ``cycles`` its length in bench cycles (None: by
    count or until cleared). Bounds: counts 1..MAX_COUNT frames, times > 0 and up to the
    run's duration (or 3600 s), delays and cycle times up to MAX_DELAY_S, values per kind;
    the E2E kinds on E2E frames only."""
    if kind not in KINDS:
        raise HilError(f"net_fault: kind {kind!r}: unknown (kinds: {', '.join(KINDS)})")
    longest = 3600.0 if run_s is None else run_s
    why = ("the run's duration" if run_s is not None else
           "the stated maximum for a run without a duration")
    if kind == "bus_off":
        if frame not in (None, "", "*"):
            raise HilError("net_fault: bus_off is the bench's whole controller: give no frame")
        if value is not None or count is not None:
            raise HilError("net_fault: bus_off: takes seconds only")
        s = BUS_OFF_DEFAULT_S if seconds is None else si_value(seconds, "s", "net_fault: seconds")
        check_bounds("net_fault: seconds", s, "s", 0.0, longest, positive=True, why=why)
        return None, None, None, max(1, int(round(s / period)))
    if frame in (None, ""):
        raise HilError(f"net_fault: {kind}: missing 'frame'")
    f = frame_named(sensors, frame)
    if kind in E2E_KINDS and not f.e2e:
        raise HilError(f"net_fault: {kind}: frame {f.name} has no E2E protection "
                       f"(e2e: none in its contract): no CRC or alive counter to corrupt")
    if kind == "id_type" and f.extended and f.frame_id > 0x7FF:
        raise HilError(f"net_fault: id_type: frame {f.name}'s id 0x{f.frame_id:X} does not "
                       f"fit an 11-bit id")
    if kind == "fd" and f.is_fd and f.dlc > 8:
        raise HilError(f"net_fault: fd: frame {f.name} has {f.dlc} bytes, more than a "
                       f"classic frame holds")
    value = _value(kind, f, value, period)
    if count is not None and seconds is not None:
        raise HilError(f"net_fault: {kind}: give count or seconds, not both")
    n = None
    if kind == "counter_jump":
        if count is not None or seconds is not None:
            raise HilError("net_fault: counter_jump: one jump, no count or seconds")
        return f, value, 1, None
    if count is not None:
        if isinstance(count, bool) or not isinstance(count, (int, float)) \
                or not math.isfinite(count) or count != int(count):
            raise HilError(f"net_fault: count: {count!r} is not a whole number")
        count = int(count)
        check_bounds("net_fault: count", count, "frames", 1, MAX_COUNT)
    elif seconds is not None:
        s = si_value(seconds, "s", "net_fault: seconds")
        check_bounds("net_fault: seconds", s, "s", 0.0, longest, positive=True, why=why)
        n = max(1, int(round(s / period)))
    return f, value, count, n


def _value(kind, f, value, period, check=check_bounds):
    if kind not in VALUE_KINDS:
        if value is not None:
            raise HilError(f"net_fault: {kind}: takes no value")
        return None
    if value is None:
        if kind == "counter_jump":
            value = 2
        elif kind == "burst":
            value = 2
        else:
            raise HilError(f"net_fault: {kind}: missing 'value' "
                           f"({'seconds' if VALUE_KINDS[kind] else 'a whole number'})")
    if VALUE_KINDS[kind] == "s":
        v = si_value(value, "s", f"net_fault: {kind}")
        check(f"net_fault: {kind}", v, "s", 0.0, MAX_DELAY_S,
              positive=True, why="the stated maximum")
        if kind == "cycle" and abs(v / period - round(v / period)) > 1e-6:
            raise HilError(f"net_fault: cycle: {v:g} s is not a whole number of bench "
                           f"periods ({period:g} s)")
        n = max(1, int(round(v / period)))
        return n * period
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise HilError(f"net_fault: {kind}: {value!r} is not a whole number")
    try:
        n = int(str(value), 0) if isinstance(value, str) else value
    except ValueError:
        raise HilError(f"net_fault: {kind}: {value!r} is not a whole number") from None
    if not math.isfinite(n) or n != int(n):
        raise HilError(f"net_fault: {kind}: {value!r} is not a whole number")
    n = int(n)
    if kind == "counter_jump":
        mod = f.e2e_scheme.mod
        check("net_fault: counter_jump", n, "", 2, mod - 1,
              why=f"a step of 1 is no jump, the counter counts modulo {mod}")
    elif kind == "burst":
        check("net_fault: burst", n, "copies", 2, MAX_BURST)
    elif kind == "dlc":
        lengths = FD_LENGTHS if f.is_fd else range(0, 9)
        if n not in lengths or n == f.dlc:
            raise HilError(f"net_fault: dlc: {n} bytes: give another length than the "
                           f"frame's {f.dlc} ({'CAN FD: ' if f.is_fd else ''}"
                           f"{', '.join(map(str, lengths))})")
    return n
