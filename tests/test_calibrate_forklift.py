"""hil calibrate on forklift sessions with one undeclared catalogue effect (every effect
the forklift supports plus the per-channel sensor effects, two magnitudes each), negative
controls and two effects outside the catalogue. Sessions: hil.analysis.synthetic (the plant at
half the profile's step, the real transducer drivers' bias, noise and 16-bit quantisation),
written as CSV + YAML and read back through hil.io; the secret never reaches calibrate."""

import json

import pytest

from tests import calib_cases as cc


@pytest.mark.parametrize("cid,effect,overrides,truth", cc.FORKLIFT_CASES,
                         ids=[c[0] for c in cc.FORKLIFT_CASES])
def test_forklift_effect_found(tmp_path, cid, effect, overrides, truth):
    rep, _ = cc.run_case("forklift", tmp_path, cid, effect, overrides)
    cc.check_found(rep, effect, truth)


@pytest.mark.parametrize("seed", [3, 29])
def test_forklift_control_invents_nothing(tmp_path, seed):
    rep, _ = cc.run_case("forklift", tmp_path, f"ctrl{seed}", None, {}, seed=seed)
    assert rep["verdict"] == "no_missing_effect", rep["unexplained"]
    assert rep["selected"] == [] and rep["params"] == {}


def test_forklift_periodic_pressure_disturbance_is_unexplained(tmp_path):
    rep, _ = cc.run_case("forklift", tmp_path, "periodic", None, {},
                         disturb=cc.periodic_pressure(f_hz=7.0, amp=4e5, channel="p_cyl"))
    assert rep["verdict"] == "unexplained_residual"
    sig = rep["unexplained"]["p_cyl"]["signature"]
    assert "spectral peak at 7" in sig, sig
    assert rep["unexplained"]["p_cyl"]["spectral_peak_hz"] == pytest.approx(7.0, abs=0.5)


def test_forklift_stick_slip_is_unexplained(tmp_path):
    rep, _ = cc.run_case("forklift", tmp_path, "stickslip", None, {},
                         disturb=cc.stick_slip_forklift())
    assert rep["verdict"] == "unexplained_residual"
    assert "p_cyl" in rep["unexplained"]
    # it names what the residual follows (the motion)
    assert "velocity" in rep["unexplained"]["p_cyl"]["signature"]


def test_forklift_report_contract_and_profile(tmp_path):
    effect, ov, truth = "pump_leakage", dict(cc.FORKLIFT_CASES[3][2]), cc.FORKLIFT_CASES[3][3]
    rep, _ = cc.run_case("forklift", tmp_path, "contract", effect, ov, plots=True)
    out = tmp_path / "out_contract"
    data = json.loads((out / "report.json").read_text())
    for k in ("session", "profile", "verdict", "selected", "candidates", "params", "before",
              "after", "unexplained"):
        assert k in data
    assert data["verdict"] == "effect_found"
    for c in data["candidates"]:
        assert {"effect", "params", "validation_gain"} <= set(c)
    p = data["params"]["pump_leakage.K"]
    assert p["unit"] == "m^3/(s*Pa)" and p["ci95"][0] <= p["value"] <= p["ci95"][1]
    for ch, ind in data["before"].items():
        assert set(ind) >= {"mae", "mean_rel", "k_ps", "fit_pct"}
        assert set(data["after"][ch]) >= {"mae", "mean_rel", "k_ps", "fit_pct"}
    for f in ("report.md", "fit.png", "residual.png", "profile.yaml"):
        assert (out / f).stat().st_size > 0
    md = (out / "report.md").read_text()
    assert "mae before" in md and "fit % after" in md
    # the written profile is a profile hil reads, with the effect on and labelled
    from hil.profiles import load_profile
    prof = load_profile(out / "profile.yaml")
    assert "pump_leakage" in prof.enabled_effects()
    assert prof.values["effects.pump_leakage.K"] == pytest.approx(p["value"])
    assert prof.sources["effects.pump_leakage.K"].startswith("calibrated: hil calibrate on contract")
    # and calibrating again against it finds nothing missing
    from hil.analysis.calibrate import calibrate
    rep2 = calibrate(tmp_path / "contract.csv", out / "profile.yaml", tmp_path / "again",
                     progress=lambda m: None)
    assert rep2["verdict"] == "no_missing_effect"
