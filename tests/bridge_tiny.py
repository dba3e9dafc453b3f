"""A tiny real rig for the bridge tests: a first-order speed loop driving a position
through a valve, compiled with numba like the real rigs (not a mock: the bridge steps it
through plant.rig.Plant exactly as it steps the forklift).

    dw/dt = (w_ref - w) / tau          speed follows its reference
    dx/dt = valve * g * w              the fork moves only with the valve open
    dE/dt = |w| * k_e                  a token energy ledger entry (J)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from plant.params import Param, ParamTable
from plant.rig import RigModel

PARAMS = ParamTable([
    Param("solver.dt", "s", "step", positive=True, default=1e-4),
    Param("tau", "s", "speed time constant", positive=True, default=0.05),
    Param("g", "m", "fork travel per rad of shaft", positive=True, default=7e-4),
    Param("k_e", "J", "energy per rad", min=0.0, default=1.0),
])
I_TAU, I_G, I_KE = 1, 2, 3


@njit(cache=True)
def init(p):
    return np.zeros(3)


@njit(cache=True)
def step(x, u, p, dt, y):
    w_ref, valve = u[0], u[1]
    x[0] += dt * (w_ref - x[0]) / p[I_TAU]
    if valve > 0.5:
        x[1] += dt * p[I_G] * x[0]
    if x[1] < 0.0:
        x[1] = 0.0
    x[2] += dt * abs(x[0]) * p[I_KE]
    y[0] = x[0]
    y[1] = x[1]
    y[2] = x[2]


@njit(cache=True)
def simulate(x, U, p, dt, n_sub, Y):
    y = np.zeros(Y.shape[1])
    for k in range(U.shape[0]):
        for _ in range(n_sub):
            step(x, U[k], p, dt, y)
        Y[k, :] = y


MODEL = RigModel(name="tiny", params=PARAMS, states=("w", "x", "E"),
                 inputs=("speed_ref", "valve_open"), outputs=("speed", "x_fork", "E_shaft"),
                 channels=("speed", "x_fork"), channel_units={"speed": "rad/s", "x_fork": "m"},
                 effects=(), init=init, step=step, simulate=simulate, safe_inputs=(0.0, 0.0))

BRIDGE = {
    "period": {"value": 1, "unit": "ms", "source": "test"},
    "watchdog_cycles": 20,
    "resume_frames": 2,
    "counter_max_delta": 1,
    "bitrate": 500000,
    "frames": {
        "T_Cmd": {"id": 0x100, "direction": "command", "cycle_ms": 1, "dlc": 4, "signals": {
            "valve_open": {"start": 12, "length": 1, "input": "valve_open", "min": 0, "max": 1},
            "speed_ref": {"start": 16, "length": 16, "signed": True, "scale": 0.02,
                          "input": "speed_ref", "min": -471, "max": 471, "unit": "rad/s"}}},
        "T_Sens": {"id": 0x200, "direction": "sensor", "cycle_ms": 1, "signals": {
            "speed": {"start": 0, "length": 16, "signed": True, "scale": 0.05, "output": "speed",
                      "min": -1600, "max": 1600, "unit": "rad/s"},
            "x_fork": {"start": 16, "length": 16, "scale": 1e-4, "output": "x_fork",
                       "min": 0, "max": 6.5, "unit": "m"},
            "bench_state": {"start": 32, "length": 2, "role": "state"},
            "tick": {"start": 48, "length": 16, "role": "tick"}}},
        "T_Slow": {"id": 0x201, "direction": "sensor", "cycle_ms": 10, "signals": {
            "E_shaft": {"start": 0, "length": 32, "scale": 0.01, "output": "E_shaft",
                        "min": 0, "max": 4e7, "unit": "J"}}},
    },
}


def contract():
    from hil.contract.dbc import build_contract
    return build_contract("tiny", BRIDGE, inputs=MODEL.inputs, outputs=MODEL.outputs, channels=None)


def plant(dt=1e-4):
    from plant.rig import Plant
    return Plant(MODEL, PARAMS.vector({}), dt)
