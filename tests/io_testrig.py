"""A tiny forklift-shaped rig for the io/replay tests while the real plants are not there.

Not a mock: a real RigModel with a compiled (numba) step, run by the same Plant/simulate
path as the real rigs. Inputs speed_ref [rad/s], valve_open [-]; channels speed [rad/s],
p_cyl [Pa], x_fork [m]:

    domega/dt = (speed_ref - omega) / tau
    dp/dt     = Be / (V0 + A x) * (valve_open * D omega / (2 pi) - A v - K_l p)
    m dv/dt   = A p - m g - b v,     dx/dt = v,   x >= 0

semi-implicit Euler (v first, then x and p with the new v).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit

from plant.params import Param, ParamTable
from plant.rig import RigModel

TABLE = ParamTable([
    Param("solver.dt", "s", "fixed step", positive=True, default=1e-4),
    Param("drive.tau", "s", "speed loop time constant", positive=True, default=0.05),
    Param("pump.D", "m^3/rev", "displacement", positive=True, default=13.3e-6),
    Param("fluid.Be", "Pa", "bulk modulus", positive=True, default=1.0e9),
    Param("cyl.V0", "m^3", "dead volume", positive=True, default=1e-3),
    Param("cyl.A", "m^2", "piston area", positive=True, default=2.8e-3),
    Param("cyl.K_l", "m^3/(s*Pa)", "leakage", min=0.0, default=2e-12),
    Param("load.m", "kg", "moving mass", positive=True, default=970.0),
    Param("load.b", "N*s/m", "viscous friction", min=0.0, default=2e4),
    Param("load.g", "m/s^2", "gravity", positive=True, default=9.81),
    Param("init.x", "m", "initial fork height", min=0.0, default=0.1),
])
_I = {p.name: i for i, p in enumerate(TABLE.params)}
TAU, D, BE, V0, A, KL, M, B, G, X0 = (_I[k] for k in (
    "drive.tau", "pump.D", "fluid.Be", "cyl.V0", "cyl.A", "cyl.K_l", "load.m", "load.b",
    "load.g", "init.x"))


@njit(cache=True)
def init(p):
    x = np.zeros(4)
    x[1] = p[M] * p[G] / p[A]
    x[2] = p[X0]
    return x


@njit(cache=True)
def step(x, u, p, dt, y):
    om, pc, xf, v = x[0], x[1], x[2], x[3]
    om += dt * (u[0] - om) / p[TAU]
    v += dt * (p[A] * pc - p[M] * p[G] - p[B] * v) / p[M]
    xf += dt * v
    if xf < 0.0:
        xf = 0.0
        if v < 0.0:
            v = 0.0
    q = u[1] * p[D] * om / (2.0 * math.pi)
    pc += dt * p[BE] / (p[V0] + p[A] * xf) * (q - p[A] * v - p[KL] * pc)
    if pc < 0.0:
        pc = 0.0
    x[0], x[1], x[2], x[3] = om, pc, xf, v
    y[0], y[1], y[2], y[3] = om, pc, xf, v


@njit(cache=True)
def simulate(x, U, p, dt, n_sub, Y):
    y = np.zeros(Y.shape[1])
    for k in range(U.shape[0]):
        for _ in range(n_sub):
            step(x, U[k], p, dt, y)
        Y[k, :] = y


MODEL = RigModel(
    name="io_testrig", params=TABLE, states=("omega", "p_cyl", "x", "v"),
    inputs=("speed_ref", "valve_open"), outputs=("speed", "p_cyl", "x_fork", "v"),
    channels=("speed", "p_cyl", "x_fork"),
    channel_units={"speed": "rad/s", "p_cyl": "Pa", "x_fork": "m"},
    effects=(), init=init, step=step, simulate=simulate, safe_inputs=(0.0, 0.0))

BRIDGE = {
    "bitrate": 1000000,
    "frames": {
        "T_Cmd": {"id": 0x100, "direction": "command", "cycle_ms": 1, "dlc": 4, "signals": {
            "valve_open": {"start": 12, "length": 1, "input": "valve_open", "min": 0, "max": 1, "unit": "-"},
            "speed_ref": {"start": 16, "length": 16, "signed": True, "scale": 0.02, "input": "speed_ref",
                          "min": -471, "max": 471, "unit": "rad/s"}}},
        "T_Sens": {"id": 0x200, "direction": "sensor", "cycle_ms": 1, "signals": {
            "speed": {"start": 0, "length": 16, "signed": True, "scale": 0.05, "output": "speed",
                      "min": -1600, "max": 1600, "unit": "rad/s"},
            "p_cyl": {"start": 16, "length": 16, "scale": 1000, "output": "p_cyl", "min": 0,
                      "max": 6.5e7, "unit": "Pa"},
            "x_fork": {"start": 32, "length": 16, "scale": 5e-5, "output": "x_fork", "min": 0,
                       "max": 3.2, "unit": "m"},
            "tick": {"start": 48, "length": 16, "role": "tick"}}},
    },
}


def make_profile(tmp_dir=None, dt: float = 1e-4):
    """A hil.profiles.Profile for the test rig (in memory; no rig registry needed)."""
    from hil.profiles import Profile
    values = {p.name: p.default for p in TABLE}
    values["solver.dt"] = dt
    raw = {"name": "io_testrig", "rig": "io_testrig", "bridge": BRIDGE,
           "logging": {"state_rate": {"value": 1000, "unit": "Hz", "source": "test"}}}
    path = Path(tmp_dir or ".") / "io_testrig.yaml"
    if tmp_dir is not None:
        import yaml
        path.write_text(yaml.safe_dump(raw))
    return Profile(path=path, raw=raw, model=MODEL, values=values,
                   sources={k: "test rig default" for k in values})


def lift_cycle(T: float = 1e-3, duration: float = 4.0):
    """Commands of a lift-hold-lower cycle (speed ramp, valve open) on a uniform grid."""
    n = int(round(duration / T))
    t = np.arange(n) * T
    speed = np.where(t < 0.3, 0.0, np.where(t < 1.5, np.minimum((t - 0.3) * 300.0, 250.0),
                     np.where(t < 2.5, 0.0, -60.0)))
    valve = np.where((t > 0.25) & (t < 1.6) | (t > 2.6), 1.0, 0.0)
    return t, {"speed_ref": speed, "valve_open": valve}


def plant_session(profile, T: float = 1e-3, duration: float = 4.0, name: str = "generated"):
    """A session generated by the plant itself (the replay convention: measurement at t[k]
    is the output after rows 0..k-1; the first row's measurement is the initial state)."""
    from hil.io.session import Session
    t, cmds = lift_cycle(T, duration)
    U = np.column_stack([cmds[n] for n in MODEL.inputs])
    n_sub = int(round(T / profile.dt))
    plant = profile.make_plant()
    y0 = np.array([plant.x[0], plant.x[1], plant.x[2], plant.x[3]])
    Y = plant.run(U[:-1], n_sub)
    Yall = np.vstack([y0, Y])
    meas = {c: Yall[:, MODEL.output_index(c)].copy() for c in MODEL.channels}
    return Session(name=name, t=t, commands=cmds, measurements=meas, profile="io_testrig",
                   units=dict(MODEL.channel_units, speed_ref="rad/s", valve_open="-"),
                   source=name)
