"""The no_load_loss effect on the forklift plant (the drive's no-load losses: iron, windage,
switching; plant/electric/converter.py): off is nominal bit for bit, on it is drawn at the DC
link (a loss lifting and lowering, nothing else moves) with the law P_ref*(|Omega|/w_ref)^n."""

import numpy as np
import pytest

from hil.analysis.cycles import forklift_lift_cycle

from forklift_helpers import O, run

NL = "effects.no_load_loss."
W_REF = 314.159                          # rad/s, the effect's default reference (3000 rpm)


def _on(P_ref, n):
    return {NL + "on": 1.0, NL + "P_ref": P_ref, NL + "n": n}


def test_off_is_nominal_bit_for_bit():
    t, U = forklift_lift_cycle(speed_rpm=2000, t_acc=0.5, t_const=1.0, t_dec=0.5)
    Y0, _, _ = run(U)
    Y1, _, _ = run(U, {NL + "P_ref": 800.0, NL + "n": 2.0})     # parameters, flag off
    assert np.array_equal(Y0, Y1)
    assert np.all(Y0[:, O["E_no_load"]] == 0.0)


@pytest.mark.parametrize("lower", [False, True])
def test_drawn_at_the_dc_link_a_loss_lifting_and_regenerating(lower):
    """The loss adds to the electric input: lifting needs E_no_load more, lowering gives
    E_no_load less back. The mechanics and hydraulics are untouched (the speed loop holds the
    speed; the loss is booked with the converter's)."""
    t, U = forklift_lift_cycle(speed_rpm=2000, t_acc=0.5, t_const=2.0, t_dec=0.5, lower=lower)
    ov = {"init.x0": 1.2} if lower else {}
    Y0, _, y0 = run(U, ov)
    Y1, _, _ = run(U, {**ov, **_on(400.0, 1.0)})
    for ch in ("speed", "torque", "p_pump", "p_cyl", "x_fork", "E_shaft", "E_conv", "E_cu"):
        assert np.array_equal(Y0[:, O[ch]], Y1[:, O[ch]]), ch
    e_nl = Y1[-1, O["E_no_load"]]
    assert e_nl > 400.0 * 2.0 * 2000 / 3000           # at least the constant part at 2000 rpm
    d_el = Y1[-1, O["E_el"]] - Y0[-1, O["E_el"]]
    assert d_el == pytest.approx(e_nl, rel=1e-9)      # + e_nl in, whichever way the power flows
    if lower:
        assert Y0[-1, O["E_el"]] < 0 and Y1[-1, O["E_el"]] < 0   # still regenerating, less
    assert np.all(Y1[:, O["p_el"]] - Y0[:, O["p_el"]] >= 0.0)


@pytest.mark.parametrize("n", [0.0, 1.0, 2.0])
def test_speed_law(n):
    """On a constant-speed lift the loss is P_ref*(Omega/w_ref)^n of the measured speed: P_ref
    at 3000 rpm, about 0.5^n of it at 1500 rpm. Tolerance 1e-3: the speed's ripple about its
    mean on the constant part (the speed loop is still 0.6 % below its reference there)."""
    P_ref = 500.0
    rates, speeds = {}, {}
    for rpm in (1500.0, 3000.0):
        t, U = forklift_lift_cycle(speed_rpm=rpm, t_acc=0.5, t_const=2.0, t_dec=0.5)
        Y, _, _ = run(U, _on(P_ref, n))
        k0, k1 = np.searchsorted(t, 1.6), np.searchsorted(t, 2.6)   # constant speed
        rate = (Y[k1, O["E_no_load"]] - Y[k0, O["E_no_load"]]) / (t[k1] - t[k0])
        w = Y[k0 + 1:k1 + 1, O["speed"]].mean()
        assert w == pytest.approx(rpm * np.pi / 30, rel=1e-2)
        assert rate == pytest.approx(P_ref * (w / W_REF) ** n, rel=1e-3)
        rates[rpm], speeds[rpm] = rate, w
    assert rates[1500.0] / rates[3000.0] == pytest.approx(
        (speeds[1500.0] / speeds[3000.0]) ** n, rel=1e-3)
