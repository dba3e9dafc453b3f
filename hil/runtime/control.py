"""Control of a running bridge: one request queue, served by the loop at a cycle boundary.

This is the one way to change a running bench: ``hil ctl`` on the command line, the pytest
plugin (hil.testing) and a live view all send the same requests, by the Unix socket of
``hil run --control PATH`` or, in the same process, by :meth:`Control.submit`.

**The cycle-boundary rule.** The bridge calls :meth:`Control.service` at the start of each
cycle k, before it takes the cycle's frames. A request applied there acts on cycle k: a
fault changes the sensor frames of cycle k, a force the inputs that cycle k applies to the
plant, a parameter the steps of cycle k. At most :data:`MAX_PER_CYCLE` requests are applied
per cycle (the rest wait for the next one), so a flood of requests cannot stretch a cycle;
an empty queue costs the cycle one check. A request never blocks the loop: the caller waits
for its acknowledgement, the loop does not wait for anyone. Each change is booked as an
event ``control`` (in the MCAP ``/events`` topic and ``--events-file``) whose ``k`` is the
cycle it applies to.

**Requests** are JSON objects; ``op`` names the operation, ``id`` (optional) is echoed in the
acknowledgement:

==========  ===========================  ====================================================
op          arguments                    what it does
==========  ===========================  ====================================================
fault       channel, kind, [value]       insert a transducer fault (drivers.FAULT_KINDS);
                                         value an SI number or a text with a unit ("5bar")
clear       channel, [kind]              remove that fault (no kind: every fault) of a channel
set         name, value                  a plant parameter listed in the profile's
                                         ``bridge.tunable``; value SI or text with a unit.
                                         Before the first cycle it also re-initialises the
                                         plant state (a pre-charge, an initial position).
                                         ``ecu.NAME``: a target of the reference
                                         controller (``--ecu-link``, hil.runtime.ecu_link),
                                         sent to it for this cycle's tick
force       input, value                 hold a plant input at value (SI), over the ECU's
                                         command and over the safe state
release     [input]                      end that force (no input: every force)
pause_link  seconds                      send no sensor frames for that many simulated
                                         seconds (the ECU's own timeout); 0 ends a pause
net_fault   frame, kind, [value],        a network fault on one of the bench's frames
            [count | seconds], [seed]    (hil.runtime.netfaults: drop, delay, jitter, cycle,
                                         crc, counter_freeze, counter_jump, stale, dlc,
                                         id_type, fd, burst; bus_off without a frame)
net_clear   [frame], [kind]              end those network faults (none given: every one)
restbus     node, on                     switch one of the other nodes of the restbus
                                         (hil.runtime.restbus) off (false) or on (true)
stimulus    target, kind, [arguments]    a waveform (ramp, sine, steps, table) on u.IN,
                                         param.NAME or restbus.FRAME.SIGNAL
                                         (hil.runtime.stimuli)
stimulus_stop [target]                   end it (no target: every stimulus)
read        [names]                      the current values (see below)
history     [names], [since]             every cycle's values from cycle ``since`` on, as
                                         lists (``--control-history`` seconds are kept)
advance     cycles | seconds | until_k   acknowledged once the bridge has run that far; in
                                         lockstep with ``--hold`` the bridge then waits there
                                         (in real time ``--hold`` waits for the first one)
stop                                     end the run after this cycle
==========  ===========================  ====================================================

``read`` also gives ``commands``, each command frame as the bridge heard it (received,
valid, rejected by reason with the likely causes, the cycles of its first and latest valid
frame, its watchdog time: hil.runtime.bridge.Bridge.commands_report), and ``ecu`` with an ECU link (hil.runtime.ecu_link): whether the reference
controller has connected, its cycle, its targets (SI) and the input faults it reported.

Names (read, history): a plant output (``p_cyl``, ``x_fork``, ``E_el``: the true value),
``sensor.CH`` (what the channel sends: counts or volts, faults included; a channel the
contract carries in several forms: its counts, else its volts, else its value, and each form
as ``sensor.CH.counts``, ``sensor.CH.volts``, ``sensor.CH.value``), ``u.IN`` (the input
applied to the plant), ``cmd.IN`` (the ECU's latest valid command), ``state`` (0 running, 1
safe), ``k`` and ``t``; ``ecu.FRAME.SIGNAL``, every signal of every frame the ECU sends that
the DBC describes, in the DBC's units (a choice as its number), as the last accepted frame
had it, the frames the mapping does not bind and the unmapped signals of command frames
too (hil.runtime.ecu_frames; NaN before the first frame; in ``history`` the value of the
latest frame taken at or before each cycle). ``read`` with ``timing: true`` adds each ECU
frame's timing under ``ecu.frames`` (cycle against GenMsgCycleTime, jitter, missed, bursts).

**Acknowledgement** (one JSON object per request)::

    {"id": ID, "ok": true,  "op": OP, "k": K, "t": T, ...result}
    {"id": ID, "ok": false, "op": OP, "k": K, "error": "one line"}

``k`` is the cycle the request was applied at (its first cycle), ``t = k * period`` in
simulated seconds. A request the bridge could not take (the run ended) gets ``ok: false``
and ``k: null``.

The socket server (:class:`ControlServer`) speaks JSON lines: one request per line, one
acknowledgement line per request, in order; several clients may be connected at once.
"""

from __future__ import annotations

import collections
import json
import math
import os
import re
import socket
import socketserver
import stat
import threading
from pathlib import Path

import numpy as np

from hil.config import units
from hil.config.channels import parse_fault
from hil.errors import HilError

MAX_PER_CYCLE = 16          # requests applied per cycle at most; the rest wait a cycle
OPS = ("fault", "clear", "set", "force", "release", "pause_link", "net_fault", "net_clear",
       "restbus", "stimulus", "stimulus_stop", "read", "history", "advance", "stop")
DEFAULT_HISTORY_S = 120.0   # simulated seconds of per-cycle values kept for ``history``
ECU_PREFIX = "ecu."         # ``set ecu.NAME``: a target of the reference controller
# the longest pause_link of a run without a duration (with one: the run's duration)
MAX_PAUSE_S = 3600.0


class ControlSocketError(HilError):
    """A control socket that cannot be served or reached: ``path``, and ``problem`` (one
    line). Its message is ``control socket PATH: PROBLEM``; the command line words it with
    its own flag (``--control``, ``--socket``)."""

    def __init__(self, path, problem: str):
        self.path, self.problem = str(path), problem
        super().__init__(f"control socket {path}: {problem}")


class Request:
    """One request on its way: the loop fills :attr:`ack` and sets the event."""

    __slots__ = ("msg", "ack", "_done")

    def __init__(self, msg: dict):
        self.msg = msg
        self.ack: dict | None = None
        self._done = threading.Event()

    def finish(self, ack: dict) -> None:
        if "id" in self.msg:
            ack = {"id": self.msg["id"], **ack}
        self.ack = ack
        self._done.set()

    def wait(self, timeout: float | None = None) -> dict:
        """The acknowledgement; ``{"ok": false, "error": "timeout"}`` after ``timeout``."""
        if not self._done.wait(timeout):
            return {**({"id": self.msg["id"]} if "id" in self.msg else {}), "ok": False,
                    "op": self.msg.get("op"), "k": None,
                    "error": f"no acknowledgement within {timeout:g} s"}
        return self.ack


class Control:
    """The request queue of one bridge and the per-cycle record for ``history``.

    ``port`` is the bridge's (hil.runtime.bridge.BridgePort): every request acts through
    it and nothing else. ``history_s``: simulated seconds of values kept (0: no history).
    ``hold`` (lockstep): the bridge starts held before cycle 0 and runs only as far as
    ``advance`` requests say. ``hold_start`` (real time): the loop starts at the first
    ``advance``, so that a test's time 0 is when it begins, then runs on its own clock.
    ``run_s``: the run's duration in simulated seconds (None: until stopped), the bound of
    a ``pause_link``. ``link``: the reference controller's side channel
    (hil.runtime.ecu_link.BenchLink) for ``set ecu.NAME`` and ``read``'s ``ecu``, or None.

    The bridge serves it at each cycle boundary: :attr:`pending`, then :meth:`service`;
    :meth:`record` after each cycle's step."""

    def __init__(self, port, history_s: float = DEFAULT_HISTORY_S, hold: bool = False,
                 hold_start: bool = False, run_s: float | None = None, link=None):
        self.queue: collections.deque[Request] = collections.deque()
        self.history_s = float(history_s)
        self.hold = bool(hold)
        self.hold_k: int | None = 0 if (hold or hold_start) else None  # wait before this cycle
        self.closed = False
        self._wake = threading.Condition()
        self._waiting: list[tuple[int, Request]] = []   # advance requests not reached yet
        self.port = port
        self.link = link
        self.run_s = run_s
        self.outputs = {n: i for i, n in enumerate(port.outputs)}
        self.inputs = {n: i for i, n in enumerate(port.inputs)}
        self.sensor_slots = dict(port.sensor_slots)
        n_out, n_in, n_ch = len(port.outputs), len(port.inputs), port.n_sensor_values
        # columns: outputs | u | cmd | sensor | state
        self._c_u = n_out
        self._c_cmd = n_out + n_in
        self._c_sens = n_out + 2 * n_in
        self._c_state = n_out + 2 * n_in + n_ch
        cap = int(round(self.history_s / port.period_s)) if self.history_s > 0 else 0
        self.hist = np.zeros((cap, self._c_state + 1)) if cap > 0 else None
        self.hist_n = 0                  # cycles recorded (cycle k is row k % cap)

    # ---- the caller's side (any thread) ----------------------------------------------
    def submit(self, msg: dict) -> Request:
        """Queue ``msg`` for the next cycle boundary; wait on the returned Request."""
        req = Request(dict(msg))
        if self.closed:
            req.finish({"ok": False, "op": msg.get("op"), "k": None,
                        "error": "the run has ended"})
            return req
        with self._wake:
            self.queue.append(req)
            self._wake.notify_all()
        return req

    def request(self, msg: dict, timeout: float | None = 30.0) -> dict:
        """Submit ``msg`` and wait (``timeout`` wall seconds) for its acknowledgement."""
        return self.submit(msg).wait(timeout)

    def call(self, op: str, timeout: float | None = 30.0, **args) -> dict:
        """One request ``op`` with ``args``; its acknowledgement, a refusal raised as a
        HilError (as :meth:`ControlClient.call` does over the socket)."""
        ack = self.request({"op": op, **args}, timeout)
        if not ack.get("ok"):
            raise HilError(f"{op}: {ack.get('error')}")
        return ack

    # ---- the bridge's side (the loop thread) -----------------------------------------
    @property
    def pending(self) -> bool:
        """Requests queued or ``advance`` requests waiting: :meth:`service` has work."""
        return bool(self.queue or self._waiting)

    def record(self, k: int, y, u, cmd_u, sensor_vals, state: int) -> None:
        """Book cycle k's values (after its step); called by the bridge every cycle."""
        h = self.hist
        if h is None:
            return
        row = h[k % len(h)]
        row[:self._c_u] = y
        row[self._c_u:self._c_cmd] = u
        row[self._c_cmd:self._c_sens] = cmd_u
        row[self._c_sens:self._c_state] = sensor_vals
        row[self._c_state] = state
        self.hist_n = k + 1

    def service(self, k: int) -> None:
        """Apply up to MAX_PER_CYCLE queued requests at the boundary before cycle k, and
        acknowledge the ``advance`` requests that cycle k reaches."""
        q = self.queue
        n = 0
        while q and n < MAX_PER_CYCLE:
            req = q.popleft()
            n += 1
            self._apply(req, k)
        if self._waiting:
            done = [(kk, r) for kk, r in self._waiting if kk <= k]
            if done:
                self._waiting = [(kk, r) for kk, r in self._waiting if kk > k]
                for kk, r in done:
                    r.finish(self._ok("advance", k, reached_k=k))

    def wait_held(self, k: int) -> bool:
        """Lockstep ``--hold``: before cycle k, serve requests until an ``advance`` moves
        the hold past k or a stop comes; True to run cycle k, False to stop."""
        port = self.port
        while self.hold_k is not None and k >= self.hold_k and not port.stopping:
            with self._wake:
                if not self.queue:
                    self._wake.wait(0.5)
            self.service(k)
        return not port.stopping

    def close(self) -> None:
        """The run ended: refuse what is queued and what comes."""
        self.closed = True
        k = self.port.k
        while self.queue:
            self.queue.popleft().finish({"ok": False, "op": None, "k": k,
                                         "error": "the run has ended"})
        for _kk, r in self._waiting:
            r.finish({"ok": False, "op": "advance", "k": k,
                      "error": f"the run ended at cycle {k} before it got there"})
        self._waiting = []

    # ---- the operations ---------------------------------------------------------------
    def _ok(self, op: str, k: int, **res) -> dict:
        return {"ok": True, "op": op, "k": k, "t": round(k * self.port.period_s, 9), **res}

    def _apply(self, req: Request, k: int) -> None:
        msg = req.msg
        op = msg.get("op")
        self._req = req
        try:
            if op not in OPS:
                raise HilError(f"op {op!r}: unknown (ops: {', '.join(OPS)})")
            res = getattr(self, f"_op_{op}")(msg, k)
        except HilError as e:
            req.finish({"ok": False, "op": op, "k": k, "error": str(e)})
            return
        except (TypeError, ValueError, KeyError) as e:
            # a malformed argument ("cycles": "ten"): refused, the bench runs on
            req.finish({"ok": False, "op": op, "k": k,
                        "error": f"{op}: bad arguments ({type(e).__name__}: {e})"})
            return
        if res is None:               # advance: acknowledged when reached
            return
        req.finish(self._ok(op, k, **res))

    def _event(self, op: str, k: int, **fields) -> None:
        self.port.event("control", at_k=k, op=op, **fields)

    def _arg(self, msg: dict, key: str):
        if key not in msg or msg[key] is None:
            raise HilError(f"{msg.get('op')}: missing '{key}'")
        return msg[key]

    def _op_fault(self, msg, k):
        port = self.port
        ch, kind = str(self._arg(msg, "channel")), str(self._arg(msg, "kind"))
        val = msg.get("value")
        text = f"{ch}:{kind}" + ("" if val is None else f"={val}")
        name, kind, value, remove = parse_fault(text, port.channels, where="fault")
        try:
            ev = port.clear(name, kind) if remove else port.fault(name, kind, value)
        except ValueError as e:
            raise HilError(f"fault: {text}: {e}") from None
        self._event("fault", k, channel=name, fault=kind, value=value, removed=remove)
        return {"channel": name, "kind": kind, "value": value, "event": ev.get("event")}

    def _op_clear(self, msg, k):
        ch = str(self._arg(msg, "channel"))
        chans = self.port.channels
        if ch not in chans:
            raise HilError(f"clear: unknown channel '{ch}' (channels: {', '.join(chans)})")
        kind = msg.get("kind")
        try:
            self.port.clear(ch, None if kind is None else str(kind))
        except ValueError as e:
            raise HilError(f"clear: {ch}:{kind}: {e}") from None
        self._event("clear", k, channel=ch, fault=kind)
        return {"channel": ch, "kind": kind}

    def _op_set(self, msg, k):
        port = self.port
        name = str(self._arg(msg, "name"))
        if name.startswith(ECU_PREFIX):
            return self._set_ecu(name, msg, k)
        tun = port.tunable
        if name not in tun:
            raise HilError(f"set: {name}: not tunable (the profile's bridge.tunable: "
                           f"{', '.join(tun) or 'none'})")
        decl = port.params.get(name)
        value = si_value(self._arg(msg, "value"), decl.unit, f"set: {name}")
        check_bounds(f"set: {name}", value, decl.unit, decl.min, decl.max, decl.positive)
        reinit = k == 0                 # nothing has run yet: the initial state follows
        old = port.set_param(name, value, reinit=reinit)
        self._event("set", k, name=name, value=value, old=old, reinit=reinit)
        return {"name": name, "value": value, "old": old, "unit": decl.unit}

    def _set_ecu(self, name: str, msg: dict, k: int) -> dict:
        """``set ecu.NAME``: checked against the target the controller declared (unit,
        bounds), sent without waiting for the controller to apply before tick k; the
        controller's report of it is the event ``ecu_param``."""
        link = self.link
        if link is None:
            raise HilError(f"set: {name}: no ECU link (the run's ECU link path, and the "
                           f"reference controller's, the same)")
        target = name[len(ECU_PREFIX):]
        spec = link.targets.get(target)
        if spec is None:
            have = ", ".join(ECU_PREFIX + n for n in link.targets) or "none yet"
            raise HilError(f"set: {name}: not a target of the ECU (targets: {have})")
        value = si_value(self._arg(msg, "value"), spec["unit"], f"set: {name}")
        check_bounds(f"set: {name}", value, spec["unit"],
                     -math.inf if spec.get("lo") is None else spec["lo"],
                     math.inf if spec.get("hi") is None else spec["hi"], bool(spec.get("positive")))
        why = link.send({"op": "set", "name": target, "value": value, "k": k})
        if why:
            raise HilError(f"set: {name}: {why}")
        old = spec.get("value")
        self._event("set", k, name=name, value=value, old=old, ecu=True)
        return {"name": name, "value": value, "old": old, "unit": spec["unit"], "ecu": True}

    def _input(self, msg, op):
        name = str(self._arg(msg, "input"))
        if name not in self.inputs:
            raise HilError(f"{op}: unknown input '{name}' (inputs: {', '.join(self.inputs)})")
        return name

    def _op_force(self, msg, k):
        name = self._input(msg, "force")
        value = si_value(self._arg(msg, "value"), None, f"force: {name}")
        lo, hi = self.port.input_range.get(name, (-math.inf, math.inf))
        check_bounds(f"force: {name}", value, self.port.input_unit.get(name, "(SI)"), lo, hi)
        self.port.force(name, value)
        self._event("force", k, input=name, value=value)
        return {"input": name, "value": value}

    def _op_release(self, msg, k):
        name = None if msg.get("input") is None else self._input(msg, "release")
        names = self.port.release(name)
        self._event("release", k, inputs=names)
        return {"inputs": names}

    def _op_pause_link(self, msg, k):
        s = si_value(self._arg(msg, "seconds"), "s", "pause_link")
        run_s = self.run_s
        check_bounds("pause_link", s, "s", 0.0, MAX_PAUSE_S if run_s is None else run_s,
                     why=("the stated maximum for a run without a duration" if run_s is None
                          else "the run's duration"))
        n = int(round(s / self.port.period_s))
        self.port.pause(k + n)
        self._event("pause_link", k, seconds=s, until_k=k + n)
        return {"seconds": s, "until_k": k + n}

    def _op_net_fault(self, msg, k):
        ev = self.port.net_fault(
            k, str(self._arg(msg, "kind")), msg.get("frame"), value=msg.get("value"),
            count=msg.get("count"), seconds=msg.get("seconds"), seed=int(msg.get("seed") or 0),
            run_s=self.run_s)
        return {"fault": ev}

    def _op_net_clear(self, msg, k):
        return {"ended": self.port.net_clear(k, msg.get("frame"), msg.get("kind"))}

    def _op_restbus(self, msg, k):
        if not self.port.has_restbus:
            raise HilError("restbus: this run has no restbus (no other node's frames in its "
                           "contract, or the run's restbus switched off)")
        on = msg.get("on")
        if not isinstance(on, bool):
            raise HilError(f"restbus: on: {on!r} must be true or false")
        return self.port.restbus_switch(k, str(self._arg(msg, "node")), on)

    def _op_stimulus(self, msg, k):
        args = {a: v for a, v in msg.items() if a not in ("op", "id", "target", "kind", "timeout")}
        ev = self.port.stimulus(k, str(self._arg(msg, "target")), str(self._arg(msg, "kind")),
                                args)
        return {"stimulus": ev}

    def _op_stimulus_stop(self, msg, k):
        return {"ended": self.port.stimulus_stop(k, msg.get("target"))}

    def _op_read(self, msg, k):
        port = self.port
        snap = port.snapshot()
        names = msg.get("names")
        vals = self._current(snap)
        vals.update(port.ecu.current())
        if names:
            missing = [n for n in names if n not in vals]
            if missing:
                raise HilError(f"read: unknown name '{missing[0]}' (names: {', '.join(vals)})")
            vals = {n: vals[n] for n in names}
        faults = {n: sorted(f) for n, f in snap.faults.items()}
        link = self.link
        ecu = None if link is None else {"connected": link.connected, "cycle": link.cycle,
                                         "targets": {n: t.get("value") for n, t in link.targets.items()},
                                         "faults": list(link.faults)}
        if msg.get("timing"):           # each ECU frame's timing (hil.runtime.ecu_frames)
            ecu = {**(ecu or {}), "frames": port.ecu.timing()}
        return {"values": vals, "faults": faults, "forced": snap.forced, "ecu": ecu,
                "commands": port.commands_report(),
                "period_s": port.period_s, "held": self.hold_k is not None and k >= self.hold_k,
                "link_paused": snap.paused_until_k > k, "net_faults": snap.net_faults,
                "tunable": snap.tunable}

    def _current(self, snap) -> dict:
        """Every name with its value after the last cycle (cycle k-1), from a snapshot
        (hil.runtime.bridge.BridgeState)."""
        out = {"k": snap.k, "t": snap.k * snap.period_s, "state": snap.state}
        out.update(snap.outputs)
        out.update({f"u.{n}": v for n, v in snap.inputs.items()})
        out.update({f"cmd.{n}": v for n, v in snap.commands.items()})
        out.update(snap.sensors)
        return out

    def columns(self) -> dict[str, int]:
        cols = dict(self.outputs)
        cols.update({f"u.{n}": self._c_u + i for n, i in self.inputs.items()})
        cols.update({f"cmd.{n}": self._c_cmd + i for n, i in self.inputs.items()})
        cols.update({n: self._c_sens + i for n, i in self.sensor_slots.items()})
        cols["state"] = self._c_state
        return cols

    def _op_history(self, msg, k):
        h = self.hist
        if h is None:
            raise HilError("history: this run keeps none (--control-history 0)")
        cols = self.columns()
        names = msg.get("names") or list(cols)
        ecu = self.port.ecu
        for n in names:
            if n not in cols and n not in ("k", "t") and not (ecu is not None and ecu.knows(n)):
                more = ", ".join(ecu.names()) if ecu is not None else ""
                raise HilError(f"history: unknown name '{n}' (names: k, t, {', '.join(cols)}"
                               f"{', ' + more if more else ''})")
        cap = len(h)
        first = max(0, self.hist_n - cap)
        since = max(first, int(msg.get("since") or 0))
        ks = np.arange(since, self.hist_n)
        rows = h[ks % cap] if len(ks) else np.zeros((0, h.shape[1]))
        out = {}
        for n in names:
            if n == "k":
                out[n] = ks.tolist()
            elif n == "t":
                out[n] = (ks * self.port.period_s).tolist()
            elif n not in cols:         # ecu.FRAME.SIGNAL: the frame's value at each cycle
                out[n] = ecu.history(n, ks)
            else:
                out[n] = rows[:, cols[n]].tolist()
        return {"since": since, "first_kept": first, "columns": out}

    def _op_advance(self, msg, k):
        if msg.get("until_k") is not None:
            target = int(msg["until_k"])
        elif msg.get("seconds") is not None:
            s = si_value(msg["seconds"], "s", "advance")
            target = k + int(round(s / self.port.period_s))
        else:
            target = k + int(self._arg(msg, "cycles"))
        if self.hold:
            self.hold_k = max(self.hold_k or 0, target)
        elif self.hold_k is not None:
            self.hold_k = None          # real time: the first advance starts the loop
        if target <= k:
            return {"reached_k": k}
        self._waiting.append((target, self._req))
        return None

    def _op_stop(self, msg, k):
        self.port.stop()
        self.hold_k = None
        self._event("stop", k)
        return {}


def check_bounds(where: str, value: float, unit: str, lo: float = -math.inf,
                 hi: float = math.inf, positive: bool = False, why: str = "") -> None:
    """The one bounds check of a write (set, force, pause_link; by the socket, the live view
    and the pytest plugin alike): a HilError naming the bounds when ``value`` is outside
    ``[lo, hi]`` (``positive``: ``> 0``), or is not finite."""
    if math.isfinite(value) and (value > 0 or not positive) and lo <= value <= hi:
        return
    low = "> 0" if positive and lo <= 0 else (f">= {lo:g}" if math.isfinite(lo) else "")
    high = f"<= {hi:g}" if math.isfinite(hi) else ""
    bounds = ", ".join(b for b in (low, high) if b) or "finite"
    raise HilError(f"{where}: {value:g} {unit} out of bounds ({bounds} {unit}"
                   f"{f'; {why}' if why else ''})")


SENSOR_FORMS = ("counts", "volts", "value")   # ``sensor.CH``: the first of these carried


def sensor_slots(chan_slots: dict) -> dict[str, int]:
    """The ``sensor.*`` names of the bridge's per-cycle channel list (``chan_slots``:
    (channel, form) -> index): ``sensor.CH.FORM`` for every form a frame carries, and
    ``sensor.CH`` for the channel's first of counts, volts, value (a contract that carries
    a channel in two forms, a value and the transmitter's volts, has one slot for each)."""
    out: dict[str, int] = {}
    by_ch: dict[str, dict[str, int]] = {}
    for (ch, form), i in chan_slots.items():
        by_ch.setdefault(ch, {})[form] = i
    for ch, forms in by_ch.items():
        first = min(forms, key=lambda f: SENSOR_FORMS.index(f) if f in SENSOR_FORMS else 99)
        out[f"sensor.{ch}"] = forms[first]
        for form, i in forms.items():
            out[f"sensor.{ch}.{form}"] = i
    return out


_NUM = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S*)\s*$")


def si_value(v, dim: str | None, where: str) -> float:
    """A number (SI) or a text, a number with an optional unit (``"250 bar"``, ``"3"``),
    in SI; ``dim`` the SI unit it must have (None: a bare number only, taken as SI)."""
    if isinstance(v, bool):
        raise HilError(f"{where}: {v!r} is not a number")
    if isinstance(v, (int, float)):
        x = float(v)
    else:
        m = _NUM.match(str(v))
        if not m:
            raise HilError(f"{where}: {v!r} is not a number with an optional unit")
        x, unit = float(m.group(1)), m.group(2)
        if unit:
            if dim is None or dim == "SI":
                raise HilError(f"{where}: {v!r}: give the value in SI, without a unit")
            try:
                x = float(units.convert(x, unit, dim))
            except units.UnitError as e:
                raise HilError(f"{where}: {v!r}: {e}") from None
    if not math.isfinite(x):
        raise HilError(f"{where}: {v!r} is not a finite number")
    return x


# ---------------------------------------------------------------------- the Unix socket
class _Handler(socketserver.StreamRequestHandler):
    def handle(self):
        ctl: Control = self.server.control
        for line in self.rfile:
            line = line.strip()
            if not line:
                continue
            try:
                msg = json.loads(line)
                if not isinstance(msg, dict):
                    raise ValueError("a request is a JSON object")
            except ValueError as e:
                ack = {"ok": False, "op": None, "k": None, "error": f"bad request: {e}"}
            else:
                # advance may take long (a lockstep run of minutes): the client's own
                # timeout decides, the server waits as long as the run goes on
                timeout = msg.get("timeout")
                ack = ctl.submit(msg).wait(float(timeout) if timeout else None)
            try:
                self.wfile.write((json.dumps(ack) + "\n").encode())
                self.wfile.flush()
            except OSError:
                return


class _Server(socketserver.ThreadingMixIn, socketserver.UnixStreamServer):
    daemon_threads = True
    allow_reuse_address = True


def _check_folder(path: Path) -> None:
    """The socket's folder: one where no other user can put another socket in its place
    (not writable by all, unless sticky as /tmp is: there only the owner may rename or
    remove it)."""
    folder = path.parent
    try:
        st = folder.stat()
    except OSError as e:
        raise ControlSocketError(path, f"{folder}: {e.strerror or e}") from None
    if st.st_mode & stat.S_IWOTH and not st.st_mode & stat.S_ISVTX:
        raise ControlSocketError(path, f"its folder {folder} is writable by every user "
                       f"(another could replace the socket): use a folder of your own")


class ControlServer:
    """``hil run --control PATH``: :class:`Control` on a Unix stream socket, JSON lines.
    The socket is the owner's only (mode 0600): whoever can write to it can steer the bench.

    Its threads are started before the loop's real-time set-up, so they keep the normal
    scheduling class and run in the loop's slack; the loop never waits for them."""

    def __init__(self, control: Control, path: str | os.PathLike):
        self.control = control
        self.path = Path(path)
        if self.path.exists() or self.path.is_symlink():
            if not self.path.is_socket():
                raise ControlSocketError(path, "exists and is not a socket")
            self.path.unlink()          # a socket left by a run that died
        # bound and listening under a private name, then renamed: the path appears only
        # once it accepts, so a client that sees it is never refused (bind and listen are
        # two calls, and a loaded machine can stop a process between them)
        tmp = self.path.with_name(f".{os.getpid()}.sock")
        if len(os.fsencode(tmp)) > len(os.fsencode(self.path)):
            tmp = self.path     # never a longer path than the one asked for (107 bytes at most)
        _check_folder(self.path)
        try:
            if tmp.is_socket():
                tmp.unlink()
            # owner-only from its first moment (whoever can write to it steers the bench):
            # created under umask 0177, i.e. mode 0600, and listening only then
            old_mask = os.umask(0o177)
            try:
                self.server = _Server(str(tmp), _Handler)
            finally:
                os.umask(old_mask)
            os.chmod(tmp, 0o600)
        except OSError as e:
            raise ControlSocketError(path, str(e.strerror or e)) from None
        try:
            if tmp != self.path:
                os.replace(tmp, self.path)
        except OSError as e:
            self.server.server_close()
            tmp.unlink(missing_ok=True)
            raise ControlSocketError(path, str(e.strerror or e)) from None
        self.server.control = control
        self.thread = threading.Thread(target=self.server.serve_forever, name="hil-control",
                                       kwargs={"poll_interval": 0.1}, daemon=True)

    def start(self) -> "ControlServer":
        self.thread.start()
        return self

    def close(self) -> None:
        self.control.close()
        self.server.shutdown()
        self.server.server_close()
        try:
            self.path.unlink()
        except OSError:
            pass


class ControlClient:
    """A client of ``hil run --control PATH``: :meth:`request` sends one request and returns
    its acknowledgement (``ok`` false is returned, not raised; :meth:`call` raises it as a
    HilError)."""

    def __init__(self, path: str | os.PathLike, timeout: float | None = 30.0):
        self.path = str(path)
        self.timeout = timeout
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self.sock.connect(self.path)
        except OSError as e:
            self.sock.close()
            raise ControlSocketError(path, f"{e.strerror or e} (is a run serving this "
                                           f"control socket?)") from None
        self.rfile = self.sock.makefile("rb")
        self._id = 0

    def request(self, msg: dict, timeout: float | None = None) -> dict:
        self._id += 1
        t = self.timeout if timeout is None else timeout
        msg = {"id": self._id, **msg}
        if t is not None:
            msg.setdefault("timeout", t)
        self.sock.settimeout(None if t is None else t + 5.0)
        try:
            self.sock.sendall((json.dumps(msg) + "\n").encode())
            line = self.rfile.readline()
        except OSError as e:
            raise ControlSocketError(self.path, str(e.strerror or e)) from None
        if not line:
            raise ControlSocketError(self.path, "the bridge closed the connection")
        return json.loads(line)

    def call(self, op: str, timeout: float | None = None, **args) -> dict:
        ack = self.request({"op": op, **args}, timeout)
        if not ack.get("ok"):
            raise HilError(f"{op}: {ack.get('error')}")
        return ack

    def close(self) -> None:
        try:
            self.rfile.close()
            self.sock.close()
        except OSError:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
