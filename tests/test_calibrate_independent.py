"""hil calibrate on sessions from a model that is not ours (tests/calib_gen_ivp.py: scipy's
solve_ivp, its own converter and power model, other friction, leakage and compliance laws).

The generator's nominal machine is the profile's, written and solved otherwise; on the
lift-lower cycle its channels differ from the plant's by about 0.1 bar, 17 um and 19 W rms,
all inside the channels' tolerances. These cases check that such a plain imperfection is not
called an effect, and that an effect written in another law is still named with its
parameter within 25 %.
"""

import numpy as np
import pytest

from tests import calib_cases_ivp as ci
from tests.calib_cases import forklift_commands
from tests.calib_gen_ivp import CHANNELS, ForkliftIVP


def test_independent_model_is_the_same_machine_otherwise_written():
    """The generator is not a copy of the plant (its traces differ) but the same machine
    (they differ by less than the channels' tolerances): run both on a short lift."""
    from hil.profiles import load_profile
    prof = load_profile("forklift")
    cmd = forklift_commands()
    n = 1800                                    # the first lift, 3.6 s
    U = np.column_stack([cmd["speed_ref"][:n], cmd["valve_open"][:n]])
    fs = 500.0
    Yi = ForkliftIVP(prof.values).run(U, fs)
    model = prof.model
    p = prof.param_vector(None)
    n_sub = int(round(1.0 / fs / prof.dt))
    Y = np.zeros((n, len(model.outputs)))
    model.simulate(model.init(p), np.ascontiguousarray(U), p, 1.0 / fs / n_sub, n_sub, Y)
    Yp = np.vstack([Y[:1], Y[:-1]])[:, [model.output_index(c) for c in CHANNELS]]
    rms = dict(zip(CHANNELS, np.sqrt(np.mean((Yi - Yp) ** 2, axis=0))))
    # tolerance (half the stated accuracy): speed 2.5 rpm, torque 0.25 N*m, pressures 1.5 bar,
    # x_fork 0.1 mm; p_el about its tolerance of 25 W: both report it as the mean over the
    # output period, as the converter does, but the power models differ (27 W rms over
    # this ramp-heavy lift, 19 W over the whole cycle)
    limits = {"speed": 0.26, "torque": 0.25, "p_pump": 1.5e5, "p_cyl": 1.5e5, "x_fork": 1e-4,
              "p_el": 30.0}
    for c in CHANNELS:
        assert rms[c] < limits[c], (c, rms[c])
    # and not the same numbers: the pressures and the power differ beyond rounding
    assert rms["p_pump"] > 1e3 and rms["p_el"] > 1.0, rms


def test_independent_control_invents_nothing(tmp_path):
    cid, eff, secret, truth = ci.IVP_CASES[0]
    rep, _ = ci.run_ivp_case(tmp_path, cid, eff, secret)
    assert rep["verdict"] == "no_missing_effect", (rep["selected"], rep["unexplained"])
    assert rep["selected"] == [] and rep["params"] == {}


@pytest.mark.parametrize("cid", ["i_cf", "i_so"])
def test_independent_effect_found(tmp_path, cid):
    _, effect, secret, truth = next(c for c in ci.IVP_CASES if c[0] == cid)
    rep, _ = ci.run_ivp_case(tmp_path, cid, effect, secret)
    assert rep["verdict"] == "effect_found", (rep["verdict"], rep["selected"], rep["unexplained"])
    assert rep["selected"] == [effect], rep["selected"]
    for k, v in truth.items():
        got = rep["params"][f"{effect}.{k}"]["value"]
        assert abs(got / v - 1.0) <= 0.25, (k, got, v)
    sel = [c for c in rep["candidates"] if c["selected"]]
    assert len(sel) == 1 and sel[0]["validation_gain"] > 0.2


def test_independent_pump_leakage_is_named_beside_the_cylinder_leakage_it_is_not_told_from(tmp_path):
    """The generator's power-law pump leakage (i_pl): on a lift-lower cycle with the valve
    open a pump and a cylinder leakage drain one volume, and their held-out gains come within
    0.01 % (87.01 and 87.02 %). Whichever is selected, the other is named beside it in
    ``indistinguishable`` and in a warning, with the true K within 25 % (observed +1 %).
    Kills: the tie left out of the report (the choice reads as the data's), the rival's
    parameters not carried."""
    cid, effect, secret, truth = next(c for c in ci.IVP_CASES if c[0] == "i_pl")
    rep, _ = ci.run_ivp_case(tmp_path, cid, effect, secret)
    leaks = {"pump_leakage", "cylinder_leakage"}
    assert len(rep["selected"]) == 1 and rep["selected"][0] in leaks, rep["selected"]
    sel = rep["selected"][0]
    rivals = rep["indistinguishable"][sel]
    assert [r["effect"] for r in rivals] == list(leaks - {sel}), rivals
    other = rivals[0]["effect"]
    K = {sel: rep["params"][f"{sel}.K"]["value"], other: rivals[0]["params"][f"{other}.K"]}
    assert abs(K["pump_leakage"] / truth["K"] - 1.0) <= 0.25, K
    assert any(w.startswith(f"{sel}: the session does not tell it from {other}")
               for w in rep["warnings"]), rep["warnings"]


def test_independent_drift_is_named_with_its_rate(tmp_path):
    """The generator's pump leakage grows as x(1 + (1 - exp(-t/6 s))), its own law (ours:
    nu0/nu(t) with nu/nu0 = 1 + (r - 1)(1 - exp(-t/tau))). The windows find the trend and
    viscosity_drift is named, its rate (the mean change of the equivalent viscosity ratio,
    1/factor, per second) within 10 % (observed -5 %: the two laws' shapes differ), not a
    static leakage. The verdict stays unexplained: the last lowering ends on the bottom stop,
    which the session reaches some 1.5 mm earlier than the fitted model, and the stop's
    impact is far beyond every tolerance. Kills: no window test (no drift, no rate), a
    static leakage selected in the drift's place."""
    import math
    cid, effect, secret, _ = next(c for c in ci.IVP_CASES if c[0] == "i_vd2")
    rep, _ = ci.run_ivp_case(tmp_path, cid, effect, secret)
    assert rep["selected"][:1] == ["viscosity_drift"], rep["selected"]
    d = rep["drift"]["viscosity_drift"]
    assert d["trend"] and d["significant"] and d["selected"]
    t_end = 13.8
    factor = 1.0 + 1.0 * (1.0 - math.exp(-t_end / 6.0))
    truth = (1.0 / factor - 1.0) / t_end
    assert abs(d["rate"] / truth - 1.0) < 0.10, (d["rate"], truth)
    assert not any(c["selected"] for c in rep["candidates"]
                   if c["effect"] in ("pump_leakage", "cylinder_leakage"))
