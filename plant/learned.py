"""Learned terms: the compiled kernel (the slots and their fields: plant.learned_spec)."""

from __future__ import annotations

import math

from numba import njit

from plant.learned_spec import F_A, F_B, F_C, F_DRIFT, F_EPS, F_FORM, F_N, F_ON, F_SITE, F_TAU, N_FIELDS, N_SLOTS


@njit(cache=True)
def any_on(p, base):
    """True when a slot is in use (the rig then builds its signal vector)."""
    for j in range(N_SLOTS):
        if p[base + j * N_FIELDS + F_ON] > 0.5:
            return True
    return False


@njit(cache=True)
def form_value(s, form, n, eps):
    if form == 0:
        return s
    if form == 1:
        return s * s
    if form == 2:
        return abs(s) ** n
    if form == 3:
        return math.tanh(s / eps)
    if form == 4:
        return s * abs(s)
    r = math.sqrt(abs(s))
    return r if s >= 0.0 else -r


@njit(cache=True)
def at_site(p, base, site, sig, t):
    """The sum of the slots in use at ``site``, on the signal vector ``sig`` at time ``t``."""
    tot = 0.0
    for j in range(N_SLOTS):
        k = base + j * N_FIELDS
        if p[k + F_ON] < 0.5 or int(p[k + F_SITE] + 0.5) != site:
            continue
        f = form_value(sig[int(p[k + F_A] + 0.5)], int(p[k + F_FORM] + 0.5), p[k + F_N],
                       p[k + F_EPS])
        b = int(math.floor(p[k + F_B] + 0.5))
        if b >= 0:
            f *= sig[b]
        d = int(p[k + F_DRIFT] + 0.5)
        if d == 1:
            f *= t
        elif d == 2:
            f *= 1.0 - math.exp(-t / p[k + F_TAU])
        tot += p[k + F_C] * f
    return tot
