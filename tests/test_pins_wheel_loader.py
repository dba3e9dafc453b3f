"""The wheel loader's own behaviour, each pinned by a computation that does not go through
the rig's component code: the accumulator's gas law and the energy it stores on an ERS
charge, the directional valve's opening law, the load-holding check valve.

Parameters come from the profile (geometry, Cd, oil); the laws are written here: the paper's
polytropic exponent kappa = 1.3 (Rudzki 2025 eq 18), the turbulent orifice
dp = rho/2 (Q/(Cd A))^2 (eq 13), a land area linear in the spool command.
"""

import math

import numpy as np
import pytest

from hil.profiles import load_profile
from plant.rigs import wheel_loader as wl

O = {n: i for i, n in enumerate(wl.OUTPUTS)}
KAPPA_PAPER = 1.3
PUMP_TEST = 34 / 64            # the paper's tests ran at 34 L/min of the 64 L/min pump
U_PART = 0.7                   # the part opening of the valve-law test
STIFF = {"effects.fluid_compliance.on": 0.0, "effects.base_compliance.on": 0.0}


@pytest.fixture(scope="module")
def prof():
    return load_profile("wheel_loader")


def _run(prof, over, U):
    p = prof.param_vector(over)
    n_sub = int(round(1e-3 / prof.dt))
    x = wl.init(p)
    Y = np.zeros((len(U), wl.N_OUT))
    wl.simulate(x, np.ascontiguousarray(U, dtype=float), p, 1e-3 / n_sub, n_sub, Y)
    return Y, wl.initial_outputs(p, U[0])


def _areas(v):
    A_cap = math.pi / 4 * v["cyl.D"] ** 2
    return A_cap, A_cap - math.pi / 4 * v["cyl.d"] ** 2


def test_ers_charge_pressure_and_energy_follow_p_v_kappa_from_the_stroke(prof):
    """Phase A of the ERS cycle: the boom at the top with 1400 kg, the ERS section opens, the
    valve neutral. The oil the cap ends push out goes into the accumulator; its volume is
    counted here from the stroke (n A_cap per metre, less what the cap oil's own compression
    keeps, V/Be dp, oil compliance at the paper's Ec), so that the pre-charge gas gives
    p = p0 (V0/(V0 - dV))^1.3 and stores E = (p V_gas - p0 V0)/(1.3 - 1). Today the rig
    agrees to 0.09 % in pressure and 0.12 % in energy (bounds 1 %); kappa = 1.4 would be
    7 % in pressure."""
    v = prof.values
    U = np.zeros((6000, 3))
    U[:, 1] = 1.0
    U[:, 2] = PUMP_TEST
    Y, y0 = _run(prof, {"load.m": 1400.0, "init.x0": v["cyl.stroke"], **STIFF}, U)
    n = v["cyl.n"]
    A_cap, _ = _areas(v)
    V0, p0 = v["acc.V0"], v["acc.p0"]
    Yf = np.vstack([y0, Y])
    dl = Yf[:, O["dl"]]
    p3 = Yf[:, O["p3"]]
    V_cap = n * (v["cyl.V0_cap"] + A_cap * dl) + math.pi / 4 * v["line.L2.D"] ** 2 * v["line.L2.L"]
    dV = np.cumsum(-n * A_cap * np.diff(dl) - 0.5 * (V_cap[1:] + V_cap[:-1]) * np.diff(p3) / v["fluid.Ec"])
    assert dV[-1] > 0.3 * V0                        # a real charge, the boom sank 0.16 m
    assert dl[-1] < dl[0] - 0.1
    p_pred = p0 * (V0 / (V0 - dV)) ** KAPPA_PAPER
    k = dV > 0.05 * V0
    assert np.max(np.abs(Y[k, O["p_acc"]] / p_pred[k] - 1.0)) < 0.01
    # at the end the accumulator and the cap ends are at one pressure (the charge has ended)
    assert Y[-1, O["p_acc"]] == pytest.approx(Y[-1, O["p3"]], rel=0.01)
    E_pred = (p_pred[-1] * (V0 - dV[-1]) - p0 * V0) / (KAPPA_PAPER - 1.0)
    assert Y[-1, O["E_acc"]] == pytest.approx(E_pred, rel=0.01)


def test_pressure_drop_of_the_p_a_land_is_linear_in_the_opening(prof):
    """A steady lift of 500 kg at 34 L/min, spool at 0.7 and at 1.0 (the open-centre gallery
    is closed above u_c = 0.05, the relief does not crack: the whole pump flow goes P->A in
    both). At the same stroke and speed the hoses, the fitting and the load are the same, so
    the difference of p1 - p3 between the two openings is the P->A land's alone:
    rho/2 (Q/Cd)^2 (1/A(0.7)^2 - 1/A(1)^2), A(u) = a_PA u + A_leak. Today 24.06 bar against
    23.98 bar (0.3 %, bound 2 %);
    a quadratic opening law would give about 74 bar."""
    v = prof.values
    n = v["cyl.n"]
    A_cap, _ = _areas(v)
    stroke = v["cyl.stroke"]
    mid = {}
    for u in (U_PART, 1.0):
        U = np.zeros((8000, 3))
        U[:, 0] = u
        U[:, 2] = PUMP_TEST
        Y, _ = _run(prof, {"load.m": 500.0, "init.x0": 0.05 * stroke, **STIFF}, U)
        k = (Y[:, O["dl"]] > 0.3) & (Y[:, O["dl"]] < 0.4)
        assert k.sum() > 500                          # it passed mid-stroke at ~0.1 m/s
        assert Y[k, O["Q_relief"]].max() == 0.0
        mid[u] = Y[k].mean(axis=0)
    v_cyl = 0.5 * (mid[U_PART][O["v_cyl"]] + mid[1.0][O["v_cyl"]])
    assert mid[U_PART][O["v_cyl"]] == pytest.approx(mid[1.0][O["v_cyl"]], rel=1e-3)  # same flow
    Q = n * A_cap * v_cyl
    assert Q == pytest.approx(PUMP_TEST * v["pump.Q_max"], rel=0.01)
    a, A_leak, Cd, rho = v["valve.a_PA"], v["valve.A_leak"], v["valve.Cd"], v["fluid.rho"]
    expect = rho / 2 * (Q / Cd) ** 2 * (1 / (U_PART * a + A_leak) ** 2 - 1 / (a + A_leak) ** 2)
    got = (mid[U_PART][O["p1"]] - mid[U_PART][O["p3"]]) - (mid[1.0][O["p1"]] - mid[1.0][O["p3"]])
    assert got == pytest.approx(expect, rel=0.02)


def test_load_holding_check_valve_holds_the_boom_with_the_spool_cracked_open(prof):
    """Spool at +0.02 (P->A land open 2 %, the open-centre gallery still open, so the pump's
    34 L/min go to tank at ~2 bar) with 1400 kg held at 121 bar: the section's check valve
    stops the cap oil from flowing back A->P. The boom may sink only by the leakage of the
    closed lands (A->T and the ERS section, each A_leak): at most Cd A_leak sqrt(2 p3/rho)
    each, 0.12 mm in 3 s. Today 0.073 mm. Without the check valve the cap oil leaves through
    the 0.22 mm^2 of P->A and the gallery: ~13 mm."""
    v = prof.values
    n = v["cyl.n"]
    A_cap, _ = _areas(v)
    U = np.zeros((3000, 3))
    U[:, 0] = 0.02
    U[:, 2] = PUMP_TEST
    Y, y0 = _run(prof, {"load.m": 1400.0, "init.x0": 0.35}, U)
    p3 = y0[O["p3"]]
    assert Y[:, O["p_v"]].max() < 0.05 * p3            # the pump side is far below the load
    q_leak = (v["valve.Cd"] + v["ers.Cd"]) * v["valve.A_leak"] * math.sqrt(2 * p3 / v["fluid.rho"])
    sink_max = q_leak * 3.0 / (n * A_cap)
    sink = y0[O["dl"]] - Y[:, O["dl"]].min()
    assert 0.0 <= sink < sink_max, (sink, sink_max)
