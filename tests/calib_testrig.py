"""A small pump-cylinder rig for the calibration tests of the generic machinery.

Not a mock: a real RigModel with a compiled step (numba), effects from the catalogue behind
their flags, so calibration runs exactly the code path it runs on the real rigs. Shaped like
the forklift lift (inputs speed_ref [rad/s], valve_open [-]; channels speed, p_pump, p_cyl,
x_fork) but much simpler (no PMSM, no Stribeck in the nominal):

    domega/dt = (speed_ref - omega)/tau_w
    Q_p  = Vth*omega/(2 pi) - K_pl*p_pump                  (pump_leakage)
    Q_v  = valve_open * Cv * (p_pump - p_cyl)               (poppet, linearised)
    Q_r  = Kr * max(p_pump - p_relief, 0)                   (relief)
    dp_pump/dt = Be_eff/V_h * (Q_p - Q_v - Q_r)
    dp_cyl/dt  = Be_eff/(V0 + A x) * (Q_v - A v - K_cl*p_cyl)     (cylinder_leakage)
    m dv/dt = A p_cyl - m g - b0 v - F_extra(v)             (cylinder_friction)
    1/Be_eff = 1/Be + 1/E_extra                             (fluid_compliance)

Semi-implicit Euler; end stop at x = 0 (v clipped to >= 0 there).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant.effects import effect_params
from plant.params import Param, ParamTable
from plant.rig import RigModel

EFFECTS = ("cylinder_friction", "pump_leakage", "cylinder_leakage", "fluid_compliance")

TABLE = ParamTable([
    Param("solver.dt", "s", "fixed step", positive=True, default=1e-4),
    Param("pump.Vth", "m^3/rev", "displacement", positive=True, default=13.3e-6),
    Param("pump.tau_w", "s", "speed loop time constant", positive=True, default=0.05),
    Param("valve.Cv", "m^3/(s*Pa)", "linear valve conductance", positive=True, default=6.7e-10),
    Param("relief.p", "Pa", "relief setting", positive=True, default=200e5),
    Param("relief.K", "m^3/(s*Pa)", "relief conductance", positive=True, default=1e-9),
    Param("hose.V", "m^3", "pump-side volume", positive=True, default=1e-3),
    Param("cyl.A", "m^2", "piston area", positive=True, default=0.0028),
    Param("cyl.V0", "m^3", "dead volume", positive=True, default=0.5e-3),
    Param("cyl.b0", "N*s/m", "nominal viscous friction", min=0.0, default=5000.0),
    Param("load.m", "kg", "moving mass", positive=True, default=970.0),
    Param("fluid.Be", "Pa", "bulk modulus", positive=True, default=1.4e9),
    Param("g", "m/s^2", "gravity", positive=True, default=9.81),
] + effect_params(EFFECTS))

_I = {p.name: i for i, p in enumerate(TABLE.params)}
VTH, TAUW, CV, PREL, KREL = (_I["pump.Vth"], _I["pump.tau_w"], _I["valve.Cv"], _I["relief.p"],
                             _I["relief.K"])
VH, AREA, V0, B0, MASS, BE, GRAV = (_I["hose.V"], _I["cyl.A"], _I["cyl.V0"], _I["cyl.b0"],
                                    _I["load.m"], _I["fluid.Be"], _I["g"])
CF_ON, CF_FC, CF_FS, CF_VS, CF_B, CF_VEPS = (_I["effects.cylinder_friction.on"],
                                             _I["effects.cylinder_friction.Fc"],
                                             _I["effects.cylinder_friction.Fs"],
                                             _I["effects.cylinder_friction.vs"],
                                             _I["effects.cylinder_friction.b"],
                                             _I["effects.cylinder_friction.v_eps"])
PL_ON, PL_K = _I["effects.pump_leakage.on"], _I["effects.pump_leakage.K"]
CL_ON, CL_K = _I["effects.cylinder_leakage.on"], _I["effects.cylinder_leakage.K"]
FC_ON, FC_E = _I["effects.fluid_compliance.on"], _I["effects.fluid_compliance.E_extra"]

STATES = ("omega", "p_pump", "p_cyl", "x", "v")
INPUTS = ("speed_ref", "valve_open")
OUTPUTS = ("speed", "p_pump", "p_cyl", "x_fork", "v")
CHANNELS = ("speed", "p_pump", "p_cyl", "x_fork")


@njit(cache=True)
def init(p):
    x = np.zeros(5)
    x[1] = 1e5
    x[2] = p[MASS] * p[GRAV] / p[AREA]
    return x


@njit(cache=True)
def step(x, u, p, dt, y):
    omega, pp, pc, xp, v = x[0], x[1], x[2], x[3], x[4]
    be = p[BE]
    if p[FC_ON] > 0.5:
        be = 1.0 / (1.0 / be + 1.0 / p[FC_E])
    omega += dt * (u[0] - omega) / p[TAUW]
    qp = p[VTH] * omega / (2.0 * math.pi)
    if p[PL_ON] > 0.5:
        qp -= p[PL_K] * pp
    qv = u[1] * p[CV] * (pp - pc)
    qr = p[KREL] * (pp - p[PREL]) if pp > p[PREL] else 0.0
    pp += dt * be / p[VH] * (qp - qv - qr)
    if pp < 0.0:
        pp = 0.0
    qc = qv - p[AREA] * v
    if p[CL_ON] > 0.5:
        qc -= p[CL_K] * pc
    pc += dt * be / (p[V0] + p[AREA] * xp) * qc
    if pc < 0.0:
        pc = 0.0
    f = p[AREA] * pc - p[MASS] * p[GRAV] - p[B0] * v
    if p[CF_ON] > 0.5:
        f -= p[CF_B] * v + math.tanh(v / p[CF_VEPS]) * (
            p[CF_FC] + p[CF_FS] * math.exp(-(v / p[CF_VS]) ** 2))
    v += dt * f / p[MASS]
    xp += dt * v
    if xp <= 0.0:
        xp = 0.0
        if v < 0.0:
            v = 0.0
    x[0], x[1], x[2], x[3], x[4] = omega, pp, pc, xp, v
    y[0], y[1], y[2], y[3], y[4] = omega, pp, pc, xp, v


@njit(cache=True)
def simulate(x, U, p, dt, n_sub, Y):
    y = np.zeros(Y.shape[1])
    for k in range(U.shape[0]):
        for _ in range(n_sub):
            step(x, U[k], p, dt, y)
        Y[k, :] = y


MODEL = RigModel(
    name="calib_testrig", params=TABLE, states=STATES, inputs=INPUTS, outputs=OUTPUTS,
    channels=CHANNELS, channel_units={"speed": "rad/s", "p_pump": "Pa", "p_cyl": "Pa",
                                      "x_fork": "m"},
    effects=EFFECTS, init=init, step=step, simulate=simulate, safe_inputs=(0.0, 0.0))


PROFILE_YAML = """\
name: calib_testrig
rig: calib_testrig
description: small pump-cylinder rig for the calibration tests
solver:
  dt: {value: 100, unit: us, source: "convergence test: not run (test rig)"}
params:
  load:
    m: {value: 970, unit: kg, source: "test rig"}
effects: {}
channels:       # accuracy only (the test rig has no driver entries; the generator uses
                # Kobold / Kuebler-like default channels with these accuracies)
  speed: {accuracy: {value: 0.5, unit: rad/s}}
  p_pump: {accuracy: {value: 3, unit: bar}}
  p_cyl: {accuracy: {value: 3, unit: bar}}
  x_fork: {accuracy: {value: 0.1, unit: mm}}
"""


def register() -> None:
    """Make ``rig: calib_testrig`` loadable by hil.profiles (in memory only)."""
    from plant.rigs import RIGS
    RIGS.setdefault("calib_testrig", "tests.calib_testrig")
