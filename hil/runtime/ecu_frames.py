"""Every frame the ECU sends, read: decoded in the DBC's units, timed against its cycle,
kept for ``read``/``history`` of ``ecu.FRAME.SIGNAL`` and logged on ``/ecu/FRAME``.

The ECU's frames are the contract's ``ecu_frames`` (hil.contract.model.EcuFrame): the
command frames the mapping binds and the ECU's own frames it does not (a status or
diagnostic frame). The bridge's command path (hil.contract.endpoint) decodes only a command
frame's input signals, in SI, for the plant; this reader decodes *every* signal of every
ECU frame with the DBC's own message (cantools' conversion; the frame codec's precompiled
plan where the frame allows it), in the DBC's units, choices as their numbers:
the ECU's state, its active DTC, the unmapped signals of a command frame.

Where the work is done. With the bus I/O threads (hil.runtime.busio, real and scaled
time) the receive thread calls :meth:`EcuFrames.take` for each frame with an ECU id as it
arrives: the arrival time and the decode happen there, outside the cycle. The cycle, when
it handles the frame, calls :meth:`EcuFrames.apply` with the verdict (a command frame's E2E
check is the cycle's): an accepted frame's values become the current ones, go into the
history and are returned for the log. Without the threads (``bus_io: cycle``, lockstep)
the cycle takes and applies the frame at once.

Timing. Each arrival of a frame with the frame's identity (id, id type, FD) is stamped:
in real time by the monotonic clock (times the scale in scaled time: bench seconds), in
lockstep by the cycle that took it (``k * period``: exact, the same on every run). Against
the DBC's cycle time T (``GenMsgCycleTime``), over the intervals d between arrivals:
``jitter = |d - T|`` (p50, p99, max), ``missed`` cycles (an interval over 1.5 T counts
``round(d / T) - 1``), ``bursts`` (an interval under 0.5 T: two frames in one cycle), and the
intervals' mean, min and max. The count, mean, min, max, missed cycles, bursts and the
largest jitter run over the whole run; the p50 and p99 of the jitter are over the last
``INTERVALS_KEPT`` intervals (a ring: a day at 1 kHz would otherwise hold 690 MB).
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np

from hil.contract.codec import FrameCodec

INTERVALS_KEPT = 1 << 16      # the jitter percentiles' window, intervals (512 KiB a frame)

PREFIX = "ecu."
PENDING_MAX = 100_000


def ecu_frame_schema(ef) -> dict:
    """The JSON schema of ``/ecu/<FRAME>`` (hil.io.mcap_log): ``t`` and every signal of the
    frame, each described by its DBC unit, its choices and its comment."""
    props = {"t": {"type": "number", "description": "the cycle that took the frame, s"}}
    for sig in ef.message.signals:
        desc = [f"unit {sig.unit}" if sig.unit else "no unit"]
        if sig.choices:
            desc.append("choices " + ", ".join(f"{int(k)} {v}" for k, v in sig.choices.items()))
        if sig.comment:
            desc.append(str(sig.comment))
        props[sig.name] = {"type": "number", "description": "; ".join(desc)}
    kind = "command frame" if ef.command is not None else "the ECU's own frame"
    return {"type": "object", "title": f"hil.ecu.{ef.name}", "properties": props,
            "description": f"{ef.name} (0x{ef.frame_id:X}, {kind}) as the ECU sent it, "
                           f"in the DBC's units; a multiplexed frame: the page that came"}


class EcuFrameReader:
    """One ECU frame: its decoder, its arrivals, its current values and their history."""

    def __init__(self, ef, hist_len: int):
        self.ef = ef
        self.name = ef.name
        self.names = tuple(ef.signal_names)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.message = ef.message
        self.multiplexed = ef.message.is_multiplexed()
        plan = None
        if not self.multiplexed:
            try:
                plan = FrameCodec(ef.message).decoder(self.names)
            except Exception:           # a layout the codec does not take: cantools decodes
                plan = None
        self._plan = plan
        self.cycle_ns = None if not ef.cycle_ms else int(round(ef.cycle_ms * 1e6))
        self.arrivals = 0
        self.last_ns = None
        self.intervals: collections.deque = collections.deque(maxlen=INTERVALS_KEPT)
        self.n_int = 0            # running over the whole run (the module text)
        self.sum_int = 0
        self.min_int = None
        self.max_int = None
        self.max_jit = 0
        self.missed = 0
        self.bursts = 0
        self.rejected: dict[str, int] = {}
        self.accepted = 0
        self.values = [math.nan] * len(self.names)
        self.hist_k: collections.deque = collections.deque(maxlen=hist_len)
        self.hist_v: collections.deque = collections.deque(maxlen=hist_len)

    def stamp(self, t_ns: int) -> None:
        last = self.last_ns
        if last is not None:
            d = t_ns - last
            self.intervals.append(d)
            self.n_int += 1
            self.sum_int += d
            self.min_int = d if self.min_int is None else min(self.min_int, d)
            self.max_int = d if self.max_int is None else max(self.max_int, d)
            T = self.cycle_ns
            if T:
                self.max_jit = max(self.max_jit, abs(d - T))
                if d > 1.5 * T:
                    self.missed += int(round(d / T)) - 1
                elif d < 0.5 * T:
                    self.bursts += 1
        self.last_ns = t_ns
        self.arrivals += 1

    def decode(self, msg):
        """Every signal of the frame in the DBC's units (a multiplexed frame: the page that
        came), or the reason it cannot be read (``id_type``, ``fd``, ``dlc``, ``decode``)."""
        ef = self.ef
        if bool(msg.is_extended_id) != ef.extended:
            return "id_type"
        if bool(msg.is_fd) != ef.is_fd:
            return "fd"
        data = msg.data
        if len(data) != ef.dlc:
            return "dlc"
        try:
            plan = self._plan
            if plan is not None:
                n = int.from_bytes(data, "little")
                out = {}
                for name, start, mask, sign, to_scaled in plan:
                    r = (n >> start) & mask
                    if r & sign:
                        r -= mask + 1
                    out[name] = float(r if to_scaled is None else to_scaled(r, False))
                return out
            dec = self.message.decode(bytes(data), decode_choices=False, scaling=True)
            return {k: float(v) for k, v in dec.items()}
        except Exception:
            return "decode"

    def timing(self) -> dict:
        """The frame's arrivals against its cycle time (the module text)."""
        out = {"id": f"0x{self.ef.frame_id:X}", "cycle_ms": self.ef.cycle_ms,
               "mapped": self.ef.command is not None, "frames": self.arrivals,
               "accepted": self.accepted, "unreadable": dict(self.rejected)}
        if self.n_int:
            out.update(interval_mean_ms=round(self.sum_int / self.n_int / 1e6, 4),
                       interval_min_ms=round(self.min_int / 1e6, 4),
                       interval_max_ms=round(self.max_int / 1e6, 4))
            T = self.cycle_ns
            if T:
                jit = np.abs(np.fromiter(self.intervals, dtype=np.int64) - T)
                out.update(jitter_p50_ms=round(float(np.percentile(jit, 50)) / 1e6, 4),
                           jitter_p99_ms=round(float(np.percentile(jit, 99)) / 1e6, 4),
                           jitter_max_ms=round(self.max_jit / 1e6, 4),
                           missed=self.missed, bursts=self.bursts)
        return out


class EcuFrames:
    """The readers of a contract's ECU frames (see the module text).

    ``mode``: the bridge's (``fast`` stamps with the cycle's time, the others with the
    monotonic clock times ``scale``); ``history_s``: simulated seconds of values kept per
    frame for ``history``."""

    def __init__(self, contract, period_s: float, mode: str = "realtime", scale: float = 1.0,
                 history_s: float = 120.0):
        self.period_s = float(period_s)
        self.fast = mode == "fast"
        self.scale = float(scale) if mode == "scaled" else 1.0
        self.readers: dict[int, EcuFrameReader] = {}
        self.by_name: dict[str, EcuFrameReader] = {}
        for ef in contract.ecu_frames or ():
            cyc = (ef.cycle_ms or self.period_s * 1e3) * 1e-3
            # every frame of the window, with room for bursts
            n = int(history_s / max(cyc / 2.0, self.period_s)) + 64
            r = EcuFrameReader(ef, n)
            self.readers[ef.frame_id] = r
            self.by_name[ef.name] = r
        self.ids = frozenset(self.readers)
        self.pending: collections.deque = collections.deque()   # (msg, decoded) taken, not applied

    def clock_ns(self) -> int:
        return int(time.monotonic_ns() * self.scale) if self.scale != 1.0 else time.monotonic_ns()

    # ---- where the frame arrives (the receive thread, or the cycle) -----------------------
    def take(self, msg, t_ns: int | None = None) -> None:
        """Stamp and decode ``msg`` (a frame with an ECU id) as it arrives; ``t_ns`` the
        time to stamp (lockstep: the cycle's), else the clock's."""
        r = self.readers[msg.arbitration_id]
        if msg.is_error_frame or msg.is_remote_frame:
            return
        if bool(msg.is_extended_id) == r.ef.extended and bool(msg.is_fd) == r.ef.is_fd:
            r.stamp(self.clock_ns() if t_ns is None else t_ns)
        p = self.pending
        if len(p) > PENDING_MAX:        # frames never handled (cannot happen in a run): bound
            p.popleft()
        p.append((msg, r.decode(msg)))

    # ---- the cycle ---------------------------------------------------------------------
    def apply(self, msg, k: int, t_ns: int, accepted: bool = True):
        """The cycle handles ``msg`` (taken before, or now): ``accepted`` its verdict (a
        command frame's E2E check; True for the ECU's own frames). The frame's values, as
        ``(reader, values)``, when they were taken; else None."""
        p = self.pending
        if p and p[0][0] is msg:
            dec = p.popleft()[1]
        else:
            # not taken on arrival (the cycle's own receive): take it now, at the cycle's time
            self.take(msg, t_ns if self.fast else None)
            dec = p.pop()[1] if p and p[-1][0] is msg else None
        r = self.readers[msg.arbitration_id]
        if dec is None:
            return None
        if type(dec) is str:
            r.rejected[dec] = r.rejected.get(dec, 0) + 1
            return None
        if not accepted:
            return None
        vals = r.values
        idx = r.index
        for name, v in dec.items():
            i = idx.get(name)
            if i is not None:
                vals[i] = v
        r.accepted += 1
        r.hist_k.append(k)
        r.hist_v.append(tuple(vals))
        return r, dec

    # ---- read, history, summary ------------------------------------------------------------
    def names(self) -> list[str]:
        return [f"{PREFIX}{r.name}.{n}" for r in self.readers.values() for n in r.names]

    def _where(self, name: str):
        rest = name[len(PREFIX):] if name.startswith(PREFIX) else None
        if rest is None or "." not in rest:
            return None
        fname, sname = rest.split(".", 1)
        r = self.by_name.get(fname)
        if r is None or sname not in r.index:
            return None
        return r, r.index[sname]

    def knows(self, name: str) -> bool:
        return self._where(name) is not None

    def current(self) -> dict:
        """``ecu.FRAME.SIGNAL`` -> the latest accepted value (NaN before the first frame)."""
        return {f"{PREFIX}{r.name}.{n}": float(v) for r in self.readers.values()
                for n, v in zip(r.names, r.values)}

    def history(self, name: str, ks) -> list:
        """The value of ``name`` at each cycle of ``ks``: the latest frame the bridge took
        at or before that cycle (NaN before the first one, or before the kept window)."""
        r, i = self._where(name)
        ks = np.asarray(ks, dtype=np.int64)
        if not r.hist_k:
            return [math.nan] * len(ks)
        K = np.fromiter(r.hist_k, dtype=np.int64, count=len(r.hist_k))
        V = np.fromiter((v[i] for v in r.hist_v), dtype=float, count=len(r.hist_v))
        j = np.searchsorted(K, ks, side="right") - 1
        out = np.where(j >= 0, V[np.clip(j, 0, None)], math.nan)
        return out.tolist()

    def timing(self) -> dict:
        """Each ECU frame's timing (by name)."""
        return {r.name: r.timing() for r in self.readers.values()}
