"""hil calibrate on wheel-loader sessions with one undeclared catalogue effect (all eight
plant effects of the rig plus the per-channel sensor effects, two magnitudes each), a
negative control and a periodic pressure disturbance outside the catalogue. The profile
under test is a snapshot of profiles/wheel_loader.yaml with the session's effect set to
none (tests/calib_cases.py: profile_without).

The plant effects' second, larger magnitude (``*_hi``) is marked ``by_hand``: the suite runs
the smaller one, closer to the sensors' tolerance, where a threshold or a sensitivity bug
shows first; the larger ones cost about 5 min of CPU more (the wheel loader's cases are the
suite's slowest, 30-80 s each), and run with ``python -m pytest -m by_hand`` and in the
confusion table (``python -m tests.calib_confusion wheel_loader``). The sensor effects keep
both cases: their two cases are two channels and two parameters, not two sizes."""

import pytest

from tests import calib_cases as cc


def _marks(case):
    plant_second = case[0].endswith("_hi") and not case[1].startswith("sensor_")
    return pytest.param(*case, id=case[0], marks=[pytest.mark.by_hand] if plant_second else [])


@pytest.mark.parametrize("cid,effect,overrides,truth,_", [_marks(c) for c in cc.WHEEL_LOADER_CASES])
def test_wheel_loader_effect_found(tmp_path, cid, effect, overrides, truth, _):
    rep, _s = cc.run_case("wheel_loader", tmp_path, cid, effect, overrides)
    cc.check_found(rep, effect, truth)
    if effect == "pressure_friction":
        # fitted as its parts (fit.SHAPES): the session's friction is Coulomb alone (v_ref at
        # the catalogue's 1e9 m/s), so the viscous part is said to be unsupported, with no
        # number. Kills: pressure_friction's shape removed (v_ref comes back as a number at
        # a bound), the viscous part's size tested as a force (kept whatever v_ref's limit)
        sh = rep["shapes"]["pressure_friction"]
        assert sh["supported"] == ["coulomb"], sh
        v = rep["params"]["pressure_friction.v_ref"]
        assert v["value"] is None and v["supported"] is False, v
        assert "not supported by the data" in v["not_identifiable"], v


def test_wheel_loader_control_invents_nothing(tmp_path):
    rep, _ = cc.run_case("wheel_loader", tmp_path, "ctrl", None, {}, seed=5)
    assert rep["verdict"] == "no_missing_effect", rep["unexplained"]
    assert rep["selected"] == []
    # without plots (hil calibrate --no-plots): the report and the profile, no figure
    out = sorted(p.name for p in (tmp_path / "out_ctrl").iterdir())
    assert out == ["profile.yaml", "report.json", "report.md"], out


def test_wheel_loader_periodic_pressure_disturbance_is_unexplained(tmp_path):
    rep, _ = cc.run_case("wheel_loader", tmp_path, "periodic", None, {},
                         disturb=cc.periodic_pressure(f_hz=9.0, amp=4e5, channel="p3"))
    assert rep["verdict"] == "unexplained_residual"
    assert "p3" in rep["unexplained"]
    assert rep["unexplained"]["p3"]["spectral_peak_hz"] == pytest.approx(9.0, abs=0.5)
