"""The bridge: the plant paced in real time, talking CAN to the ECU (``hil run``, from
hil.runtime.run; the summary's console lines are hil.runtime.report's).

Every cycle does the same work (hil.runtime.loop paces it):

1. take every frame that arrived: command frames go through their receiving
   :class:`hil.contract.endpoint.Endpoint` (identity: id, id type and FD-ness; DLC; CRC-8
   and alive counter; decode; clamp to the DBC range), and the newest valid one of each
   frame is kept; every frame the ECU sends that the DBC describes (the command frames,
   all their signals, and the ECU's own status and diagnostic frames) is read in the DBC's
   units and timed (hil.runtime.ecu_frames: decoded in the receive thread when there is
   one, applied here when accepted); own sensor frames echoed by the bus are skipped; a
   sensor frame this bridge did not send is another bench's (counted; ``FOREIGN_LIMIT`` of
   them stop the run); unknown ids and error frames are counted;
2. the watchdog, per command frame and a time: no valid frame for its watchdog time
   (``contract.frames.F.watchdog`` / ``bridge.frames.F.watchdog_ms``; without one,
   ``watchdog_cycles`` of the frame's own cycle time, not the bridge's) puts the plant
   inputs in the model's safe state (``model.safe_inputs``: speed reference 0, valves
   closed) and logs an event naming the frame; ``resume_frames`` consecutive valid
   commands leave it again;
3. step the plant ``n_sub = period / dt`` substeps with those inputs;
4. map the outputs through the transducer channels (counts, volts or the measured value)
   and send the sensor frames that are due (each at its cycle time, the tick frame last; a
   J1939 request for one sends it at once, hil.contract.j1939);
5. hand a record to the logger (non-blocking) and book the cycle's timing.

Where the frames go in and out (``bridge.bus_io``): with ``thread`` (the default in real
and scaled time) a receive thread queues the frames as they arrive and a transmit thread
sends the frames a cycle hands it (hil.runtime.busio, the CAN controller's part on a dSPACE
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
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass
from io import StringIO

import can
import numpy as np

from hil.contract.dbc import Contract
from hil.contract.endpoint import RESYNC, Endpoint
from hil.contract.model import E2E_KINDS, SignalKind
from hil.errors import HilError
from hil.runtime.bus import ManagedBus
from hil.runtime.control import sensor_slots
from hil.runtime.busio import BusIO, OwnFrames
from hil.runtime.ecu_frames import EcuFrames, ecu_frame_schema
from hil.runtime.netfaults import NetFaults
from hil.runtime.stimuli import Stimuli
from hil.runtime.report import print_summary
from hil.runtime.spec import RunSpec
from hil.runtime.loop import (GcGuard, LoopStats, Pacer, SpinBudget, find_interruptions,
                              realtime_setup, realtime_undo, rt_share_limit)

STATE_ACTIVE, STATE_SAFE = 0, 1
FOREIGN_LIMIT = 10          # sensor-id frames this bridge did not send: another bench
LISTEN_MIN_S = 0.05         # before the start, listen at least this long for another bench
SWITCH_INTERVAL_S = 20e-6   # GIL hand-over while the bus I/O threads run (CPython's default 5 ms)

log = logging.getLogger(__name__)


def _channel_conversion(ch, forms):
    """What a channel's signals carry, as ``fn(value_si, dt)``: the channel's ADC counts,
    its output volts, or (``value``) the value the DAQ measured, in SI. One form: that
    value; several: a list, from one sample of the channel (one call of its to_counts, whose
    output volts before the ADC it keeps as ``last_volts``)."""
    if len(forms) == 1:
        form = forms[0]
        if form == "counts":
            return ch.to_counts
        if form == "volts":
            return ch.to_volts

        def measured(x, dt, _c=ch.to_counts, _f=ch.from_counts):
            return _f(_c(x, dt))
        return measured

    def several(x, dt, _forms=tuple(forms)):
        c = ch.to_counts(x, dt)
        v = ch.last_volts
        return [c if fm == "counts" else v if fm == "volts" else ch.from_counts(c)
                for fm in _forms]
    return several


def reject_cause(f, why: str, max_delta: int = 1) -> str:
    """The likely cause of a command frame rejected for ``why`` (hil.contract.endpoint's
    verdicts), as a person fixing the ECU or the mapping reads it."""
    if why == "crc":
        return f.e2e_scheme.crc_cause()
    if why == "counter_stale":
        return "the ECU's alive counter does not advance from one frame to the next"
    if why == "counter_jump":
        return f"the ECU's alive counter steps by more than counter_max_delta ({max_delta})"
    if why == "dlc":
        return f"the ECU sends another length than the DBC's {f.dlc} bytes"
    if why == "id_type":
        return ("the ECU sends it with an 11-bit id, the DBC has a 29-bit one" if f.extended
                else "the ECU sends it with a 29-bit id, the DBC has an 11-bit one")
    if why == "fd":
        return ("the ECU sends it as a classic frame, the DBC has CAN FD" if f.is_fd
                else "the ECU sends it as CAN FD, the DBC has a classic frame")
    if why == "remote":
        return "the ECU sends remote frames under the command's id"
    return "its payload does not decode by the DBC"


def all_rejected_lines(commands: list[dict]) -> list[str]:
    """One line per command frame the ECU sent that was never accepted (received, none
    valid): the frame, the reasons and their likely causes (``commands``: as
    :meth:`Bridge.commands_report` gives them)."""
    out = []
    for c in commands:
        if c["received"] and not c["valid"] and c["rejected"]:
            why = sorted(c["rejected"], key=lambda w: -c["rejected"][w])
            out.append(f"every {c['frame']} rejected: " + "; ".join(
                f"{w} ({c['rejected'][w]} frames); {c['causes'].get(w, '')}" for w in why))
    return out


class Bridge:
    """One bridge: contract + plant + channels + bus + pacing, as ``spec`` (a
    :class:`hil.runtime.spec.RunSpec`) says. ``run()`` is the loop; :attr:`port` is what the
    control path and the live view may do to it (:class:`BridgePort`)."""

    def __init__(self, contract: Contract, plant, spec: RunSpec, bus: ManagedBus,
                 channels: dict | None = None, logger=None):
        self.contract = contract
        self.plant = plant
        self.model = plant.model
        self.spec = spec
        self.bus = bus
        self.channels = channels or {}
        self.mode = mode = spec.mode
        self.logger = logger
        self.trace_every = int(spec.trace_every)
        self.rt = spec.realtime
        self.period_s = spec.period_ns * 1e-9
        try:                                  # the rig's checks of parameters and step
            plant.validate()
        except ValueError as e:
            raise HilError(f"rig {self.model.name}: {e}") from None
        n_sub = self.period_s / plant.dt
        self.n_sub = int(round(n_sub))
        if self.n_sub < 1 or abs(n_sub - self.n_sub) > 1e-6 * n_sub:
            raise HilError(f"bridge.period: {self.period_s:g} s is not a whole number of "
                           f"plant steps of {plant.dt:g} s")
        self.pacer = Pacer(spec.period_ns, mode=mode, scale=spec.scale, spin_ns=spec.spin_ns)
        self.stats = LoopStats(capacity=2_000_000, period_ns=spec.period_ns)
        # the receiving end of each command frame (hil.contract.endpoint): identity, DLC,
        # E2E, decode and clamp of its input signals; and where each value goes in u
        self.cmd_rx = {f.frame_id: Endpoint(f, [s.name for s in f.by_kind(SignalKind.INPUT)],
                                            spec.counter_max_delta)
                       for f in contract.commands}
        self._cmd_idx = {f.frame_id: tuple((s.name, self.model.inputs.index(s.ref))
                                           for s in f.by_kind(SignalKind.INPUT))
                         for f in contract.commands}
        self.sensor_ids = {f.frame_id for f in contract.sensors}
        # each command frame's watchdog, a time: the frame's own (contract.frames.F.watchdog,
        # bridge.frames.F.watchdog_ms), else watchdog_cycles of its own cycle time (a 10 ms
        # frame at a 1 ms period times out after 10 x watchdog_cycles bench cycles); counted
        # in bench cycles, the time rounded up to a whole cycle
        period_ms = self.period_s * 1e3
        self._cmd_every = {f.frame_id: max(1, int(round(f.cycle_ms / period_ms)))
                           for f in contract.commands}
        self._cmd_timeout = {
            f.frame_id: (spec.watchdog_cycles * self._cmd_every[f.frame_id]
                         if f.watchdog_s is None else
                         max(1, math.ceil(f.watchdog_s / self.period_s - 1e-9)))
            for f in contract.commands}
        self.watchdog_s = {f.name: self._cmd_timeout[f.frame_id] * self.period_s
                           for f in contract.commands}
        # every frame the ECU sends that the DBC describes, read in the DBC's units and
        # timed (hil.runtime.ecu_frames); decoded in the receive thread when there is one
        self.ecu = EcuFrames(contract, self.period_s, mode=mode, scale=spec.scale,
                             history_s=spec.history_s)
        self._cmd_seen = {fid: 0 for fid in self._cmd_every}
        self.cmd_first_k: dict[int, int] = {}   # each command frame's first valid one (cycle)
        self.cmd_last_k: dict[int, int] = {}    # and its latest
        self._cmd_since = {fid: 0 for fid in self._cmd_every}
        # lockstep: the ECU answers the tick frame of cycle k in cycle k + 1 when its
        # command is due, i.e. when the tick value is a multiple of the command's cycle
        self._lock_every = min(self._cmd_every.values(), default=1)
        ticks = [int(s.maximum) for f in contract.sensors for s in f.by_kind(SignalKind.TICK)]
        self._tick_mask = ticks[0] if ticks else (1 << 62) - 1
        # the sensor frames this bridge sent lately: the bus's echo of them is not another
        # bench's (hil.runtime.busio.OwnFrames)
        self.own = OwnFrames(self.sensor_ids)
        self.foreign_frames = 0             # sensor-id frames this bridge did not send
        self.foreign_ids: dict[int, int] = {}
        self.second_bench = None            # the event, once another bench was detected
        self._early: list = []              # non-sensor frames received before the start
        self.safe_u = np.asarray(self.model.safe_inputs, dtype=np.float64)
        self.u = self.safe_u.copy()
        self.cmd_u = self.safe_u.copy()     # the latest valid command values
        self.state = STATE_SAFE
        self.ever_active = False
        self.since_valid = 0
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
        self.after_last_cycle = 0       # frames booked after the last cycle (not applied)
        self.spin_budget: SpinBudget | None = None   # set by run()
        self.last_read_ns: int | None = None   # CLOCK_MONOTONIC of the bus's last read
        self.events_path = spec.events_path   # append each event as a JSON line
        self.io: BusIO | None = None     # the I/O threads, while run() runs in real time
        self._loop_thread = threading.get_ident()
        self._deferred_events = collections.deque()  # events raised in the I/O threads
        # control of the running bridge (hil.runtime.control, through self.port): its
        # requests are applied at the start of a cycle; None costs the cycle nothing
        self.control = None                     # the run's Control, while run() runs
        self.tunable = tuple(spec.tunable)      # parameters `set` may change (bridge.tunable)
        self.forced: dict[int, float] = {}      # input index -> value held by `force`
        self.tx_paused_until = 0                # no sensor frames before this cycle (pause_link)
        self.j1939 = contract.j1939      # the bench's J1939 node, on a J1939 contract
        self.j1939_frames = 0            # requests and address claims answered
        self._asked: set[int] = set()    # own frames requested (J1939): sent next cycle
        # the diagnostic traffic on the bus, decoded and logged (hil.contract.diag_trace:
        # UDS, J1939 DM); set by hil run; None reads none of it
        self.diag = None
        self.diag_frames = 0
        self._build_tx()
        self.netfaults = NetFaults(self)    # per-frame network faults (hil.runtime.netfaults)
        self.restbus = None                 # the other nodes' frames (hil.runtime.restbus)
        self.playbus = None                 # a recorded bus played beside (hil.runtime.playbus)
        self.stimuli = Stimuli(self)        # waveforms on inputs, parameters, restbus signals
        self.port = BridgePort(self)
        if bus is not None:         # the bus's own events (failed, reopened) are the run's
            bus.report_events_to(self.event)

    @property
    def clamped(self) -> dict[str, int]:
        """Command values clamped to their DBC range, per signal (all command frames)."""
        out: dict[str, int] = {}
        for rx in self.cmd_rx.values():
            for name, n in rx.clamped.items():
                out[name] = out.get(name, 0) + n
        return out

    def commands_report(self) -> list[dict]:
        """Each command frame as the bridge heard it: frames received, valid, rejected by
        reason (with the likely cause of each, hil.contract.e2e), the cycles of its first and
        latest valid frame (None: never). The ECU has connected at its first valid command;
        the plugin's verdict (hil.testing) and the end of ``hil run`` read this."""
        out = []
        for fid, rx in self.cmd_rx.items():
            f = rx.frame
            out.append({"frame": f.name, "id": f"0x{fid:X}", "received": self.frames_in_by_id.get(fid, 0),
                        "valid": rx.valid, "resync": rx.resyncs, "rejected": dict(rx.rejected),
                        "causes": {why: reject_cause(f, why, self.spec.counter_max_delta)
                                   for why in rx.rejected},
                        "first_valid_k": self.cmd_first_k.get(fid),
                        "last_valid_k": self.cmd_last_k.get(fid),
                        "timeout_s": self._cmd_timeout[fid] * self.period_s})
        return out

    # ---- set-up of the transmit side -------------------------------------------------
    def _build_tx(self) -> None:
        outs = self.model.outputs
        period_ms = self.period_s * 1e3
        self.tx = []
        self.tx_ep = {}                 # frame id -> its sending Endpoint (its E2E counter)
        chan_used = {}
        # the frame with the tick goes last: it ends the cycle for the ECU, whose task then
        # has every value of the cycle (the others keep the contract's order)
        sensors = sorted(self.contract.sensors, key=lambda f: bool(f.by_kind(SignalKind.TICK)))
        # each channel is sampled once a cycle, whatever forms (counts, volts, measured
        # value) the frames carry it in: its slots in the cycle's list are contiguous
        forms: dict[str, list[str]] = {}
        for f in sensors:
            for s in f.by_kind(SignalKind.CHANNEL):
                fl = forms.setdefault(s.ref, [])
                if s.channel_form not in fl:
                    fl.append(s.channel_form)
        slot, n = {}, 0
        for name, fl in forms.items():
            for form in fl:
                slot[(name, form)] = n
                n += 1
        for f in sensors:
            every = f.cycle_ms / period_ms
            n_every = max(1, int(round(every)))
            if abs(every - n_every) > 1e-9 * max(1.0, every):
                raise HilError(f"bridge.frames.{f.name}.cycle_ms: {f.cycle_ms:g} ms is not a "
                               f"multiple of the period {period_ms:g} ms")
            sigs = []
            for s in f.signals:
                if s.kind == SignalKind.CHANNEL:
                    ch = self.channels[s.ref]
                    if s.ref not in chan_used:
                        chan_used[s.ref] = (ch, outs.index(s.ref), slot[(s.ref, forms[s.ref][0])])
                    # what a failed channel (NaN) sends: the mapping's fail: (SignalDef.fail)
                    fv = s.maximum if s.fail_value is None else s.fail_value
                    sigs.append((s.name, "channel", slot[(s.ref, s.channel_form)],
                                 s.minimum, s.maximum, (fv, s.fail, f.name, s.ref)))
                elif s.kind == SignalKind.MUX:         # a multiplexed frame: its pages in turn
                    sigs.append((s.name, "mux", tuple(s.ref), s.minimum, s.maximum, None))
                elif s.kind == SignalKind.CONST:       # an unmapped signal: its initial value
                    sigs.append((s.name, "const", float(s.ref), s.minimum, s.maximum, None))
                elif s.kind == SignalKind.OUTPUT:
                    sigs.append((s.name, "output", outs.index(s.ref), s.minimum, s.maximum,
                                 (s.maximum, "max", f.name, None)))
                elif s.kind == SignalKind.TICK:
                    sigs.append((s.name, "tick", int(s.maximum), s.minimum, s.maximum, None))
                elif s.kind in E2E_KINDS:
                    continue                          # written by the frame's E2E scheme
                else:
                    sigs.append((s.name, str(s.kind), None, s.minimum, s.maximum, None))
            msg = can.Message(arbitration_id=f.frame_id, data=bytes(f.dlc),
                              is_extended_id=f.extended, is_fd=f.is_fd, bitrate_switch=f.is_fd)
            # the sending end of the frame (hil.contract.endpoint): its precompiled encoder;
            # the values are put in range above, each clamp counted (sensor_clamped)
            ep = Endpoint(f)
            self.tx_ep[f.frame_id] = ep
            self.tx.append((f, n_every, tuple(sigs), {}, msg,
                            ep.encode_protected if f.e2e else ep.encode))
        # the channels the frames carry, by name: (channel, output index, first slot)
        chan_used = {name: chan_used[name] for name in forms}
        self.chan_used = chan_used
        # where each (channel, form) is in the cycle's list (the control path's names)
        self.chan_slots = dict(slot)
        # per cycle: one conversion per channel, in slot order, into a reused list
        self._chan_plan = tuple((_channel_conversion(ch, forms[name]), idx, len(forms[name]))
                                for name, (ch, idx, _i) in chan_used.items())
        self.chan_values = [0.0] * n
        self.sensor_clamped = 0
        self.sensor_clamped_by: dict[str, int] = {}   # per signal: out of range or failed
        self.sensor_failing: set[str] = set()          # signals sending their fail value
        # the trace: plant channels, inputs, ledger, bench state
        self.trace_cols = (["k", "state"] + [f"u.{n}" for n in self.model.inputs]
                           + list(self.model.channels)
                           + [n for n in outs if n.startswith("E_")])
        self._log_ch = [(n, outs.index(n)) for n in self.model.channels]
        self._log_e = [(n, outs.index(n)) for n in outs if n.startswith("E_")]
        self._trace_idx = [outs.index(n) for n in self.model.channels] + \
                          [outs.index(n) for n in outs if n.startswith("E_")]

    def attach_logger(self, logger) -> None:
        """Log the run to ``logger`` (hil.io.mcap_log.McapLogger). A log that fails while
        the bridge runs (disk full, the writer died) is an event and a line on stderr at
        once; the run goes on (the ECU under test is not cut off by a full disk) and
        ``hil run`` fails at its end."""
        self.logger = logger
        logger.on_failure = self._log_failed
        schema = getattr(logger, "schema", None)
        if schema is not None:          # /ecu/<FRAME>: every signal with the DBC's unit
            for r in self.ecu.readers.values():
                schema("/ecu/" + r.name, ecu_frame_schema(r.ef))

    def _log_failed(self, why: str) -> None:
        t = max(self.pacer.k - 1, 0) * self.period_s
        log.error("hil: error: log %s: %s at t=%.3f s; the run goes on without a log",
                  self.logger.path, why, t)
        self.event("log_failed", error=why, path=str(self.logger.path))

    # ---- events ----------------------------------------------------------------------
    def event(self, kind: str, at_k: int | None = None, **fields) -> None:
        """Book an event of the cycle that just ran (``at_k``: of that cycle instead, e.g. a
        control request applied before cycle ``at_k``)."""
        if threading.get_ident() != self._loop_thread:
            # raised in another thread (a bus call in an I/O thread, the ECU link's
            # reader): the loop thread books it next cycle, of the cycle it names
            self._deferred_events.append((kind, fields if at_k is None else {**fields, "at_k": at_k}))
            return
        k = self.pacer.k - 1 if at_k is None else at_k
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
                self.logger.event(max(k, 0) * self.spec.period_ns, kind, **fields)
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
            if fid in self.ecu.ids and not msg.is_remote_frame:
                # the ECU's own frame, not mapped (status, diagnosis): read, not applied
                got = self.ecu.apply(msg, k, t_ns)
                if self.logger is not None:
                    self.logger.log_frame(t_ns, fid, msg.is_extended_id, msg.dlc, msg.data, "rx",
                                          fd=msg.is_fd)
                    if got is not None:
                        self.logger.log("/ecu/" + got[0].name, t_ns, {"t": round(t_ns * 1e-9, 9), **got[1]})
                return False
            if self.diag is not None and self._diag(msg, t_ns):
                return False
            if self.j1939 is not None and msg.is_extended_id and self._j1939(msg):
                return False
            if self.restbus is not None and fid in self.restbus.ids:
                self.echo_frames += 1          # the restbus's own frame, looped back
                return False
            if fid in self.sensor_ids:
                if self.own.is_own(fid, msg.data):
                    self.echo_frames += 1      # our own frame, looped back by the bus
                    return False
                self._foreign(msg)             # a sensor frame this bridge did not send
            else:
                self.unknown_ids += 1
            if self.logger is not None:
                self.logger.log_frame(t_ns, fid, msg.is_extended_id, msg.dlc, msg.data, "rx",
                                      fd=msg.is_fd)
            return False
        if msg.is_remote_frame:
            st.reject("remote")
            return False
        why = rx.receive(msg.data, msg.is_extended_id, msg.is_fd)
        ok = why is None
        if why is not None and why is not RESYNC:
            st.reject(why)
        # every signal of the frame, in the DBC's units, the unmapped ones too (the ECU's
        # state, its DTC): decoded when it arrived, taken when the frame is accepted
        got = self.ecu.apply(msg, k, t_ns, ok)
        if self.logger is not None:
            self.logger.log_frame(t_ns, fid, msg.is_extended_id, msg.dlc, msg.data, "rx",
                                  name=rx.frame.name if ok else None,
                                  signals=dict(rx.values) if ok else None, fd=msg.is_fd)
            if got is not None:
                self.logger.log("/ecu/" + got[0].name, t_ns, {"t": round(t_ns * 1e-9, 9), **got[1]})
        if ok:
            if fid not in self.cmd_first_k:
                self.cmd_first_k[fid] = k      # the ECU connected: its first valid command
            self.cmd_last_k[fid] = k
            vals = rx.values
            cmd_u = self.cmd_u
            for name, idx in self._cmd_idx[fid]:
                cmd_u[idx] = vals[name]
            return True
        return False

    def _diag(self, msg, t_ns: int) -> bool:
        """A diagnostic frame (UDS, J1939 DM, hil.contract.diag_trace): its decoded
        messages on their MCAP topics; a DM1 that changed and every DM2 an event (``dm1``,
        ``dm2``: what ``hil_bench.dm1`` and the scenarios' ``dm1`` step read). True when
        the frame was only that."""
        got = self.diag.take(msg.arbitration_id, msg.is_extended_id, msg.data, t_ns * 1e-9)
        if got is None:
            return False
        recs, consumed = got
        lg = self.logger
        for topic, rec in recs:
            if lg is not None:
                lg.log(topic, t_ns, {"t": round(t_ns * 1e-9, 9), **rec})
            if rec.get("dm") in ("DM1", "DM2") and rec.get("changed"):
                f = dict(source_address=rec["source_address"], dtcs=rec["dtcs"],
                         lamps=rec["lamps"], transport=rec["transport"])
                if rec["dm"] == "DM1":
                    self.event("dm1", **f)
                else:
                    self.event("dm2", **f)
        if consumed:
            self.diag_frames += 1
            if lg is not None:
                lg.log_frame(t_ns, msg.arbitration_id, msg.is_extended_id, msg.dlc, msg.data,
                             "rx", fd=msg.is_fd)
        return consumed

    def _j1939(self, msg) -> bool:
        """A J1939 network-management frame for the bench (hil.contract.j1939): answer it.
        True when it was one (a request or an address claim)."""
        sends, asked, ev, handled = self.j1939.handle(msg.arbitration_id, msg.data)
        for fid, data in sends:
            self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=True))
        if asked:
            self._asked.update(asked)
        if ev is not None:
            self.event(ev, source_address=msg.arbitration_id & 0xFF)
        if handled:
            self.j1939_frames += 1
        return handled

    def _foreign(self, msg) -> None:
        """A frame with one of this bridge's sensor ids that it did not send: another bench
        on the bus. From ``FOREIGN_LIMIT`` of them on (a few milliseconds of another bench's
        traffic; one stray frame is not a bench) the bridge books the event, says so on
        stderr and stops: the ECU cannot tell the two benches' frames apart, so from then
        on its commands answer a mix of two plants and the run means nothing."""
        fid = msg.arbitration_id
        self.foreign_frames += 1
        self.foreign_ids[fid] = self.foreign_ids.get(fid, 0) + 1
        if self.foreign_frames == FOREIGN_LIMIT and self.second_bench is None:
            ids = ", ".join(f"0x{i:X}" for i in sorted(self.foreign_ids))
            self.event("second_bench", frames=self.foreign_frames,
                       ids=[f"0x{i:X}" for i in sorted(self.foreign_ids)])
            self.second_bench = self.events[-1]
            log.error("hil: error: bus %s: another bench is sending this bridge's sensor frames "
                      "(%s: %d frames it did not send) at t=%.3f s; stopping",
                      self.bus.cfg.describe(), ids, self.foreign_frames, self.second_bench["t"])
            self.stop_requested = True

    def _drain(self, k: int, t_ns: int) -> int:
        valid = 0
        if self._early:                 # frames that arrived while it listened at start
            for msg in self._early:
                if self._handle(msg, k, t_ns):
                    valid += 1
            self._early.clear()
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
        expired = None
        seen, since, timeout = self._cmd_seen, self._cmd_since, self._cmd_timeout
        for fid, rx in self.cmd_rx.items():
            if rx.valid != seen[fid]:
                seen[fid] = rx.valid
                since[fid] = 0
            else:
                since[fid] += 1
                if since[fid] >= timeout[fid] and expired is None:
                    expired = rx.frame
        if self.state == STATE_ACTIVE:
            if expired:
                self.state = STATE_SAFE
                for rx in self.cmd_rx.values():
                    rx.reset()
                self.event("watchdog", cycles_without_command=self.since_valid,
                           last_valid_k=self.last_valid_k,
                           safe_inputs=list(map(float, self.safe_u)), frame=expired.name,
                           watchdog_s=round(self.watchdog_s[expired.name], 9))
        else:
            if valid and all(rx.streak >= self.spec.resume_frames for rx in self.cmd_rx.values()):
                self.state = STATE_ACTIVE
                self.event("resume" if self.ever_active else "ecu_connected")
                self.ever_active = True
        if self.state == STATE_ACTIVE:
            self.u[:] = self.cmd_u
        else:
            self.u[:] = self.safe_u
        if self.forced:                 # hil.runtime.control `force`: over command and safe state
            for i, v in self.forced.items():
                self.u[i] = v

    # ---- transmit --------------------------------------------------------------------
    def _send_sensors(self, k: int, y, t_ns: int, dt: float) -> None:
        yl = y.tolist()                 # python floats, one call (not float(y[i]) per signal)
        cv = self.chan_values
        i = 0
        for conv, idx, nf in self._chan_plan:
            if nf == 1:
                cv[i] = conv(yl[idx], dt)
                i += 1
            else:                       # one sample, several forms (counts, volts, value)
                cv[i:i + nf] = conv(yl[idx], dt)
                i += nf
        state = self.state
        send = self.bus.send
        lg = self.logger
        io = self.io
        batch = [] if io is not None else None
        book = self.own.book
        asked = self._asked
        failing = self.sensor_failing
        nf = self.netfaults if self.netfaults.active else None
        if nf is not None:              # frames a network fault held back, due now
            for f, ext, fd, wire, signals in nf.release(k):
                self._send_faulted(f, ext, fd, wire, signals, t_ns, batch)
        for f, n_every, sigs, data, msg, encode in self.tx:
            if nf is None:
                if k % n_every and not (asked and f.frame_id in asked):
                    continue
            elif not nf.due(f, k, not k % n_every or bool(asked and f.frame_id in asked)):
                continue
            # the plan's tags are plain words (the plan is built from the SignalKinds in
            # _build_tx): a str compare here, no enum lookup per signal and cycle
            for sname, kind, ref, lo, hi, fail in sigs:
                if kind == "channel":
                    v = cv[ref]
                elif kind == "output":
                    v = yl[ref]
                elif kind == "tick":
                    v = k & ref
                elif kind == "const":
                    v = ref
                elif kind == "mux":
                    v = ref[(k // n_every) % len(ref)]
                else:
                    v = state
                if not (lo <= v <= hi):
                    if v != v:          # NaN (a failed channel): what its mapping says
                        v = self._failed(sname, fail, hi)
                    else:
                        v = lo if v < lo else hi
                    self.sensor_clamped += 1
                    cb = self.sensor_clamped_by
                    cb[sname] = cb.get(sname, 0) + 1
                elif failing and sname in failing:
                    self._recovered(sname, fail)
                data[sname] = v
            if nf is not None:          # a network fault on this frame (hil.runtime.netfaults)
                self._send_net_fault(nf, f, k, data, encode, t_ns, batch)
                continue
            payload = encode(data)      # hil.contract.codec.FrameCodec: cantools' encoding, precompiled
            signals = dict(data) if lg is not None else None
            if batch is not None:       # the transmit thread sends it (hil.runtime.busio)
                batch.append((f.frame_id, (f.extended, True) if f.is_fd else f.extended,
                              payload, (f, signals, t_ns)))
                continue
            msg.data = payload          # one Message per frame, reused (send copies it out)
            book((f.frame_id, payload))  # before the send: the echo may come back at once
            if send(msg):
                self._book_tx(f, payload, signals, t_ns)
            else:
                self.tx_failed += 1          # bus down or transmit queue full: frame lost
        if asked:
            asked.clear()
        if batch:
            io.submit(k, self._t_start, batch)
        elif batch is None:
            self.stats.record_out(time.monotonic_ns() - self._t_start)

    def _send_net_fault(self, nf, f, k: int, data: dict, encode, t_ns: int, batch) -> None:
        """Frame f of cycle k through its network faults (hil.runtime.netfaults): its
        values, its alive counter, then what goes on the wire, now or held back."""
        vals = nf.values(f, k, data)
        nf.counter(f, k)
        payload = encode(vals)
        signals = dict(vals) if self.logger is not None else None
        for release, ext, fd, wire in nf.wire(f, k, payload):
            if release > k:
                nf.hold(release, f, ext, fd, wire, signals)
            else:
                self._send_faulted(f, ext, fd, wire, signals, t_ns, batch)

    def _send_faulted(self, f, ext: bool, fd: bool, wire: bytes, signals, t_ns: int,
                      batch) -> None:
        """Send one frame as a network fault made it (id type, FD-ness, length)."""
        if batch is not None:
            batch.append((f.frame_id, (ext, True) if fd else ext, wire, (f, signals, t_ns)))
            return
        self.own.book((f.frame_id, wire))
        if self.bus.send(can.Message(arbitration_id=f.frame_id, data=wire, is_extended_id=ext,
                                     is_fd=fd, bitrate_switch=fd)):
            self._book_tx(f, wire, signals, t_ns)
        else:
            self.tx_failed += 1

    def _failed(self, sname: str, fail, hi: float) -> float:
        """The value a failed channel's signal sends (NaN in: an open wire, a short) as
        its mapping's ``fail:`` chose it (hil.contract.model.set_fail; default its maximum);
        the first cycle of a failure is an event ``sensor_failed`` naming the signal."""
        value, label, frame, channel = fail if fail is not None else (hi, "max", None, None)
        if sname not in self.sensor_failing:
            self.sensor_failing.add(sname)
            self.event("sensor_failed", signal=sname, frame=frame, channel=channel,
                       sent=label, value=float(value))
        return value

    def _recovered(self, sname: str, fail) -> None:
        self.sensor_failing.discard(sname)
        self.event("sensor_recovered", signal=sname,
                   frame=fail[2] if fail else None, channel=fail[3] if fail else None)

    def _book_tx(self, f, payload, signals, t_ns: int) -> None:
        """A sensor frame was handed to the bus: count it and log it."""
        self.stats.frames_out += 1
        fid = f.frame_id
        self.frames_out_by_id[fid] = self.frames_out_by_id.get(fid, 0) + 1
        if self.logger is not None:
            self.logger.log_frame(t_ns, fid, f.extended, f.dlc, payload, "tx",
                                  name=f.name, signals=signals, fd=f.is_fd)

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
        period_ns = self.spec.period_ns
        t_ns = k * period_ns
        ctl = self.control
        if ctl is not None and ctl.pending:
            ctl.service(k)              # requests apply at the cycle boundary, before cycle k
        self.bus.poll()
        self._collect_io()
        self.own.turn()
        # lockstep: wait for the ECU only after a cycle that sent it sensor frames (not while
        # the link is paused) and when one of its command frames is due
        if lockstep and k > 0 and self._tx_last and ((k - 1) & self._tick_mask) % self._lock_every == 0:
            valid = self._lockstep_wait(
                k, t_ns, self.spec.lockstep_timeout_s if (self._got_last and self.state == STATE_ACTIVE)
                else self.spec.lockstep_idle_s)
            self._got_last = valid > 0
        else:
            valid = self._drain(k, t_ns)
        if self.stimuli.active:         # hil.runtime.stimuli: this cycle's values
            self.stimuli.apply(k)
        self._watchdog(valid)
        lg = self.logger
        if lg is not None and k > 0 and lg.plant_due(t_ns):
            # session convention: inputs applied from t on, channels measured at t
            y0 = self.plant.y
            lg.log_plant(t_ns, {n: float(self.u[i]) for i, n in enumerate(self.model.inputs)},
                         {n: float(y0[i]) for n, i in self._log_ch},
                         energy={n: float(y0[i]) for n, i in self._log_e})
        y = self.plant.advance(self.u, self.n_sub)
        # pause_link: no sensor frames (and in lockstep no wait for an answer next cycle);
        # a network fault's bus-off likewise (hil.runtime.netfaults)
        nf = self.netfaults
        if nf.active:
            nf.begin(k)
        bus_off = nf.active and nf.silent(k)
        self._tx_last = k >= self.tx_paused_until and not bus_off
        if self._tx_last:
            self._send_sensors(k, y, t_ns + period_ns, self.period_s)
        if not bus_off:                 # the other nodes' frames go on through a pause_link
            if self.restbus is not None:    # the DBC's other nodes (hil.runtime.restbus)
                self.restbus.send(k)
            if self.playbus is not None:    # a recorded bus beside (hil.runtime.playbus)
                self.playbus.send(k)
        if ctl is not None:
            ctl.record(k, y, self.u, self.cmd_u, self.chan_values, self.state)
        if self.trace_every and k % self.trace_every == 0:
            self.trace.append([k, self.state] + [float(v) for v in self.u]
                              + [float(y[i]) for i in self._trace_idx])

    _got_last = True
    _tx_last = True
    last_valid_k = None
    wait_ns = 0
    _t_start = 0
    io_report = None
    interruptions = None     # set by run() (hil.runtime.loop.find_interruptions)

    def _listen_before_start(self) -> None:
        """Before sending anything: listen ``max(LISTEN_MIN_S, 2 x the longest sensor
        cycle)`` on the bus (it has been open since before the plant was built, so what
        arrived meanwhile counts too). Every frame with one of this bridge's sensor ids is
        then another bench's, and the bridge refuses to start (HilError) rather than send
        its frames among them. Other frames are kept for the first cycle."""
        window = max(LISTEN_MIN_S, 2e-3 * max((f.cycle_ms for f in self.contract.sensors),
                                              default=0.0))
        end = time.monotonic() + window
        foreign: dict[int, int] = {}
        while True:
            rest = end - time.monotonic()
            msg = self.bus.recv(max(rest, 0.0))
            if msg is None:
                if rest <= 0 or not self.bus.up:
                    break
                continue
            if msg.arbitration_id in self.sensor_ids and not msg.is_error_frame:
                foreign[msg.arbitration_id] = foreign.get(msg.arbitration_id, 0) + 1
            else:
                if msg.arbitration_id in self.ecu.ids:
                    self.ecu.take(msg, 0 if self.mode == "fast" else None)   # its arrival
                self._early.append(msg)
        if foreign:
            ids = ", ".join(f"0x{i:X}" for i in sorted(foreign))
            self.foreign_frames += sum(foreign.values())
            self.foreign_ids.update(foreign)
            self.event("second_bench", frames=self.foreign_frames,
                       ids=[f"0x{i:X}" for i in sorted(foreign)], before_start=True)
            raise HilError(f"bus {self.bus.cfg.describe()}: another bench is already sending "
                           f"this bridge's sensor frames ({ids}: {self.foreign_frames} frames "
                           f"before the start); not starting")

    def step_cycle(self, control=None) -> None:
        """Run one cycle now, unpaced and without waiting (tests, single stepping);
        ``control`` (hil.runtime.control.Control) serves its requests at its boundary."""
        k = self.pacer.k
        self.pacer.k = k + 1
        self.control = control
        self._cycle(k, lockstep=False)

    def run(self, duration_s: float | None = None, progress=None, control=None) -> dict:
        """The paced loop until ``duration_s`` simulated seconds or a stop request;
        ``control`` (hil.runtime.control.Control, bound to :attr:`port`) is served at each
        cycle boundary and closed at the end. ``progress(bridge, k)`` every 1000 cycles."""
        self.control = control
        n_cycles = None if duration_s is None else int(round(duration_s / self.period_s))
        if n_cycles is not None and n_cycles + 1 > self.stats.capacity and self.stats.n == 0:
            # the ring holds the whole run (3 int64 a cycle: 86 MB an hour at 1 kHz),
            # allocated before the loop, so the summary can give the lateness by window
            self.stats = LoopStats(capacity=n_cycles + 1, period_ns=self.spec.period_ns)
        self._listen_before_start()
        if self.j1939 is not None:           # J1939-81: claim the address before sending
            fid, data = self.j1939.claim()
            self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=True))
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
        self.plant.warm_up(self.safe_u)
        fast = self.mode == "fast"
        pacer = self.pacer
        self._loop_thread = threading.get_ident()
        switch_interval = sys.getswitchinterval()
        if not fast and self.spec.bus_io == "thread":
            # after realtime_setup: the threads inherit its class and CPU (hil.runtime.busio). On one
            # CPU under SCHED_FIFO they run only while this thread sleeps, so it must sleep
            # every cycle: the spin window is at most half the period. The receive thread,
            # one priority up, preempts the spin when a frame arrives and waits for the GIL:
            # it gets it after the switch interval, here 20 us instead of 5 ms.
            pacer.spin_ns = min(pacer.spin_ns, int(pacer.wall_period_ns // 2))
            sys.setswitchinterval(SWITCH_INTERVAL_S)
            self.io = BusIO(self.bus, own=self.own, ecu=self.ecu)
            self.io.start()
        # under SCHED_FIFO the spin gives way before the kernel's real-time throttling stops
        # the loop (hil.runtime.loop.SpinBudget)
        fifo = self.rt_report.get("sched_fifo", {}).get("applied") and self.mode == "realtime"
        self.spin_budget = SpinBudget(pacer.spin_ns,
                                      threads=self.io.threads if self.io is not None else (),
                                      limit=rt_share_limit() if fifo else None)
        wall0 = time.monotonic()
        try:
            self._loop(n_cycles, fast, wall0, progress)
        finally:
            rx_left = self._stop_io(switch_interval)
            self._book_after_stop(rx_left)
            realtime_undo(self.rt_report)
        self.wall_s = time.monotonic() - wall0
        return self.summary()

    def _book_after_stop(self, rx_left: list) -> None:
        """Frames that reached the bridge before it stopped but after its last cycle had
        taken its frames (the receive thread's queue, or the socket in the cycle mode): a
        stop request (SIGINT, SIGTERM) between an ECU's send and the next cycle would
        otherwise drop them without a word. Each is handled as in a cycle (checked, counted,
        logged); none is applied, as no cycle follows (``frames.after_last_cycle``)."""
        k = max(0, self.pacer.k - 1)
        t_ns = self.pacer.k * self.spec.period_ns
        n = 0
        for msg in rx_left:
            self._handle(msg, k, t_ns)
            n += 1
        if self.bus.up:
            while True:
                msg = self.bus.recv(0.0)
                if msg is None:
                    break
                self._handle(msg, k, t_ns)
                n += 1
        self.after_last_cycle = n
        # the bus's last read (CLOCK_MONOTONIC, shared by the machine's processes): a frame
        # sent after it can only be missed, one sent before it was either counted or lost
        self.last_read_ns = time.monotonic_ns()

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
        ctl = self.control
        if ctl is not None and ctl.hold_k == 0 and not fast:
            # real time --hold: the paced loop starts at the first advance
            if not ctl.wait_held(0):
                return
        budget = self.spin_budget
        with GcGuard() as gcg:
            pacer.start()
            budget.start()
            try:
                while not self.stop_requested and (n_cycles is None or pacer.k < n_cycles):
                    if ctl is not None and ctl.hold_k is not None and pacer.k >= ctl.hold_k:
                        # lockstep --hold: wait here, between cycles, for an advance
                        if not ctl.wait_held(pacer.k):
                            break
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
                        pacer.spin_ns = budget.update(k)
                    if progress is not None and k % 1000 == 0:
                        progress(self, k)
                    if self.report_requested:
                        self.report_requested = False
                        self.wall_s = time.monotonic() - wall0
                        self._report()
            except KeyboardInterrupt:
                self.stop_requested = True
            finally:
                if ctl is not None:
                    ctl.close()
            st.gc_collections = gcg.collections

    def _report(self) -> None:
        """SIGUSR1: the summary so far, in the console's lines (hil.runtime.report), as one
        record of this module's logger."""
        buf = StringIO()
        print_summary(self.summary(), file=buf)
        log.info("%s", buf.getvalue().rstrip("\n"))

    def _stop_io(self, switch_interval: float) -> list:
        """End the I/O threads (after sending what is queued) and book what they did; the
        frames the receive thread took after the last cycle had taken its frames."""
        if self.io is None:
            return []
        st, pacer = self.stats, self.pacer
        try:
            self.io.stop()
            self._collect_io()
            rx_left = list(self.io.rx)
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
        return rx_left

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
                       "after_last_cycle": self.after_last_cycle,
                       "last_read_monotonic_ns": self.last_read_ns,
                       "commands_valid": sum(rx.valid for rx in self.cmd_rx.values()),
                       "commands_by_frame": self.commands_report(),
                       "in_by_id": {f"0x{k:X}": v for k, v in sorted(self.frames_in_by_id.items())},
                       "out_by_id": {f"0x{k:X}": v for k, v in sorted(self.frames_out_by_id.items())},
                       "rejected": st["rejected"], "rejected_total": sum(st["rejected"].values()),
                       "clamped": dict(self.clamped),
                       "resync": sum(rx.resyncs for rx in self.cmd_rx.values()),
                       "unknown_ids": self.unknown_ids, "error_frames": self.error_frames,
                       "diagnostic": self.diag_frames,
                       "diag_trace": None if self.diag is None else self.diag.report(),
                       "echo": self.echo_frames, "foreign": self.foreign_frames,
                       "foreign_by_id": {f"0x{k:X}": v for k, v in sorted(self.foreign_ids.items())},
                       "sensor_clamped": self.sensor_clamped,
                       "sensor_clamped_by_signal": dict(self.sensor_clamped_by),
                       "j1939": None if self.j1939 is None else {
                           "source_address": self.j1939.source_address,
                           "claims_sent": self.j1939.claims_sent,
                           "requests_answered": self.j1939.requests_answered,
                           "nacks_sent": self.j1939.nacks_sent,
                           "address_lost": self.j1939.address_lost},
                       "tx_failed": self.tx_failed},
            "bus": {"config": self.bus.cfg.describe(), **self.bus.report,
                    "kernel_drops": self.bus.drops(), "failures": self.bus.failures,
                    "reopens": self.bus.reopens, "send_errors": self.bus.send_errors,
                    "recv_errors": self.bus.recv_errors},
            "realtime": self.rt_report,
            "spin_budget": self.spin_budget.report() if self.spin_budget is not None else None,
            # periodic interruptions of the loop's CPU, found at start (hil.runtime.loop)
            "interruptions": self._where_interruptions_fall(),
            "bus_io": {"mode": "thread" if (self.io is not None or self.io_report is not None) else "cycle",
                       **(self.io_report or {})},
            "reanchors": self.pacer.reanchors,
            "state": "safe" if self.state == STATE_SAFE else "active",
            "events": self.events,
            # every ECU frame: its arrivals against its cycle time (hil.runtime.ecu_frames)
            "ecu_frames": self.ecu.timing(),
            # the network faults still active, the restbus (hil.runtime.netfaults, .restbus)
            "net_faults": self.netfaults.report(),
            "restbus": self.restbus.report() if self.restbus is not None else None,
            "play_bus": self.playbus.report() if self.playbus is not None else None,
            "watchdog_s": {n: round(v, 9) for n, v in self.watchdog_s.items()},
            "final": {n: float(y[i]) for i, n in enumerate(self.model.outputs)},
        }
        timing = getattr(self.plant, "timing", None)   # an FMU plant: its cycles' cost (hil.fmu)
        if timing is not None:
            out["plant"] = {"fmu": str(self.model.fmu.path), **timing(self.period_s)}
        if self.trace_every:
            out["trace"] = {"columns": self.trace_cols, "rows": self.trace}
        return out


@dataclass(frozen=True)
class BridgeState:
    """A bridge after its last cycle (:meth:`BridgePort.snapshot`): what the control path's
    ``read`` and the live view's ``/bench/state`` show. Values in SI."""
    k: int                          # cycles run: the index of the next cycle
    period_s: float                 # the cycle [s]
    state: int                      # STATE_ACTIVE (0) or STATE_SAFE (1)
    ever_active: bool               # the ECU has connected once
    cycles_without_command: int     # bench cycles since the last valid command frame
    watchdog_cycles: int            # the spec's watchdog_cycles
    frames_in: int
    frames_out: int
    rejected: int                   # command frames rejected, every reason
    overruns: int
    tx_failed: int
    outputs: dict[str, float]       # the plant's outputs (the true values)
    inputs: dict[str, float]        # the inputs applied to the plant
    commands: dict[str, float]      # the ECU's latest valid command values
    sensors: dict[str, float]       # ``sensor.CH[.FORM]``: what the channels send
    forced: dict[str, float]        # inputs held by ``force``
    paused_until_k: int             # no sensor frames before this cycle (``pause``)
    tunable: dict[str, float]       # the tunable plant parameters' values
    faults: dict[str, dict[str, float | None]]   # channel -> fault kind -> value (SI)
    net_faults: list[dict]          # the network faults active (hil.runtime.netfaults)

    @property
    def t_s(self) -> float:
        """Simulated time [s] after the last cycle."""
        return self.k * self.period_s


class BridgePort:
    """What the control path (hil.runtime.control) and the live view (hil.live) may do to a
    bridge, and all they may read of it: force and release a plant input, fault and clear a
    transducer channel, pause the sensor frames, set a tunable parameter, stop, book an
    event, and take a :meth:`snapshot`. Each write is meant for a cycle boundary (the
    control path applies its requests there); none checks bounds (the control path does).

    The names it offers: ``outputs``, ``inputs``, ``params`` (the rig's parameter table),
    ``tunable``, ``channels`` (the transducer channels, by name), ``sensor_slots``
    (``sensor.CH[.FORM]`` -> place in the cycle's list), ``input_range`` and ``input_unit``
    (each input's command signals' DBC range and unit), ``period_s`` and ``ecu`` (every
    frame the ECU sends, read: hil.runtime.ecu_frames)."""

    def __init__(self, bridge: Bridge):
        self._bridge = bridge
        m = bridge.model
        self.outputs: tuple[str, ...] = tuple(m.outputs)
        self.inputs: tuple[str, ...] = tuple(m.inputs)
        self.params = m.params
        self.tunable: tuple[str, ...] = bridge.tunable
        self.channels: dict = bridge.channels
        self.period_s: float = bridge.period_s
        self.ecu: EcuFrames = bridge.ecu
        self.sensor_frames: tuple = tuple(bridge.contract.sensors)   # the bench's own frames
        self.sensor_slots: dict[str, int] = sensor_slots(bridge.chan_slots)
        self.n_sensor_values: int = len(bridge.chan_slots)
        self.watchdog_cycles: int = int(bridge.spec.watchdog_cycles)
        # each input's declared range: its command signals' DBC range (the ECU's own limits,
        # what the bridge clamps a command to); a force is held within it
        self.input_range: dict[str, tuple[float, float]] = {}
        self.input_unit: dict[str, str] = {}
        for f in getattr(bridge.contract, "commands", ()):
            for s in f.by_kind(SignalKind.INPUT):
                lo, hi = self.input_range.get(s.ref, (s.minimum, s.maximum))
                self.input_range[s.ref] = (min(lo, s.minimum), max(hi, s.maximum))
                self.input_unit.setdefault(s.ref, s.unit)
        self._in = {n: i for i, n in enumerate(self.inputs)}

    # ---- reads -----------------------------------------------------------------------
    @property
    def k(self) -> int:
        """Cycles run: the index of the next cycle."""
        return self._bridge.pacer.k

    @property
    def stopping(self) -> bool:
        """A stop was asked for (a request, a signal, another bench)."""
        return self._bridge.stop_requested

    def paused(self, k: int) -> bool:
        """Whether cycle ``k`` sends no sensor frames (``pause``)."""
        return self._bridge.tx_paused_until > k

    def commands_report(self) -> list[dict]:
        """Each command frame as the bridge heard it (:meth:`Bridge.commands_report`)."""
        return self._bridge.commands_report()

    def tunable_values(self) -> dict[str, float]:
        """The tunable plant parameters' current values (SI)."""
        p, idx = self._bridge.plant.p, self.params.index
        return {n: float(p[idx(n)]) for n in self.tunable}

    def snapshot(self) -> BridgeState:
        """The bridge after its last cycle (cycle ``k - 1``)."""
        br = self._bridge
        y, st, cv = br.plant.y, br.stats, br.chan_values
        return BridgeState(
            k=br.pacer.k, period_s=br.period_s, state=int(br.state),
            ever_active=bool(br.ever_active), cycles_without_command=int(br.since_valid),
            watchdog_cycles=self.watchdog_cycles, frames_in=int(st.frames_in),
            frames_out=int(st.frames_out), rejected=int(sum(st.rejected.values())),
            overruns=int(st.overruns), tx_failed=int(br.tx_failed),
            outputs={n: float(y[i]) for i, n in enumerate(self.outputs)},
            inputs={n: float(br.u[i]) for i, n in enumerate(self.inputs)},
            commands={n: float(br.cmd_u[i]) for i, n in enumerate(self.inputs)},
            sensors={n: float(cv[i]) for n, i in self.sensor_slots.items()},
            forced={n: float(br.forced[i]) for n, i in self._in.items() if i in br.forced},
            paused_until_k=int(br.tx_paused_until), tunable=self.tunable_values(),
            faults={n: {kind: (None if v is None else float(v)) for kind, v in ch.faults.items()}
                    for n, ch in self.channels.items() if getattr(ch, "faults", None)},
            net_faults=br.netfaults.report())

    # ---- writes (at a cycle boundary) ------------------------------------------------
    def force(self, name: str, value: float) -> None:
        """Hold input ``name`` at ``value`` (SI), over the ECU's command and the safe state."""
        self._bridge.forced[self._in[name]] = float(value)

    def release(self, name: str | None = None) -> list[str]:
        """End the force of ``name`` (None: every force); the inputs released."""
        forced = self._bridge.forced
        if name is None:
            names = [n for n, i in self._in.items() if i in forced]
            forced.clear()
            return names
        forced.pop(self._in[name], None)
        return [name]

    def fault(self, channel: str, kind: str, value: float | None = None) -> dict:
        """Insert a transducer fault (drivers.FAULT_KINDS) on ``channel``; its event."""
        return self.channels[channel].insert_fault(kind, value)

    def clear(self, channel: str, kind: str | None = None):
        """Remove fault ``kind`` (None: every fault) of ``channel``; the channel's event."""
        ch = self.channels[channel]
        return ch.clear_faults() if kind is None else ch.clear_fault(kind)

    def pause(self, until_k: int) -> None:
        """Send no sensor frames before cycle ``until_k`` (the current cycle or before: none
        paused)."""
        self._bridge.tx_paused_until = int(until_k)

    def set_param(self, name: str, value: float, reinit: bool = False) -> float:
        """Set plant parameter ``name`` to ``value`` (SI); with ``reinit`` (before the first
        cycle) the plant's initial state follows it. Returns the old value."""
        br = self._bridge
        i = self.params.index(name)
        old = float(br.plant.p[i])
        br.plant.p[i] = value
        if reinit:
            br.plant.reset()
        return old

    def net_fault(self, k: int, kind: str, frame: str | None, value=None, count=None,
                  seconds=None, seed: int = 0, run_s: float | None = None) -> dict:
        """Start a network fault on the bench's sensor frame ``frame`` (None: every one) at
        cycle ``k`` (hil.runtime.netfaults, which checks it); its event."""
        return self._bridge.netfaults.start(k, kind, frame, value=value, count=count,
                                            seconds=seconds, seed=seed, run_s=run_s)

    def net_clear(self, k: int, frame: str | None = None, kind: str | None = None) -> list[dict]:
        """End the network faults of ``frame`` (None: every frame) of ``kind`` (None: all)."""
        return self._bridge.netfaults.clear(k, frame, kind)

    @property
    def has_restbus(self) -> bool:
        """The run sends other nodes' frames (hil.runtime.restbus)."""
        return self._bridge.restbus is not None

    def restbus_switch(self, k: int, node: str, on: bool) -> dict:
        """Switch restbus node ``node`` off or on at cycle ``k``; its event."""
        return self._bridge.restbus.switch(k, node, on)

    def stimulus(self, k: int, target: str, kind: str, args: dict) -> dict:
        """Start a waveform on ``target`` (hil.runtime.stimuli) at cycle ``k``; its event."""
        return self._bridge.stimuli.start(k, target, kind, args)

    def stimulus_stop(self, k: int, target: str | None = None) -> list[dict]:
        """End the waveform on ``target`` (None: every one)."""
        return self._bridge.stimuli.stop(k, target)

    def stop(self) -> None:
        """End the run after the current cycle."""
        self._bridge.request_stop()

    def event(self, kind: str, at_k: int | None = None, **fields) -> None:
        """Book an event of the run (:meth:`Bridge.event`)."""
        self._bridge.event(kind, at_k=at_k, **fields)

