"""Stimuli: a plant input, a tunable parameter or a restbus signal driven by a waveform
while the bench runs (the control path's ``stimulus`` and ``stimulus_stop``; ``hil ctl
stimulus``, ``hil_bench.stimulus``, a scenario's ``stimulus`` step).

Targets:

- ``u.IN``: a plant input, held at the waveform's value each cycle over the ECU's command
  and the safe state (as ``force``); at the stimulus's end the input is released (the
  ECU's command again);
- ``param.NAME``: a parameter of ``bridge.tunable``, set each cycle; it keeps its last value;
- ``restbus.FRAME.SIGNAL``: a signal of a restbus frame (hil.runtime.restbus, the DBC's
  units), from the frame's next send on; it keeps its last value.

Waveforms (times in simulated seconds from the stimulus's first cycle; values in SI, or in
the DBC's units for a restbus signal):

==========  ======================================  ==========================================
kind        arguments                               value at t
==========  ======================================  ==========================================
ramp        from, to, seconds                       from -> to over seconds, then ends
sine        offset, amplitude, period, seconds      offset + amplitude sin(2 pi t / period)
steps       values, every, [seconds]                values[i] for i*every <= t, the list
                                                    repeated until seconds (default: once)
table       t, v (lists; or a CSV file, two         linear between the points, ends at the
            columns t,v, read before the run)       last point
==========  ======================================  ==========================================

Every value the waveform can reach is checked before it starts against the target's
bounds (an input's DBC range, a parameter's declared bounds, a signal's DBC range):
refused in one line, the bench unchanged. Start and end are events ``stimulus`` and
``stimulus_end``; the values driven are in ``history`` (``u.IN``, and a parameter's
effect on the plant).
"""

from __future__ import annotations

import math

from hil.contract.model import SignalKind
from hil.errors import HilError
from hil.io.stimulus_table import read_table  # noqa: F401  (the table kind's CSV)
from hil.runtime.control import check_bounds, si_value

KINDS = ("ramp", "sine", "steps", "table")
MAX_S = 3600.0
MAX_POINTS = 100_000


class Waveform:
    """A value of time, with its end (``seconds``) and every value it can take (range)."""

    def __init__(self, kind: str, args: dict, where: str):
        self.kind = kind
        w = f"{where}: {kind}"

        def num(key, dim=None, default=None):
            if key not in args or args[key] is None:
                if default is not None:
                    return default
                raise HilError(f"{w}: missing '{key}'")
            return si_value(args[key], dim, f"{w}: {key}")

        def dur(key, default=None):
            s = num(key, "s", default)
            check_bounds(f"{w}: {key}", s, "s", 0.0, MAX_S, positive=True,
                         why="the stated maximum")
            return s

        if kind == "ramp":
            self.a, self.b = num("from"), num("to")
            self.seconds = dur("seconds")
            self.lo, self.hi = min(self.a, self.b), max(self.a, self.b)
        elif kind == "sine":
            self.off, self.amp = num("offset", default=0.0), num("amplitude")
            self.period = dur("period")
            self.seconds = dur("seconds")
            self.lo, self.hi = self.off - abs(self.amp), self.off + abs(self.amp)
        elif kind == "steps":
            vals = args.get("values")
            if not isinstance(vals, list) or not vals or len(vals) > MAX_POINTS:
                raise HilError(f"{w}: values: a list of 1..{MAX_POINTS} values")
            self.vals = [si_value(v, None, f"{w}: values[{i}]") for i, v in enumerate(vals)]
            self.every = dur("every")
            self.seconds = dur("seconds", len(self.vals) * self.every)
            self.lo, self.hi = min(self.vals), max(self.vals)
        elif kind == "table":
            ts, vs = args.get("t"), args.get("v")
            if not isinstance(ts, list) or not isinstance(vs, list) or len(ts) != len(vs) \
                    or not 2 <= len(ts) <= MAX_POINTS:
                raise HilError(f"{w}: t, v: two lists of the same length, 2..{MAX_POINTS} points")
            self.ts = [si_value(x, "s", f"{w}: t[{i}]") for i, x in enumerate(ts)]
            self.vs = [si_value(x, None, f"{w}: v[{i}]") for i, x in enumerate(vs)]
            if self.ts[0] != 0.0 or any(b <= a for a, b in zip(self.ts, self.ts[1:])):
                raise HilError(f"{w}: t: starts at 0 and rises ({self.ts[:4]}...)")
            self.seconds = self.ts[-1]
            check_bounds(f"{w}: t", self.seconds, "s", 0.0, MAX_S, positive=True)
            self.lo, self.hi = min(self.vs), max(self.vs)
            self._i = 0
        else:
            raise HilError(f"{where}: kind {kind!r}: unknown (kinds: {', '.join(KINDS)})")

    def at(self, t: float) -> float:
        k = self.kind
        if k == "ramp":
            return self.a + (self.b - self.a) * min(1.0, t / self.seconds)
        if k == "sine":
            return self.off + self.amp * math.sin(2.0 * math.pi * t / self.period)
        if k == "steps":
            return self.vals[int(t / self.every + 1e-9) % len(self.vals)]
        ts, vs = self.ts, self.vs           # table: linear between its points
        i = self._i
        while i + 1 < len(ts) - 1 and ts[i + 1] <= t:
            i += 1
        self._i = i
        if t >= ts[-1]:
            return vs[-1]
        f = (t - ts[i]) / (ts[i + 1] - ts[i])
        return vs[i] + f * (vs[i + 1] - vs[i])


class Stimuli:
    """The stimuli of one bridge: :meth:`apply` at the start of each cycle while any runs."""

    def __init__(self, bridge):
        self.bridge = bridge
        self.running: dict[str, tuple] = {}   # target -> (waveform, start_k, end_k, apply)
        self.active = False

    def start(self, k: int, target: str, kind: str, args: dict) -> dict:
        br = self.bridge
        where = f"stimulus: {target}"
        wf = Waveform(kind, args, where)
        apply, unit, lo, hi = self._target(target, where)
        for v in (wf.lo, wf.hi):
            check_bounds(where, v, unit, lo, hi)
        if target in self.running:
            self._end(k, target, "replaced")
        n = max(1, int(round(wf.seconds / br.period_s)))
        self.running[target] = (wf, k, k + n, apply)
        self.active = True
        ev = {"target": target, "stimulus": kind, "seconds": round(n * br.period_s, 9),
              "until_k": k + n, "lo": wf.lo, "hi": wf.hi}
        br.event("stimulus", at_k=k, **ev)
        return ev

    def _target(self, target: str, where: str):
        br = self.bridge
        if target.startswith("u."):
            name = target[2:]
            inputs = list(br.model.inputs)
            if name not in inputs:
                raise HilError(f"{where}: unknown input '{name}' (inputs: {', '.join(inputs)})")
            i = inputs.index(name)
            lo, hi, unit = -math.inf, math.inf, "(SI)"
            for f in br.contract.commands:
                for s in f.by_kind(SignalKind.INPUT):
                    if s.ref == name:
                        lo, hi, unit = s.minimum, s.maximum, s.unit

            def apply(v, _i=i):
                br.forced[_i] = v
            apply.release = lambda _i=i: br.forced.pop(_i, None)
            return apply, unit, lo, hi
        if target.startswith("param."):
            name = target[6:]
            if name not in br.tunable:
                raise HilError(f"{where}: {name}: not tunable (the profile's bridge.tunable: "
                               f"{', '.join(br.tunable) or 'none'})")
            decl = br.model.params.get(name)
            i = br.model.params.index(name)

            def apply(v, _i=i):
                br.plant.p[_i] = v
            lo = decl.min if decl.min is not None else -math.inf
            hi = decl.max if decl.max is not None else math.inf
            if decl.positive:
                lo = max(lo, 1e-300)
            return apply, decl.unit, lo, hi
        if target.startswith("restbus."):
            rb = br.restbus
            parts = target.split(".")
            if rb is None or len(parts) != 3:
                raise HilError(f"{where}: no restbus frame signal of that name (restbus."
                               f"FRAME.SIGNAL; this run's restbus: "
                               f"{'none' if rb is None else ', '.join(f.rf.name for f in rb.frames)})")
            _, frame, sig = parts
            rb.set_value(frame, sig, rb.value(frame, sig))      # checks the names
            s = rb.signal(frame, sig)
            lo = s.minimum if s.minimum is not None else -math.inf
            hi = s.maximum if s.maximum is not None else math.inf

            def apply(v):
                rb.set_value(frame, sig, v)
            return apply, s.unit or "-", lo, hi
        raise HilError(f"{where}: a target is u.INPUT, param.NAME or restbus.FRAME.SIGNAL")

    def stop(self, k: int, target: str | None = None) -> list[dict]:
        names = list(self.running) if target is None else [target]
        if target is not None and target not in self.running:
            raise HilError(f"stimulus_stop: {target}: no stimulus running on it (running: "
                           f"{', '.join(self.running) or 'none'})")
        return [self._end(k, n, "stopped") for n in names]

    def _end(self, k: int, target: str, why: str) -> dict:
        wf, k0, _k1, apply = self.running.pop(target)
        rel = getattr(apply, "release", None)
        if rel is not None:
            rel()
        self.active = bool(self.running)
        ev = {"target": target, "stimulus": wf.kind, "why": why, "cycles": k - k0}
        self.bridge.event("stimulus_end", at_k=k, **ev)
        return ev

    def apply(self, k: int) -> None:
        """Cycle k's values (before the cycle's inputs are applied)."""
        P = self.bridge.period_s
        for target, (wf, k0, k1, apply) in list(self.running.items()):
            if k >= k1:
                self._end(k, target, "time")
                continue
            apply(wf.at((k - k0) * P))
