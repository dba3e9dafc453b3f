"""Effect shapes and the joint refit (hil.analysis.calibrate: fit_shape, joint_refit):

- a friction candidate fits its Coulomb, Stribeck and viscous parts together and reports
  which of them the data support; a part they do not support is said so, with no number and
  no interval, and written to the profile as absent (the catalogue's 0);
- up to three effects are selected in rounds, then re-fitted together, each kept only while
  it improves the held-out error: a spurious third effect that the rounds accept is dropped.

Forklift sessions from our generator (hil.analysis.synthetic: the plant at half the step, the
real transducer drivers) and one from the independent generator (tests/calib_gen_ivp.py:
solve_ivp, an arctan friction sign, its own converter), calibrated through
hil.analysis.calibrate.calibrate as the command does. Each test says which mutation of the
calibration it kills.
"""

import numpy as np
import pytest
import yaml

from hil.analysis.calibrate import calibrate
from hil.analysis.cycles import forklift_lift_cycle
from hil.analysis.synthetic import generate
from hil.profiles import load_profile
from tests import calib_cases as cc
from tests import calib_cases_ivp as ci

# Parameters on our own generator: within 3 % (the catalogue's effects come out within 3 %
# on it, docs/analysis.md; the rest is the generator's half step and the drivers' noise).
# On the independent generator: within 25 % (its friction law differs: arctan sign, and its
# converter and pump friction are other laws: tests/calib_cases_ivp.py).
OWN_TOL = 0.03
IVP_TOL = 0.25


def _friction(tmp_path, cid, **params):
    return cc.run_case("forklift", tmp_path, cid, "cylinder_friction",
                       cc._on("cylinder_friction", **params))


def _not_reported_as_a_number(rep, *names):
    for k in names:
        e = rep["params"][f"cylinder_friction.{k}"]
        assert e["value"] is None and e["ci95"] == [None, None], (k, e)
        assert e["identifiable"] is False and e["supported"] is False
        assert "not supported by the data" in e["not_identifiable"], e


def _within(rep, truth, tol):
    for k, v in truth.items():
        e = rep["params"][f"cylinder_friction.{k}"]
        assert e["supported"] and e["identifiable"], (k, e)
        assert abs(e["value"] / v - 1.0) <= tol, (k, e["value"], v)
        lo, hi = e["ci95"]
        assert lo < e["value"] < hi, (k, e)


def test_coulomb_only_friction_reports_the_coulomb_part(tmp_path):
    """Kills: the shape fit removed (cylinder_friction fitted as Fc and b in log10, as
    before: b comes back as a number at its lower bound, 1 N*s/m, and no ``shapes``), and a
    part rule that keeps every part (b and the hump would be reported as numbers)."""
    rep, _ = _friction(tmp_path, "coulomb", Fc=2000.0)
    assert rep["verdict"] == "effect_found" and rep["selected"] == ["cylinder_friction"]
    sh = rep["shapes"]["cylinder_friction"]
    assert sh["supported"] == ["coulomb"], sh
    assert sh["parts"]["viscous"]["status"] == "not_supported"
    assert sh["parts"]["stribeck"]["status"] == "not_supported"
    _within(rep, {"Fc": 2000.0}, OWN_TOL)
    _not_reported_as_a_number(rep, "b", "Fs", "vs")
    # the calibrated profile has the parts absent (the catalogue's 0), and says why
    prof = load_profile(tmp_path / "out_coulomb" / "profile.yaml")
    assert prof.values["effects.cylinder_friction.b"] == 0.0
    assert prof.values["effects.cylinder_friction.Fs"] == 0.0
    assert "part absent" in prof.sources["effects.cylinder_friction.b"]
    assert abs(prof.values["effects.cylinder_friction.Fc"] / 2000.0 - 1.0) <= OWN_TOL


def test_coulomb_and_stribeck_friction_reports_both_parts(tmp_path):
    """A friction with a Stribeck hump (Fs 1500 N above a Coulomb 1000 N, vs 20 mm/s).
    Kills: the shape fit removed (the hump is then held at the catalogue's 0: the fit of Fc
    and b leaves a structured residual and the verdict is unexplained_residual, with b at
    its bound), and the Stribeck part left out of the shape."""
    truth = {"Fc": 1000.0, "Fs": 1500.0, "vs": 0.02}
    rep, _ = _friction(tmp_path, "stribeck", **truth)
    assert rep["verdict"] == "effect_found", (rep["verdict"], rep["unexplained"])
    assert rep["selected"] == ["cylinder_friction"]
    assert rep["shapes"]["cylinder_friction"]["supported"] == ["coulomb", "stribeck"]
    _within(rep, truth, OWN_TOL)
    _not_reported_as_a_number(rep, "b")


def test_coulomb_and_viscous_friction_on_the_independent_model(tmp_path):
    """The independent generator's friction (arctan sign), Coulomb 800 N and viscous
    1500 N*s/m: the viscous part is within every channel's tolerance (it lowers no channel's
    held-out residual by even half a tolerance) yet identified, and leaving it out would bias
    the Coulomb force by a third (it absorbs the viscous part's mean). Kills: parts judged by
    the effect's rule (20 % held-out gain and half a tolerance on a channel: the viscous part
    would be left out, Fc about +33 %), and the shape fit removed where its rule differs (the
    hump is fitted and reported not supported here)."""
    cid, effect, secret, _ = next(c for c in ci.IVP_CASES if c[0] == "i_cf_lo")
    rep, _ = ci.run_ivp_case(tmp_path, cid, effect, secret)
    assert rep["verdict"] == "effect_found", (rep["verdict"], rep["unexplained"])
    assert rep["selected"] == ["cylinder_friction"]
    sh = rep["shapes"]["cylinder_friction"]
    assert sh["supported"] == ["coulomb", "viscous"], sh
    assert sh["parts"]["viscous"]["improvement_tol"] < 0.5      # within the tolerances
    _within(rep, {"Fc": 800.0, "b": 1500.0}, IVP_TOL)
    _not_reported_as_a_number(rep, "Fs", "vs")


def _commands_with_holds(hold_s=0.3, row_dt=2e-3):
    """tests.calib_cases.forklift_commands with the valve closed for ``hold_s`` after each
    lift, the fork up (a hold tells cylinder leakage, which lets the fork sink, from pump
    leakage, which bleeds the closed line: without holds the two are the same flow loss)."""
    parts = []
    for up, dn in ((2500, 2000), (1800, 2600)):
        parts.append(forklift_lift_cycle(speed_rpm=up, t_acc=0.5, t_const=2.0, t_dec=0.5,
                                         row_dt=row_dt)[1])
        parts.append(np.zeros((int(round(hold_s / row_dt)), 2)))
        parts.append(forklift_lift_cycle(speed_rpm=dn, t_acc=0.5, t_const=1.5, t_dec=0.5,
                                         row_dt=row_dt, lower=True)[1])
    U = np.vstack(parts)
    return {"speed_ref": U[:, 0], "valve_open": U[:, 1]}


def test_joint_refit_rejects_a_spurious_third_effect(tmp_path):
    """Pump leakage and a Coulomb friction. The rounds select pump_leakage (fitted alone,
    its K compensates for the friction not yet in the model), then cylinder_friction on top,
    then cylinder_leakage, which takes up what the first round's K left behind and wins about
    90 % on the held-out part. Re-fitted together, the two true effects explain the session
    and the cylinder leakage brings nothing: it is dropped. Kills: the joint refit removed
    (JOINT_REFIT = False: the three are reported), and a refit that keeps every effect
    (the same)."""
    raw = yaml.safe_load(cc.profile_without("forklift", None, tmp_path).read_text())
    for e in ("pump_leakage", "cylinder_friction"):
        raw["effects"][e] = "none"
    pp = tmp_path / "forklift_without_two.yaml"
    pp.write_text(yaml.safe_dump(raw, sort_keys=False))
    prof = load_profile(pp)
    truth = {**cc._on("pump_leakage", K=1e-12), **cc._on("cylinder_friction", Fc=1500.0)}
    path = tmp_path / "two.csv"
    generate(prof, _commands_with_holds(), 500.0, path, overrides=truth, seed=11)
    rep = calibrate(path, str(pp), tmp_path / "out", progress=lambda m: None)
    assert rep["verdict"] == "effect_found", (rep["verdict"], rep["unexplained"])
    assert sorted(rep["selected"]) == ["cylinder_friction", "pump_leakage"], rep["selected"]
    jr = rep["joint_refit"]
    # the case is built so that the rounds accept a third effect (otherwise this tests nothing)
    assert len(jr["effects"]) == 3 and [d["effect"] for d in jr["dropped"]] == ["cylinder_leakage"], jr
    assert jr["held_out_cost_joint"] <= jr["held_out_cost_rounds"]
    assert all(d["held_out_gain"] >= 0.2 for d in jr["kept"])
    assert abs(rep["params"]["pump_leakage.K"]["value"] / 1e-12 - 1.0) <= OWN_TOL
    assert abs(rep["params"]["cylinder_friction.Fc"]["value"] / 1500.0 - 1.0) <= OWN_TOL
    assert not any(k.startswith("cylinder_leakage.") for k in rep["params"])
    dropped = [c for c in rep["candidates"] if c["effect"] == "cylinder_leakage" and c["round"] == 3]
    assert dropped and not dropped[0]["selected"] and dropped[0]["dropped_in_joint_refit"]
    # the calibrated profile: the two effects on, the dropped one not
    out = load_profile(tmp_path / "out" / "profile.yaml")
    assert {"pump_leakage", "cylinder_friction"} <= set(out.enabled_effects())
    assert "cylinder_leakage" not in out.enabled_effects()


# the suite runs the 20 mm/s case, where the hump reaches the working speeds and the parts
# trade off (the one that failed); 5 and 10 mm/s are by_hand (and confusion-table) cases
@pytest.mark.parametrize("cid", [pytest.param(c[0], marks=[] if c[0] == "grown_vs20" else
                                              [pytest.mark.by_hand])
                                 for c in cc.GROWN_FRICTION_CASES])
def test_grown_seal_friction_comes_back_part_by_part(tmp_path, cid):
    """Wheel loader, whose profile has cylinder_friction on as a viscous part alone
    (b = 2459 N*s/m): the seals grown to b = 4000 N*s/m with a Coulomb force of 1500 N and a
    Stribeck hump of 1000 N on top, at a Stribeck velocity of 5, 10 or 20 mm/s. Found as the
    profile's friction re-fitted, every part supported and within 15 % (observed within
    3 %), the added viscous part (b over the profile's) too, the sign's smoothing stated.
    Kills: a shape fit judged where its evaluation limit stopped it (SHAPE_CONTINUE = 0: at
    20 mm/s the hump trades with the viscous and Coulomb parts, and the fit stopped at 20
    evaluations lands with b -21 %, vs -27 %); a part rule or start that loses a part.
    Longer than most cases: the shape's full fit may be continued, and the part rule
    re-fits each part's absence."""
    _, ov, truth = next(c for c in cc.GROWN_FRICTION_CASES if c[0] == cid)
    rep, _ = cc.run_case("wheel_loader", tmp_path, cid, None, ov)
    assert rep["verdict"] == "effect_found", (rep["verdict"], rep["unexplained"])
    assert rep["selected"] == ["cylinder_friction"], rep["selected"]
    sel = [c for c in rep["candidates"] if c["selected"]]
    assert len(sel) == 1 and sel[0]["kind"] == "refit"
    sh = rep["shapes"]["cylinder_friction"]
    assert sh["supported"] == ["coulomb", "stribeck", "viscous"], sh
    for k, v in truth.items():
        e = rep["params"][f"cylinder_friction.{k}"]
        assert e["supported"] and e["identifiable"], (k, e)
        assert abs(e["value"] / v - 1.0) <= 0.15, (k, e["value"], v)
    b = rep["params"]["cylinder_friction.b"]
    assert b["profile_value"] == cc.WL_PROFILE_B
    added = (b["value"] - cc.WL_PROFILE_B) / (truth["b"] - cc.WL_PROFILE_B)
    assert abs(added - 1.0) <= 0.15, ("added viscous part", added)
    for c, d in rep["channels"].items():
        assert d["verdict"] in ("effect", "within_tolerance"), (c, d)
    # the sign's smoothing at zero velocity: held, and said so (the catalogue's 1 mm/s, which
    # the session's plant ran with too)
    sm = sh["sign_smoothing"]
    assert sm["param"] == "cylinder_friction.v_eps" and sm["fitted"] is False
    assert sm["value"] == 1e-3 and "catalogue" in sm["source"], sm
    md = (tmp_path / f"out_{cid}" / "report.md").read_text()
    assert "Sign at zero velocity: tanh(v / v_eps), cylinder_friction.v_eps = 1 mm/s, not fitted" in md
