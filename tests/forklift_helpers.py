"""Shared helpers of the forklift tests: load the profile, run the plant over a cycle."""

from __future__ import annotations

import numpy as np

from hil.profiles import load_profile
from plant.rigs import forklift as F

O = {n: i for i, n in enumerate(F.OUTPUTS)}


def profile():
    return load_profile("forklift")


def run(U, overrides=None, n_sub=None, pr=None, dt=None):
    """Run the plant from its initial state; returns (Y, p, y0)."""
    pr = pr or profile()
    dt = dt or pr.dt
    n_sub = n_sub or int(round(1e-3 / dt))
    p = pr.param_vector(overrides)
    x = F.init(p)
    y0 = F.initial_outputs(p)
    Y = np.zeros((len(U), F.N_OUT))
    F.simulate(x, np.ascontiguousarray(U, dtype=float), p, dt, n_sub, Y)
    return Y, p, y0


def const(n, speed=0.0, valve=0.0):
    U = np.zeros((n, 2))
    U[:, 0] = speed
    U[:, 1] = valve
    return U
