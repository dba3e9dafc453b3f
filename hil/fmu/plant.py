"""A running FMU plant: the interface the bridge steps a plant through (as
:class:`plant.rig.Plant`): ``advance(u, n_sub)`` -> outputs ``y`` (SI, the model's output
order), ``p`` (the parameter vector, which the control path changes), ``t``, ``dt``,
``model``, ``validate``, ``reset``, ``warm_up``; ``run(U)`` for replay.

One cycle: the parameters the control path changed since the last cycle are set on the
FMU (a cycle boundary: FMI allows a tunable parameter to change between doSteps), the
inputs are set once (converted to the FMU's units), ``n_sub`` doSteps of ``dt`` advance it,
the outputs are read and converted to SI. The cycle's cost (set, doSteps, get) is booked
in a ring of the last 65,536 cycles (:meth:`FmuPlant.timing`: its percentiles, the
real-time factor of the whole run).

FMI 2.0 through FMPy's ``FMU2Slave``, FMI 3.0 through ``FMU3Slave`` (Float64 variables).
A doStep the FMU refuses (status error, discard, or FMI 3's terminate) ends the run with
one line naming the FMU and the time: the plant cannot go on from a step it did not take.
"""

from __future__ import annotations

import time

import numpy as np

from hil.fmu.description import FmuError, fmpy

RING = 65536


class FmuPlant:
    """An instance of an :class:`hil.fmu.mapping.FmuModel` stepped at ``dt``."""

    def __init__(self, model, p: np.ndarray, dt: float, name: str = "bench"):
        if not dt > 0.0:
            raise ValueError(f"step dt must be > 0, got {dt}")
        self.model = model
        self.p = np.array(p, dtype=np.float64)
        self.dt = float(dt)
        self.t = 0.0
        self.x = np.zeros(0)                     # the state is inside the FMU
        self.y = np.zeros(len(model.outputs))
        self._name = name
        d = model.fmu
        self._fmi3 = d.fmi_version.startswith("3.")
        self._in_vr = [b.vr for b in model.in_bind]
        self._in_a = np.array([b.a for b in model.in_bind])
        self._in_b = np.array([b.b for b in model.in_bind])
        self._out_vr = [b.vr for b in model.out_bind]
        self._out_a = np.array([b.a for b in model.out_bind])
        self._out_b = np.array([b.b for b in model.out_bind])
        names = model.params.names
        self._pidx = [(names.index(b.name), b) for b in model.param_bind]
        self._tunable = [(i, b) for i, b in self._pidx if b.tunable]
        self._applied = self.p.copy()
        self._ring = np.zeros(RING, dtype=np.int64)
        self.cycles = 0
        self.cost_ns = 0
        self.slave = None
        self._open()

    # ---- the FMU's life ----------------------------------------------------------------
    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except Exception as e:                  # FMPy's FMICallException and the like
            raise FmuError(f"{self.model.fmu.path}: {what}: the FMU refused at "
                           f"t={self.t:.6f} s ({' '.join(str(e).split()) or type(e).__name__})"
                           ) from None

    def _open(self) -> None:
        d = self.model.fmu
        cls = fmpy.fmi3.FMU3Slave if self._fmi3 else fmpy.fmi2.FMU2Slave
        s = cls(guid=d.guid, unzipDirectory=self.model.unzipped(),
                modelIdentifier=d.model_identifier, instanceName=self._name)
        self.slave = s
        self._call("instantiate", s.instantiate)
        if self._fmi3:
            self._call("enterInitializationMode", s.enterInitializationMode, None, 0.0)
        else:
            self._call("setupExperiment", s.setupExperiment, None, 0.0)
            self._call("enterInitializationMode", s.enterInitializationMode)
        # the parameters the profile gives, and any other a request changed from its start
        table = self.model.params
        given = [(i, b) for i, b in self._pidx if b.name in self.model.given
                 or float(self.p[i]) != table.get(b.name).default]
        if given:
            self._set_real("set parameters", [b.vr for _, b in given],
                           [b.a * float(self.p[i]) + b.b for i, b in given])
        self._set_inputs(np.asarray(self.model.safe_inputs, dtype=np.float64))
        self._call("exitInitializationMode", s.exitInitializationMode)
        self._applied[:] = self.p
        self._read()

    def _set_real(self, what, vrs, vals) -> None:
        s = self.slave
        self._call(what, s.setFloat64 if self._fmi3 else s.setReal, vrs, list(vals))

    def _set_inputs(self, u) -> None:
        if self._in_vr:
            self._set_real("set inputs", self._in_vr, (self._in_a * u + self._in_b).tolist())

    def _read(self) -> None:
        s = self.slave
        v = self._call("get outputs", s.getFloat64 if self._fmi3 else s.getReal, self._out_vr)
        np.multiply(self._out_a, v, out=self.y)
        self.y += self._out_b

    def close(self) -> None:
        s, self.slave = self.slave, None
        if s is not None:
            try:
                s.terminate()
            except Exception:
                pass
            try:
                s.freeInstance()
            except Exception:
                pass

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ---- the Plant interface -------------------------------------------------------------
    def validate(self) -> None:
        self.model.validate(self.p, self.dt)

    def reset(self) -> None:
        """A fresh instance with the current parameters, at t = 0."""
        self.close()
        self.t = 0.0
        self._open()

    def warm_up(self, u) -> None:
        """Nothing: an FMU's step cannot be taken back (not every FMU can get and set its
        state), and FMPy's calls need no compilation."""

    def advance(self, u, n_sub: int = 1) -> np.ndarray:
        t0 = time.perf_counter_ns()
        p = self.p
        for i, b in self._tunable:          # a control request since the last cycle
            if p[i] != self._applied[i]:
                self._set_real(f"set {b.name}", [b.vr], [b.a * float(p[i]) + b.b])
                self._applied[i] = p[i]
        self._set_inputs(np.asarray(u, dtype=np.float64))
        s = self.slave
        dt = self.dt
        for _ in range(int(n_sub)):
            if self._fmi3:
                r = self._call("doStep", s.doStep, self.t, dt)
                if r[1]:
                    raise FmuError(f"{self.model.fmu.path}: doStep: the FMU asks to terminate "
                                   f"at t={self.t:.6f} s")
            else:
                self._call("doStep", s.doStep, self.t, dt)
            self.t += dt
        self._read()
        c = time.perf_counter_ns() - t0
        self._ring[self.cycles % RING] = c
        self.cycles += 1
        self.cost_ns += c
        return self.y

    def run(self, U: np.ndarray, n_sub: int = 1) -> np.ndarray:
        """A whole input table, one row a cycle (replay): Y (rows x outputs), as
        :meth:`plant.rig.Plant.run`."""
        U = np.asarray(U, dtype=np.float64)
        Y = np.zeros((U.shape[0], len(self.model.outputs)))
        for k in range(U.shape[0]):
            Y[k] = self.advance(U[k], n_sub)
        return Y

    # ---- the cost ------------------------------------------------------------------------
    def timing(self, period_s: float | None = None) -> dict:
        """The cost of the cycles' FMU calls (set, doSteps, get): percentiles of the last
        RING cycles in microseconds, and the real-time factor (wall time in the FMU over
        simulated time; < 1: faster than real time)."""
        n = min(self.cycles, RING)
        if not n:
            return {"cycles": 0}
        c = self._ring[:n] / 1e3
        sim = self.t if self.t > 0 else None
        out = {"cycles": self.cycles, "p50_us": round(float(np.percentile(c, 50)), 1),
               "p99_us": round(float(np.percentile(c, 99)), 1),
               "max_us": round(float(c.max()), 1),
               "real_time_factor": round(self.cost_ns * 1e-9 / sim, 4) if sim else None}
        if period_s:
            out["over_period"] = int((c > period_s * 1e6).sum())
        return out


def probe(model, p, dt: float, n_sub: int, cycles: int = 200) -> dict:
    """The cost of ``cycles`` cycles (``n_sub`` doSteps each, safe inputs) on a second
    instance of the FMU, before the run: the bench's instance stays at t = 0."""
    fp = FmuPlant(model, p, dt, name="probe")
    try:
        u = np.asarray(model.safe_inputs, dtype=np.float64)
        for _ in range(cycles):
            fp.advance(u, n_sub)
        return fp.timing()
    finally:
        fp.close()


def preflight_line(plant, period_s: float, mode: str, scale: float) -> str | None:
    """The one line said before a paced run whose FMU is too slow for its period (its
    cycles' p99 over the wall period), or None. The FMU is timed on a second instance."""
    if mode == "fast" or not hasattr(plant, "timing"):
        return None
    cs = plant.model.fmu.md.coSimulation
    if getattr(cs, "canBeInstantiatedOnlyOncePerProcess", False):
        return (f"{plant.model.fmu.path.name}: not timed before the run (it can be "
                f"instantiated only once per process): its doStep cost is in the summary")
    n_sub = max(1, int(round(period_s / plant.dt)))
    t = probe(plant.model, plant.p, plant.dt, n_sub)
    wall = period_s / (scale if mode == "scaled" else 1.0)
    p99 = t["p99_us"] * 1e-6
    if p99 <= wall:
        return None
    need = period_s / (p99 * 1.25)
    return (f"{plant.model.fmu.path.name}: doStep p99 {_ms(p99)} > period {_ms(wall)}"
            f"{' (scaled)' if mode == 'scaled' else ''}: use --scale (--scale {need:.2g} "
            f"or less) or a longer period")


def _ms(s: float) -> str:
    return f"{s * 1e3:.3g} ms"
