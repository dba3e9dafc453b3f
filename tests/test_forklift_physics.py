"""Forklift plant physics: equilibrium, pump flow, end stops, relief, regeneration, ledger."""

import math

import numpy as np
import pytest

from hil.analysis.cycles import RPM, forklift_lift_cycle
from plant.ledger import closure
from plant.rigs import forklift as F

from forklift_helpers import O, const, profile, run


def _mass(pr, payload=None):
    v = pr.values
    return (v["load.payload"] if payload is None else payload) + v["load.tare"] \
        + v["load.piston"] + v["load.extra"]


@pytest.mark.parametrize("payload", [0.0, 920.0])
def test_static_equilibrium_after_a_lift_pressure_is_weight_over_area(payload):
    pr = profile()
    t, U = forklift_lift_cycle(speed_rpm=2000, t_acc=0.5, t_const=2.0, t_dec=0.5, t_post=0.05)
    U = np.vstack([U, const(12000)])          # valve closed, 12 s to settle
    Y, p, _ = run(U, {"load.payload": payload})
    w = _mass(pr, payload) * pr.values["env.g"]
    assert Y[-1, O["x_fork"]] > 0.3
    assert Y[-1, O["p_cyl"]] == pytest.approx(w / pr.values["cyl.A"], rel=2e-3)
    assert abs(Y[-1, O["v_fork"]]) < 1e-4


def test_initial_state_above_the_bottom_holds_the_load_in_equilibrium():
    pr = profile()
    Y, p, _ = run(const(2000), {"init.x0": 0.8})
    w = _mass(pr) * pr.values["env.g"]
    assert np.allclose(Y[:, O["p_cyl"]], w / pr.values["cyl.A"], rtol=1e-9)
    assert np.allclose(Y[:, O["x_fork"]], 0.8, rtol=0, atol=1e-9)


def test_pump_flow_is_displacement_times_speed_times_eta_vol():
    pr = profile()
    t, U = forklift_lift_cycle(speed_rpm=2400, t_acc=0.5, t_const=3.0, t_dec=0.5)
    Y, p, _ = run(U)
    k = np.searchsorted(t, 3.0)                # constant-speed part
    omega = Y[k, O["speed"]]
    q_expect = omega * pr.values["pump.Vth"] / (2 * math.pi) * pr.values["pump.eta_vol"]
    assert Y[k, O["Q_pump"]] == pytest.approx(q_expect, rel=1e-3)
    # and in steady lifting the fork moves at Q/A (compression negligible at constant pressure)
    v = Y[k - 200:k + 200, O["v_fork"]].mean()
    assert v == pytest.approx(q_expect / pr.values["cyl.A"], rel=5e-3)


def test_ledger_closes_over_a_full_lift():
    t, U = forklift_lift_cycle(t_const=6.56, t_post=0.05)
    Y, p, y0 = run(U)
    c = closure(F.LEDGER, F.OUTPUTS, y0, Y[-1])
    assert c["inputs"] > 7e4
    assert abs(c["relative"]) < 5e-3, c
    # every loss is a dissipation
    for n in F.LEDGER.losses:
        assert c["terms"][n] >= -1e-6, (n, c["terms"][n])


def test_ledger_closes_over_lift_hold_lower_with_effects_on():
    t1, U1 = forklift_lift_cycle(speed_rpm=2500, t_acc=0.5, t_const=3.0, t_dec=0.5, t_post=0.05)
    t2, U2 = forklift_lift_cycle(speed_rpm=2500, t_acc=0.5, t_const=2.5, t_dec=0.5, t_post=0.05,
                                 lower=True)
    U = np.vstack([U1, const(500), U2])
    ov = {"effects.cylinder_friction.on": 1, "effects.cylinder_friction.Fc": 300.0,
          "effects.cylinder_friction.b": 2000.0, "effects.pump_leakage.on": 1,
          "effects.pump_leakage.K": 2e-12, "effects.cylinder_leakage.on": 1,
          "effects.cylinder_leakage.K": 1e-13, "effects.fluid_compliance.on": 1,
          "effects.fluid_compliance.E_extra": 3e9, "effects.no_load_loss.on": 1,
          "effects.no_load_loss.P_ref": 300.0, "effects.no_load_loss.n": 1.0}
    Y, p, y0 = run(U, ov)
    c = closure(F.LEDGER, F.OUTPUTS, y0, Y[-1])
    assert abs(c["residual"]) < 5e-3 * max(abs(c["losses"]), abs(c["stored_change"]))
    assert c["terms"]["E_cyl_leak"] > 0 and c["terms"]["E_pump_vol"] > 0
    assert c["terms"]["E_no_load"] > 0.01 * c["losses"]      # the term matters here


def test_end_stop_holds_at_the_top_and_the_relief_valve_limits_pressure():
    pr = profile()
    t, U = forklift_lift_cycle(speed_rpm=3000, t_acc=0.5, t_const=9.5, t_dec=0.5)
    Y, p, _ = run(U)
    L = pr.values["cyl.L"]
    x = Y[:, O["x_fork"]]
    assert x.max() <= L + 1e-12
    at_top = x >= L - 1e-9
    assert at_top.sum() > 1000                      # it reached the stop and stayed there
    assert np.all(np.diff(np.flatnonzero(at_top)) == 1)
    k = np.searchsorted(t, 9.0)
    # pump still turning against the stop: all of its flow leaves through the relief valve
    p_crack = pr.values["relief.p_crack"]
    q = Y[k, O["Q_pump"]]
    assert Y[k, O["Q_relief"]] == pytest.approx(q, rel=2e-2)
    p_expect = p_crack + q / pr.values["relief.k_open"]
    assert Y[k, O["p_pump"]] == pytest.approx(p_expect, rel=1e-2)
    assert Y[:, O["p_pump"]].max() < p_crack + pr.values["relief.Q_max"] / pr.values["relief.k_open"]
    assert Y[-1, O["E_relief"]] > 0


def test_bottom_end_stop_holds_when_lowering_too_far():
    t, U = forklift_lift_cycle(speed_rpm=1500, t_acc=0.5, t_const=8.0, t_dec=0.5, lower=True)
    Y, p, _ = run(U, {"init.x0": 0.3})
    x = Y[:, O["x_fork"]]
    assert x.min() >= 0.0
    assert np.all(x[np.searchsorted(t, 5.0):] == 0.0)
    assert Y[:, O["p_pump"]].min() >= profile().values["fluid.p_min"] - 1e-6


def test_relief_limits_pressure_with_the_valve_closed():
    pr = profile()
    t, U = forklift_lift_cycle(speed_rpm=1000, t_acc=0.2, t_const=2.0, t_dec=0.2)
    U[:, 1] = 0.0                                    # poppet closed: the pump is dead-headed
    Y, p, _ = run(U)
    pp = Y[:, O["p_pump"]]
    q = 1000 * RPM * pr.values["pump.Vth"] / (2 * math.pi) * pr.values["pump.eta_vol"]
    assert pp.max() <= pr.values["relief.p_crack"] + 1.05 * q / pr.values["relief.k_open"]
    assert pp.max() > pr.values["relief.p_crack"]
    assert np.all(Y[:, O["p_cyl"]] == 0.0) and np.all(Y[:, O["x_fork"]] == 0.0)


def test_lowering_regenerates_negative_electric_power():
    t, U = forklift_lift_cycle(speed_rpm=3000, t_acc=1.0, t_const=3.0, t_dec=1.0, lower=True)
    Y, p, y0 = run(U, {"init.x0": 1.6})
    k0, k1 = np.searchsorted(t, 2.0), np.searchsorted(t, 4.0)
    assert np.all(Y[k0:k1, O["speed"]] < -300)
    assert np.all(Y[k0:k1, O["p_el"]] < -1000)       # generating several kW
    assert Y[-1, O["E_el"]] < -0.3 * (y0[O["E_pot"]] - Y[-1, O["E_pot"]])
    assert np.all(Y[k0:k1, O["v_fork"]] < 0)


def test_effects_off_is_nominal_bit_for_bit_and_on_changes_the_result():
    t, U = forklift_lift_cycle(speed_rpm=2000, t_acc=0.5, t_const=1.0, t_dec=0.5)
    Y0, _, _ = run(U)
    Y1, _, _ = run(U, {"effects.pump_leakage.K": 5e-12, "effects.cylinder_friction.Fc": 500.0})
    assert np.array_equal(Y0, Y1)                    # parameters without the flag: no effect
    Y2, _, _ = run(U, {"effects.pump_leakage.on": 1, "effects.pump_leakage.K": 5e-12})
    assert Y2[-1, O["x_fork"]] < Y0[-1, O["x_fork"]] - 1e-3


def test_viscosity_drift_scales_the_laminar_leakages_by_nu0_over_nu():
    """The oil warming: nu(t) = nu0*(1 + (r - 1)*(1 - exp(-t/tau))), and every laminar leakage
    (the pump's volumetric loss, the leakage effects) as nu0/nu(t). Off is the nominal bit
    for bit; on, the pump flow in steady lifting is Q_th - (1 - eta_vol)*Q_th*nu0/nu(t) (a
    drift applied to the wrong term, or with the ratio inverted, moves it by percent), and
    the ledger still closes with the growing loss booked."""
    pr = profile()
    t, U = forklift_lift_cycle(speed_rpm=2400, t_acc=0.5, t_const=3.0, t_dec=0.5)
    Y0, _, _ = run(U)
    Y1, _, _ = run(U, {"effects.viscosity_drift.r": 0.4, "effects.viscosity_drift.tau": 1.5})
    assert np.array_equal(Y0, Y1)
    r, tau = 0.4, 1.5
    ov = {"effects.viscosity_drift.on": 1, "effects.viscosity_drift.r": r,
          "effects.viscosity_drift.tau": tau}
    Y2, _, y0 = run(U, ov)
    k = np.searchsorted(t, 3.0)                # constant-speed part
    omega = Y2[k, O["speed"]]
    tk = Y2[k, O["t"]]
    nu = 1.0 + (r - 1.0) * (1.0 - math.exp(-tk / tau))
    q_th = omega * pr.values["pump.Vth"] / (2 * math.pi)
    q_expect = q_th - (1.0 - pr.values["pump.eta_vol"]) * q_th / nu
    # the outlet flow is evaluated on the step's mean speed and time: 1e-4 relative
    assert Y2[k, O["Q_pump"]] == pytest.approx(q_expect, rel=1e-4)
    assert Y2[-1, O["x_fork"]] < Y0[-1, O["x_fork"]] - 5e-3
    # the leakage effects follow the same ratio: with pump_leakage on, its loss grows too
    ovl = {"effects.pump_leakage.on": 1, "effects.pump_leakage.K": 2e-12}
    Yl, _, _ = run(U, ovl)
    Yld, _, yd0 = run(U, {**ovl, **ov})
    extra_static = Y0[-1, O["x_fork"]] - Yl[-1, O["x_fork"]]
    extra_drift = Y2[-1, O["x_fork"]] - Yld[-1, O["x_fork"]]
    assert extra_drift > 1.5 * extra_static > 0.0
    c = closure(F.LEDGER, F.OUTPUTS, yd0, Yld[-1])
    assert abs(c["residual"]) < 5e-3 * max(abs(c["losses"]), abs(c["stored_change"]))
