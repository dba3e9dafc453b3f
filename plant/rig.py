"""The rig contract: a numba-free :class:`RigSpec`, the compiled :class:`RigModel` built from
it on first use, and :class:`Plant`, a running instance.

A rig is two modules. ``plant/rigs/NAME_spec.py`` (imports no numba, compiles nothing) holds
the :class:`RigSpec`: the names of states, inputs and outputs, the parameter table assembled
from the components' declarations (``plant.components``) and the effects' (``plant.effects``),
the measured channels and their units, the safe inputs, and the checks of ``validate``. The
ECU side, the profile loader and the DBC export need nothing else.

``plant/rigs/NAME.py`` holds the compiled functions (numba ``@njit(cache=True)``); its index
constants are derived from the spec's name tuples (:func:`indices`), never numbered by hand:

``init(p) -> x0``
    initial state vector from the parameter vector ``p``.
``step(x, u, p, dt, y)``
    advance the state ``x`` (in place) by one fixed step ``dt`` under the inputs ``u``, and
    write the outputs ``y``. Fixed cost: no unbounded iteration inside. No globals that
    change, no I/O, no clock.
``simulate(x, U, p, dt, n_sub, Y)``
    for each row k of ``U``: ``n_sub`` steps with inputs ``U[k]``, then outputs into
    ``Y[k]``: the step's two halves (advance, write outputs) in a loop, so ``simulate`` gives
    what ``step`` repeated gives, bit for bit (tests/test_rig_contract.py). The same step is
    used by the real-time bridge (one row per cycle), replay, sweeps and calibration: there
    is no second model. (A factory closing over the step compiles, but numba's disk cache
    misses on such closures in every new process, so each rig writes this loop as a
    four-line function.)
``initial_outputs(p, u=None) -> y0``
    the output row of the initial state (ledger closure from t = 0); ``u`` defaults to the
    safe inputs.

The compiled module registers the spec's layout with ``plant.jit.key_cache_on_layout``, so
numba's cache is keyed on the parameter, state and output names: a new parameter anywhere in
the table recompiles the step instead of loading one compiled against the old indices.

Outputs are SI. ``channels`` names the measured outputs as the profile and session files
call them; the rest of ``outputs`` are internal signals and the energy ledger (names starting
with ``E_``, joules, cumulative).
"""

from __future__ import annotations

import hashlib
import importlib
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from plant.effects import CATALOGUE
from plant.params import ParamTable


def indices(names: tuple[str, ...], *wanted: str) -> tuple[int, ...] | int:
    """Positions of ``wanted`` in ``names`` (one int for one name): index constants derived
    from a name tuple, e.g. ``S_TH, S_OM = indices(STATES, "theta", "omega")``."""
    pos = {n: i for i, n in enumerate(names)}
    try:
        out = tuple(pos[w] for w in wanted)
    except KeyError as e:
        raise KeyError(f"'{e.args[0]}' is not among {names}") from None
    return out[0] if len(out) == 1 else out


@dataclass(frozen=True)
class RigSpec:
    """Everything about a rig except its compiled step; importing it compiles nothing."""

    name: str
    params: ParamTable
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    channels: tuple[str, ...]
    channel_units: dict            # channel -> SI unit, e.g. {"p_cyl": "Pa"}
    effects: tuple[str, ...]
    safe_inputs: tuple[float, ...]  # the inputs of the safe state (speed 0, valves closed)
    module: str | None = None       # the compiled module, e.g. "plant.rigs.forklift"
    # rig-specific checks of validate: f(spec, p, dt) -> problem or None (plain Python)
    checks: tuple[Callable, ...] = field(default_factory=tuple)
    # learned terms (plant.learned_spec): the sites where the step adds them, the signals
    # they may be written in; () for a rig without slots
    learned_sites: tuple[str, ...] = ()
    learned_signals: tuple[str, ...] = ()

    def index(self, name: str) -> int:
        """Position of parameter ``name`` in the parameter vector."""
        try:
            return self.params.index(name)
        except KeyError:
            raise KeyError(f"rig '{self.name}' has no parameter '{name}'") from None

    def output_index(self, name: str) -> int:
        return self.outputs.index(name)

    def input_index(self, name: str) -> int:
        return self.inputs.index(name)

    def state_index(self, name: str) -> int:
        return self.states.index(name)

    def option_code(self, effect: str, option: str, choice: str) -> float:
        """The number the parameter vector carries for ``effects.EFFECT.OPTION = choice``."""
        return float(CATALOGUE[effect].code(option, choice))

    def layout_key(self) -> str:
        """A digest of the names that fix the compiled step's indices."""
        h = hashlib.sha256()
        for group in (self.params.names, self.states, self.inputs, self.outputs):
            h.update("\x1f".join(group).encode())
            h.update(b"\x1e")
        return h.hexdigest()[:16]

    def validate(self, p, dt: float) -> None:
        """Refuse a parameter vector and step the compiled step must not run with: wrong
        length, a value outside its declared range, an unknown option code, two effects that
        exclude each other, or a rig-specific problem (e.g. a step that does not divide the
        converter's period). Raises ValueError with a one-line message."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"step dt must be > 0, got {dt}")
        p = np.asarray(p, dtype=float)
        if p.shape != (len(self.params),):
            raise ValueError(f"rig '{self.name}': parameter vector of shape {p.shape}, "
                             f"expected ({len(self.params)},)")
        for i, q in enumerate(self.params):
            problem = q.check(float(p[i]))
            if problem:
                raise ValueError(f"{q.name}: {problem}")
        on = {e: p[self.index(f"effects.{e}.on")] > 0.5 for e in self.effects
              if f"effects.{e}.on" in self.params}
        for e in self.effects:
            eff = CATALOGUE[e]
            choices = {}
            for opt in eff.options:
                name = f"effects.{e}.{opt.name}"
                code = float(p[self.index(name)])
                if code != int(code) or not 0 <= code < len(opt.choices):
                    raise ValueError(f"{name}: code {code:g} is none of {opt.describe()}")
                choices[opt.name] = opt.choices[int(code)]
            if on.get(e):
                problem = eff.conflict(choices, {k for k, v in on.items() if v})
                if problem:
                    raise ValueError(f"effects.{e}: {problem}")
        for check in self.checks:
            problem = check(self, p, float(dt))
            if problem:
                raise ValueError(problem)


_SPEC_FIELDS = tuple(RigSpec.__dataclass_fields__)
_COMPILED = ("init", "step", "simulate", "initial_outputs")


class RigModel:
    """A rig's spec and its compiled functions (``init``, ``step``, ``simulate``,
    ``initial_outputs``). Built from a spec with a ``module``, the compiled module is
    imported (and numba compiles or loads its cache) on the first use of one of them; every
    spec attribute (``params``, ``outputs``, ``validate``, ...) is available without it.

    ``RigModel(spec)`` or, for a rig defined in one file (the tests' small rigs),
    ``RigModel(name=..., params=..., ..., init=..., step=..., simulate=...)``.
    """

    def __init__(self, spec: RigSpec | None = None, **kw):
        compiled = {k: kw.pop(k) for k in _COMPILED if k in kw}
        if spec is None:
            spec = RigSpec(**kw)
        elif kw:
            raise TypeError(f"RigModel(spec, ...): unexpected {sorted(kw)}")
        self.spec = spec
        self._compiled = compiled or None

    def __getattr__(self, name: str):
        if "spec" not in self.__dict__:
            raise AttributeError(name)
        if name in _SPEC_FIELDS or hasattr(RigSpec, name):
            return getattr(self.__dict__["spec"], name)
        if name in _COMPILED:
            compiled = self._load()
            if name in compiled:
                return compiled[name]
            raise AttributeError(f"rig '{self.spec.name}' defines no {name}")
        raise AttributeError(name)

    def _load(self) -> dict:
        if self._compiled is None:
            if self.spec.module is None:
                raise RuntimeError(f"rig '{self.spec.name}' has no compiled module")
            mod = importlib.import_module(self.spec.module)
            self._compiled = {k: getattr(mod, k) for k in _COMPILED if hasattr(mod, k)}
        return self._compiled

    def __repr__(self) -> str:
        return f"RigModel({self.spec.name!r})"


class Plant:
    """A running instance: model + parameter vector + state, stepped at a fixed ``dt``."""

    def __init__(self, model: RigModel, p: np.ndarray, dt: float):
        if not dt > 0.0:
            raise ValueError(f"step dt must be > 0, got {dt}")
        self.model = model
        self.p = np.ascontiguousarray(p, dtype=np.float64)
        self.dt = float(dt)
        self.x = model.init(self.p)
        self.y = np.zeros(len(model.outputs))
        self.t = 0.0
        self._u = np.zeros(len(model.inputs))
        self._U1 = np.zeros((1, len(model.inputs)))
        self._Y1 = np.zeros((1, len(model.outputs)))

    def validate(self) -> None:
        """The rig's checks of this plant's parameters and step (ValueError)."""
        self.model.validate(self.p, self.dt)

    def reset(self) -> None:
        self.x = self.model.init(self.p)
        self.y[:] = 0.0
        self.t = 0.0

    def warm_up(self, u) -> None:
        """One step with inputs ``u``, then back to the state before it: every compiled path
        dispatched once before a paced loop starts."""
        x0 = self.x.copy()
        t0 = self.t
        self.advance(u, 1)
        self.x[:] = x0
        self.t = t0

    def advance(self, u, n_sub: int = 1) -> np.ndarray:
        """``n_sub`` steps with inputs ``u``; returns the outputs (a view, copy to keep)."""
        self._U1[0, :] = u
        self.model.simulate(self.x, self._U1, self.p, self.dt, n_sub, self._Y1)
        self.t += n_sub * self.dt
        self.y[:] = self._Y1[0]
        return self.y

    def run(self, U: np.ndarray, n_sub: int = 1) -> np.ndarray:
        """Run a whole input table (one row per output sample); returns Y (rows x outputs)."""
        U = np.ascontiguousarray(U, dtype=np.float64)
        Y = np.zeros((U.shape[0], len(self.model.outputs)))
        self.model.simulate(self.x, U, self.p, self.dt, n_sub, Y)
        self.t += U.shape[0] * n_sub * self.dt
        if len(Y):
            self.y[:] = Y[-1]
        return Y
