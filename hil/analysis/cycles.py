"""Reference command cycles for the rigs (offline: tables, tests, benchmarks, the reference
controller may reuse them). A cycle is ``(t, U)``: the row times [s] and the input rows in
the rig's input order (SI), one row per output sample.

Forklift inputs: ``speed_ref`` [rad/s], ``valve_open`` [-].
"""

from __future__ import annotations

import math

import numpy as np

RPM = 2.0 * math.pi / 60.0


def forklift_lift_cycle(speed_rpm: float = 3000.0, t_acc: float = 1.0, t_const: float = 6.0,
                        t_dec: float = 1.0, t_pre: float = 0.1, t_post: float = 0.5,
                        row_dt: float = 1e-3, lower: bool = False):
    """One lift (or, with ``lower``, one lowering) of the forklift.

    Sequence (the paper's signal builder: acceleration, constant speed, deceleration):
    valve opens at t = 0 with the pump at rest; after ``t_pre`` the speed reference ramps
    linearly to ``speed_rpm`` in ``t_acc``, holds for ``t_const``, ramps down to zero in
    ``t_dec``; the valve closes ``t_post`` after the speed reference reached zero and the row
    table ends 0.1 s later. Lowering uses the negative speed (the machine runs as a motor).

    Returns (t, U) with U[:, 0] = speed_ref [rad/s], U[:, 1] = valve_open [-]; row k holds the
    command over (t[k] - row_dt, t[k]].
    """
    w = (-1.0 if lower else 1.0) * speed_rpm * RPM
    t_end_ramp = t_pre + t_acc + t_const + t_dec
    t_close = t_end_ramp + t_post
    n = int(round((t_close + 0.1) / row_dt))
    t = (np.arange(n) + 1) * row_dt
    tc = t - 0.5 * row_dt                      # command at the middle of the row's interval
    s = np.zeros(n)
    a = (tc - t_pre) / t_acc
    s = np.where((tc > t_pre) & (tc <= t_pre + t_acc), a, s)
    s = np.where((tc > t_pre + t_acc) & (tc <= t_pre + t_acc + t_const), 1.0, s)
    d = (t_end_ramp - tc) / t_dec
    s = np.where((tc > t_pre + t_acc + t_const) & (tc <= t_end_ramp), d, s)
    U = np.zeros((n, 2))
    U[:, 0] = w * np.clip(s, 0.0, 1.0)
    U[:, 1] = np.where(tc <= t_close, 1.0, 0.0)
    return t, U
