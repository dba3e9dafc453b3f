"""The bridge: the plant paced in real time, talking CAN to the ECU (``hil run``).

Every cycle does the same work (hil.loop paces it):

1. take every frame that arrived: command frames are checked (DLC, CRC-8, alive counter),
   decoded with cantools, clamped to their DBC range, and the newest valid one of each frame
   is kept; own frames echoed by the bus are skipped; unknown ids and error frames counted;
2. the watchdog: no valid command for ``watchdog_cycles`` cycles puts the plant inputs in
   the model's safe state (``model.safe_inputs``: speed reference 0, valves closed) and
   logs an event; ``resume_frames`` consecutive valid commands leave it again;
3. step the plant ``n_sub = period / dt`` substeps with those inputs;
4. map the outputs through the transducer channels (counts or volts) and send the sensor
   frames that are due;
5. hand a record to the logger (non-blocking) and book the cycle's timing.

Where the frames go in and out (``bridge.bus_io``): with ``thread`` (the default in real
and scaled time) a receive thread queues the frames as they arrive and a transmit thread
sends the frames a cycle hands it (hil.busio, the CAN controller's part on a dSPACE
board); the cycle itself neither waits on a socket nor pays for one, and TET is its own
work. The threads' CPU time and the output latency (cycle start until its last frame is
with the kernel) are reported beside TET. With ``cycle``, and always in ``--fast``
lockstep, the cycle receives and sends itself.

``--fast`` is lockstep: after sending a cycle's sensor frames the bridge waits (up to
``lockstep_timeout``) for the ECU's next valid command, then steps at once. Simulated time
is always ``k * period``; ``--duration`` counts simulated seconds.
"""

from __future__ import annotations

import collections
import json
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from hil import e2e
from hil.bus import ManagedBus, bus_config
from hil.busio import BusIO
from hil.dbc import Contract, FrameDef, contract_for
from hil.errors import HilError
from hil.loop import GcGuard, LoopStats, Pacer, find_interruptions, realtime_setup, realtime_undo

STATE_ACTIVE, STATE_SAFE = 0, 1
SWITCH_INTERVAL_S = 20e-6   # GIL hand-over while the bus I/O threads run (CPython's default 5 ms)


@dataclass
class BridgeConfig:
    period_ns: int = 1_000_000
    watchdog_cycles: int = 50
    resume_frames: int = 2
    counter_max_delta: int = 1
    lockstep_timeout_s: float = 0.2
    lockstep_idle_s: float = 0.02      # after a missed cycle (a tenth of lockstep_timeout)
    spin_ns: int = 500_000
    bus_io: str = "thread"             # "thread": hil.busio between cycles; "cycle": in the cycle

    @classmethod
    def from_section(cls, bridge: dict | None, source: str = "profile") -> "BridgeConfig":
        from hil.units import UnitError, to_si
        b = bridge or {}
        cfg = cls()

        def q(key, default_s):
            leaf = b.get(key)
            if leaf is None:
                return default_s
            if not isinstance(leaf, dict) or "value" not in leaf or "unit" not in leaf:
                raise HilError(f"{source}: bridge.{key}: expected {{value, unit, source}}")
            try:
                v = float(to_si(float(leaf["value"]), str(leaf["unit"])))
            except (UnitError, TypeError, ValueError) as e:
                raise HilError(f"{source}: bridge.{key}: {e}") from None
            if not v > 0:
                raise HilError(f"{source}: bridge.{key}: must be > 0")
            return v

        def n(key, default, lo, hi):
            v = b.get(key, default)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise HilError(f"{source}: bridge.{key}: {v!r} must be an integer {lo}..{hi}")
            return v

        cfg.period_ns = int(round(q("period", 1e-3) * 1e9))
        cfg.watchdog_cycles = n("watchdog_cycles", 50, 1, 10**7)
        cfg.resume_frames = n("resume_frames", 2, 1, 1000)
        cfg.counter_max_delta = n("counter_max_delta", 1, 1, 15)
        cfg.lockstep_timeout_s = q("lockstep_timeout", 0.2)
        cfg.lockstep_idle_s = cfg.lockstep_timeout_s / 10.0
        cfg.spin_ns = int(round(q("spin", 500e-6) * 1e9))
        io = b.get("bus_io", "thread")
        if io not in ("thread", "cycle"):
            raise HilError(f"{source}: bridge.bus_io: {io!r} must be 'thread' or 'cycle'")
        cfg.bus_io = io
        return cfg


class CommandRx:
    """Receiving side of one command frame: E2E check, decode, clamp, newest value."""

    def __init__(self, frame: FrameDef, model_inputs, max_delta: int):
        self.frame = frame
        self.msg = frame.message
        self.check = e2e.CounterCheck(max_delta)
        self.inputs = [(s.name, model_inputs.index(s.ref), s.minimum, s.maximum)
                       for s in frame.by_kind("input")]
        self.values: dict[str, float] = {}
        self.valid = 0          # valid frames received
        self.streak = 0         # consecutive valid frames (for leaving the safe state)
        self.seen_cycle = -1    # cycle of the newest valid frame
        self.resyncs = 0        # first frames after a reset (sequence re-established, not applied)
        self._plan = frame.codec.decoder([name for name, _i, _lo, _hi in self.inputs])

    def accept(self, data: bytes, stats: LoopStats, clamped: dict) -> bool:
        f = self.frame
        if len(data) != f.dlc:
            stats.reject("dlc")
            self.streak = 0
            return False
        if not e2e.crc_ok(f.frame_id, data):
            stats.reject("crc")
            self.streak = 0
            return False
        verdict = self.check.check(data[1] & 0x0F)
        if verdict == "resync":
            self.resyncs += 1
            self.streak = 0
            return False
        if verdict != "ok":
            stats.reject(f"counter_{verdict}")
            self.streak = 0
            return False
        plan = self._plan
        try:
            if plan is not None:
                # the frame's precompiled decode (hil.dbc.FrameCodec), input signals only
                n = int.from_bytes(data, "little")
                raw = []
                for _name, start, mask, sign, to_scaled in plan:
                    r = (n >> start) & mask
                    if r & sign:
                        r -= mask + 1
                    raw.append(r if to_scaled is None else to_scaled(r, False))
            else:
                dec = self.msg.decode(data, decode_choices=False, scaling=True)
                raw = [dec[name] for name, _i, _lo, _hi in self.inputs]
        except Exception:
            stats.reject("decode")
            self.streak = 0
            return False
        vals = {}
        for (name, _idx, lo, hi), v in zip(self.inputs, raw):
            v = float(v)
            if v < lo:
                v = lo
                clamped[name] = clamped.get(name, 0) + 1
            elif v > hi:
                v = hi
                clamped[name] = clamped.get(name, 0) + 1
            vals[name] = v
        self.values = vals
        self.valid += 1
        self.streak += 1
        return True


class Bridge:
    """One bridge: contract + plant + channels + bus + pacing. ``run()`` is the loop."""

    def __init__(self, contract: Contract, plant, cfg: BridgeConfig, bus: ManagedBus,
                 channels: dict | None = None, mode: str = "realtime", scale: float = 1.0,
                 logger=None, trace_every: int = 0, rt: bool = True):
        self.contract = contract
        self.plant = plant
        self.model = plant.model
        self.cfg = cfg
        self.bus = bus
        self.channels = channels or {}
        self.mode = mode
        self.logger = logger
        self.trace_every = int(trace_every)
        self.rt = rt and mode != "fast"
        self.period_s = cfg.period_ns * 1e-9
        n_sub = self.period_s / plant.dt
        self.n_sub = int(round(n_sub))
        if self.n_sub < 1 or abs(n_sub - self.n_sub) > 1e-6 * n_sub:
            raise HilError(f"bridge.period: {self.period_s:g} s is not a whole number of "
                           f"plant steps of {plant.dt:g} s")
        self.pacer = Pacer(cfg.period_ns, mode=mode, scale=scale, spin_ns=cfg.spin_ns)
        self.stats = LoopStats(capacity=2_000_000, period_ns=cfg.period_ns)
        self.cmd_rx = {f.frame_id: CommandRx(f, self.model.inputs, cfg.counter_max_delta)
                       for f in contract.commands}
        self.sensor_ids = {f.frame_id for f in contract.sensors}
        self.safe_u = np.asarray(self.model.safe_inputs, dtype=np.float64)
        self.u = self.safe_u.copy()
        self.cmd_u = self.safe_u.copy()     # the latest valid command values
        self.state = STATE_SAFE
        self.ever_active = False
        self.since_valid = 0
        self.clamped: dict[str, int] = {}
        self.unknown_ids = 0
        self.error_frames = 0
        self.echo_frames = 0
        self.tx_failed = 0
        self.events: list[dict] = []
        self.trace: list[list] = []
        self.trace_cols: list[str] = []
        self.rt_report: dict = {}
        self.frames_in_by_id: dict[int, int] = {}
        self.frames_out_by_id: dict[int, int] = {}
        self.stop_requested = False
        self.events_path = None          # append each event as a JSON line (--events-file)
        self.io: BusIO | None = None     # the I/O threads, while run() runs in real time
        self._loop_thread = threading.get_ident()
        self._deferred_events = collections.deque()  # events raised in the I/O threads
        self._build_tx()

    # ---- set-up of the transmit side -------------------------------------------------
    def _build_tx(self) -> None:
        outs = self.model.outputs
        period_ms = self.period_s * 1e3
        self.tx = []
        chan_used = {}
        for f in self.contract.sensors:
            every = f.cycle_ms / period_ms
            n_every = max(1, int(round(every)))
            if abs(every - n_every) > 1e-9 * max(1.0, every):
                raise HilError(f"bridge.frames.{f.name}.cycle_ms: {f.cycle_ms:g} ms is not a "
                               f"multiple of the period {period_ms:g} ms")
            sigs = []
            for s in f.signals:
                if s.kind == "channel":
                    ch = self.channels[s.ref]
                    if s.ref not in chan_used:
                        chan_used[s.ref] = (ch, outs.index(s.ref), len(chan_used))
                    sigs.append((s.name, "channel", chan_used[s.ref][2], s.minimum, s.maximum))
                elif s.kind == "output":
                    sigs.append((s.name, "output", outs.index(s.ref), s.minimum, s.maximum))
                elif s.kind == "tick":
                    sigs.append((s.name, "tick", int(s.maximum), s.minimum, s.maximum))
                else:
                    sigs.append((s.name, s.kind, None, s.minimum, s.maximum))
            msg = can.Message(arbitration_id=f.frame_id, data=bytes(f.dlc),
                              is_extended_id=f.extended, is_fd=False)
            self.tx.append((f, n_every, tuple(sigs), {}, msg, f.codec.encode))
        self.chan_used = chan_used
        # per cycle: one conversion per channel, in chan_used order, into a reused list
        self._chan_plan = tuple((ch.to_counts if ch.encoding == "counts" else ch.to_volts, idx)
                                for ch, idx, _i in chan_used.values())
        self._chan_vals = [0.0] * len(chan_used)
        self.sensor_clamped = 0
        # the trace: plant channels, inputs, ledger, bench state
        self.trace_cols = (["k", "state"] + [f"u.{n}" for n in self.model.inputs]
                           + list(self.model.channels)
                           + [n for n in outs if n.startswith("E_")])
        self._log_ch = [(n, outs.index(n)) for n in self.model.channels]
        self._log_e = [(n, outs.index(n)) for n in outs if n.startswith("E_")]
        self._trace_idx = [outs.index(n) for n in self.model.channels] + \
                          [outs.index(n) for n in outs if n.startswith("E_")]

    # ---- events ----------------------------------------------------------------------
    def event(self, kind: str, **fields) -> None:
        if threading.get_ident() != self._loop_thread:
            # raised by a bus call in an I/O thread: the loop thread books it next cycle
            self._deferred_events.append((kind, fields))
            return
        k = self.pacer.k - 1
        ev = {"kind": kind, "k": k, "t": round(max(k, 0) * self.period_s, 6), **fields}
        self.events.append(ev)
        if self.events_path:
            try:
                with open(self.events_path, "a") as fh:
                    fh.write(json.dumps(ev) + "\n")
            except OSError:
                pass
        if self.logger is not None:
            try:
                self.logger.event(max(k, 0) * self.cfg.period_ns, kind, **fields)
            except Exception:
                pass

    # ---- receive ---------------------------------------------------------------------
    def _handle(self, msg, k: int, t_ns: int) -> bool:
        """Process one received frame; True when it was a valid command."""
        st = self.stats
        st.frames_in += 1
        if msg.is_error_frame:
            self.error_frames += 1
            return False
        fid = msg.arbitration_id
        self.frames_in_by_id[fid] = self.frames_in_by_id.get(fid, 0) + 1
        rx = self.cmd_rx.get(fid)
        if rx is None:
            if self.logger is not None and fid not in self.sensor_ids:
                self.logger.log_frame(t_ns, fid, msg.is_extended_id, msg.dlc, msg.data, "rx")
            if fid in self.sensor_ids:
                self.echo_frames += 1          # our own frame, looped back by the bus
            else:
                self.unknown_ids += 1
            return False
        if msg.is_remote_frame:
            st.reject("remote")
            return False
        ok = rx.accept(msg.data, st, self.clamped)
        if self.logger is not None:
            self.logger.log_frame(t_ns, fid, msg.is_extended_id, msg.dlc, msg.data, "rx",
                                  name=rx.frame.name if ok else None,
                                  signals=dict(rx.values) if ok else None)
        if ok:
            for name, idx, _lo, _hi in rx.inputs:
                self.cmd_u[idx] = rx.values[name]
            rx.seen_cycle = k
            return True
        return False

    def _drain(self, k: int, t_ns: int) -> int:
        valid = 0
        if self.io is not None:
            rx = self.io.rx
            while rx:
                if self._handle(rx.popleft(), k, t_ns):
                    valid += 1
            return valid
        bus = self.bus
        while True:
            msg = bus.recv(0.0)
            if msg is None:
                return valid
            if self._handle(msg, k, t_ns):
                valid += 1

    def _lockstep_wait(self, k: int, t_ns: int, timeout: float) -> int:
        """Fast mode: wait for the ECU's next valid command (or the timeout)."""
        valid = self._drain(k, t_ns)
        t_wait = time.monotonic_ns()
        end = time.monotonic() + timeout
        while valid == 0:
            rest = end - time.monotonic()
            if rest <= 0:
                break
            msg = self.bus.recv(rest)
            if msg is None:
                if not self.bus.up:
                    break
                continue
            if self._handle(msg, k, t_ns):
                valid += 1
                self.wait_ns += time.monotonic_ns() - t_wait
                t_wait = None
                valid += self._drain(k, t_ns)
        if t_wait is not None:
            self.wait_ns += time.monotonic_ns() - t_wait
        return valid

    # ---- the watchdog ----------------------------------------------------------------
    def _watchdog(self, valid: int) -> None:
        if valid:
            self.since_valid = 0
            self.last_valid_k = self.pacer.k - 1
        else:
            self.since_valid += 1
        if self.state == STATE_ACTIVE:
            if self.since_valid >= self.cfg.watchdog_cycles:
                self.state = STATE_SAFE
                for rx in self.cmd_rx.values():
                    rx.check.reset()
                    rx.streak = 0
                self.event("watchdog", cycles_without_command=self.since_valid,
                           last_valid_k=self.last_valid_k,
                           safe_inputs=list(map(float, self.safe_u)))
        else:
            if valid and all(rx.streak >= self.cfg.resume_frames for rx in self.cmd_rx.values()):
                self.state = STATE_ACTIVE
                self.event("resume" if self.ever_active else "ecu_connected")
                self.ever_active = True
        if self.state == STATE_ACTIVE:
            self.u[:] = self.cmd_u
        else:
            self.u[:] = self.safe_u

    # ---- transmit --------------------------------------------------------------------
    def _send_sensors(self, k: int, y, t_ns: int, dt: float) -> None:
        yl = y.tolist()                 # python floats, one call (not float(y[i]) per signal)
        cv = self._chan_vals
        i = 0
        for conv, idx in self._chan_plan:
            cv[i] = conv(yl[idx], dt)
            i += 1
        state = self.state
        send = self.bus.send
        lg = self.logger
        io = self.io
        batch = [] if io is not None else None
        for f, n_every, sigs, data, msg, encode in self.tx:
            if k % n_every:
                continue
            for sname, kind, ref, lo, hi in sigs:
                if kind == "channel":
                    v = cv[ref]
                elif kind == "output":
                    v = yl[ref]
                elif kind == "tick":
                    v = k & ref
                else:
                    v = state
                if not (lo <= v <= hi):
                    if v != v:          # NaN (a failed channel): send the range end
                        v = hi
                    v = lo if v < lo else hi
                    self.sensor_clamped += 1
                data[sname] = v
            payload = encode(data)      # hil.dbc.FrameCodec: cantools' encoding, precompiled
            signals = dict(data) if lg is not None else None
            if batch is not None:       # the transmit thread sends it (hil.busio)
                batch.append((f.frame_id, f.extended, payload, (f, signals, t_ns)))
                continue
            msg.data = payload          # one Message per frame, reused (send copies it out)
            if send(msg):
                self._book_tx(f, payload, signals, t_ns)
            else:
                self.tx_failed += 1          # bus down or transmit queue full: frame lost
        if batch:
            io.submit(k, self._t_start, batch)
        elif batch is None:
            self.stats.record_out(time.monotonic_ns() - self._t_start)

    def _book_tx(self, f, payload, signals, t_ns: int) -> None:
        """A sensor frame was handed to the bus: count it and log it."""
        self.stats.frames_out += 1
        fid = f.frame_id
        self.frames_out_by_id[fid] = self.frames_out_by_id.get(fid, 0) + 1
        if self.logger is not None:
            self.logger.log_frame(t_ns, fid, f.extended, f.dlc, payload, "tx",
                                  name=f.name, signals=signals)

    def _collect_io(self) -> None:
        """Book what the I/O threads did since the last cycle: sent frames, bus events."""
        ev = self._deferred_events
        while ev:
            kind, fields = ev.popleft()
            self.event(kind, **fields)
        if self.io is None:
            return
        done = self.io.done
        st = self.stats
        while done:
            _k, t_start, t_sent, frames, oks = done.popleft()
            if t_sent is not None:          # None: lost to a full backlog, never sent
                st.record_out(t_sent - t_start)
            for (_fid, _ext, payload, (f, signals, t_ns)), ok in zip(frames, oks):
                if ok:
                    self._book_tx(f, payload, signals, t_ns)
                else:
                    self.tx_failed += 1

    # ---- the loop --------------------------------------------------------------------
    def request_stop(self, *_):
        self.stop_requested = True

    report_requested = False

    def request_report(self, *_):
        """SIGUSR1: print the stats so far (after the current cycle)."""
        self.report_requested = True

    def _cycle(self, k: int, lockstep: bool) -> None:
        """One cycle's work (everything but the pacing)."""
        period_ns = self.cfg.period_ns
        t_ns = k * period_ns
        self.bus.poll()
        self._collect_io()
        if lockstep and k > 0:
            valid = self._lockstep_wait(
                k, t_ns, self.cfg.lockstep_timeout_s if (self._got_last and self.state == STATE_ACTIVE)
                else self.cfg.lockstep_idle_s)
            self._got_last = valid > 0
        else:
            valid = self._drain(k, t_ns)
        self._watchdog(valid)
        lg = self.logger
        if lg is not None and k > 0 and lg.plant_due(t_ns):
            # session convention: inputs applied from t on, channels measured at t
            y0 = self.plant.y
            lg.log_plant(t_ns, {n: float(self.u[i]) for i, n in enumerate(self.model.inputs)},
                         {n: float(y0[i]) for n, i in self._log_ch},
                         energy={n: float(y0[i]) for n, i in self._log_e})
        y = self.plant.advance(self.u, self.n_sub)
        self._send_sensors(k, y, t_ns + period_ns, self.period_s)
        if self.trace_every and k % self.trace_every == 0:
            self.trace.append([k, self.state] + [float(v) for v in self.u]
                              + [float(y[i]) for i in self._trace_idx])

    _got_last = True
    last_valid_k = None
    wait_ns = 0
    _t_start = 0
    io_report = None
    interruptions = None     # set by run() (hil.loop.find_interruptions)

    def step_cycle(self) -> None:
        """Run one cycle now, unpaced and without waiting (tests, single stepping)."""
        k = self.pacer.k
        self.pacer.k = k + 1
        self._cycle(k, lockstep=False)

    def run(self, duration_s: float | None = None, progress=None) -> dict:
        """The paced loop until ``duration_s`` simulated seconds or a stop request."""
        n_cycles = None if duration_s is None else int(round(duration_s / self.period_s))
        if self.rt:
            self.rt_report = realtime_setup()
            # after realtime_setup: on the loop's CPU, under its scheduling class
            self.interruptions = find_interruptions() if self.mode == "realtime" else \
                {"why": f"{self.mode} time"}
        else:
            why = "fast mode" if self.mode == "fast" else "disabled (--no-rt)"
            self.rt_report = {k: {"applied": False, "why": why}
                              for k in ("sched_fifo", "affinity", "mlockall")}
            self.interruptions = {"why": why}
        # warm up every path once outside the loop (numba dispatch), then start clean
        x0 = self.plant.x.copy()
        self.plant.advance(self.safe_u, 1)
        self.plant.x[:] = x0
        self.plant.t = 0.0
        fast = self.mode == "fast"
        pacer = self.pacer
        self._loop_thread = threading.get_ident()
        switch_interval = sys.getswitchinterval()
        if not fast and self.cfg.bus_io == "thread":
            # after realtime_setup: the threads inherit its class and CPU (hil.busio). On one
            # CPU under SCHED_FIFO they run only while this thread sleeps, so it must sleep
            # every cycle: the spin window is at most half the period. The receive thread,
            # one priority up, preempts the spin when a frame arrives and waits for the GIL:
            # it gets it after the switch interval, here 20 us instead of 5 ms.
            pacer.spin_ns = min(pacer.spin_ns, int(pacer.wall_period_ns // 2))
            sys.setswitchinterval(SWITCH_INTERVAL_S)
            self.io = BusIO(self.bus, own_ids=self.sensor_ids)
            self.io.start()
        wall0 = time.monotonic()
        try:
            self._loop(n_cycles, fast, wall0, progress)
        finally:
            self._stop_io(switch_interval)
            realtime_undo(self.rt_report)
        self.wall_s = time.monotonic() - wall0
        return self.summary()

    def _where_interruptions_fall(self) -> dict | None:
        """The interruptions found at start, each with where it falls in the period: its
        offsets after a deadline (one offset when its period is a multiple of the loop's;
        otherwise several, gcd apart). One that falls just before a deadline costs that
        cycle's lateness, one inside the first TET of the period that cycle's TET."""
        f = self.interruptions
        if not f or not f.get("sources") or self.mode != "realtime":
            return f
        P = self.pacer.period_ns
        out = []
        for x in f["sources"]:
            g = math.gcd(int(x["period_ns"]), P)
            first = (x["phase_ns"] - self.pacer.t0) % g
            # more than ten offsets (300 Hz against 1 kHz: g = 1 ns): it falls anywhere
            pos = [round((first + j * g) / 1e3, 1) for j in range(P // g)] if P // g <= 10 else None
            out.append({**x, "after_deadline_us": pos})
        return {**f, "sources": out}

    def _loop(self, n_cycles, fast: bool, wall0: float, progress) -> None:
        clock = time.monotonic_ns
        st = self.stats
        pacer = self.pacer
        with GcGuard() as gcg:
            pacer.start()
            try:
                while not self.stop_requested and (n_cycles is None or pacer.k < n_cycles):
                    late = pacer.wait()
                    t_start = self._t_start = clock()
                    k = pacer.k - 1
                    self.wait_ns = 0
                    self._cycle(k, fast)
                    t_end = clock()
                    if fast:
                        # TET without the lockstep wait for the ECU
                        st.record(t_end - t_start - self.wait_ns, 0, False)
                        gcg.maybe_collect(k, None)
                    else:
                        nxt = pacer.deadline(pacer.k)
                        st.record(t_end - t_start, late, t_end > nxt)
                        gcg.maybe_collect(k, nxt - t_end)
                    if progress is not None and k % 1000 == 0:
                        progress(self, k)
                    if self.report_requested:
                        self.report_requested = False
                        self.wall_s = time.monotonic() - wall0
                        _print_summary(self.summary())
            except KeyboardInterrupt:
                self.stop_requested = True
            st.gc_collections = gcg.collections

    def _stop_io(self, switch_interval: float) -> None:
        """End the I/O threads (after sending what is queued) and book what they did."""
        if self.io is None:
            return
        st, pacer = self.stats, self.pacer
        try:
            self.io.stop()
            self._collect_io()
            # the echoes the receive thread counted are frames in, as in the cycle mode
            st.frames_in += self.io.echo_frames
            self.echo_frames += self.io.echo_frames
            self.io_report = {"spin_us": pacer.spin_ns / 1e3, "rx_priority": self.io.rx_priority,
                              "rx_frames": self.io.rx_frames,
                              # received after the last cycle had taken its frames: not applied
                              "rx_after_last_cycle": len(self.io.rx), "tx_frames": self.io.tx_frames,
                              "tx_backlog_lost": self.io.tx_backlog_lost,
                              "rx_thread_cpu_us_per_cycle": round(self.io.rx_cpu_ns / 1e3 / max(1, st.n), 2),
                              "tx_thread_cpu_us_per_cycle": round(self.io.tx_cpu_ns / 1e3 / max(1, st.n), 2)}
        finally:
            self.io = None
            sys.setswitchinterval(switch_interval)

    def summary(self) -> dict:
        st = self.stats.summary()
        rx_cmds = sum(self.frames_in_by_id.get(f, 0) for f in self.cmd_rx)
        y = self.plant.y
        out = {
            "profile": self.contract.name, "mode": self.mode, "scale": self.pacer.scale,
            "period_s": self.period_s, "n_sub": self.n_sub, "sim_time_s": round(self.pacer.k * self.period_s, 6),
            "wall_s": round(getattr(self, "wall_s", 0.0), 3),
            "timing": st,
            "frames": {"in": st["frames_in"], "out": st["frames_out"],
                       "commands_in": rx_cmds,
                       "commands_valid": sum(rx.valid for rx in self.cmd_rx.values()),
                       "in_by_id": {f"0x{k:X}": v for k, v in sorted(self.frames_in_by_id.items())},
                       "out_by_id": {f"0x{k:X}": v for k, v in sorted(self.frames_out_by_id.items())},
                       "rejected": st["rejected"], "rejected_total": sum(st["rejected"].values()),
                       "clamped": dict(self.clamped),
                       "resync": sum(rx.resyncs for rx in self.cmd_rx.values()),
                       "unknown_ids": self.unknown_ids, "error_frames": self.error_frames,
                       "echo": self.echo_frames, "sensor_clamped": self.sensor_clamped,
                       "tx_failed": self.tx_failed},
            "bus": {"config": self.bus.cfg.describe(), **self.bus.report,
                    "kernel_drops": self.bus.drops(), "failures": self.bus.failures,
                    "reopens": self.bus.reopens, "send_errors": self.bus.send_errors,
                    "recv_errors": self.bus.recv_errors},
            "realtime": self.rt_report,
            # periodic interruptions of the loop's CPU, found at start (hil.loop)
            "interruptions": self._where_interruptions_fall(),
            "bus_io": {"mode": "thread" if (self.io is not None or self.io_report is not None) else "cycle",
                       **(self.io_report or {})},
            "reanchors": self.pacer.reanchors,
            "state": "safe" if self.state == STATE_SAFE else "active",
            "events": self.events,
            "final": {n: float(y[i]) for i, n in enumerate(self.model.outputs)},
        }
        if self.trace_every:
            out["trace"] = {"columns": self.trace_cols, "rows": self.trace}
        return out


# ---- helpers shared by run / controller / demo ----------------------------------------

def open_logger(path: str | None, profile, contract: Contract):
    """An McapLogger when hil.io.mcap_log exists and a path is given, else None."""
    if not path:
        return None
    try:
        from hil.io.mcap_log import McapLogger
    except ImportError:
        print("hil: warning: hil.io.mcap_log is not available; no MCAP log written", file=sys.stderr)
        return None
    lg = McapLogger(path, profile=profile, dbc_text=contract.dbc_text())
    lg.start()
    return lg


def apply_faults(channels: dict, specs: list[str], source: str = "--fault") -> list[dict]:
    events = []
    for spec in specs or []:
        try:
            chname, rest = spec.split(":", 1)
        except ValueError:
            raise HilError(f"{source}: {spec}: expected CH:KIND[=VALUE]") from None
        if chname not in channels:
            raise HilError(f"{source}: {spec}: no channel {chname!r} (have {', '.join(channels)})")
        kind, _, val = rest.partition("=")
        try:
            value = float(val) if val else None
        except ValueError:
            raise HilError(f"{source}: {spec}: value {val!r} is not a number") from None
        try:
            events.append(channels[chname].insert_fault(kind, value))
        except (ValueError, KeyError) as e:
            raise HilError(f"{source}: {spec}: {e}") from None
    return events


def io_line(s: dict) -> str:
    """Where the bus I/O ran, the output latency and the I/O threads' CPU (not in TET)."""
    t, io = s["timing"], s.get("bus_io", {})
    out = (f"output latency p50/p99 {t['output_latency_p50_us']}/{t['output_latency_p99_us']} us"
           if "output_latency_p50_us" in t else "no output latency")
    if io.get("mode") == "thread" and "rx_thread_cpu_us_per_cycle" in io:
        return (f"bus I/O in its threads: {out}; their CPU {io['rx_thread_cpu_us_per_cycle']} "
                f"(rx) + {io['tx_thread_cpu_us_per_cycle']} (tx) us per cycle, not in TET")
    return f"bus I/O in the cycle: {out}"


def interruptions_line(s: dict) -> str:
    """The periodic interruptions of the loop's CPU found at start, with their cost."""
    f = s.get("interruptions") or {}
    if "sources" not in f:
        return f"periodic interruptions of the loop's CPU: not looked for ({f.get('why')})"
    if not f["sources"]:
        return f"periodic interruptions of the loop's CPU: none over 10 us in {f['scan_ms']:g} ms"

    def at(x):
        pos = x.get("after_deadline_us", ())
        if pos is None:
            return ", anywhere in the period"
        if not pos:
            return ""
        return f", at {'/'.join(f'{p:g}' for p in pos[:4])}{'/...' if len(pos) > 4 else ''} us after a deadline"
    return ("periodic interruptions of the loop's CPU: "
            + "; ".join(f"{x['hz']} Hz ({x['cost_us']} us each{at(x)})" for x in f["sources"]))


def _print_summary(s: dict, file=sys.stderr) -> None:
    t = s["timing"]
    fr = s["frames"]
    print(f"bridge {s['profile']} {s['mode']}: {s['sim_time_s']:.3f} s simulated in {s['wall_s']:.3f} s, "
          f"{t['cycles']} cycles, {t['overruns']} overruns", file=file)
    if "lateness_p99_us" in t:
        print(f"  lateness p50/p99/p99.9/max {t['lateness_p50_us']}/{t['lateness_p99_us']}/"
              f"{t['lateness_p999_us']}/{t['lateness_max_us']} us; TET p99 {t['tet_p99_us']} us "
              f"({100 * t['tet_p99_frac']:.1f} % of the period)", file=file)
    print(f"  {io_line(s)}", file=file)
    print(f"  frames in {fr['in']} (commands {fr['commands_in']}, valid {fr['commands_valid']}), "
          f"out {fr['out']}; rejected {fr['rejected']}; clamped {fr['clamped']}; "
          f"unknown ids {fr['unknown_ids']}; error frames {fr['error_frames']}", file=file)
    b = s["bus"]
    print(f"  bus {b['config']}: rcvbuf {b.get('rcvbuf_bytes')} B "
          f"({'applied' if b.get('rcvbuf_applied') else 'not applied'}: {b.get('rcvbuf_how')}), "
          f"kernel drops {b['kernel_drops']}, reopens {b['reopens']}", file=file)
    rt = s["realtime"]
    print("  " + ", ".join(f"{k} {'applied' if v.get('applied') else 'not applied (' + str(v.get('why')) + ')'}"
                           for k, v in rt.items()), file=file)
    print(f"  {interruptions_line(s)}", file=file)
    for ev in s["events"]:
        print(f"  event t={ev['t']:.3f} s: {ev['kind']}", file=file)


def mode_of(args) -> tuple[str, float]:
    if getattr(args, "fast", False):
        return "fast", 1.0
    if getattr(args, "scale", None):
        return "scaled", float(args.scale)
    return "realtime", 1.0


def cmd_run(args) -> int:
    from hil.profile import load_profile
    prof = load_profile(args.profile)
    bridge_sec = prof.section("bridge") or {}
    from hil.dbc import profile_channels
    channels = profile_channels(prof)
    contract = contract_for(prof, channels=channels, warn=lambda m: print(m, file=sys.stderr))
    cfg = BridgeConfig.from_section(bridge_sec, str(prof.path))
    if getattr(args, "period", None):
        cfg.period_ns = int(round(float(args.period) * 1e6))
    if getattr(args, "bus_io", None):
        cfg.bus_io = args.bus_io
    if getattr(args, "watchdog_cycles", None):
        if args.watchdog_cycles < 1:
            raise HilError(f"--watchdog-cycles: {args.watchdog_cycles}: must be >= 1")
        cfg.watchdog_cycles = int(args.watchdog_cycles)
    bcfg = bus_config(bridge_sec, args.bus, args.channel, getattr(args, "bus_opt", None), str(prof.path))
    try:
        from hil.channels import apply_faults as _apply
    except ImportError:
        _apply = apply_faults
    fault_events = _apply(channels or {}, args.fault)
    plant = prof.make_plant()
    mode, scale = mode_of(args)
    logger = open_logger(args.log, prof, contract)
    bridge_ref = {}
    bus = ManagedBus(bcfg, on_event=lambda kind, **kw: bridge_ref["b"].event(kind, **kw))
    bus.open()
    br = Bridge(contract, plant, cfg, bus, channels=channels, mode=mode, scale=scale,
                logger=logger, trace_every=getattr(args, "trace_every", 0) or 0,
                rt=not getattr(args, "no_rt", False))
    bridge_ref["b"] = br
    br.events_path = getattr(args, "events_file", None)
    for ev in fault_events:
        br.event("fault", **{k: v for k, v in ev.items() if k != "kind"}, fault=ev.get("kind"))
    signal.signal(signal.SIGTERM, br.request_stop)
    signal.signal(signal.SIGINT, br.request_stop)
    signal.signal(signal.SIGUSR1, br.request_report)
    ready = getattr(args, "ready_file", None)
    if ready:
        Path(ready).write_text(json.dumps({"pid": os.getpid()}))
    print(f"hil run: {prof.name} on {bcfg.describe()}, {mode}"
          f"{f' x{scale:g}' if mode == 'scaled' else ''}, period {cfg.period_ns / 1e6:g} ms, "
          f"{br.n_sub} plant steps per cycle; {contract.bus_load().summary()}", file=sys.stderr, flush=True)
    try:
        summary = br.run(args.duration)
    finally:
        bus.close()
        if logger is not None:
            try:
                t_end = br.pacer.k * cfg.period_ns
                logger.log("/loop/timing", t_end, br.stats.summary())
                fr = {k: v for k, v in br.summary()["frames"].items()
                      if k not in ("in_by_id", "out_by_id")}
                logger.event(t_end, "stop", **fr)
            except Exception:
                pass
            try:
                summary_log = logger.close()
            except Exception as e:          # the log must not take the summary with it
                summary_log = {"error": str(e)}
        else:
            summary_log = None
    summary["log"] = {"path": args.log, **(summary_log or {})} if logger is not None else None
    _print_summary(summary)
    if getattr(args, "summary", None):
        Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
        Path(args.summary).write_text(json.dumps(summary))
    return 0
