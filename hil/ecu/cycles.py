"""The reference controller's control cycles (the ECU stand-in's application, hil.ecu):
each takes one bench tick's decoded measurements and returns its commands; the targets a
bench may change while it runs (``TARGETS``) with the schema's units and bounds.

- forklift ``lift_hold_lower``: idle; open the poppet valve and ramp the speed reference up
  (acceleration), run at ``speed_max`` (constant speed), and decelerate on the decoded fork
  position: ``w <= w_max * sqrt(d / d_full)``, d the distance to go, ``d_full`` the braking
  distance from full speed at the ramp rate, estimated online from the measured fork speed
  per unit pump speed; and no faster than the approach loop, a fork speed of ``Kp * d + Ki *
  integral(d dt)`` (its gains the characteristics an XCP master calibrates, hil.ecu.xcp_slave;
  by default Kp = 40 1/s and Ki = 0, which the braking law always undercuts above the
  tolerance, so the loop shapes the approach only once calibrated); creep at ``speed_min``
  in the last millimetres; stop within
  ``tolerance``, wait ``settle`` with speed 0, close the valve; hold; then the same down to
  ``bottom_height``; close the valve; done.
- wheel loader ``S1``..``S4`` (Rudzki 2025 Table 3: valve openings, i.e. flow rates
  A..D): lift with the directional valve at the opening to the top, hold, lower at the same
  opening to the bottom. ``ers`` (Figure 11): A, lower with the energy recovery section open
  (charging the accumulator), B, storage (all closed), C, lift on the accumulator first
  (ERS open, main valve closed) then on the main pump.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from hil.config.schema import ControllerSection
from hil.errors import HilError


def _si(section: ControllerSection, key: str, default=None, source="profile"):
    """``key`` of the checked ``bridge.controller:`` section in SI, else ``default``."""
    v = getattr(section, key)
    if v is None:
        if default is None:
            raise HilError(f"{source}: bridge.controller.{key}: missing")
        return float(default)
    return float(v)


_SCHEMA = {f.metadata["key"]: f.metadata for f in dataclasses.fields(ControllerSection)}


def cycle_targets(cycle) -> dict[str, dict]:
    """The cycle's targets a bench may set while it runs: ``{key: {value, unit, lo, hi,
    positive, description}}``, the key, unit, bounds and description those of the
    ``bridge.controller:`` schema (hil.config.schema.ControllerSection), the value the
    cycle's current one (SI)."""
    out = {}
    for key, attr in cycle.TARGETS.items():
        m = _SCHEMA[key]
        out[key] = {"value": float(getattr(cycle, attr)), "unit": m["dim"],
                    "lo": None if m["lo"] == -math.inf else m["lo"],
                    "hi": None if m["hi"] == math.inf else m["hi"],
                    "positive": bool(m["positive"]), "description": m["doc"]}
    return out


def check_target(spec: dict, value) -> str | None:
    """Why ``value`` is not a valid value of target ``spec`` (cycle_targets), or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"{value!r} is not a finite number"
    if spec.get("positive") and value <= 0:
        return f"{value:g} {spec['unit']}: must be > 0"
    if spec.get("lo") is not None and value < spec["lo"]:
        return f"{value:g} {spec['unit']}: below {spec['lo']:g}"
    if spec.get("hi") is not None and value > spec["hi"]:
        return f"{value:g} {spec['unit']}: above {spec['hi']:g}"
    return None


class ForkliftCycle:
    """Lift, hold and lower to a target height on the decoded fork position."""

    name = "lift_hold_lower"
    # the targets a bench may set while it runs (hil.runtime.ecu_link): schema key ->
    # attribute; each is read where the cycle uses it, so a new target height counts from
    # the next tick of a lift, a new hold time in the hold under way
    TARGETS = {"target_height": "target", "bottom_height": "bottom", "hold": "hold_s",
               "speed_max": "w_max", "tolerance": "tol"}

    def __init__(self, c: ControllerSection, source="profile", target=None, hold=None,
                 period=1e-3):
        self.target = float(target) if target is not None else _si(c, "target_height", None, source)
        self.bottom = _si(c, "bottom_height", 0.02, source)
        self.w_max = _si(c, "speed_max", None, source)
        self.ramp = _si(c, "ramp_time", 1.0, source)
        self.w_min = _si(c, "speed_min", 0.05 * self.w_max, source)
        self.tol = _si(c, "tolerance", 0.005, source)
        self.settle = _si(c, "settle", 0.3, source)
        self.hold_s = float(hold) if hold is not None else _si(c, "hold", 2.0, source)
        self.idle = _si(c, "idle", 0.5, source)
        self.position = c.position or "x_fork"
        self.speed_signal = c.speed or "speed"
        self.period = period
        self.phase = "idle"
        self.t_phase = 0.0
        self.w = 0.0
        self.gain = None            # fork m/s per rad/s, estimated online
        self.xs = deque(maxlen=max(2, int(round(0.02 / period)) + 1))
        self.v = 0.0
        self.phases: list[dict] = []
        self.reached: dict[str, float] = {}
        self.done = False
        # the approach loop (fork speed Kp * d + Ki * integral of d; calibrated over XCP)
        self.kp = 40.0
        self.ki = 0.0
        self.integ = 0.0

    def pos_error(self, x: float) -> float:
        """The move's target minus the position ``x``: the top until the lower begins, then
        the bottom."""
        return (self.bottom if self.phase in ("lower", "stop_bottom", "done") else self.target) - x

    def _enter(self, phase, t, x):
        self.phase, self.t_phase = phase, t
        self.phases.append({"phase": phase, "t": round(t, 6), "x": x})
        self.integ = 0.0

    def _move(self, t, x, w_meas, d, sign):
        """Speed reference for a move with ``d`` metres to go (sign +1 up, -1 down)."""
        dw = self.w_max * self.period / self.ramp
        w_ramp = abs(self.w) + dw
        w = min(self.w_max, w_ramp)
        self.integ += max(d, 0.0) * self.period
        if self.gain is not None:
            d_full = self.gain * self.w_max * self.ramp / 2.0
            w = min(w, self.w_max * math.sqrt(max(d, 0.0) / d_full),
                    (self.kp * max(d, 0.0) + self.ki * self.integ) / self.gain)
        return sign * max(self.w_min, w)

    def step(self, t: float, meas: dict) -> dict:
        x = meas[self.position]
        w_meas = meas.get(self.speed_signal, self.w)
        self.xs.append(x)
        if len(self.xs) >= 2:
            self.v = (self.xs[-1] - self.xs[0]) / ((len(self.xs) - 1) * self.period)
        if self.phase in ("lift", "lower") and abs(w_meas) > 0.3 * self.w_max and abs(self.v) > 1e-4:
            g = abs(self.v / w_meas)
            self.gain = g if self.gain is None else 0.98 * self.gain + 0.02 * g
        valve = 0.0
        ph = self.phase
        if ph == "idle":
            self.w = 0.0
            if t - self.t_phase >= self.idle:
                self._enter("lift", t, x)
        if self.phase == "lift":
            valve = 1.0
            d = self.target - x
            if d <= self.tol:
                self.w = 0.0
                self._enter("stop_top", t, x)
            else:
                self.w = self._move(t, x, w_meas, d, +1)
        if self.phase == "stop_top":
            self.w = 0.0
            valve = 1.0
            if t - self.t_phase >= self.settle:
                valve = 0.0
                self.reached["top"] = x
                self._enter("hold", t, x)
        if self.phase == "hold":
            self.w, valve = 0.0, 0.0
            if t - self.t_phase >= self.hold_s:
                self.reached["hold_end"] = x
                self._enter("lower", t, x)
        if self.phase == "lower":
            valve = 1.0
            d = x - self.bottom
            if d <= self.tol:
                self.w = 0.0
                self._enter("stop_bottom", t, x)
            else:
                self.w = self._move(t, x, w_meas, d, -1)
        if self.phase == "stop_bottom":
            self.w = 0.0
            valve = 1.0
            if t - self.t_phase >= self.settle:
                valve = 0.0
                self.reached["bottom"] = x
                self._enter("done", t, x)
                self.done = True
        if self.phase == "done":
            self.w, valve = 0.0, 0.0
        return {"speed_ref": self.w, "valve_open": valve}

    def report(self) -> dict:
        return {"cycle": self.name, "target": self.target, "bottom": self.bottom,
                "phases": self.phases, "reached": self.reached, "gain_est": self.gain}


class WheelLoaderCycle:
    """Rudzki 2025: Table 3 openings S1..S4 (lift, hold, lower) and the Figure 11 ERS cycle.

    ``S1``..``S4``: lift with the directional valve at the opening's spool position and the
    pump at its setting to ``top``, hold (valve neutral, pump idle), lower at the same
    opening to ``bottom``.
    ``ers`` (Figure 11, with opening S4): lift to the top on the pump; A, charging: lower
    with the ERS section open and the valve neutral, the cap-end oil goes into the
    accumulator until the boom stops (accumulator full), then the boom drops freely
    (valve to lower) to the bottom; B, storage: all closed for ``hold``; C, discharging: the
    ERS section opens, the boom rises on the stored energy alone until it stops, then the
    main pump lifts it to the top.
    """

    TARGETS = {"top": "top", "bottom": "bottom", "hold": "hold_s"}

    def __init__(self, c: ControllerSection, name: str, source="profile", target=None,
                 hold=None, period=1e-3, inputs=()):
        self.name = name
        openings = c.openings or {}
        if name != "ers" and name not in openings:
            raise HilError(f"--cycle: {name}: no such cycle (have {', '.join(openings)}, ers)")
        op = openings.get("S4" if name == "ers" else name) or {"valve": 1.0, "pump": 0.5}
        self.u_valve = float(op.get("valve", 1.0))
        self.u_pump = float(op.get("pump", 0.5))
        self.top = float(target) if target is not None else _si(c, "top", None, source)
        self.bottom = _si(c, "bottom", 0.05, source)
        self.target = self.top
        self.hold_s = float(hold) if hold is not None else _si(c, "hold", 2.0, source)
        self.idle = _si(c, "idle", 0.5, source)
        self.tol = _si(c, "tolerance", 0.005, source)
        self.max_move = _si(c, "max_move_time", 60.0, source)
        self.still = _si(c, "still_speed", 0.002, source)
        self.position = c.position or "dl"
        self.inputs = tuple(inputs)
        self.period = period
        self.xs = deque(maxlen=max(2, int(round(0.1 / period)) + 1))
        self.v = 0.0
        self.phase, self.t_phase = "idle", 0.0
        self.phases: list[dict] = []
        self.reached: dict[str, float] = {}
        self.done = False
        ers = name == "ers"
        self.plan = (["lift", "hold", "A_charge", "A_drop", "B_storage", "C_discharge",
                      "lift_main", "done"] if ers else ["lift", "hold", "lower", "done"])

    def _next(self, t, x):
        i = self.plan.index(self.phase) + 1 if self.phase in self.plan else 0
        self.phase, self.t_phase = self.plan[i], t
        self.phases.append({"phase": self.phase, "t": round(t, 6), "x": x})
        self.done = self.phase == "done"

    def step(self, t: float, meas: dict) -> dict:
        x = meas[self.position]
        self.xs.append(x)
        if len(self.xs) >= 2:
            self.v = (self.xs[-1] - self.xs[0]) / ((len(self.xs) - 1) * self.period)
        el = t - self.t_phase
        ph = self.phase
        valve = ers = pump = 0.0
        if ph == "idle":
            if el >= self.idle:
                self._next(t, x)
        elif ph in ("lift", "lift_main"):
            valve, pump = self.u_valve, self.u_pump
            if x >= self.top - self.tol or el >= self.max_move:
                self.reached["top" if ph == "lift" else "top2"] = x
                self._next(t, x)
        elif ph in ("hold", "B_storage"):
            if el >= self.hold_s:
                if ph == "hold":
                    self.reached["hold_end"] = x
                self._next(t, x)
        elif ph == "lower" or ph == "A_drop":
            valve, pump = -self.u_valve, self.u_pump
            if x <= self.bottom + self.tol or el >= self.max_move:
                self.reached["bottom"] = x
                self._next(t, x)
        elif ph == "A_charge":
            ers = 1.0
            if x <= self.bottom + self.tol or (el > 0.5 and abs(self.v) < self.still) \
                    or el >= self.max_move:
                self.reached["charged_at"] = x
                self._next(t, x)
        elif ph == "C_discharge":
            ers = 1.0
            if x >= self.top - self.tol or (el > 0.5 and abs(self.v) < self.still) \
                    or el >= self.max_move:
                self.reached["ers_lift"] = x
                self._next(t, x)
        cmd = {"valve_cmd": valve, "ers_cmd": ers}
        if "pump_cmd" in self.inputs:
            cmd["pump_cmd"] = pump
        return cmd

    def report(self) -> dict:
        return {"cycle": self.name, "target": self.top, "bottom": self.bottom,
                "phases": self.phases, "reached": self.reached}


class PlaybackCycle:
    """The commands of a recorded session, played as this ECU's commands (``--play``).

    Until ``at`` (simulated s) the wrapped cycle runs; from then on the command that answers
    the tick of time t is the session's command at ``from_s + (t + period - at)`` (sample
    and hold: the last sample at or before that time; the session's time starts at 0): a
    session's commands at t are those applied from t on (docs/io.md), and the answer to
    tick k is applied from cycle k + 1 on, so a recording of a bench run plays back on the
    same cycles. To ``to_s`` (default its end); after that the last sample is held and the
    cycle is done. The commands go out as the ECU's own
    frames (its counter and CRC), so the bench takes them as it takes any ECU's: E2E,
    clamping, the watchdog. The input fault detection stays on: a latched stop ends the
    playback as it ends the cycle. ``session`` is a :class:`hil.io.session.Session`
    (hil.io.sessions.load_session: a session CSV or our own MCAP log, whose commands are the
    inputs applied to the plant)."""

    TARGETS: dict = {}

    def __init__(self, inner, session, at: float = 0.0, from_s: float = 0.0,
                 to_s: float | None = None, inputs=(), period: float = 1e-3,
                 source: str = "--play"):
        # time from the recording's start; an MCAP log of a bench run keeps the bench's own
        # time (its first plant sample is cycle 1's: hil.io.session_mcap's t0_ns)
        t = (np.asarray(session.t, dtype=float) - float(session.t[0])
             + float(session.meta.get("t0_ns", 0)) * 1e-9)
        end = float(t[-1]) if to_s is None else float(to_s)
        if not 0.0 <= from_s < end <= float(t[-1]) + 1e-9:
            raise HilError(f"{source}: {session.source or session.name}: -: from {from_s:g} s "
                           f"to {end:g} s is not inside the recording (0 to {t[-1]:g} s)")
        missing = [n for n in inputs if n not in session.commands]
        if missing:
            raise HilError(f"{source}: {session.source or session.name}: -: no command "
                           f"{', '.join(missing)} in the recording")
        self.inner = inner
        self.period = float(period)
        self.name = f"play({inner.name})"
        self.at, self.from_s, self.to_s = float(at), float(from_s), end
        self.t = t
        self.cmd = {n: np.asarray(session.commands[n], dtype=float) for n in inputs}
        self.source = session.source or session.name
        self.playing = False
        self.ticks = 0
        self.done = False
        self.position = getattr(inner, "position", None)

    @property
    def phase(self):
        if self.done:
            return "done"
        return "play" if self.playing else self.inner.phase

    @phase.setter
    def phase(self, value):             # the fault stop: "fault" ends the playback too
        self.inner.phase = value
        self.playing = False

    def step(self, t: float, meas: dict) -> dict:
        if t < self.at - 1e-9:
            return self.inner.step(t, meas)
        self.playing = not self.done
        tr = self.from_s + (t + self.period - self.at)     # applied from the next cycle on
        i = max(0, int(np.searchsorted(self.t, min(tr, self.to_s) + 1e-9, side="right")) - 1)
        self.ticks += 1
        if tr >= self.to_s - 1e-9:
            self.done = True
        return {n: float(v[i]) for n, v in self.cmd.items()}

    def report(self) -> dict:
        return {**self.inner.report(), "cycle": self.name,
                "play": {"session": str(self.source), "at": self.at, "from": self.from_s,
                         "to": self.to_s, "ticks": self.ticks, "done": self.done}}


def make_cycle(profile, name=None, target=None, hold=None, period=1e-3):
    """The cycle for a Profile (forklift or wheel loader)."""
    c = profile.bridge.controller
    name = name or c.cycle
    rig = profile.model.name
    inputs = profile.model.inputs
    src = str(profile.path)
    # a plant that is not one of the rigs (an FMU, hil.fmu) on a rig's contract: the cycle
    # its profile names
    if rig == "forklift" or (rig != "wheel_loader" and name == "lift_hold_lower"):
        if name not in (None, "lift_hold_lower"):
            raise HilError(f"--cycle: {name}: the forklift has the cycle lift_hold_lower")
        return ForkliftCycle(c, src, target=target, hold=hold, period=period)
    if rig == "wheel_loader":
        return WheelLoaderCycle(c, name or "S4", src, target=target, hold=hold, period=period,
                                inputs=inputs)
    raise HilError(f"{src}: rig: no reference controller for rig {rig!r}")
