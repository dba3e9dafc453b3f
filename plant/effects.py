"""The effect catalogue: named options a profile can switch on, each "none" by default.

As in PyBaMM's submodel options, an effect is a named switch with its own parameters. In the
parameter vector of a rig each effect ``E`` that the rig supports has a flag
``effects.E.on`` (0 = none, 1 = on) and its parameters ``effects.E.<param>``. The compiled
step tests the flag before touching anything, so switching an effect off gives the nominal
model bit for bit (tests/test_effects_nominal.py checks this).

Per-channel effects (``sensor_lag``, ``sensor_offset``) act on the measured outputs, not on
the physics; their parameters are ``effects.E.<channel>.<param>``.

Alternatives are options, not numbers (PyBaMM's ``possible_options``): an effect is "none"
(the default) or on, and an option of an effect names its choices, the first the default,
e.g. ``pressure_friction: {form: cap_only, nominal: replaced, v_ref: {...}}``. The vector
carries an option as its choice's code ``effects.E.<option>`` (0 = the first choice, ...), so
the compiled step branches on an integer; an unknown choice is refused with the list of
choices (:meth:`Effect.code`), and choices that exclude another effect are checked by
``RigSpec.validate`` (:meth:`Effect.conflict`).

Calibration (``hil.analysis.calibrate``) adds an effect by writing exactly such an entry into
the profile's ``effects:`` section.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from plant.params import Param


@dataclass(frozen=True)
class Option:
    """A named alternative of an effect: ``choices[0]`` is the default."""

    name: str
    choices: tuple[str, ...]
    description: str

    def describe(self) -> str:
        return " | ".join(f"{i} = {c}" for i, c in enumerate(self.choices))


@dataclass(frozen=True)
class Effect:
    name: str
    description: str
    params: tuple[Param, ...] = field(default_factory=tuple)
    per_channel: bool = False
    options: tuple[Option, ...] = field(default_factory=tuple)
    # (option, choice, other effect): with that choice the other effect must be "none"
    excludes: tuple[tuple[str, str, str], ...] = field(default_factory=tuple)

    def option(self, name: str) -> Option:
        for o in self.options:
            if o.name == name:
                return o
        raise KeyError(f"effect '{self.name}' has no option '{name}'"
                       + (f" (options: {', '.join(o.name for o in self.options)})"
                          if self.options else " (it has no options)"))

    def code(self, option: str, choice: str) -> int:
        """The code of ``choice`` of ``option``; ValueError naming the choices if unknown."""
        o = self.option(option)
        if choice not in o.choices:
            raise ValueError(f"unknown choice {choice!r} of option '{option}' "
                             f"(choices: {', '.join(o.choices)})")
        return o.choices.index(choice)

    def conflict(self, choices: dict[str, str], on: set[str]) -> str | None:
        """A problem when, with these option choices, an effect that is on is excluded."""
        for opt, choice, other in self.excludes:
            if choices.get(opt) == choice and other in on:
                return (f"{opt} = {choice} excludes effect '{other}' (set it to none)")
        return None

    def param_names(self, channels: tuple[str, ...] = ()) -> list[str]:
        if self.per_channel:
            return [f"effects.{self.name}.{c}.{p.name}" for c in channels for p in self.params]
        return [f"effects.{self.name}.{p.name}" for p in self.params]

    def declare(self, channels: tuple[str, ...] = ()) -> list[Param]:
        """The Params this effect adds to a rig's table (flag first, then parameters)."""
        out = [Param(f"effects.{self.name}.on", "-", f"{self.name}: 0 = none, 1 = on",
                     min=0.0, max=1.0, default=0.0)]
        targets = channels if self.per_channel else (None,)
        for c in targets:
            for p in self.params:
                name = (f"effects.{self.name}.{c}.{p.name}" if c is not None
                        else f"effects.{self.name}.{p.name}")
                out.append(Param(name, p.unit, p.description, p.min, p.max, False, p.default))
        for o in self.options:
            out.append(Param(f"effects.{self.name}.{o.name}", "-",
                             f"{o.description}: {o.describe()}", min=0.0,
                             max=float(len(o.choices) - 1), default=0.0))
        return out


CATALOGUE: dict[str, Effect] = {e.name: e for e in (
    Effect("cylinder_friction",
           "Extra cylinder friction beyond the nominal: F = b*v + tanh(v/v_eps)*(Fc + Fs*exp(-(v/vs)^2))",
           (Param("Fc", "N", "Coulomb force", min=0.0, default=0.0),
            Param("Fs", "N", "Stribeck (static excess) force", min=0.0, default=0.0),
            Param("vs", "m/s", "Stribeck velocity", min=1e-6, default=0.01),
            Param("b", "N*s/m", "viscous coefficient", min=0.0, default=0.0),
            Param("v_eps", "m/s", "regularisation velocity of sign(v) (numerical)", min=1e-9,
                  default=1e-3))),
    Effect("pump_leakage",
           "Internal pump leakage proportional to the pressure difference: Q_leak = K*(p_out - p_in)",
           (Param("K", "m^3/(s*Pa)", "leakage coefficient", min=0.0, default=0.0),)),
    Effect("cylinder_leakage",
           "Leakage across the piston (double acting: cap to rod; single acting: to drain): Q = K*dp",
           (Param("K", "m^3/(s*Pa)", "leakage coefficient", min=0.0, default=0.0),)),
    Effect("fluid_compliance",
           "Extra compliance (entrained air, hose expansion) in series with the oil: 1/Be_eff = 1/Be + 1/E_extra",
           (Param("E_extra", "Pa", "bulk modulus of the extra compliance", min=1e6, default=1e12),)),
    Effect("sensor_lag",
           "First-order lag of a measured channel: tau*dy/dt = y_true - y",
           (Param("tau", "s", "time constant", min=0.0, default=0.0),), per_channel=True),
    Effect("sensor_offset",
           "Offset and gain error of a measured channel: y = gain*y_true + offset",
           (Param("offset", "SI", "offset in the channel's SI unit", default=0.0),
            Param("gain", "-", "gain", min=0.0, default=1.0)), per_channel=True),
    Effect("valve_deadband",
           "Spool deadband: |u| < d gives no opening; above it the opening rises from zero: u' = sign(u)*(|u|-d)/(1-d)",
           (Param("d", "-", "deadband as a fraction of the command range", min=0.0, max=0.9, default=0.0),)),
    Effect("base_compliance",
           "The machine on its tyres and the ground: a spring-damper under the attachment, carrying the body mass",
           (Param("k", "N/m", "vertical stiffness", min=1.0, default=1e7),
            Param("c", "N*s/m", "vertical damping", min=0.0, default=1e4))),
    Effect("viscosity_drift",
           "Oil warming over a session: nu(t) = nu0*(1 + (r - 1)*(1 - exp(-t/tau))); the "
           "rig's viscous laws follow nu (laminar drops) or nu0/nu (laminar leakage)",
           (Param("r", "-", "final viscosity ratio nu_end/nu0", min=0.05, max=2.0, default=1.0),
            Param("tau", "s", "warming time constant", min=1.0, default=600.0))),
    Effect("accumulator_heat",
           "Gas heat exchange with the wall (thermal time constant), between adiabatic and "
           "isothermal; the wall at T0 + dT + warm*t (a warm, or warming, accumulator)",
           (Param("tau", "s", "thermal time constant", min=1e-3, default=10.0),
            Param("dT", "K", "wall temperature above the pre-charge temperature acc.T0 from the "
                  "start (a difference)", default=0.0),
            Param("warm", "K/s", "warming rate of the wall over the session", default=0.0))),
    Effect("pressure_friction",
           "Seal friction proportional to the chamber pressure force (seals pressed by the oil): "
           "F = (p_cap*A_cap [+ p_rod*A_rod])*(v/v_ref + f_c*tanh(v/v_eps))",
           (Param("v_ref", "m/s", "speed at which the viscous part equals the pressure force "
                  "(viscous friction per unit pressure force 1/v_ref)", min=1e-6, default=1e9),
            Param("f_c", "-", "Coulomb friction as a fraction of the pressure force (1 - eta_mh)",
                  min=0.0, max=0.5, default=0.0),
            Param("v_eps", "m/s", "regularisation velocity of sign(v) (numerical)", min=1e-9,
                  default=1e-3)),
           options=(Option("form", ("both_chambers", "cap_only"),
                           "which chambers' pressure forces press the seals: both, or only the "
                           "cap chamber's (piston seal pressed by the load-holding side)"),
                    Option("nominal", ("kept", "replaced"),
                           "the cylinder's nominal friction (cyl.b, cyl.Fc, ...): kept beside this "
                           "friction, or replaced by it")),
           excludes=(("nominal", "replaced", "cylinder_friction"),)),
    Effect("no_load_loss",
           "Speed-dependent no-load losses of the electric drive (motor iron and windage, converter "
           "switching and auxiliaries), drawn at the DC link: P = P_ref*(|Omega|/w_ref)^n",
           (Param("P_ref", "W", "no-load loss of motor and converter at the reference speed w_ref",
                  min=0.0, default=0.0),
            Param("n", "-", "speed exponent of the loss: 0 constant (converter switching at a fixed "
                  "frequency, auxiliaries), 1 iron hysteresis, 2 eddy currents, 3 windage",
                  min=0.0, max=3.0, default=1.0),
            Param("w_ref", "rad/s", "reference shaft speed of P_ref", min=1e-3,
                  default=314.159))),
)}


def effect_params(names: tuple[str, ...], channels: tuple[str, ...] = ()) -> list[Param]:
    """All Params of the named effects, for a rig that supports them."""
    out: list[Param] = []
    for n in names:
        out.extend(CATALOGUE[n].declare(channels))
    return out
