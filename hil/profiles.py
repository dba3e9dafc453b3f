"""The rig profiles: where the shipped ones are, and loading one.

The shipped profiles are the top-level data package ``profiles`` (beside ``hil``, ``plant``
and ``drivers``; package data, installed with ``pip install .``), which says where its files
are (:data:`PROFILE_DIR`, re-exported here) and which are rig profiles
(:func:`shipped_profiles`), so a bare profile name (``--profile forklift``) works from any
directory. The module sits above hil.config (the schema, units,
channels) and hil.fmu (an FMU plant's mapping), which it puts together.

Load a rig profile (``profiles/NAME.yaml``): every parameter once, as value, unit, source.

Layout of a profile::

    name: forklift
    rig: forklift                  # which plant.rigs model
    description: ...
    citations: {minav2011: "T. A. Minav et al., ..."}
    params:                        # nested groups; each leaf is {value, unit, source}
      pmsm:
        Rs: {value: 0.54, unit: ohm, source: "Minav 2011 sec. II, CFM90M"}
    solver:
      dt: {value: 20, unit: us, source: "convergence test: bench/convergence.py"}
    effects:                       # catalogue effects; "none" or their parameters
      cylinder_friction: none
      pump_leakage: {K: {value: 1e-12, unit: m^3/(s*Pa), source: "calibrated: ..."}}
    variants: {cfm112m: {pmsm.Rs: {value, unit, source}, ...}}   # alternative parameter sets
    defaults: {pump_cmd: {value, unit, source}}   # commands a session may leave out
    sensor_effects: ...            # per-channel sensor effects of a rig without its own
    bridge: {period, watchdog_cycles, ..., bus, frames, controller: {...}}
    contract: {file, bench_node, frames}   # the ECU's own DBC + mapping (hil.contract.external)
    logging: {state_rate, chunk_seconds}
    base: forklift                 # optional: every section of that profile not given here
    channels:                      # transducers: hil.config.channels builds them

Every section is checked when the profile loads (hil.config.schema), except the transducer
entries of ``channels:`` (only their ``accuracy`` is read here; hil.config.channels builds
them and the drivers check them): the users read the typed sections of :class:`Profile`
(``prof.bridge.period_s``, ``prof.logging.state_rate_hz``, ``prof.controller.hold``,
``prof.defaults``, ``prof.variants``, ``prof.tunables``), never the raw YAML.

Every problem is one line, ``FILE: KEY: PROBLEM`` (a :class:`ProfileError`).
"""

from __future__ import annotations

import copy
import difflib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from profiles import PROFILE_DIR, shipped_profiles  # noqa: F401  (where the shipped ones are)
from hil.config import schema
from hil.config.channels import build_channels_from_raw
from hil.config.schema import ProfileError, SignalKind, flatten, param_leaf, unknown_key
from hil.config.yamlfile import read_yaml
from hil.fmu.mapping import build_model as fmu_model, check_tunable as fmu_check_tunable
from plant import sensor_effects as se
from plant.effects import CATALOGUE
from plant.rig import Plant, RigModel
from plant.rigs import get_rig



# the sections a profile may have (channels, sensors, adcs: hil.config.channels)
TOP_LEVEL = ("name", "rig", "plant", "description", "citations", "params", "variants", "solver",
             "effects", "sensor_effects", "defaults", "channels", "sensors", "adcs", "bridge",
             "logging", "contract", "diagnostics", "xcp", "base")


# a rig's own sections, which a profile with an FMU plant does not take from its base
RIG_SECTIONS = ("rig", "params", "solver", "effects", "variants", "sensor_effects")


def _accuracy_only(entries) -> bool:
    """A ``channels:`` section that gives each channel's accuracy only (a rig with no
    transducer models, e.g. a calibration test rig): nothing for the drivers to build."""
    return (not isinstance(entries, dict) or
            all(isinstance(e, dict) and set(e) <= {"accuracy"} for e in entries.values()))


def resolve_profile_path(name_or_path: str | Path) -> Path:
    """Accept a path, or a bare profile name found in the shipped profiles (:data:`PROFILE_DIR`)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    for cand in (PROFILE_DIR / f"{name_or_path}.yaml", PROFILE_DIR / str(name_or_path)):
        if cand.exists():
            return cand
    raise ProfileError(f"{name_or_path}: -: no such profile file")


@dataclass
class Profile:
    """A loaded profile: the plant parameters in SI (``values``) and the checked sections.

    The sections are checked from ``raw`` when the Profile is made (so also for one built in
    memory); a bad one raises :class:`ProfileError` naming ``path`` and the dotted place."""
    path: Path
    raw: dict
    model: RigModel
    values: dict[str, float]                    # SI, by dotted parameter name
    sources: dict[str, str] = field(default_factory=dict)
    tunables: dict[str, tuple[float, float] | None] = field(default_factory=dict)
    """parameters marked ``tunable: true``: their SI ``bounds`` (None: not given)"""
    bridge: schema.BridgeSection = field(init=False, repr=False)
    logging: schema.LoggingSection = field(init=False, repr=False)
    diagnostics: schema.DiagnosticsSection | None = field(init=False, repr=False)
    """``diagnostics:``, UDS over ISO-TP (None: the profile has no diagnostics)"""
    xcp: schema.XcpSection | None = field(init=False, repr=False)
    """``xcp:``, XCP on CAN (None: the profile has no XCP)"""
    solver: schema.SolverSection = field(init=False, repr=False)
    defaults: dict[str, float] = field(init=False, repr=False)      # command -> SI
    variants: dict[str, dict[str, float]] = field(init=False, repr=False)
    sensor_effects: dict[str, float] = field(init=False, repr=False)  # dotted -> SI
    channel_accuracy: dict[str, float] = field(init=False, repr=False)  # channel -> SI
    contract: schema.ContractSection | None = field(init=False, repr=False)
    """``contract:``, an external contract (the ECU's own DBC; None: ours from bridge.frames)"""

    def __post_init__(self):
        spath, raw, model = str(self.path), self.raw, self.model
        sec = schema.check_sections(raw, spath)
        self.bridge, self.logging = sec.bridge, sec.logging
        self.diagnostics = sec.diagnostics
        self.xcp = sec.xcp
        for i, name in enumerate(self.bridge.tunable):      # hil.runtime.control `set`
            if name not in model.params:
                raise ProfileError(f"{spath}: bridge.tunable[{i}]: {name}: unknown parameter "
                                   f"of rig '{model.name}'" + _did_you_mean(name, model.params.names))
        self.contract = schema.contract_section(raw.get("contract"), spath,
                                                Path(self.path).parent)
        for fr in (self.contract.frames.values() if self.contract else ()):
            for sg in fr.signals.values():
                if sg.kind in (SignalKind.INPUT, SignalKind.OUTPUT):
                    names = model.inputs if sg.kind == SignalKind.INPUT else model.outputs
                    if sg.ref not in names:
                        raise ProfileError(f"{spath}: contract.frames.{fr.name}.signals."
                                           f"{sg.name}.{sg.kind}: {sg.ref!r} is not an "
                                           f"{sg.kind} of rig '{model.name}' ({', '.join(names)})")
        dt = self.values.get("solver.dt")
        if dt is None and "solver.dt" in model.params:
            dt = model.params.get("solver.dt").default
        self.solver = schema.SolverSection(dt_s=dt)
        iu = getattr(model, "input_units", None) or schema.frame_input_units(self.bridge.frames)
        self.defaults = schema.defaults_section(raw.get("defaults"), spath, tuple(model.inputs),
                                                iu, model.name)
        self.variants = schema.variants_section(raw.get("variants"), spath, model.params)
        chans = tuple(model.channels)
        self.sensor_effects = schema.sensor_effects_section(
            raw.get("sensor_effects"), spath, se.sensor_table(chans), se.SENSOR_EFFECTS,
            getattr(model, "channel_units", None))
        self.channel_accuracy = schema.channel_accuracy(raw.get("channels"), spath,
                                                        getattr(model, "channel_units", None))
        if not _accuracy_only(raw.get("channels")):
            # the transducer channels (sensor, ADC, encoding) checked now, as the drivers
            # build them, so that a broken channel fails at load and not at first use
            build_channels_from_raw(raw, spath)

    @property
    def controller(self) -> schema.ControllerSection:
        """``bridge.controller:``, the reference controller's settings."""
        return self.bridge.controller

    @property
    def name(self) -> str:
        return str(self.raw.get("name", self.path.stem))

    @property
    def dt(self) -> float:
        step = getattr(self.model, "fmu_step", None)    # an FMU plant: one doStep (hil.fmu)
        return self.values["solver.dt"] if step is None else step

    def section(self, name: str, default=None):
        """The raw YAML of a section no schema covers (``citations``, ``channels``)."""
        return self.raw.get(name, default)

    def enabled_effects(self) -> list[str]:
        return [e for e in self.model.effects if self.values.get(f"effects.{e}.on", 0.0) > 0.5]

    def param_vector(self, overrides: dict[str, float] | None = None) -> np.ndarray:
        vals = dict(self.values)
        if overrides:
            vals.update(overrides)
        return self.model.params.vector(vals)

    def make_plant(self, overrides: dict[str, float] | None = None,
                   dt: float | None = None) -> Plant:
        make = getattr(self.model, "make_plant", None)      # an FMU plant (hil.fmu)
        if make is not None:
            return make(self.param_vector(overrides), dt or self.dt)
        return Plant(self.model, self.param_vector(overrides), dt or self.dt)

    def with_conditions(self, conditions: dict, source: str = "conditions") -> "Profile":
        """A copy with parameter overrides ``{dotted.key: {value, unit}}`` (session sidecar)."""
        new = copy.copy(self)
        new.values = dict(self.values)
        new.sources = dict(self.sources)
        for key, leaf in (conditions or {}).items():
            if key not in self.model.params:
                raise ProfileError(f"{source}: {key}: unknown parameter of rig '{self.model.name}'")
            if not isinstance(leaf, dict):
                raise ProfileError(f"{source}: {key}: expected {{value, unit}}, got {leaf!r}")
            new.values[key] = param_leaf(leaf, source, key, self.model.params.get(key),
                                         need_source=False)
            new.sources[key] = f"{source}"
        return new

    def variant(self, name: str) -> "Profile":
        """A copy with the parameters of ``variants.NAME`` (checked at load)."""
        if name not in self.variants:
            raise ProfileError(f"{self.path}: variants.{name}: no such variant"
                               + (f" (have {', '.join(self.variants)})" if self.variants else ""))
        new = copy.copy(self)
        new.values = {**self.values, **self.variants[name]}
        new.sources = {**self.sources, **{k: f"{self.path}: variants.{name}"
                                          for k in self.variants[name]}}
        return new


def _did_you_mean(key: str, known) -> str:
    close = difflib.get_close_matches(key, list(known), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _with_base(raw: dict, path: Path) -> dict:
    """``base: NAME``: the sections of profile NAME (a shipped name or a path relative to
    this file), each top-level section of this file replacing the base's whole. One level:
    a base that names a base of its own is refused."""
    if "base" not in raw:
        return raw
    spath = str(path)
    name = raw["base"]
    if not isinstance(name, str) or not name:
        raise ProfileError(f"{spath}: base: {name!r} must be a profile name")
    cand = Path(path).parent / name
    bpath = cand if cand.is_file() else resolve_profile_path(name)
    if bpath.resolve() == Path(path).resolve():
        raise ProfileError(f"{spath}: base: {name}: a profile cannot be its own base")
    braw = read_yaml(bpath, ProfileError)
    if not isinstance(braw, dict):
        raise ProfileError(f"{bpath}: -: a profile must be a YAML mapping")
    if "base" in braw:
        raise ProfileError(f"{spath}: base: {name}: it has a base itself (one level only)")
    out = dict(braw)
    out.pop("name", None)
    if "plant" in raw:              # an FMU plant on a rig's bench: not the rig's model
        for k in RIG_SECTIONS:
            out.pop(k, None)
    out.update({k: v for k, v in raw.items() if k != "base"})
    return out


def load_profile(name_or_path: str | Path) -> Profile:
    path = resolve_profile_path(name_or_path)
    spath = str(path)
    raw = read_yaml(path, ProfileError)
    if not isinstance(raw, dict):
        raise ProfileError(f"{spath}: -: a profile must be a YAML mapping")
    raw = _with_base(raw, path)
    for key in raw:
        if key not in TOP_LEVEL:
            raise unknown_key(spath, "", key, TOP_LEVEL)
    if "plant" in raw:
        # an FMU as the plant (hil.fmu.mapping): its mapping checked against the FMU
        if "rig" in raw:
            raise ProfileError(f"{spath}: plant: a profile names a rig or an FMU plant, not both "
                               f"(rig: {raw['rig']})")
        frames = schema.check_sections(raw, spath).bridge.frames
        model, values, sources, tunables = fmu_model(raw, spath, path.parent, frames)
        prof = Profile(path=path, raw=raw, model=model, values=values, sources=sources,
                       tunables=tunables)
        fmu_check_tunable(model, prof.bridge.tunable, spath)
        return prof
    if "rig" not in raw:
        raise ProfileError(f"{spath}: rig: missing (which plant model, e.g. forklift)")
    try:
        model = get_rig(str(raw["rig"]))
    except KeyError as e:
        raise ProfileError(f"{spath}: rig: {e.args[0]}") from None

    values: dict[str, float] = {}
    sources: dict[str, str] = {}
    tunables: dict[str, tuple[float, float] | None] = {}
    params = raw.get("params") or {}
    for key, leaf in flatten(params, spath, "params").items():
        if key not in model.params:
            raise ProfileError(f"{spath}: params.{key}: unknown parameter of rig '{model.name}'"
                               + _did_you_mean(key, model.params.names))
        values[key] = param_leaf(leaf, spath, f"params.{key}", model.params.get(key))
        sources[key] = str(leaf["source"])
        tune = schema.tunable(leaf, spath, f"params.{key}", model.params.get(key))
        if tune is not False:
            tunables[key] = tune
    svalues, ssources = schema.solver_section(raw.get("solver"), spath, model.params)
    values.update(svalues)
    sources.update(ssources)

    effects = raw.get("effects") or {}
    if not isinstance(effects, dict):
        raise ProfileError(f"{spath}: effects: expected a mapping of effect -> none | parameters")
    for ename, eparams in effects.items():
        if ename not in CATALOGUE:
            raise ProfileError(f"{spath}: effects.{ename}: unknown effect (catalogue: "
                               f"{', '.join(sorted(CATALOGUE))})")
        if ename not in model.effects:
            raise ProfileError(f"{spath}: effects.{ename}: rig '{model.name}' does not support it")
        if eparams in (None, "none"):
            continue
        if not isinstance(eparams, dict):
            raise ProfileError(f"{spath}: effects.{ename}: expected 'none' or a mapping of parameters")
        values[f"effects.{ename}.on"] = 1.0
        sources[f"effects.{ename}.on"] = "profile"
        eparams = dict(eparams)
        for opt in CATALOGUE[ename].options:      # named alternatives -> their codes
            if opt.name in eparams:
                choice = eparams.pop(opt.name)
                try:
                    code = CATALOGUE[ename].code(opt.name, str(choice))
                except ValueError as e:
                    raise ProfileError(f"{spath}: effects.{ename}.{opt.name}: {e}") from None
                values[f"effects.{ename}.{opt.name}"] = float(code)
                sources[f"effects.{ename}.{opt.name}"] = "profile"
        for pkey, leaf in flatten(eparams, spath, f"effects.{ename}").items():
            full = f"effects.{ename}.{pkey}"
            if full not in model.params:
                raise ProfileError(f"{spath}: {full}: unknown parameter of effect '{ename}'")
            values[full] = param_leaf(leaf, spath, full, model.params.get(full))
            sources[full] = str(leaf["source"])

    missing = [p.name for p in model.params if p.default is None and p.name not in values]
    if missing:
        raise ProfileError(f"{spath}: params.{missing[0]}: missing required parameter"
                           + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    return Profile(path=path, raw=raw, model=model, values=values, sources=sources,
                   tunables=tunables)
