"""A profile's FMU plant: ``plant: {fmu: ..., step: ..., inputs:, outputs:, safe:}`` and
its ``params:``, checked against the FMU's modelDescription when the profile loads.

::

    plant:
      fmu: lift.fmu                  # beside the profile, or {package: crane-fmu, file: X.fmu}
      step: {value: 1, unit: ms, source: "..."}   # the communication step of one doStep
      inputs:                        # plant input (what the contract's commands set) -> FMU input
        speed_ref: pump.n_ref
        valve_open: valve.cmd
      outputs:                       # transducer channel or plant output -> FMU output
        x_fork: cyl.x
        E_hyd: E_hyd                 # E_*: energy ledger entries, logged as the rigs' are
        boom_x: {fmu: "boom.end[0]", unit: m}   # unit: only where the FMU declares none
      safe: {speed_ref: {value: 0, unit: rad/s}}   # the watchdog's inputs (default 0 each)
    params:                          # FMU parameters by their FMU names: {value, unit, source}
      load: {payload: {value: 920, unit: kg, source: "..."}}

Each FMU input bound is a Real input; each output a Real output; each parameter a Real
parameter that is not constant (fixed or tunable), its value in the FMU's own min/max;
``bridge.tunable`` names tunable ones only. Units are converted through the FMU's unit
definitions (hil.fmu.description): the plant's inputs and outputs are SI as for a rig
(``rad/s`` where the FMU speaks ``rpm``, ``Pa`` where it speaks ``bar``). Every problem is one
line ``FILE: PLACE: PROBLEM`` naming the profile's place and the FMU's variable.
"""

from __future__ import annotations

import difflib
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.config.quantity import quantity
from hil.config.schema import ProfileError, flatten, frame_input_units, param_leaf, tunable
from hil.config.units import UNITS
from hil.fmu.description import (REAL_TYPES, Description, Unit, bench_dims_for, bench_unit,
                                 extract, read, si_dim_unit)
from hil.fmu.plant import FmuPlant
from plant.params import Param, ParamTable
from plant.rig import RigModel, RigSpec

PLANT_KEYS = ("fmu", "step", "inputs", "outputs", "safe")
STEP_PARAM = "plant.step"       # the communication step (Profile.dt), beside the FMU's own


@dataclass(frozen=True)
class Binding:
    """One plant signal bound to an FMU variable: ``bench = a * fmu + b`` (outputs) or
    ``fmu = a * bench + b`` (inputs), both linear through SI base units."""
    name: str
    var: str
    vr: int
    a: float
    b: float


@dataclass(frozen=True)
class ParamBinding:
    name: str           # the profile's name = the FMU's variable name
    vr: int
    a: float            # fmu = a * p + b
    b: float
    tunable: bool       # the FMU's variability


class FmuModel(RigModel):
    """The rig model of an FMU plant: a :class:`plant.rig.RigSpec` built from the mapping
    (names, parameters with their SI units and the FMU's ranges, channels, safe inputs)
    that the profile, the contract and the bridge read as a rig's, and the FMU behind it.
    ``make_plant`` gives an :class:`hil.fmu.plant.FmuPlant`."""

    def __init__(self, spec: RigSpec, desc: Description, inputs: tuple[Binding, ...],
                 outputs: tuple[Binding, ...], params: tuple[ParamBinding, ...],
                 given: frozenset[str]):
        super().__init__(spec)
        self.fmu = desc
        self.in_bind = inputs
        self.out_bind = outputs
        self.param_bind = params
        self.given = given          # the parameters the profile sets (the rest keep start)
        self._unzipped = None

    @property
    def fmu_step(self) -> float:
        """The communication step of one doStep (``plant.step``): the profile's ``dt``."""
        return self.params.get(STEP_PARAM).default

    def make_plant(self, p: np.ndarray, dt: float) -> FmuPlant:
        return FmuPlant(self, p, dt)

    def unzipped(self) -> str:
        """The FMU extracted once per process (FMPy's extract, a temporary folder)."""
        if self._unzipped is None:
            self._unzipped = extract(self.fmu.path)
        return self._unzipped

    def __repr__(self) -> str:
        return f"FmuModel({self.fmu.path.name!r})"


def _err(spath: str, place: str, problem: str) -> ProfileError:
    return ProfileError(f"{spath}: {place}: {problem}")


def fmu_path(spec, spath: str, base: Path) -> Path:
    """``plant.fmu``: a path (relative to the profile's folder) or ``{package, file}``, a
    file an installed distribution ships (e.g. crane-fmu's MobileCrane.fmu)."""
    if isinstance(spec, str) and spec:
        p = Path(spec)
        return p if p.is_absolute() else Path(base) / p
    if isinstance(spec, dict) and set(spec) == {"package", "file"}:
        try:
            files = importlib.metadata.distribution(str(spec["package"])).files or ()
        except importlib.metadata.PackageNotFoundError:
            raise _err(spath, "plant.fmu.package", f"{spec['package']}: not installed") from None
        for f in files:
            if f.name == str(spec["file"]):
                return Path(f.locate())
        raise _err(spath, "plant.fmu.file", f"{spec['file']}: not among the files of "
                   f"{spec['package']}")
    raise _err(spath, "plant.fmu", f"{spec!r}: expected a path or {{package, file}}")


def _var(d: Description, name, spath: str, place: str, causality: tuple[str, ...]):
    if not isinstance(name, str) or name not in d.variables:
        close = difflib.get_close_matches(str(name), list(d.variables), n=1)
        raise _err(spath, place, f"{name!r}: no such variable in {d.path.name}"
                   + (f" (did you mean '{close[0]}'?)" if close else ""))
    v = d.variables[name]
    if v.causality not in causality:
        raise _err(spath, place, f"{name}: causality {v.causality} in {d.path.name}, "
                   f"expected {' or '.join(causality)}")
    if v.type not in REAL_TYPES:
        raise _err(spath, place, f"{name}: type {v.type} in {d.path.name}: the bench "
                   f"binds Real (Float64) variables only")
    return v


def _entry(entry, spath: str, place: str) -> tuple[str, str | None]:
    """``NAME`` or ``{fmu: NAME[, unit: U]}`` -> (FMU name, unit or None)."""
    if isinstance(entry, str):
        return entry, None
    if isinstance(entry, dict) and "fmu" in entry and set(entry) <= {"fmu", "unit"}:
        unit = entry.get("unit")
        if unit is not None and str(unit) not in UNITS:
            raise _err(spath, f"{place}.unit", f"unknown unit '{unit}'")
        return entry["fmu"], None if unit is None else str(unit)
    raise _err(spath, place, f"{entry!r}: expected an FMU variable name or {{fmu, unit}}")


def _fmu_unit(v, given: str | None, spath: str, place: str, fname: str) -> Unit:
    """The unit of an FMU variable's numbers: its declared one, or the mapping's ``unit:``
    where it declares none (or a dimensionless one), or where its numbers are not in the
    unit it declares (crane-fmu: radian declared, degrees computed); of the declared
    unit's dimension then."""
    if given is None:
        return v.unit
    u = bench_unit(given)
    if v.unit.declared and u.exps != v.unit.exps:
        raise _err(spath, f"{place}.unit", f"'{given}' ({u.dimension()}) is not of the "
                   f"dimension of {v.name}'s unit '{v.unit.name}' in {fname} "
                   f"({v.unit.dimension()})")
    return u


def _conv(fu: Unit, bench_dim: str, spath: str, place: str, var: str, fname: str):
    """(a, b) with bench = a * fmu + b, the bench's value in its SI dimension ``bench_dim``."""
    bu = si_dim_unit(bench_dim)
    if fu.declared and fu.exps != bu.exps:
        raise _err(spath, place, f"{var}: unit '{fu.name}' ({fu.dimension()}) in {fname} "
                   f"does not convert to {bench_dim} ({bu.dimension()})")
    a = fu.factor / bu.factor
    b = (fu.offset - bu.offset) / bu.factor
    return a, b


def build_model(raw: dict, spath: str, base_dir: Path, frames: dict | None) -> tuple[
        FmuModel, dict[str, float], dict[str, str], dict]:
    """The FMU plant of a profile: (model, SI values, sources, tunables) as load_profile
    makes them for a rig."""
    sec = raw.get("plant")
    if not isinstance(sec, dict):
        raise _err(spath, "plant", "expected a mapping {fmu, step, inputs, outputs}")
    for k in sec:
        if k not in PLANT_KEYS:
            raise _err(spath, f"plant.{k}", f"unknown key (plant: {{{', '.join(PLANT_KEYS)}}})")
    for k in ("fmu", "step", "inputs", "outputs"):
        if k not in sec:
            raise _err(spath, f"plant.{k}", "missing")
    path = fmu_path(sec["fmu"], spath, base_dir)
    d = read(path)              # FmuError (a HilError): FILE: PLACE: PROBLEM of the .fmu
    fname = path.name
    step = quantity(sec["step"], spath, "plant.step", "s", need_source=True, error=ProfileError)
    if not step > 0:
        raise _err(spath, "plant.step", f"{step:g} s must be > 0")

    # inputs: what the contract's commands set
    iu = frame_input_units(frames)
    ins_raw = sec["inputs"]
    if not isinstance(ins_raw, dict) or not ins_raw:
        raise _err(spath, "plant.inputs", "expected a mapping {plant input: FMU input}")
    in_bind, used = [], {}
    for name, entry in ins_raw.items():
        place = f"plant.inputs.{name}"
        var, unit = _entry(entry, spath, place)
        v = _var(d, var, spath, place, ("input",))
        if v.name in used:
            raise _err(spath, place, f"{v.name}: already bound to plant input {used[v.name]}")
        used[v.name] = name
        fu = _fmu_unit(v, unit, spath, place, fname)
        dim = iu.get(name)
        if dim is None:
            dim = bench_dims_for(fu)[0] if fu.declared and bench_dims_for(fu) else "-"
        a, b = _conv(fu, dim, spath, place, v.name, fname)
        in_bind.append(Binding(str(name), v.name, v.vr, 1.0 / a, -b / a))
    for fr_name, fr in (frames or {}).items():
        for sg_name, sg in (fr.signals or {}).items():
            if sg.input is not None and sg.input not in ins_raw:
                raise _err(spath, "plant.inputs", f"{sg.input}: the command {fr_name}."
                           f"{sg_name} sets it: bind it to an FMU input")

    # outputs: transducer channels (their unit: the channel's) and plant outputs
    chans_raw = raw.get("channels") or {}
    outs_raw = sec["outputs"]
    if not isinstance(outs_raw, dict) or not outs_raw:
        raise _err(spath, "plant.outputs", "expected a mapping {channel or output: FMU output}")
    out_bind, channel_units = [], {}
    for name, entry in outs_raw.items():
        place = f"plant.outputs.{name}"
        var, unit = _entry(entry, spath, place)
        v = _var(d, var, spath, place, ("output",))
        fu = _fmu_unit(v, unit, spath, place, fname)
        ch = chans_raw.get(name) if isinstance(chans_raw, dict) else None
        if isinstance(ch, dict) and str(ch.get("unit")) in UNITS:
            dim = UNITS[str(ch["unit"])][0]
            channel_units[str(name)] = dim
        elif str(name).startswith("E_"):
            dim = "J"
        else:
            dims = bench_dims_for(fu) if fu.declared else []
            dim = dims[0] if dims else "-"
        a, b = _conv(fu, dim, spath, place, v.name, fname)
        out_bind.append(Binding(str(name), v.name, v.vr, a, b))
    outputs = tuple(b.name for b in out_bind)
    channels = tuple(n for n in outputs if n in channel_units)
    for ch_name in (chans_raw if isinstance(chans_raw, dict) else ()):
        if ch_name not in outputs:
            raise _err(spath, f"channels.{ch_name}", f"no FMU output feeds it: bind it in "
                       f"plant.outputs")

    # parameters: every Real parameter of the FMU that is not constant, at its start value
    decls, pbind = [Param(STEP_PARAM, "s", "communication step of one doStep", positive=True,
                          default=step)], []
    for v in d.variables.values():
        if v.causality != "parameter" or v.type not in REAL_TYPES or v.variability == "constant":
            continue
        if v.name == STEP_PARAM:
            raise _err(spath, "plant.fmu", f"{fname} has a parameter named {STEP_PARAM}, "
                       f"the bench's name of the communication step")
        fu = v.unit
        dims = bench_dims_for(fu) if fu.declared else []
        dim = dims[0] if dims else "SI"
        a, b = (1.0, 0.0) if dim == "SI" else _conv(fu, dim, spath, "params", v.name, fname)
        # the FMU's range in the bench's SI; its start value is the default
        lo = -np.inf if v.min is None else a * v.min + b
        hi = np.inf if v.max is None else a * v.max + b
        start = None if v.start is None else a * v.start + b
        decls.append(Param(v.name, dim, v.description or f"FMU parameter {v.name}",
                           min=float(lo), max=float(hi), default=start))
        pbind.append(ParamBinding(v.name, v.vr, 1.0 / a, -b / a, v.variability == "tunable"))
    table = ParamTable(decls)
    values, sources, tunables = {STEP_PARAM: step}, {STEP_PARAM: str(sec["step"]["source"])}, {}
    for key, leaf in flatten(raw.get("params") or {}, spath, "params").items():
        place = f"params.{key}"
        if key not in table:
            if key in d.variables:
                v = d.variables[key]
                why = (f"causality {v.causality}" if v.causality != "parameter" else
                       f"variability {v.variability}" if v.variability == "constant" else
                       f"type {v.type}")
                raise _err(spath, place, f"{key}: {why} in {fname}: not a parameter the "
                           f"bench can set (a Real parameter, fixed or tunable)")
            close = difflib.get_close_matches(key, list(table.names), n=1)
            raise _err(spath, place, f"no such parameter in {fname}"
                       + (f" (did you mean '{close[0]}'?)" if close else ""))
        decl = table.get(key)
        if decl.unit == "SI":
            # a unit the bench has no name for: its dimension must be the FMU's
            fv = d.variables[key]
            si = param_leaf(leaf, spath, place, None)
            u = si_dim_unit(UNITS[str(leaf["unit"])][0])
            if fv.unit.declared and u.exps != fv.unit.exps:
                raise _err(spath, f"{place}.unit", f"'{leaf['unit']}' ({u.dimension()}) is not "
                           f"the unit of {key} in {fname} ({fv.unit.dimension()})")
            si = u.to_base(si)
            problem = decl.check(si)
            if problem:
                raise _err(spath, place, problem + f" (the range of {key} in {fname})")
        else:
            si = param_leaf(leaf, spath, place, decl)
        values[key] = si
        sources[key] = str(leaf["source"])
        t = tunable(leaf, spath, place, decl)
        if t is not False:
            tunables[key] = t

    safe = []
    safe_raw = sec.get("safe") or {}
    if not isinstance(safe_raw, dict):
        raise _err(spath, "plant.safe", "expected a mapping {plant input: {value, unit}}")
    for name in safe_raw:
        if name not in ins_raw:
            raise _err(spath, f"plant.safe.{name}", f"not a plant input ({', '.join(ins_raw)})")
    for bnd in in_bind:
        leaf = safe_raw.get(bnd.name)
        safe.append(0.0 if leaf is None else
                    quantity(leaf, spath, f"plant.safe.{bnd.name}", iu.get(bnd.name),
                             error=ProfileError))
    spec = RigSpec(name=f"fmu {path.stem}", params=table, states=(),
                   inputs=tuple(b.name for b in in_bind), outputs=outputs, channels=channels,
                   channel_units=channel_units, effects=(), safe_inputs=tuple(safe))
    model = FmuModel(spec, d, tuple(in_bind), tuple(out_bind), tuple(pbind),
                     frozenset(k for k in values if k != STEP_PARAM))
    return model, values, sources, tunables


def check_tunable(model: FmuModel, names, spath: str) -> None:
    """``bridge.tunable`` on an FMU: parameters its modelDescription makes tunable."""
    tun = {b.name: b.tunable for b in model.param_bind}
    for i, n in enumerate(names):
        if n in tun and not tun[n]:
            raise _err(spath, f"bridge.tunable[{i}]", f"{n}: variability fixed in "
                       f"{model.fmu.path.name}: it cannot change while the FMU runs")


def mapping_lines(model) -> list[str]:
    """How a profile's plant signals and parameters sit on its FMU (``hil contract check``,
    ``hil fmu info --profile``): one line each, with the conversion."""
    if not isinstance(model, FmuModel):
        return []
    d = model.fmu
    out = [f"plant: {d.path} (FMI {d.fmi_version} co-simulation, {d.model_name!r}), "
           f"step {model.params.get(STEP_PARAM).default * 1e3:g} ms"]
    for b in model.in_bind:
        v = d.variables[b.var]
        out.append(f"    input  {b.name:<14} -> {b.var:<24} [{v.unit.name or '-'}] = "
                   f"{b.a:.6g} x SI{'' if not b.b else f' {b.b:+.6g}'}")
    for b in model.out_bind:
        v = d.variables[b.var]
        kind = "channel" if b.name in model.channels else "output "
        out.append(f"    {kind} {b.name:<14} <- {b.var:<24} [{v.unit.name or '-'}] x {b.a:.6g}"
                   f"{'' if not b.b else f' {b.b:+.6g}'}")
    for b in model.param_bind:
        if b.name in model.given:
            out.append(f"    param  {b.name:<14} -> {b.name:<24} "
                       f"({'tunable' if b.tunable else 'fixed'})")
    return out
