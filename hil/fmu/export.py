"""``hil fmu export --profile forklift -o forklift.fmu [--fmi 3]``: a rig as an FMI 2.0
co-simulation FMU, built offline by pythonfmu (its prebuilt export library and the script
below); with ``--fmi 3`` as an FMI 3.0 one, by pythonfmu3 (the same class on its API,
units declared by pythonfmu3 itself).

The FMU's Python class steps the rig's own compiled step (``plant.rig.Plant`` with the
rig of the profile): there is no second model. Its variables:

- inputs: the rig's inputs (``speed_ref`` [rad/s], ``valve_open`` [-]), SI;
- outputs: every output of the rig (channels, internal signals, the energy ledger E_*), SI;
- parameters: every parameter of the rig at the profile's value (SI) as its start; those
  the profile marks tunable or lists in ``bridge.tunable`` are ``tunable``, the rest
  ``fixed``; the fixed step ``solver.dt`` among them;
- one doStep of h takes ``h / solver.dt`` steps (h must be a multiple of it: FMI's
  discard otherwise).

pythonfmu writes no units: the export adds the modelDescription's ``UnitDefinitions`` (each
SI unit with its base-unit exponents, hil.fmu.description) and each variable's ``unit``,
so a tool that reads units, and the bench's own mapping, converts them.

The FMU runs in the Python that loads it (pythonfmu's library embeds no interpreter of its
own): that Python needs numpy, numba and this package's ``plant`` (``pip install
hil-bench-bridge``).
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from hil.config.units import UNITS
from hil.errors import HilError
from hil.fmu.description import BASE, si_dim_unit

try:
    from pythonfmu.builder import FmuBuilder
except ImportError:                 # the extra `fmu`
    FmuBuilder = None
try:
    from pythonfmu3.builder import FmuBuilder as FmuBuilder3
except ImportError:
    FmuBuilder3 = None

SCRIPT = '''"""{rig} rig of hil-bench-bridge as an FMI 2.0 co-simulation FMU (hil fmu export,
from {profile}); steps plant.rigs.{rig} (hil.fmu.export)."""
import json

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from plant.rig import Plant
from plant.rigs import get_rig

SPEC = json.loads(r"""{spec}""")


class {cls}(Fmi2Slave):
    author = "hil-bench-bridge (hil fmu export)"
    description = SPEC["description"]

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model = get_rig(SPEC["rig"])
        self.p = np.array(SPEC["p"], dtype=np.float64)
        self.u = np.array(SPEC["safe"], dtype=np.float64)
        self.y = np.array(SPEC["y0"], dtype=np.float64)
        self.dt = float(SPEC["dt"])
        self.plant = None
        tun = set(SPEC["tunable"])
        for i, n in enumerate(self.model.params.names):
            self.register_variable(Real(
                n, causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.tunable if n in tun else Fmi2Variability.fixed,
                getter=lambda i=i: float(self.p[i]), setter=lambda v, i=i: self._set_p(i, v)),
                nested=False)
        for j, n in enumerate(self.model.inputs):
            self.register_variable(Real(
                n, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                getter=lambda j=j: float(self.u[j]), setter=lambda v, j=j: self._set_u(j, v)),
                nested=False)
        for k, n in enumerate(self.model.outputs):
            self.register_variable(Real(
                n, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                getter=lambda k=k: float(self.y[k])), nested=False)

    def _set_p(self, i, v):
        self.p[i] = v           # the plant shares the vector: a tunable acts at the next step

    def _set_u(self, j, v):
        self.u[j] = v

    def exit_initialization_mode(self):
        self.plant = Plant(self.model, self.p, self.dt)
        self.plant.validate()
        self.y[:] = self.model.initial_outputs(self.p, self.u)

    def do_step(self, current_time, step_size):
        n = int(round(step_size / self.dt))
        if n < 1 or abs(n * self.dt - step_size) > 1e-9 * step_size:
            return False        # not a whole number of the rig's steps
        self.y[:] = self.plant.advance(self.u, n)
        return True
'''


SCRIPT3 = '''"""{rig} rig of hil-bench-bridge as an FMI 3.0 co-simulation FMU (hil fmu export
--fmi 3, from {profile}); steps plant.rigs.{rig} (hil.fmu.export)."""
import json

import numpy as np
from pythonfmu3 import (Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3StepResult, Fmi3Variability,
                        Float64, Unit)

from plant.rig import Plant
from plant.rigs import get_rig

SPEC = json.loads(r"""{spec}""")


class {cls}(Fmi3Slave):
    author = "hil-bench-bridge (hil fmu export)"
    description = SPEC["description"]

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model = get_rig(SPEC["rig"])
        self.p = np.array(SPEC["p"], dtype=np.float64)
        self.u = np.array(SPEC["safe"], dtype=np.float64)
        self.y = np.array(SPEC["y0"], dtype=np.float64)
        self.dt = float(SPEC["dt"])
        self.plant = None
        self.register_units([Unit(name, **base) for name, base in SPEC["unit_defs"].items()])
        self.time = 0.0         # FMI 3.0's independent variable
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous, unit="s"))
        unit = SPEC["unit_of"]
        tun = set(SPEC["tunable"])
        for i, n in enumerate(self.model.params.names):
            self.register_variable(Float64(
                n, causality=Fmi3Causality.parameter, unit=unit.get(n),
                variability=Fmi3Variability.tunable if n in tun else Fmi3Variability.fixed,
                getter=lambda i=i: float(self.p[i]), setter=lambda v, i=i: self._set_p(i, v)),
                nested=False)
        for j, n in enumerate(self.model.inputs):
            self.register_variable(Float64(
                n, causality=Fmi3Causality.input, variability=Fmi3Variability.continuous,
                unit=unit.get(n), start=float(self.u[j]),
                getter=lambda j=j: float(self.u[j]), setter=lambda v, j=j: self._set_u(j, v)),
                nested=False)
        for k, n in enumerate(self.model.outputs):
            self.register_variable(Float64(
                n, causality=Fmi3Causality.output, variability=Fmi3Variability.continuous,
                unit=unit.get(n), getter=lambda k=k: float(self.y[k])), nested=False)

    def _set_p(self, i, v):
        self.p[i] = v

    def _set_u(self, j, v):
        self.u[j] = v

    def exit_initialization_mode(self):
        self.plant = Plant(self.model, self.p, self.dt)
        self.plant.validate()
        self.y[:] = self.model.initial_outputs(self.p, self.u)

    def do_step(self, current_time, step_size):
        n = int(round(step_size / self.dt))
        if n < 1 or abs(n * self.dt - step_size) > 1e-9 * step_size:
            return Fmi3StepResult(status=Fmi3Status.discard)
        self.y[:] = self.plant.advance(self.u, n)
        self.time = current_time + step_size
        return Fmi3StepResult()
'''


def _spec(prof) -> dict:
    m = prof.model
    p = prof.param_vector()
    tunable = sorted(set(prof.tunables) | set(prof.bridge.tunable))
    safe = [float(v) for v in m.safe_inputs]
    y0 = [float(v) for v in m.initial_outputs(p, safe)]
    units = {q.name: q.unit for q in m.params}
    iu = getattr(m, "input_units", None) or {}
    from_frames = {}
    for fr in (prof.bridge.frames or {}).values():
        for sg in (fr.signals or {}).values():
            if sg.input is not None:
                from_frames.setdefault(sg.input, str(sg.unit))
    ch_units = dict(getattr(m, "channel_units", None) or {})
    return {"rig": m.name, "description": prof.raw.get("description", m.name),
            "p": [float(v) for v in p], "safe": safe, "y0": y0, "dt": float(prof.dt),
            "tunable": tunable, "units": units, "inputs": list(m.inputs),
            "input_units": {n: iu.get(n) or _si(from_frames.get(n)) for n in m.inputs},
            "outputs": list(m.outputs),
            "output_units": {n: ch_units.get(n) or ("J" if n.startswith("E_") else None)
                             for n in m.outputs}}


def _si(unit: str | None) -> str | None:
    return UNITS[unit][0] if unit in UNITS else None


def _unit_of(spec: dict) -> dict[str, str]:
    """Each variable's SI unit, where the rig declares one (the internal signals have none)."""
    return {k: v for k, v in {**spec["units"], **spec["input_units"],
                              **spec["output_units"]}.items() if v and v != "SI"}


def _unit_defs(unit_of: dict[str, str]) -> dict[str, dict]:
    """The FMI unit definitions of those units: base-unit exponents and factor."""
    out = {}
    for u in sorted(set(unit_of.values())):
        su = si_dim_unit(u)
        attrs = {b: e for b, e in zip(BASE, su.exps) if e}
        if su.factor != 1.0:
            attrs["factor"] = su.factor
        out[u] = attrs
    return out


def _add_units(fmu: Path, spec: dict) -> None:
    """Write UnitDefinitions and each variable's unit into the built FMU's modelDescription
    (pythonfmu writes none)."""
    with zipfile.ZipFile(fmu) as zf:
        items = {n: zf.read(n) for n in zf.namelist()}
    root = ET.fromstring(items["modelDescription.xml"])
    unit_of = _unit_of(spec)
    defs = ET.Element("UnitDefinitions")
    for u, base in _unit_defs(unit_of).items():
        el = ET.SubElement(defs, "Unit", name=u)
        ET.SubElement(el, "BaseUnit", {k: repr(v) if k == "factor" else str(v)
                                       for k, v in base.items()})
    pos = [i for i, ch in enumerate(root) if ch.tag in ("ModelExchange", "CoSimulation")]
    root.insert(pos[-1] + 1 if pos else 0, defs)
    for sv in root.iter("ScalarVariable"):
        u = unit_of.get(sv.get("name"))
        real = sv.find("Real")
        if u and real is not None:
            real.set("unit", u)
    items["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for n, data in items.items():
            zf.writestr(n, data)
    tmp.replace(fmu)


def export_rig(prof, out: str | Path, fmi: str = "2") -> Path:
    """Build the FMU (FMI ``fmi``: "2" with pythonfmu, "3" with pythonfmu3) of the rig of
    ``prof`` (a loaded hil.profiles.Profile) at ``out``; its path."""
    builder = FmuBuilder if fmi == "2" else FmuBuilder3
    if builder is None:
        raise HilError(f"hil fmu export: {'pythonfmu' if fmi == '2' else 'pythonfmu3'} is not "
                       f"installed (the extra 'fmu': pip install 'hil-bench-bridge[fmu]')")
    if getattr(prof.model, "fmu", None) is not None:
        raise HilError(f"{prof.path}: plant: the profile's plant is an FMU already "
                       f"({prof.model.fmu.path})")
    # a PythonFMU FMU (crane-fmu's) runs in this process's interpreter with its own copy of
    # pythonfmu on sys.path, without the binaries an export copies: an FMU built from that
    # copy would have none, so it is refused, not written
    here = Path(sys.modules[builder.__module__].__file__).parent
    if not any((here / "resources" / "binaries").glob("*/*")):
        raise HilError(f"hil fmu export: {here}: this pythonfmu has no binaries (an FMU's own "
                       f"copy, loaded in this process by a PythonFMU FMU): export in a "
                       f"process of its own")
    spec = _spec(prof)
    cls = "".join(c if c.isalnum() else "_" for c in prof.model.name)
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="hil_fmu_") as td:
        # the module the FMU imports: one name per rig and FMI version, as an FMI 2.0 and an
        # FMI 3.0 export loaded in one process would otherwise share one (Python caches it)
        script = Path(td) / f"hil_{cls}_fmi{fmi}.py"
        if fmi == "3":
            spec["unit_of"] = {**_unit_of(spec), "time": "s"}
            spec["unit_defs"] = _unit_defs(spec["unit_of"])
        script.write_text((SCRIPT if fmi == "2" else SCRIPT3).format(
            rig=prof.model.name, profile=prof.path, cls=cls, spec=json.dumps(spec)))
        try:
            built = builder.build_FMU(script, dest=Path(td) / "out")
        except Exception as e:
            raise HilError(f"hil fmu export: the FMI {fmi} builder could not build the FMU of "
                           f"{prof.path}: {' '.join(str(e).split())}") from None
        if fmi == "2":          # pythonfmu writes no units; pythonfmu3 writes them itself
            _add_units(Path(built), spec)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), out)
    return out
