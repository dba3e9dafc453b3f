"""The compiled kernels of the per-channel sensor effects (``sensor_lag``, ``sensor_offset``;
declared in plant/sensor_effects.py, which says what they do): a first-order lag and the
whole series' effects from :func:`plant.sensor_effects.sensor_vector`."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def first_order_lag(u, dt, tau, out):
    """out[k] = out[k-1] + a*(u[k] - out[k-1]), a = 1 - exp(-dt/tau); out[0] = u[0].
    NaN samples of u hold the lag's state (the sensor keeps its last reading)."""
    n = u.shape[0]
    if n == 0:
        return
    a = 1.0 - math.exp(-dt / tau)
    y = u[0]
    out[0] = y
    for k in range(1, n):
        uk = u[k]
        if uk == uk:  # not NaN
            if y != y:
                y = uk
            else:
                y = y + a * (uk - y)
        out[k] = y


@njit(cache=True)
def apply_sensor_effects(Y, dt, s):
    """Apply the sensor effects to the channel series ``Y`` (rows = samples, columns =
    channels, SI) sampled every ``dt`` seconds; ``s`` from :func:`sensor_vector`.
    Returns a new array; with both flags 0 it is an exact copy of ``Y``."""
    n, m = Y.shape
    out = Y.copy()
    lag_on = s[0] > 0.5
    off_on = s[1] > 0.5
    if lag_on:
        col = np.empty(n)
        for j in range(m):
            tau = s[2 + j]
            if tau > 0.0:
                first_order_lag(Y[:, j].copy(), dt, tau, col)
                out[:, j] = col
    if off_on:
        for j in range(m):
            off = s[2 + m + j]
            gain = s[2 + 2 * m + j]
            if off != 0.0 or gain != 1.0:
                for k in range(n):
                    out[k, j] = gain * out[k, j] + off
    return out
