"""Double-acting hydraulic cylinder(s): n identical cylinders in parallel (the boom has two).

Cap-end chamber (pressure p3) and rod-end chamber (p4), piston position x from the retracted
stop (0 .. stroke), velocity v = dx/dt (+ extends):

    V_cap = n * (V0_cap + A_cap * x),        V_rod = n * (V0_rod + A_rod * (stroke - x))
    dV_cap/dt = n A_cap v,                   dV_rod/dt = -n A_rod v
    F = n * (p3 A_cap - p4 A_rod) - F_f(v)                               (Rudzki eq 1, 16)
    F_f = b v + Fc tanh(v / v_eps)            (nominal friction; cylinder_friction adds more)
    F_pf = (p3 A_cap + p4 A_rod) (v / v_ref + f_c tanh(v / v_eps))   (pressure_friction effect:
           seals pressed by the oil, friction rising with the load; f_c is 1 - eta_mh of eq 1)

A_cap = pi D^2/4 (eq 2), A_rod = pi (D^2 - d^2)/4. The chamber pressures follow
plant.hydraulics.chamber. End stops: the rig holds x in [0, stroke] (an inelastic stop, the
kinetic energy lost is booked); each chamber keeps its dead volume V0 (stability guard).
"""

import math

from numba import njit


@njit(cache=True)
def areas(D, d):
    """(A_cap, A_rod) [m^2] of one cylinder."""
    A_cap = 0.25 * math.pi * D * D
    return A_cap, A_cap - 0.25 * math.pi * d * d


@njit(cache=True)
def volumes(x, n, A_cap, A_rod, V0_cap, V0_rod, stroke):
    """(V_cap, V_rod) of the n cylinders together [m^3]."""
    return n * (V0_cap + A_cap * x), n * (V0_rod + A_rod * (stroke - x))


@njit(cache=True)
def friction(v, b, Fc, v_eps):
    """Nominal friction force [N] of one cylinder (viscous + regularised Coulomb)."""
    return b * v + Fc * math.tanh(v / v_eps)


@njit(cache=True)
def stribeck(v, Fc, Fs, vs, b, v_eps):
    """cylinder_friction effect: F = b v + tanh(v/v_eps) (Fc + Fs exp(-(v/vs)^2))."""
    return b * v + math.tanh(v / v_eps) * (Fc + Fs * math.exp(-(v / vs) ** 2))


@njit(cache=True)
def force(p3, p4, n, A_cap, A_rod):
    """Hydraulic force of the n cylinders [N] (before friction)."""
    return n * (p3 * A_cap - p4 * A_rod)


@njit(cache=True)
def pressure_friction(v, p3, p4, A_cap, A_rod, w_rod, v_ref, f_c, v_eps):
    """pressure_friction effect, one cylinder [N]:
    (p3 A_cap + w_rod p4 A_rod)(v/v_ref + f_c tanh(v/v_eps)).
    w_rod = 1: both chambers' pressure forces press the seals; w_rod = 0: only the cap
    chamber's (the piston seal pressed by the load-holding side). Gauge pressures below zero
    (cavitation clamp) press no seal: clipped at 0."""
    Fp = max(p3, 0.0) * A_cap + w_rod * max(p4, 0.0) * A_rod
    return Fp * (v / v_ref + f_c * math.tanh(v / v_eps))
