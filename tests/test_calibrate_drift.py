"""Time-varying effects, effects the profile already has, and sensor effects beyond the
sensor's accuracy (hil.analysis.drift, hil.analysis.known, hil.analysis.calibrate):

- a session whose leakage grows as the oil warms comes back as ``viscosity_drift`` with its
  rate, found by a trend in windows across the session, not as a static leakage; a session
  with a static effect, or with the oil at another but constant viscosity, gets no drift;
- worn seals (more cylinder friction on the wheel loader, whose profile has that friction
  on) are found as that effect grown, with the change from the profile's value;
- a position sensor's gain far beyond the Kuebler D8's stated accuracy is not a sensor
  effect.

Each test names the mutation it kills. Sessions from hil.analysis.synthetic (the plant at
half the profile's step, through the drivers), calibrated as ``hil calibrate`` does.
"""

import math

import numpy as np
import yaml

from hil.analysis import drift as dr
from hil.analysis import fit as ft
from hil.analysis.replay import read_sensor_effects
from hil.profiles import load_profile
from hil.io.sessions import load_session
from tests import calib_cases as cc
from tests.calib_cases import _on


def _mean_rate(r, tau, t_end):
    """The report's rate: (nu(t_end)/nu0 - 1)/t_end for nu/nu0 = 1 + (r - 1)(1 - exp(-t/tau))."""
    return (r - 1.0) * (1.0 - math.exp(-t_end / tau)) / t_end


def test_leakage_growing_as_the_oil_warms_is_viscosity_drift_with_its_rate(tmp_path):
    """Forklift, the oil's viscosity halving with tau = 6 s over a 13.8 s session: the pump's
    leakage grows by 80 %. Kills: no window test (no ``drift`` report, no rate), a rate from
    the wrong law or the wrong time base (off by tens of per cent), a static leakage named
    in the drift's place."""
    r, tau = 0.5, 6.0
    rep, _ = cc.run_case("forklift", tmp_path, "vd", "viscosity_drift",
                         _on("viscosity_drift", r=r, tau=tau))
    assert rep["verdict"] == "effect_found", (rep["selected"], rep["unexplained"])
    assert rep["selected"] == ["viscosity_drift"], rep["selected"]
    d = rep["drift"]["viscosity_drift"]
    assert d["trend"] and d["significant"] and d["selected"]
    assert abs(d["t_stat"]) > d["t_crit"]
    # the windows fall with the viscosity: each window's constant ratio follows nu(t)/nu0
    # at the window's middle within 0.04 (observed 0.016 at most: the ratio changes by up
    # to 0.2 within an early window, whose constant is its average; a constant from the
    # session's start instead of window-local fits reads 0.75 in the last window, 0.19 off)
    for w in d["windows"]:
        assert w["informative"]
        truth = 1.0 + (r - 1.0) * (1.0 - math.exp(-w["t_s"] / tau))
        assert abs(w["value"] - truth) < 0.04, (w, truth)
    # the rate: the mean over the session, well determined where r and tau trade off
    # (observed within 1 %; 10 % allows another noise seed)
    t_end = 13.8
    assert d["rate_unit"] == "1/s"
    assert abs(d["rate"] / _mean_rate(r, tau, t_end) - 1.0) < 0.10, d["rate"]
    assert abs(rep["params"]["viscosity_drift.r"]["value"] / r - 1.0) < 0.15
    # a static leakage was a candidate and lost on the held-out part (the forecast)
    static = [c for c in rep["candidates"] if c["effect"] in ("pump_leakage", "cylinder_leakage")]
    sel = [c for c in rep["candidates"] if c["selected"]][0]
    assert static and max(c["validation_gain"] for c in static) < sel["validation_gain"] - 0.2


def test_a_static_leakage_gets_no_drift_verdict(tmp_path):
    """Forklift pump leakage, constant: found as pump_leakage; the drift test runs and finds
    no trend. Kills: a trend test that passes on noise (critical value or windows wrong)."""
    cid, effect, ov, truth = next(c for c in cc.FORKLIFT_CASES if c[0] == "pl_hi")
    rep, _ = cc.run_case("forklift", tmp_path, cid, effect, ov)
    assert rep["selected"] == ["pump_leakage"], rep["selected"]
    d = rep["drift"]["viscosity_drift"]
    assert not d["trend"] and not d["significant"] and not d["selected"]
    assert abs(d["t_stat"]) < d["t_crit"]


def test_oil_at_another_constant_viscosity_is_not_a_drift(tmp_path):
    """The oil at 0.6 nu0 from the start to the end (warmer than the profile says, but not
    warming): the windows find that constant in every window, and a well-fitted drift (its
    time constant at the fit range's 0.5 s, so that it is a constant from the first second
    on) is refused. Kills: windows that are not window-local (they then scatter), and the
    rule that a drift needs a trend (the drift fit would then be selectable: its held-out
    gain is far above the selection's threshold)."""
    prof_path = cc.profile_without("forklift", None, tmp_path)
    prof = load_profile(prof_path)
    from hil.analysis.synthetic import generate
    path = tmp_path / "warm.csv"
    generate(prof, cc.forklift_commands(), 500.0, path,
             overrides=_on("viscosity_drift", r=0.6, tau=1e-3), seed=11)
    prof = read_sensor_effects(prof)
    prob = ft.Problem(prof, load_session(path, prof))
    base_val = ft.robust_cost(prob.residual(prob.simulate({}), prob.val_rows))
    cand = next(c for c in ft.plant_candidates(prof, float(prob.t[-1])) if c.effect == "viscosity_drift")
    res = ft.fit_candidate(prob, cand, {}, base_val, max_nfev=10,
                           x0={"effects.viscosity_drift.r": 0.6, "effects.viscosity_drift.tau": 0.5})
    # selectable by the selection's thresholds alone (held-out gain about 0.9)
    from hil.analysis.calibrate import GAIN_MIN
    assert res.validation_gain > 3 * GAIN_MIN, res.validation_gain
    results = [res]
    trends = dr.review(prob, results, [cand], {}, base_val, lambda c, x0: None, lambda m: None)
    tr = trends["viscosity_drift"]
    # every window's constant is the session's 0.6 within 2 % (window-local fits)
    vals = [w["value"] for w in tr["windows"] if w["informative"]]
    assert len(vals) == dr.N_WINDOWS and np.all(np.abs(np.array(vals) / 0.6 - 1.0) < 0.02), vals
    assert not tr["trend"] and not tr["significant"]
    assert getattr(res, "blocked", "").startswith("not a drift")


def test_worn_seals_are_the_profiles_cylinder_friction_grown(tmp_path):
    """Wheel loader (its profile has cylinder_friction on, b = 2459 N*s/m, no Coulomb part):
    the session's seals are worn, b = 8000 N*s/m and Fc = 1500 N. Kills: effects the profile
    has left out of the candidates (the session then comes back as pressure_friction, which
    wins 78 % on the held-out part against this friction's 99.8 %), and a written profile
    that loses the friction's other parameters."""
    rep, _ = cc.run_case("wheel_loader", tmp_path, "wear", None,
                         {"effects.cylinder_friction.b": 8000.0,
                          "effects.cylinder_friction.Fc": 1500.0})
    assert rep["verdict"] == "effect_found", (rep["selected"], rep["unexplained"])
    assert rep["selected"] == ["cylinder_friction"], rep["selected"]
    sel = [c for c in rep["candidates"] if c["selected"]]
    assert len(sel) == 1 and sel[0]["kind"] == "refit"
    b = rep["params"]["cylinder_friction.b"]
    assert abs(b["value"] / 8000.0 - 1.0) < 0.15, b
    assert abs(b["profile_value"] - 2459.0) < 1.0
    assert abs(b["change"] - (8000.0 / 2459.0 - 1.0)) < 0.15 * 8000.0 / 2459.0, b
    fc = rep["params"]["cylinder_friction.Fc"]
    assert abs(fc["value"] / 1500.0 - 1.0) < 0.15, fc
    ch = rep["known_effects"]["cylinder_friction"]["cylinder_friction.b"]
    assert ch["profile_value"] == b["profile_value"] and ch["value"] == b["value"]
    # the written profile: the friction re-fitted, its unfitted parameters as they were
    raw = yaml.safe_load((tmp_path / "out_wear" / "profile.yaml").read_text())
    cf = raw["effects"]["cylinder_friction"]
    assert abs(cf["b"]["value"] / b["value"] - 1.0) < 1e-9 and "re-fitted" in cf["b"]["source"]
    assert "vs" not in cf and "v_eps" not in cf
    reloaded = load_profile(tmp_path / "out_wear" / "profile.yaml")
    assert abs(reloaded.values["effects.cylinder_friction.b"] / b["value"] - 1.0) < 1e-9


def test_a_sensor_error_far_beyond_its_accuracy_is_not_a_sensor_effect(tmp_path):
    """Wheel loader, p3 reading 60 bar high (20 times the Kobold SEN-8600's stated 3 bar): a
    sensor offset would explain it (held-out gain near 100 %) but is refused, and the
    channel is unexplained, with the reason, not a plain imperfection (a constant offset
    correlates with nothing, yet it follows that refused gain and offset). Kills: no upper
    bound on a sensor effect (sensor_offset selected), a bound not in stated accuracies
    (the pinned 8 / 12 accuracies below), and a refused sensor leaving the channel as a
    plain imperfection (the session would pass as no_missing_effect)."""
    rep, _ = cc.run_case("wheel_loader", tmp_path, "p3off60", "sensor_offset",
                         _on("sensor_offset", **{"p3.offset": 60e5, "p3.gain": 1.0}))
    assert "sensor_offset" not in rep["selected"], rep["selected"]
    so = [c for c in rep["candidates"] if c["effect"] == "sensor_offset" and c.get("channel") == "p3"]
    assert so and so[0]["validation_gain"] > 0.9
    assert "20 times the stated accuracy 3 bar" in so[0]["blocked"], so[0].get("blocked")
    assert rep["channels"]["p3"]["verdict"] == "unexplained", rep["channels"]["p3"]
    assert "refused" in rep["unexplained"]["p3"]["signature"]
    assert rep["verdict"] == "unexplained_residual"
    # the bound, in stated accuracies (10): 24 bar (8) is a sensor effect, 36 bar (12) not
    from types import SimpleNamespace
    from hil.analysis.calibrate import SENSOR_MAX_FACTOR, sensor_beyond_accuracy
    assert SENSOR_MAX_FACTOR == 10.0
    prof = read_sensor_effects(load_profile(cc.profile_without("wheel_loader", None, tmp_path)))
    prob = ft.Problem(prof, load_session(tmp_path / "p3off60.csv", prof))
    cand = ft.Candidate("sensor_offset", [
        ft.FitParam("effects.sensor_offset.p3.offset", -6e7, 6e7, False, 0.0, "Pa"),
        ft.FitParam("effects.sensor_offset.p3.gain", 0.5, 1.5, False, 1.0, "-")],
        channel="p3", kind="sensor")
    def res(offset, gain=1.0):
        return SimpleNamespace(candidate=cand, values={"effects.sensor_offset.p3.offset": offset,
                                                       "effects.sensor_offset.p3.gain": gain})
    assert sensor_beyond_accuracy(prob, res(24e5)) is None
    assert sensor_beyond_accuracy(prob, res(36e5)) is not None
    # a gain counts by the error it gives on this session's readings
    pmax = float(np.nanmax(prob.meas[:, prob.channels.index("p3")]))
    assert sensor_beyond_accuracy(prob, res(0.0, 1.0 + 24e5 / pmax)) is None
    assert sensor_beyond_accuracy(prob, res(0.0, 1.0 + 36e5 / pmax)) is not None


def test_a_warming_accumulator_is_named_with_its_rate_a_static_one_is_not(tmp_path):
    """Wheel loader, the accumulator's shell warming at 1.5 K/s (28 K over the session) with
    the gas following it at tau = 2 s; the profile has accumulator_heat off. The plain
    candidate (tau alone, the wall at T0) explains 73 % of the held-out cost; the windows'
    wall temperature rises, the drift (tau and the warming rate together) is fitted and
    named with its rate. A session with the plain effect (tau = 8 s, the wall at T0) gets
    no drift. Kills: no drift for the accumulator (the plain tau is then selected and p_acc
    stays unexplained), a rate off by tens of per cent, a trend test that passes on a
    static accumulator."""
    rep, _ = cc.run_case("wheel_loader", tmp_path, "ahw", "accumulator_heat",
                         _on("accumulator_heat", tau=2.0, warm=1.5))
    assert rep["verdict"] == "effect_found", (rep["selected"], rep["unexplained"])
    assert rep["selected"] == ["accumulator_heat"], rep["selected"]
    sel = [c for c in rep["candidates"] if c["selected"]]
    assert len(sel) == 1 and sel[0]["kind"] == "drift"
    d = rep["drift"]["accumulator_heat"]
    assert d["trend"] and d["significant"] and d["selected"] and d["rate_unit"] == "K/s"
    # the warming rate within 10 % (observed 0.3 %), tau within 15 % (the cases' bound)
    assert abs(d["rate"] / 1.5 - 1.0) < 0.10, d["rate"]
    assert abs(rep["params"]["accumulator_heat.tau"]["value"] / 2.0 - 1.0) < 0.15
    assert rep["channels"]["p_acc"]["verdict"] == "effect"
    cid, effect, ov, truth, _ = next(c for c in cc.WHEEL_LOADER_CASES if c[0] == "ah_lo")
    (tmp_path / "static").mkdir()
    rep2, _ = cc.run_case("wheel_loader", tmp_path / "static", cid, effect, ov)
    assert rep2["selected"] == ["accumulator_heat"], rep2["selected"]
    d2 = rep2["drift"]["accumulator_heat"]
    assert not d2["trend"] and not d2["selected"]
    assert [c["kind"] for c in rep2["candidates"] if c["selected"]] == ["plant"]


def test_a_laminar_leakage_growing_with_the_oil_warming_is_explained(tmp_path):
    """Forklift, a pump leakage K = 1e-12 m^3/(s*Pa) that grows as the oil warms
    (viscosity_drift r = 0.5, tau = 6 s: K*nu0/nu(t), 1.82 times larger at the end); the
    profile has neither. The model's own volumetric loss is an efficiency on the flow (it
    follows the speed), so a drift of it alone explains the position lost but not the
    pressure the leak sets with the valve closed, nor the torque, power and speed that
    follow it (the old verdict: cylinder_leakage, unexplained on five channels). The drift
    carries a laminar leakage it scales (drift.leakage_carriers): every channel explained,
    the leakage's growth over the session within 15 % (observed 0.1 %). Kills: a drift
    without a leakage, the cylinder's leakage as the carrier (its fit leaves the pump's
    pressure), a tau fitted from one start (a local minimum at 0.24 training cost against
    the truth's 0.068). About 560 plant runs: the windows' trend test runs three times
    (plain, with each leakage) and the carried fits start from three time constants. So the
    replay runs at the converter's modulation period, 125 us, four times the profile's
    31.25 us (the forklift's convergence test puts it 0.05 % from the fine step;
    docs/plant.md), and the session is generated at half that: the same runs and verdicts,
    the growth and K as at the profile's step within 0.1 %, in half the time (1-2 minutes
    instead of 2-4; the case is about what the drift carries, not the step)."""
    def coarse(raw):
        raw["solver"]["dt"] = {"value": 125, "unit": "us",
                               "source": "test: conv.T_mod, the convergence test's 0.05 % step"}
    rep, _ = cc.run_case("forklift", tmp_path, "leakgrow", None,
                         {**_on("pump_leakage", K=1e-12), **_on("viscosity_drift", r=0.5, tau=6.0)},
                         edit_profile=coarse)
    assert rep["verdict"] == "effect_found", (rep["selected"], rep["unexplained"])
    assert rep["selected"] == ["viscosity_drift"], rep["selected"]
    for c in ("speed", "torque", "p_pump", "p_cyl", "x_fork", "p_el"):
        assert rep["channels"][c]["verdict"] in ("effect", "within_tolerance"), (c, rep["channels"][c])
    d = rep["drift"]["viscosity_drift"]
    assert d["selected"] and d["carrier"] == "pump_leakage", d
    T = (len(cc.forklift_commands()["speed_ref"]) - 1) / 500.0     # the plant's last row
    truth = 1.0 / (1.0 + (0.5 - 1.0) * (1.0 - math.exp(-T / 6.0)))
    assert abs(d["leakage_growth"] / truth - 1.0) < 0.15, (d["leakage_growth"], truth)
    assert abs(rep["params"]["pump_leakage.K"]["value"] / 1e-12 - 1.0) < 0.15
    # the written profile switches the carried leakage on with the drift
    prof = load_profile(tmp_path / "out_leakgrow" / "profile.yaml")
    assert {"viscosity_drift", "pump_leakage"} <= set(prof.enabled_effects())
