"""The reference controller (``hil controller``): the ECU stand-in, the role of the seed's
dSPACE upper-level program, in its own process, on the same DBC, with its own alive counter
and CRC.

It is event-driven like an ECU task triggered by a CAN receive interrupt: every sensor frame
that carries the bench tick (``role: tick``) ends a bench cycle; the controller decodes the
cycle's signals (the transducer counts or volts scaled back to SI with the channel's own
calibration, as the ECU would), computes its command and sends one command frame. Its time
base is the bench tick (``k * period``), so the same controller runs in real time, scaled
time and lockstep.

The cycles (forklift ``lift_hold_lower``, wheel loader ``S1``..``S4`` and ``ers``, the
playback of a recorded session) are in hil.ecu.cycles; the UDS server in
hil.ecu.uds_server, its DTC memory in hil.ecu.dtc_memory; this file is the ECU's task:
the bus, decoding, fault detection, the commands and the ECU's own frames.

Input fault detection (both rigs): every decoded transducer channel that reads a fault (the
channel's own detection gives NaN: an open wire below the live zero or bias, a short or an
over-range at the top of the span) for ``fault_debounce`` (bridge.controller, default 5 ms)
stops the machine: from then on every command is 0 (pump speed 0, valves closed, the rig's
safe inputs), the cycle ends in the phase ``fault``, and the controller reports the channel,
the fault code and the time on stderr and in its summary (``fault``). The stop latches, as an
ECU's would until a service reset. ``--no-fault-detection`` turns this off: a deliberately
broken ECU for the bench's own tests (it must fail the open-wire test).

The ECU's own frames. A frame of the contract's DBC that the ECU sends and the mapping does
not bind (a status or diagnostic frame: ``Contract.ecu_own``) that the profile's
``contract.controller:`` names (``FRAME.SIGNAL: phase | dtc | mode``; unmapped signals of a
command frame too) goes at its cycle time, before the tick's command frames (in lockstep
the bench then has it when the command comes); its other signals at their initial values.
The named signals carry this stand-in's state by the signal's value table:
``phase`` the cycle's phase by name, ``dtc`` the latched input fault as ``<channel>_<code>``
(``p_pump_over_range``; 0 without one), ``mode`` ``Auto``, or ``Error`` once a fault has
latched; a name the table lacks sends the signal's largest raw value.

Diagnostics. With a ``diagnostics:`` section in the profile the controller is a UDS server
(hil.ecu.uds_server) on the same bus, its DTC memory (hil.ecu.dtc_memory) fed every tick
with each watched channel's test results (open wire, short, out of range from the channel's
own detection, stale when the channel's frame misses ``stale_cycles`` of its cycles);
docs/diagnostics.md. The DTCs do not stop the machine: the stop above does, and latches.

With ``--ecu-link PATH`` (hil.runtime.ecu_link; the bench's ``hil run --ecu-link PATH``) the
controller offers its cycle's targets (``TARGETS`` of each cycle: the ``bridge.controller:``
keys, with the schema's unit and bounds) as parameters the bench may change while it runs,
applies each change at the tick the bench names, before that tick's command, and reports
the change and a latched input fault back to the bench, which books them as events of its
run and in its summary.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import can

from hil.config.profile import load_profile
from hil.contract.dbc import Contract, contract_for, profile_channels
from hil.contract.diagnostics import description_of
from hil.contract.endpoint import Endpoint
from hil.ecu.cycles import (_SCHEMA, ForkliftCycle, PlaybackCycle, WheelLoaderCycle,  # noqa: F401
                            _si, check_target, cycle_targets, make_cycle)
from hil.ecu.dtc_memory import DtcMemory, channel_results
try:        # the diag extra (udsoncan, can-isotp); without it the stand-in serves no UDS
    from hil.ecu.uds_server import UdsServer
    DIAG_MISSING = None
except ModuleNotFoundError as e:
    UdsServer, DIAG_MISSING = None, e.name
from hil.errors import HilError
from hil.io.sessions import load_session
from hil.runtime.spec import RunSpec
from hil.runtime.bus import ManagedBus, bus_config, with_fd
from hil.runtime.ecu_link import EcuEnd
from hil.runtime.loop import realtime_setup


class Controller:
    """The ECU side of the contract: decode sensor frames, run the cycle, send commands."""

    def __init__(self, contract: Contract, channels: dict | None, cycle, bus: ManagedBus,
                 period_s: float, tick_bits: int | None = None, status: dict | None = None,
                 source: str = "profile"):
        self.contract = contract
        self.channels = channels or {}
        self.cycle = cycle
        self.bus = bus
        self.period_s = period_s
        self.sensors = {f.frame_id: f for f in contract.sensors}
        # the receiving end of each sensor frame and the sending end of each command frame
        # (hil.contract.endpoint: identity, DLC, decode, clamp; encode, clamp, E2E)
        self.rx = {f.frame_id: Endpoint(f) for f in contract.sensors}
        self.tx = [Endpoint(f) for f in contract.commands]
        trig = [f for f in contract.sensors if f.by_kind("tick")]
        if not trig:
            raise HilError(f"{contract.name}: bridge.frames: no sensor frame has a tick signal")
        self.trigger = trig[0]
        self.tick_mod = 1 << self.trigger.by_kind("tick")[0].length
        self._tick_name = self.trigger.by_kind("tick")[0].name
        self.cmd_frames = contract.commands
        # command signal name -> the plant input it carries, per command frame
        self._inputs = [[(s.name, s.ref) for s in f.by_kind("input")] for f in self.cmd_frames]
        self.meas: dict[str, float] = {}
        self.raw: dict[str, float] = {}
        self.bench_state = None
        self.tick_last = None
        self.k = None                 # unwrapped bench cycle
        self.k0 = None
        self.gaps = 0
        self.sensor_frames = 0
        # for "frames sent = frames received": sensor frames after the first tick frame,
        # and how many the bench sent for those ticks (by their cycle times)
        self.counted = 0
        self.expected = 0
        self._every = [max(1, int(round(f.cycle_ms / (period_s * 1e3)))) for f in contract.sensors]
        self._tick_every = max(1, int(round(self.trigger.cycle_ms / (period_s * 1e3))))
        self.commands_sent = 0
        self._cmd_every = [max(1, int(round(f.cycle_ms / (period_s * 1e3)))) for f in contract.commands]
        self.send_failed = 0
        # the ECU's own frames (status, diagnosis: the contract's ecu_own) and the unmapped
        # signals of its command frames that carry this stand-in's state (``status``, the
        # contract's ``controller:`` section): phase, active DTC, mode
        self._own_tx, self._cmd_status = status_plan(contract, status or {}, period_s, source)
        self.status_sent = 0
        self.other_frames = 0
        self.rejected: dict[str, int] = {}   # sensor frames refused by their endpoint, by why
        self.record: list[tuple] = []
        self.safe_cycles = 0
        # --join-after-watchdog: stay silent until the bench goes from running to its safe
        # state (another ECU stopped), then take over; found from the raw state bits
        self.join_after_watchdog = False
        self.joined_at_k = None
        st = [(f.frame_id, s) for f in contract.sensors for s in f.signals if s.kind == "state"]
        self._state_sig = st[0] if st else None
        self._seen_running = False
        self.stop_requested = False
        # input fault detection: a channel reading NaN (its own detection) this many cycles
        # in a row stops the machine (all commands 0) and latches
        self.fault_detection = True
        self.fault_debounce_cycles = 5
        self.fault = None
        # the bench's side channel (hil.runtime.ecu_link), with --ecu-link
        self.link: EcuEnd | None = None
        self._link_pending: list[dict] = []
        self.link_applied: list[dict] = []
        self._bad: dict[str, int] = {}
        self._codes: dict[str, str | None] = {}
        # diagnostics (enable_diagnostics): the UDS server, its DTC memory, and per channel
        # the last reading's detection code and input volts, per sensor frame the last tick
        # it came in (stale)
        self.uds: UdsServer | None = None
        self.dtcs: DtcMemory | None = None
        self.last_cmd: dict[str, float] = {}
        self._code_now: dict[str, str | None] = {}
        self._volts: dict[str, float] = {}
        self._seen_k: dict[int, int] = {}
        self._diag_frames: list[tuple[int, tuple[str, ...], int]] = []
        self._dec = {}
        for f in contract.sensors:
            conv = []
            for s in f.signals:
                if s.kind == "channel":
                    ch = self.channels[s.ref]
                    form = s.channel_form          # counts, volts, or the value in SI
                    cnt = form == "counts"
                    conv.append((s.name, s.ref, ch.from_counts if cnt else
                                 ch.from_volts if form == "volts" else None, cnt))
                elif s.kind == "output":
                    conv.append((s.name, s.ref, None, False))
                elif s.kind == "state":
                    conv.append((s.name, "_state", None, False))
            self._dec[f.frame_id] = conv

    def _on_sensor(self, f, dec: dict) -> bool:
        """Take one accepted sensor frame's values (``dec``: signal name -> value); True
        when it ended a bench cycle (a new tick)."""
        for sname, ref, fn, counts in self._dec[f.frame_id]:
            v = dec.get(sname)
            if v is None:               # not on this page of a multiplexed frame
                continue
            if ref == "_state":
                self.bench_state = int(v)
                continue
            self.raw[ref] = v
            if fn is None:
                self.meas[ref] = float(v)
            else:
                x = float(fn(int(round(v)))) if counts else float(fn(float(v)))
                self.meas[ref] = x
                if x != x:                      # the channel's detection flagged it
                    self._bad[ref] = self._bad.get(ref, 0) + 1
                    self._codes[ref] = getattr(self.channels[ref], "last_code", None)
                elif ref in self._bad:
                    del self._bad[ref]
                if self.dtcs is not None:
                    ch = self.channels[ref]
                    self._code_now[ref] = self._codes[ref] if x != x else None
                    self._volts[ref] = (ch.adc_min + int(round(v)) * ch.volts_per_count
                                        if counts else float(v))
        if self.dtcs is not None and self.k is not None:
            self._seen_k[f.frame_id] = self.k
        if f is not self.trigger:
            return False
        tick = int(dec[self._tick_name])
        if self.tick_last is None:
            self.k = self.k0 = tick
            self.joined_at_k = tick
        else:
            d = (tick - self.tick_last) % self.tick_mod
            if d == 0:
                return False            # a duplicate
            self.gaps += max(0, d // self._tick_every - 1)   # tick frames missed
            for kk in range(self.k + 1, self.k + d + 1):
                self.expected += sum(1 for e in self._every if kk % e == 0)
            self.k += d
        self.tick_last = tick
        if self.dtcs is not None:
            self._seen_k[f.frame_id] = self.k
        return True

    # ---- diagnostics ------------------------------------------------------------------
    def enable_diagnostics(self, description, section) -> None:
        """Serve UDS (hil.ecu.uds_server) with the description's DIDs and a DTC memory
        (hil.ecu.dtc_memory) of its DTCs, on the controller's bus."""
        ours = {f.frame_id for f in self.contract.sensors} | {f.frame_id for f in self.cmd_frames}
        for key in ("request_id", "response_id", "functional_id"):
            if getattr(section, key) in ours:
                raise HilError(f"{description.path}: diagnostics.{key}: "
                               f"0x{getattr(section, key):X} is a frame of the contract")
        self.dtcs = DtcMemory(description, self.period_s)
        self.uds = UdsServer(description, section, self.dtcs, self._send_diag, self.diag_value,
                             reset_refused=self._reset_refused)
        watched = set(self.dtcs.channels)
        for f, every in zip(self.contract.sensors, self._every):
            chans = tuple(s.ref for s in f.signals if s.kind == "channel" and s.ref in watched)
            if chans:
                self._diag_frames.append((f.frame_id, chans, every))

    def _send_diag(self, can_id: int, data: bytes) -> None:
        if not self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False)):
            self.send_failed += 1

    def diag_value(self, source: str):
        """The value of a DID's source (hil.contract.diagnostics) now."""
        if source == "software_version":
            return self.uds.desc.software_version
        if source == "session":
            return self.uds.session
        if source == "state":
            return str(getattr(self.cycle, "phase", ""))
        if source == "fault":
            return "none" if self.fault is None else f"{self.fault['channel']}_{self.fault['code']}"
        head, _, name = source.partition(".")
        if head == "target":
            attr = getattr(self.cycle, "TARGETS", {}).get(name)
            return float(getattr(self.cycle, attr)) if attr else math.nan
        if head == "channel":
            return self.meas.get(name, math.nan)
        return self.raw.get(name, math.nan)

    def _reset_refused(self) -> str | None:
        """An ECUReset while the machine moves (a command not 0) is refused (0x22)."""
        moving = [n for n, v in self.last_cmd.items() if abs(v) > 0.0]
        return f"commands {', '.join(moving)} not 0" if moving else None

    def _diagnose(self) -> None:
        """This tick's test results into the DTC memory."""
        k, n = self.k, self.dtcs.description.stale_cycles
        if self.dtcs.settled and not any(self._code_now.values()) and all(
                k - self._seen_k[fid] <= n * every for fid, _, every in self._diag_frames):
            return          # every test passes again: this tick changes nothing
        results = {}
        for fid, chans, every in self._diag_frames:
            stale = k - self._seen_k.setdefault(fid, k) > n * every
            for ref in chans:
                for fault, failed in channel_results(self.channels.get(ref), self._volts.get(ref),
                                                     self._code_now.get(ref), stale).items():
                    results[(ref, fault)] = failed
        self.dtcs.evaluate(k, results, self.uds.snapshot)

    def _status_value(self, kind: str, names: dict, sig) -> float:
        """The value (the DBC's scaling) of one status signal: ``phase`` the cycle's phase,
        ``dtc`` the latched input fault (``<channel>_<code>``, 0 without one), ``mode``
        ``Auto`` or, with a latched fault, ``Error``, each by the signal's value table; a
        name the table does not have sends the signal's largest raw value."""
        if kind == "dtc" and self.fault is None:
            raw = 0
        else:
            name = (str(getattr(self.cycle, "phase", "")) if kind == "phase" else
                    f"{self.fault['channel']}_{self.fault['code']}" if kind == "dtc" else
                    "Error" if self.fault is not None else "Auto")
            raw = names.get(name)
            if raw is None:
                raw = (1 << sig.length) - 1 if not sig.is_signed else (1 << (sig.length - 1)) - 1
        return raw * sig.scale + sig.offset

    def _send(self, cmd: dict) -> None:
        """Send the ECU's own frames due at this tick, then the command frames due (each at
        its own cycle time): in lockstep the bench has the others once the command came."""
        tick = self.tick_last or 0
        for msg, every, fixed, sigs, fid, ext, fd in self._own_tx:
            if tick % every:
                continue
            vals = dict(fixed)
            for name, kind, names, sig in sigs:
                vals[name] = self._status_value(kind, names, sig)
            try:
                data = msg.encode(vals, scaling=True, strict=False)
            except Exception:               # a value the frame cannot hold: not sent
                self.send_failed += 1
                continue
            if self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=ext,
                                         is_fd=fd, bitrate_switch=fd)):
                self.status_sent += 1
            else:
                self.send_failed += 1
        for ep, inputs, every in zip(self.tx, self._inputs, self._cmd_every):
            if tick % every:
                continue
            values = {name: cmd.get(ref, 0.0) for name, ref in inputs}
            for name, kind, names, sig in self._cmd_status.get(ep.frame_id, ()):
                values[name] = self._status_value(kind, names, sig)
            payload = ep.send(values)
            msg = can.Message(arbitration_id=ep.frame_id, data=payload, is_extended_id=ep.extended,
                              is_fd=ep.is_fd, bitrate_switch=ep.is_fd)
            if self.bus.send(msg):
                self.commands_sent += 1
            else:
                self.send_failed += 1

    def _link_hello(self) -> None:
        self.link.hello({"cycle": self.cycle.name, "targets": cycle_targets(self.cycle)})

    def _link_service(self) -> None:
        """At a new tick, before its command: apply the bench's target changes meant for
        this tick or an earlier one (``for_k``), and report each back."""
        link = self.link
        self._link_pending += link.poll()
        if not self._link_pending:
            return
        k = self.k
        keep = []
        for msg in self._link_pending:
            for_k = msg.get("k")
            # a controller whose tick count differs from the bench's by more than a tick
            # wrap (it joined late) applies at once
            if isinstance(for_k, int) and k < for_k <= k + self.tick_mod:
                keep.append(msg)
                continue
            self._link_apply(msg, k, for_k)
        self._link_pending = keep

    def _link_apply(self, msg: dict, k: int, for_k) -> None:
        t = round((k - self.k0) * self.period_s, 6)
        name, value = msg.get("name"), msg.get("value")
        targets = cycle_targets(self.cycle)
        if msg.get("op") != "set" or name not in targets:
            self.link.send({"op": "refused", "name": name, "value": value, "k": k, "t": t,
                            "error": f"{name!r}: not a target of the cycle {self.cycle.name} "
                                     f"(targets: {', '.join(targets)})"})
            return
        why = check_target(targets[name], value)
        if why:
            self.link.send({"op": "refused", "name": name, "value": value, "k": k, "t": t,
                            "error": f"{name}: {why}"})
            return
        attr = self.cycle.TARGETS[name]
        old = float(getattr(self.cycle, attr))
        setattr(self.cycle, attr, float(value))
        rec = {"name": name, "value": float(value), "old": old, "k": k, "for_k": for_k, "t": t,
               "phase": getattr(self.cycle, "phase", None)}
        self.link_applied.append(rec)
        self.link.send({"op": "applied", **rec})

    def _filter(self, frame_id) -> None:
        """Receive only ``frame_id`` (None: everything); in the kernel on socketcan."""
        if self.bus.bus is None:
            return
        try:
            self.bus.bus.set_filters(None if frame_id is None else
                                     [{"can_id": frame_id, "can_mask": 0x1FFFFFFF,
                                       "extended": self.sensors[frame_id].extended}])
        except Exception:
            pass

    def run(self, duration_s=None, linger_s=0.5, wait_first_s=60.0, record_every=1) -> dict:
        pos = getattr(self.cycle, "position", None)
        if self.join_after_watchdog and self._state_sig is not None:
            self._filter(self._state_sig[0])    # while waiting, only the frame with the state
        t_done = None
        wall0 = time.monotonic()
        last_rx = time.monotonic()
        cpu0 = time.process_time()
        link = self.link
        uds = self.uds
        while not self.stop_requested:
            if link is not None and not link.connected:
                self._link_hello()          # until the bench's socket is there
            self.bus.poll()
            busy = uds is not None and uds.busy
            if busy:
                uds.service()               # consecutive frames, STmin, a pending answer
            msg = self.bus.recv(0.0005 if busy else 0.2)
            now = time.monotonic()
            if uds is not None and msg is not None and not msg.is_extended_id \
                    and msg.arbitration_id in uds.ids:
                uds.on_frame(msg.arbitration_id, msg.data)
                uds.service()
                continue
            if msg is None:
                if self.k is None and now - wall0 > wait_first_s:
                    raise HilError(f"bus {self.bus.cfg.describe()}: no sensor frame from the bench "
                                   f"within {wait_first_s:g} s")
                if self.k is not None and now - last_rx > wait_first_s:
                    break
                continue
            f = self.sensors.get(msg.arbitration_id)
            if f is None or msg.is_error_frame:
                self.other_frames += 1
                continue
            ep = self.rx[f.frame_id]
            why = ep.receive(msg.data, msg.is_extended_id, msg.is_fd)
            if why is not None:          # wrong id type, FD-ness or DLC: counted, not used
                self.rejected[why] = self.rejected.get(why, 0) + 1
                continue
            if self.join_after_watchdog:
                if self._state_sig is None or msg.arbitration_id != self._state_sig[0]:
                    continue
                state = int(ep.values[self._state_sig[1].name])
                if state == 0:
                    self._seen_running = True
                elif self._seen_running:
                    self.join_after_watchdog = False      # the bench is safe: take over
                    self._filter(None)
                last_rx = now
                wall0 = now
                continue
            last_rx = now
            self.sensor_frames += 1
            if self.k is not None:
                self.counted += 1
            if not self._on_sensor(f, ep.values):
                continue
            t = (self.k - self.k0) * self.period_s
            if link is not None:
                self._link_service()
            if self.bench_state == 1:
                self.safe_cycles += 1
            if self.fault is None and self.fault_detection and self._bad:
                ch, n = max(self._bad.items(), key=lambda kv: kv[1])
                if n >= self.fault_debounce_cycles:
                    self.fault = {"channel": ch, "code": self._codes.get(ch), "t": round(t, 6),
                                  "k": self.k, "phase": getattr(self.cycle, "phase", None)}
                    print(f"controller: input fault on {ch} ({self.fault['code']}) at t={t:.3f} s "
                          f"in phase {self.fault['phase']}: machine stopped", file=sys.stderr,
                          flush=True)
                    if link is not None:        # the bench books it (event ecu_fault)
                        link.send({"op": "fault", **self.fault})
            if self.dtcs is not None:
                self._diagnose()
            if self.fault is not None:
                # stopped: every command 0 (speed 0, valves closed); the cycle stays stopped
                cmd = {ref: 0.0 for ref in self._cmd_names()}
                self.cycle.phase = "fault"
            else:
                cmd = self.cycle.step(t, self.meas)
            self.last_cmd = cmd
            self._send(cmd)
            if record_every and (self.k % record_every == 0):
                self.record.append((self.k, self.bench_state, self.meas.get(pos),
                                    *[cmd.get(n, 0.0) for n in sorted(cmd)]))
            if self.cycle.done and t_done is None:
                t_done = t
            if t_done is not None and t - t_done >= linger_s:
                break
            if duration_s is not None and t >= duration_s:
                break
        # what it cost: this process's CPU per bench tick answered (a real ECU's task has
        # its own core; this one shares the machine: docs/ecu_tests.md, real time)
        self.cpu_s = time.process_time() - cpu0
        return self.summary()

    def summary(self) -> dict:
        return {"profile": self.contract.name, "sensor_frames": self.sensor_frames,
                "sensor_frames_counted": self.counted, "sensor_frames_expected": self.expected,
                "commands_sent": self.commands_sent, "send_failed": self.send_failed,
                "status_sent": self.status_sent,
                "tick_gaps": self.gaps, "first_k": self.k0, "last_k": self.k,
                "cpu_s": round(getattr(self, "cpu_s", 0.0), 3),
                "cpu_per_tick_us": (round(getattr(self, "cpu_s", 0.0) / (self.k - self.k0 + 1) * 1e6, 1)
                                    if self.k is not None else None),
                "other_frames": self.other_frames, "rejected": dict(self.rejected),
                "clamped": {n: c for ep in self.rx.values() for n, c in ep.clamped.items()},
                "safe_cycles_seen": self.safe_cycles,
                "kernel_drops": self.bus.drops(), "bus": self.bus.report,
                "done": bool(self.cycle.done), "fault": self.fault,
                "link": None if self.link is None else {
                    "path": self.link.path, "connected": self.link.connected,
                    "applied": self.link_applied},
                "fault_detection": self.fault_detection, **self.cycle.report(),
                "uds": None if self.uds is None else self.uds.report(),
                "position_channel": (self.channels[self.cycle.position].describe()
                                     if getattr(self.cycle, "position", None) in self.channels
                                     and hasattr(self.channels[self.cycle.position], "describe")
                                     else None),
                "record": {"columns": ["k", "bench_state", "position"]
                           + sorted(self._cmd_names()), "rows": self.record}}

    def _cmd_names(self):
        return [s.ref for f in self.cmd_frames for s in f.by_kind("input")]


def status_plan(contract: Contract, status: dict, period_s: float, source: str):
    """What the stand-in sends besides its commands: ``(own, cmd)``. ``own``: each of the
    ECU's own frames that ``status`` names (it needs a cycle time and no multiplexing), as
    ``(message, every, initial values, status signals, id, extended, fd)``; ``cmd``: per command frame id, the status
    signals among its unmapped ones. A status signal is ``(name, kind, choice name -> raw,
    cantools signal)``; ``status`` maps ``FRAME.SIGNAL`` to its kind (phase, dtc, mode)."""
    by_name = {e.name: e for e in contract.ecu_frames or ()}
    sigs_of: dict[str, list] = {}
    for key, kind in status.items():
        fname, sname = key.split(".", 1)
        where = f"{source}: contract.controller.{key}"
        ef = by_name.get(fname)
        if ef is None:
            raise HilError(f"{where}: {fname} is not a frame the ECU sends (it sends "
                           f"{', '.join(by_name) or 'none'})")
        sig = next((x for x in ef.message.signals if x.name == sname), None)
        if sig is None:
            raise HilError(f"{where}: no signal {sname} in {fname}")
        if ef.command is not None and any(d.name == sname and d.kind != "const"
                                          for d in ef.command.signals):
            raise HilError(f"{where}: {sname} is mapped (the bench reads it as a command)")
        if not sig.choices:
            raise HilError(f"{where}: {sname} has no value table (VAL_); the stand-in writes "
                           f"its {kind} by the table's names")
        names = {str(v): int(k) for k, v in sig.choices.items()}
        sigs_of.setdefault(fname, []).append((sname, kind, names, sig))
    own = []
    for ef in contract.ecu_own:
        if ef.name not in sigs_of:
            continue                    # a frame of the ECU's the stand-in has no part in
        if not ef.cycle_ms or ef.message.is_multiplexed():
            raise HilError(f"{source}: contract.controller.{ef.name}.{sigs_of[ef.name][0][0]}: "
                           f"the stand-in sends {ef.name} at its cycle time, and "
                           f"{'it has none (GenMsgCycleTime)' if not ef.cycle_ms else 'it is multiplexed'}")
        fixed = {}
        for sig in ef.message.signals:
            raw = sig.raw_initial if sig.raw_initial is not None else 0
            fixed[sig.name] = raw * sig.scale + sig.offset
        every = max(1, int(round(ef.cycle_ms / (period_s * 1e3))))
        own.append((ef.message, every, fixed, tuple(sigs_of.get(ef.name, ())), ef.frame_id,
                    ef.extended, ef.is_fd))
    cmd = {ef.frame_id: tuple(sigs_of[ef.name]) for ef in contract.ecu_frames or ()
           if ef.command is not None and ef.name in sigs_of}
    return own, cmd


def off_the_bridge_cpu() -> dict:
    """Keep this process off the CPU a real-time bridge on this machine pins its loop to
    (hil.runtime.loop.realtime_setup: the last CPU of the affinity set). There the bridge
    runs SCHED_FIFO above this controller: after a stall it catches up cycle after cycle
    without sleeping, and a controller on its CPU answers none of those ticks, so the
    bench's watchdog fires although the controller lost nothing; and the two together on
    one CPU reach the kernel's RT throttling (95 % of each second), which stops both for
    50 ms. Measured: docs/ecu_tests.md, real time."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) < 2:
            return {"applied": False, "why": "one CPU"}
        rest = set(cpus[:-1])
        os.sched_setaffinity(0, rest)
        return {"applied": True, "cpus": sorted(rest), "avoid": cpus[-1]}
    except (AttributeError, OSError) as e:
        return {"applied": False, "why": getattr(e, "strerror", None) or str(e)}


def cmd_controller(args) -> int:
    # the profile with its rig's numba-free spec: the ECU side compiles no plant step
    prof = load_profile(args.profile)
    bridge_sec = prof.bridge
    channels = profile_channels(prof)
    contract = contract_for(prof, channels=channels, warn=None)
    period_s = RunSpec.from_profile(prof).period_ns * 1e-9     # the bench's cycle
    # the cycle steps once per tick frame, at that frame's cycle time
    ticks = [f.cycle_ms * 1e-3 for f in contract.sensors if f.by_kind("tick")]
    step_s = max(ticks[0] if ticks else 0.0, period_s)
    cycle = make_cycle(prof, args.cycle, target=getattr(args, "target_height", None),
                       hold=getattr(args, "hold", None), period=step_s)
    if getattr(args, "play", None):
        # a recorded session's commands as this ECU's, from --play-at on (loaded before
        # the bus opens: the loop never waits for a file)
        cycle = PlaybackCycle(cycle, load_session(args.play, prof), at=args.play_at,
                              from_s=args.play_from, to_s=args.play_to,
                              inputs=prof.model.inputs, period=step_s)
    bcfg = with_fd(bus_config(bridge_sec, args.bus, args.channel, getattr(args, "bus_opt", None),
                              str(prof.path)), contract.has_fd)
    bus = ManagedBus(bcfg)
    # from here on every exit, a HilError included, closes the bus (an open python-can bus
    # left to the garbage collector says it "was not properly shut down")
    ctl = None
    try:
        bus.open()
        ctl = Controller(contract, channels, cycle, bus, period_s,
                         status=prof.contract.controller if prof.contract is not None else None,
                         source=str(prof.path))
        ctl.join_after_watchdog = bool(getattr(args, "join_after_watchdog", False))
        desc = description_of(prof, channels=tuple(channels or ()), targets=tuple(_SCHEMA))
        if desc is not None and UdsServer is None:
            print(f"controller: {prof.path}: diagnostics: no UDS server, {DIAG_MISSING} is "
                  f"not installed (pip install 'hil-bench-bridge[diag]')", file=sys.stderr,
                  flush=True)
        elif desc is not None:
            ctl.enable_diagnostics(desc, prof.diagnostics)
        ctl.fault_detection = not getattr(args, "no_fault_detection", False)
        if getattr(args, "ecu_link", None):
            ctl.link = EcuEnd(args.ecu_link)
            ctl._link_hello()
        ctl.fault_debounce_cycles = max(1, int(round(
            _si(prof.controller, "fault_debounce", 5e-3, str(prof.path)) / (period_s))))

        def stop(*_):
            ctl.stop_requested = True
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, stop)
        rt = ({"sched_fifo": {"applied": False, "why": "--no-rt"}} if getattr(args, "no_rt", False)
              else {"sched_fifo": realtime_setup(priority=40, cpu=None, mlock=False)["sched_fifo"],
                    "affinity": off_the_bridge_cpu()})
        print(f"hil controller: {prof.name} cycle {cycle.name} on {bcfg.describe()}; SCHED_FIFO "
              f"{'applied' if rt['sched_fifo']['applied'] else 'not applied'}", file=sys.stderr, flush=True)
        s = ctl.run(duration_s=args.duration, linger_s=getattr(args, "linger", 0.5),
                    wait_first_s=getattr(args, "wait", 60.0))
    finally:
        bus.close()
        if ctl is not None and ctl.link is not None:
            ctl.link.close()
    print(f"controller: {s['sensor_frames']} sensor frames, {s['commands_sent']} commands, "
          f"{s['tick_gaps']} missed ticks, kernel drops {s['kernel_drops']}, "
          f"rejected {s['rejected']}, done {s['done']}; "
          f"reached {s['reached']}", file=sys.stderr)
    s["realtime"] = rt
    if getattr(args, "record", None):
        Path(args.record).parent.mkdir(parents=True, exist_ok=True)
        Path(args.record).write_text(json.dumps(s))
    return 0 if s["done"] or s["fault"] or args.duration is not None else 1
