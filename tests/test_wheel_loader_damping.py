"""The pressure_friction effect (seal friction proportional to the pressure force, the
paper's eta_mh) and what it does to Table 5's step lowering. With the seals pressed by the
cap chamber alone (option form = cap_only, Table 5's) the damping ratio rises with the load,
as measured (log decrement 0.81, 0.85, 0.88); with both chambers' pressure forces (form =
both_chambers)
it is about flat, falling slightly; a constant viscous friction's falls (zeta ~ 1/sqrt(m)).
Also: the steady state carries it exactly."""

import math

import numpy as np
import pytest

from hil.analysis import tables_wheel_loader as t5
from hil.profiles import load_profile
from plant.hydraulics import cylinder_double
from plant.rigs import wheel_loader as wl

I = wl.SPEC.index


@pytest.fixture(scope="module")
def prof():
    return load_profile("wheel_loader")


@pytest.mark.parametrize("w_rod", [1.0, 0.0])
def test_pressure_friction_formula(w_rod):
    A_cap, A_rod = cylinder_double.areas(0.06, 0.035)
    F = cylinder_double.pressure_friction(0.05, 100e5, 20e5, A_cap, A_rod, w_rod, 2.0, 0.01, 1e-3)
    Fp = 100e5 * A_cap + w_rod * 20e5 * A_rod
    assert F == pytest.approx(Fp * (0.05 / 2.0 + 0.01 * math.tanh(50.0)), rel=1e-12)
    assert cylinder_double.pressure_friction(-0.05, 100e5, 20e5, A_cap, A_rod, w_rod, 2.0, 0.01,
                                             1e-3) == pytest.approx(-F)
    # a cavitating chamber presses no seal
    assert cylinder_double.pressure_friction(0.05, -0.5e5, 0.0, A_cap, A_rod, w_rod, 2.0, 0.0, 1e-3) == 0.0


@pytest.mark.parametrize("form, w_rod", [("both_chambers", 1.0), ("cap_only", 0.0)])
@pytest.mark.parametrize("u", [0.8, -0.8])
def test_steady_state_force_balance_with_pressure_friction(prof, u, form, w_rod):
    p = prof.param_vector({"load.m": 500.0, "effects.cylinder_friction.on": 0.0,
                           "effects.pressure_friction.on": 1.0,
                           "effects.pressure_friction.v_ref": 1.0,
                           "effects.pressure_friction.f_c": 0.02,
                           "effects.pressure_friction.form":
                               wl.SPEC.option_code("pressure_friction", "form", form)})
    x = 0.35
    out = np.zeros(7)
    wl.steady_state(p, u, 34 / 64, x, out)
    p3, p4, v = out[2], out[3], out[4]
    n = p[I("cyl.n")]
    A_cap, A_rod = cylinder_double.areas(p[I("cyl.D")], p[I("cyl.d")])
    from plant import boom
    a, rc, ph = p[I("boom.a")], p[I("boom.rc")], p[I("boom.phi_off")]
    th = boom.angle(p[I("boom.l_min")] + x, a, rc, ph)
    M1 = p[I("boom.m")] * p[I("boom.r_cg")] + 500.0 * p[I("load.R")]
    Fload = p[I("env.g")] * M1 * math.cos(th) / boom.lever(th, a, rc, ph)
    Ff = n * cylinder_double.friction(v, p[I("cyl.b")], p[I("cyl.Fc")], p[I("cyl.v_eps")])
    Ff += n * cylinder_double.pressure_friction(v, p3, p4, A_cap, A_rod, w_rod, 1.0, 0.02,
                                                p[I("effects.pressure_friction.v_eps")])
    assert n * (p3 * A_cap - p4 * A_rod) - Ff == pytest.approx(Fload, rel=1e-9)
    assert abs(Ff) > 0.02 * Fload            # the effect is really there


def _zeta(prof, load, friction):
    p = prof.param_vector({"load.m": load})
    p[I("cyl.b")] = 0.0
    p[I("cyl.Fc")] = 0.0
    if friction.startswith("pressure"):
        p[I("effects.pressure_friction.on")] = 1.0
        p[I("effects.pressure_friction.v_ref")] = 1.5
        p[I("effects.pressure_friction.form")] = wl.SPEC.option_code(
            "pressure_friction", "form", "cap_only" if friction == "pressure_cap" else "both_chambers")
        p[I("effects.cylinder_friction.on")] = 0.0
    else:
        p[I("effects.pressure_friction.on")] = 0.0
        p[I("effects.cylinder_friction.on")] = 1.0
        p[I("effects.cylinder_friction.b")] = 5000.0
        p[I("effects.cylinder_friction.Fc")] = 0.0
        p[I("effects.cylinder_friction.Fs")] = 0.0
    o = t5._osc(p, prof.dt)
    assert o is not None
    return o


def test_damping_ratio_against_load_for_each_friction_form(prof):
    """The measured decrement rises x1.09 from G1 to G3. The cap chamber's pressure force
    grows with the load; the rod chamber's (about 20-24 bar after the pulse at every load)
    does not, so counting it makes the friction less load-proportional."""
    lo, hi = _zeta(prof, 0.0, "pressure_cap"), _zeta(prof, 600.0, "pressure_cap")
    assert hi["T"] > 1.3 * lo["T"]                                # the load slows the mode
    assert hi["zeta"] > 1.04 * lo["zeta"]                         # cap chamber only: rises
    blo, bhi = _zeta(prof, 0.0, "pressure_both"), _zeta(prof, 600.0, "pressure_both")
    assert 0.90 * blo["zeta"] < bhi["zeta"] < blo["zeta"]         # both chambers: about flat
    vlo, vhi = _zeta(prof, 0.0, "viscous"), _zeta(prof, 600.0, "viscous")
    assert vhi["zeta"] < 0.8 * vlo["zeta"]                        # constant viscous: falls


def test_shared_flow_floor_against_a_brute_force_search():
    """The lifting pair's floor for one flow per opening and one piston area (Table 4):
    the reported in-sample fit is the least-squares optimum at its weight (no area on a fine
    grid does better, the flows then being the weighted means), its errors are the errors of
    that fit computed here by hand, and the per-column figure is each held case against the
    mean of the other two loads at its opening."""
    from hil.analysis.tables_wheel_loader import T4, shared_flow_floor
    f = shared_flow_floor()
    Q = np.array([[T4[f"{g}{j}"][4] for j in "ABCD"] for g in "123"])
    v = np.array([[T4[f"{g}{j}"][2] for j in "ABCD"] for g in "123"]) * 0.006
    w = f["in_sample"]["w"]

    def at(A):
        q = []
        for j in range(4):              # each opening's flow on a fine grid
            x = np.linspace(Q[:, j].min() * 0.7, Q[:, j].max() * 1.3, 20001)[:, None]
            c = np.sum(w * ((x - Q[:, j]) / Q[:, j]) ** 2 + (1 - w) * ((x / A - v[:, j]) / v[:, j]) ** 2, axis=1)
            q.append(float(x[np.argmin(c), 0]))
        q = np.array(q)
        cost = float(np.sum(w * ((q - Q) / Q) ** 2 + (1 - w) * ((q / A - v) / v) ** 2))
        return cost, q
    A = f["in_sample"]["A_cm2"]
    c0, q0 = at(A)
    assert all(at(a)[0] >= c0 - 1e-9 for a in np.linspace(40.0, 70.0, 61))
    assert np.mean(np.abs(q0 - Q) / Q) == pytest.approx(f["in_sample"]["err_Q1"], abs=2e-4)
    assert np.mean(np.abs(q0 / A - v) / v) == pytest.approx(f["in_sample"]["err_v1"], abs=2e-4)
    # the one-value-per-opening figure, by hand for every held case
    loo = np.mean([abs(Q[i, j] - np.mean(np.delete(Q[:, j], i))) / Q[i, j]
                   for i in range(3) for j in range(4)])
    assert f["loo_one_value_per_opening_per_column"]["Q1"] == pytest.approx(loo, rel=1e-12)
    # held-out cases are predicted worse than the fitted ones
    assert min(f["loo"]["err_Q1"], f["loo"]["err_v1"]) > max(f["in_sample"]["err_Q1"], f["in_sample"]["err_v1"])
