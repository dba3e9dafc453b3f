"""Wheel-loader hydraulic components: friction factor, orifice, accumulator law."""

import math

import numpy as np
import pytest

from plant.hydraulics import accumulator, line, orifice


@pytest.mark.parametrize("Re", [1.0, 50.0, 500.0, 1500.0, 1999.0])
def test_friction_factor_laminar_is_64_over_re(Re):
    assert line.friction_factor(Re, 1e-4) == pytest.approx(64.0 / Re, rel=1e-12)


@pytest.mark.parametrize("delta", [0.0, 1e-5, 1e-4, 1e-3, 1e-2])
@pytest.mark.parametrize("Re", [4000.0, 1e4, 1e5, 1e6])
def test_friction_factor_turbulent_matches_colebrook(Re, delta):
    Re_d = 5000.0 / delta if delta > 0 else math.inf
    if Re >= Re_d:
        pytest.skip("fully rough regime: constant, tested separately")
    f = line.friction_factor(Re, delta)
    f_ref = line.colebrook_iterated(Re, delta, 200)
    # the iterated value satisfies Colebrook itself
    x = 1.0 / math.sqrt(f_ref)
    assert x == pytest.approx(-2.0 * math.log10(delta / 3.7 + 2.51 * x / Re), rel=1e-12)
    assert f == pytest.approx(f_ref, rel=1e-4)


def test_friction_factor_fully_rough_is_constant():
    delta = 1e-2
    Re_d = 5000.0 / delta
    f_d = line.colebrook_serghides(Re_d, delta)
    for Re in (Re_d, 2 * Re_d, 100 * Re_d):
        assert line.friction_factor(Re, delta) == pytest.approx(f_d, rel=1e-12)


@pytest.mark.parametrize("delta", [0.0, 1e-4, 1e-2])
def test_friction_factor_continuous_at_every_boundary(delta):
    bounds = [2000.0, 4000.0] + ([5000.0 / delta] if delta > 0 else [])
    for b in bounds:
        lo = line.friction_factor(b * (1 - 1e-9), delta)
        hi = line.friction_factor(b * (1 + 1e-9), delta)
        assert abs(hi - lo) / lo < 1e-6, (b, lo, hi)
    # transition is the straight line between f(2000) and f(4000)
    f2, f4 = line.friction_factor(2000.0, delta), line.friction_factor(4000.0 - 1e-9, delta)
    assert line.friction_factor(3000.0, delta) == pytest.approx(0.5 * (f2 + f4), rel=1e-6)


def test_hose_pressure_drop_laminar_and_sign():
    D, L, nu, rho = 0.0127, 2.0, 30e-6, 870.0
    Q = 1e-5                    # Re ~ 33: Hagen-Poiseuille
    dp = line.pressure_drop(Q, D, L, nu, rho, 1.5e-6)
    assert dp == pytest.approx(128 * rho * nu * L * Q / (math.pi * D ** 4), rel=1e-9)
    assert line.pressure_drop(-Q, D, L, nu, rho, 1.5e-6) == pytest.approx(-dp, rel=1e-12)


def test_orifice_drop_proportional_to_q_squared():
    A, Cd, rho, nu, ReT = 10e-6, 0.7, 870.0, 30e-6, 100.0
    for Q in (1e-4, 3e-4, 5.7e-4):
        d1 = orifice.pressure_drop(Q, A, Cd, rho, nu, ReT)
        d2 = orifice.pressure_drop(2 * Q, A, Cd, rho, nu, ReT)
        assert d2 / d1 == pytest.approx(4.0, rel=1e-12)
        assert d1 == pytest.approx(rho * Q * Q / (2 * Cd * Cd * A * A), rel=1e-12)   # eq 13
        assert orifice.flow(d1, A, Cd, rho, nu, ReT) == pytest.approx(Q, rel=1e-12)


def test_orifice_laminar_branch_and_continuity():
    A, Cd, rho, nu, ReT = 10e-6, 0.7, 870.0, 30e-6, 100.0
    Dh = math.sqrt(4 * A / math.pi)
    Q_T = math.pi * nu * ReT * Dh / 4
    lo = orifice.pressure_drop(Q_T * (1 - 1e-9), A, Cd, rho, nu, ReT)
    hi = orifice.pressure_drop(Q_T * (1 + 1e-9), A, Cd, rho, nu, ReT)
    assert abs(hi - lo) / lo < 1e-6
    q = 0.3 * Q_T
    assert orifice.pressure_drop(q, A, Cd, rho, nu, ReT) == pytest.approx(
        q * 2 * rho * nu * ReT / (math.pi * Dh ** 3 * Cd ** 2), rel=1e-12)        # eq 12


def test_accumulator_polytropic_law():
    p0, V0, kap = 60e5, 2e-3, 1.3
    for Vs in (0.0, 1e-4, 5e-4, 1e-3):
        p = accumulator.pressure(Vs, 313.15, p0, V0, kap, 313.15, 0.0, 1.6e9, 1e-4, 0.1)
        assert p * (V0 - Vs) ** kap == pytest.approx(p0 * V0 ** kap, rel=1e-12)
    # stored energy = integral of p dV
    Vs = 8e-4
    vv = np.linspace(0, Vs, 20001)
    pp = [accumulator.pressure(v, 313.15, p0, V0, kap, 313.15, 0.0, 1.6e9, 1e-4, 0.1) for v in vv]
    assert accumulator.stored_energy(Vs, p0, V0, kap, 0.1) == pytest.approx(np.trapezoid(pp, vv), rel=1e-6)


def test_paper_energy_formula_and_bound():
    from hil.analysis.sweep import paper_energy_kJ, storage_bounds_kJ
    # 2 L pre-charged to 60 bar, charged to the 250 bar relief, adiabatic (n = 1.4): about 15 kJ
    iso, adi = storage_bounds_kJ(60.0, 2.0, 250.0)
    assert adi == pytest.approx(15.1, abs=0.1)
    assert iso == pytest.approx(0.1 * 60 * 2 * math.log(250 / 60), rel=1e-12)
    assert iso > adi
    V2 = 2.0 * (60 / 250) ** (1 / 1.4)
    assert paper_energy_kJ(60.0, 250.0, V2) == pytest.approx((250 * V2 - 60 * 2.0) / 0.4 / 10, rel=1e-9)


def test_accumulator_heat_effect_between_isothermal_and_adiabatic():
    """accumulator_heat: a fast compression is adiabatic (gamma), a held charge relaxes to the
    wall temperature (isothermal p V = p0 V0)."""
    p0, V0, gam, T0 = 60e5, 2e-3, 1.4, 313.15
    T = T0
    Vs = 0.0
    dt = 1e-4
    for _ in range(1000):                     # 0.1 s compression of 0.8 L, tau = 100 s
        Vg = accumulator.gas_volume(Vs, V0, 0.1)
        T += dt * accumulator.temperature_rate(T, Vg, -8e-3, gam, T0, 100.0)
        Vs += 8e-3 * dt
    p_fast = accumulator.pressure(Vs, T, p0, V0, 1.3, T0, 1.0, 1.6e9, 1e-4, 0.1)
    assert p_fast * (V0 - Vs) ** gam == pytest.approx(p0 * V0 ** gam, rel=0.01)
    for _ in range(200000):                   # hold 20 s with tau = 1 s
        T += dt * accumulator.temperature_rate(T, V0 - Vs, 0.0, gam, T0, 1.0)
    p_held = accumulator.pressure(Vs, T, p0, V0, 1.3, T0, 1.0, 1.6e9, 1e-4, 0.1)
    assert p_held * (V0 - Vs) == pytest.approx(p0 * V0, rel=1e-6)
    assert p_held < p_fast


def test_viscosity_drift_and_deadband_hooks():
    from plant.hydraulics import fluid, valve
    assert fluid.viscosity(30e-6, 1e6, 0.0, 0.5, 600.0) == 30e-6                  # off: nominal
    assert fluid.viscosity(30e-6, 0.0, 1.0, 0.5, 600.0) == pytest.approx(30e-6)
    assert fluid.viscosity(30e-6, 1e6, 1.0, 0.5, 600.0) == pytest.approx(15e-6)
    assert valve.deadband(0.05, 1.0, 0.1) == 0.0
    assert valve.deadband(0.55, 1.0, 0.1) == pytest.approx(0.5)
    assert valve.deadband(-0.55, 1.0, 0.1) == pytest.approx(-0.5)
    assert valve.deadband(0.05, 0.0, 0.1) == 0.05


@pytest.mark.parametrize("Q", [1e-5, 2e-4, 5.7e-4, 1.5e-3])
def test_hose_drop_and_slope_consistent(Q):
    D, L, nu, rho, eps = 0.00846, 8.0, 30e-6, 870.0, 1.5e-6
    d, s = line.drop_and_slope(Q, D, L, nu, rho, eps)
    assert d == pytest.approx(line.pressure_drop(Q, D, L, nu, rho, eps), rel=1e-12)
    h = 1e-6 * Q
    fd = (line.pressure_drop(Q + h, D, L, nu, rho, eps) - line.pressure_drop(Q - h, D, L, nu, rho, eps)) / (2 * h)
    assert s == pytest.approx(fd, rel=2e-3)
