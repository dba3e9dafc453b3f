"""hil calibrate on wheel-loader sessions with one undeclared catalogue effect (all eight
plant effects of the rig plus the per-channel sensor effects, two magnitudes each), a
negative control and a periodic pressure disturbance outside the catalogue. The profile
under test is a snapshot of hil/profiles/wheel_loader.yaml with the session's effect set to
none (tests/calib_cases.py: profile_without)."""

import pytest

from tests import calib_cases as cc


@pytest.mark.parametrize("cid,effect,overrides,truth,_", cc.WHEEL_LOADER_CASES,
                         ids=[c[0] for c in cc.WHEEL_LOADER_CASES])
def test_wheel_loader_effect_found(tmp_path, cid, effect, overrides, truth, _):
    rep, _s = cc.run_case("wheel_loader", tmp_path, cid, effect, overrides)
    cc.check_found(rep, effect, truth)


def test_wheel_loader_control_invents_nothing(tmp_path):
    rep, _ = cc.run_case("wheel_loader", tmp_path, "ctrl", None, {}, seed=5)
    assert rep["verdict"] == "no_missing_effect", rep["unexplained"]
    assert rep["selected"] == []


def test_wheel_loader_periodic_pressure_disturbance_is_unexplained(tmp_path):
    rep, _ = cc.run_case("wheel_loader", tmp_path, "periodic", None, {},
                         disturb=cc.periodic_pressure(f_hz=9.0, amp=4e5, channel="p3"))
    assert rep["verdict"] == "unexplained_residual"
    assert "p3" in rep["unexplained"]
    assert rep["unexplained"]["p3"]["spectral_peak_hz"] == pytest.approx(9.0, abs=0.5)
