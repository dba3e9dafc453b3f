"""The generic calibration machinery on a small rig of its own (tests/calib_testrig.py: a
real RigModel with a compiled step, not a mock): sensor effects, bad input, identifiability
warnings, the report and the written profile."""

import math

import numpy as np
import pytest

from plant import sensor_effects as se
from plant import sensor_kernels as sk
from tests import calib_testrig as tr

tr.register()


@pytest.fixture(scope="module")
def rig_profile(tmp_path_factory):
    from hil.profiles import load_profile
    d = tmp_path_factory.mktemp("rig")
    p = d / "calib_testrig.yaml"
    p.write_text(tr.PROFILE_YAML)
    return load_profile(p)


def _commands(fs=500.0, T=12.0, speeds=(250.0, -150.0)):
    t = np.arange(int(T * fs)) / fs
    ph = t % 6.0
    up, dn = speeds
    speed = np.where(ph < 2.5, up * np.clip(ph / 0.3, 0, 1), 0.0)
    lower = (ph > 3.5) & (ph < 5.5)
    speed = np.where(lower, dn * np.clip((ph - 3.5) / 0.3, 0, 1), speed)
    valve = np.where((ph < 2.7) | lower, 1.0, 0.0)
    return {"speed_ref": speed, "valve_open": valve}


def _session(rig_profile, tmp_path, name, overrides, **kw):
    from hil.analysis.synthetic import generate
    path = tmp_path / f"{name}.csv"
    generate(rig_profile, kw.pop("commands", None) or _commands(), 500.0, path,
             overrides=overrides, seed=kw.pop("seed", 3), **kw)
    return path


def test_sensor_effects_off_is_identity_bit_for_bit():
    rng = np.random.default_rng(1)
    Y = rng.normal(size=(500, 3)) * 1e5
    chans = ("a", "b", "c")
    out = sk.apply_sensor_effects(Y, 1e-3, se.sensor_vector({}, chans))
    assert np.array_equal(out, Y) and out is not Y
    # flags on but every channel at its neutral value: still identical
    s = se.sensor_vector({"effects.sensor_lag.on": 1.0, "effects.sensor_offset.on": 1.0}, chans)
    assert np.array_equal(sk.apply_sensor_effects(Y, 1e-3, s), Y)


def test_sensor_lag_and_offset_match_their_equations():
    dt, tau = 1e-3, 0.05
    n = 400
    u = np.ones((n, 2))
    u[0] = 0.0
    s = se.sensor_vector({"effects.sensor_lag.on": 1.0, "effects.sensor_lag.x.tau": tau,
                          "effects.sensor_offset.on": 1.0, "effects.sensor_offset.y.offset": 2.0,
                          "effects.sensor_offset.y.gain": 3.0}, ("x", "y"))
    out = sk.apply_sensor_effects(u, dt, s)
    k = np.arange(n)
    # step at k = 1 through the exact zero-order-hold discretisation of tau*dy/dt = u - y
    np.testing.assert_allclose(out[1:, 0], 1.0 - np.exp(-dt * k[1:] / tau), rtol=1e-12)
    np.testing.assert_allclose(out[:, 1], 3.0 * u[:, 1] + 2.0)
    assert se.sensor_table(("x",)).names == ("effects.sensor_lag.on", "effects.sensor_lag.x.tau",
                                             "effects.sensor_offset.on",
                                             "effects.sensor_offset.x.offset",
                                             "effects.sensor_offset.x.gain")


def test_control_on_the_test_rig_invents_nothing(rig_profile, tmp_path):
    from hil.analysis.calibrate import calibrate
    path = _session(rig_profile, tmp_path, "ctrl", {})
    rep = calibrate(path, rig_profile.path, tmp_path / "o", progress=lambda m: None)
    assert rep["verdict"] == "no_missing_effect"
    assert rep["candidates"] == []


@pytest.mark.parametrize("effect,ov,truth", [
    ("pump_leakage", {"effects.pump_leakage.on": 1.0, "effects.pump_leakage.K": 3e-12}, {"K": 3e-12}),
    ("cylinder_friction", {"effects.cylinder_friction.on": 1.0, "effects.cylinder_friction.Fc": 1500.0,
                           "effects.cylinder_friction.b": 3000.0}, {"Fc": 1500.0, "b": 3000.0}),
])
def test_effect_on_the_test_rig(rig_profile, tmp_path, effect, ov, truth):
    from hil.analysis.calibrate import calibrate
    from tests.calib_cases import check_found
    path = _session(rig_profile, tmp_path, effect, ov)
    rep = calibrate(path, rig_profile.path, tmp_path / "o", progress=lambda m: None)
    check_found(rep, effect, truth)


def test_sensor_offset_written_beside_a_rig_without_sensor_params(rig_profile, tmp_path):
    """The test rig does not declare the per-channel sensor parameters: the calibrated
    profile carries them in its sensor_effects: section, and calibrate reads them back."""
    from hil.analysis.calibrate import calibrate
    from hil.profiles import load_profile
    ov = {"effects.sensor_offset.on": 1.0, "effects.sensor_offset.p_cyl.offset": 15e5,
          "effects.sensor_offset.p_cyl.gain": 1.0}
    path = _session(rig_profile, tmp_path, "off", ov)
    rep = calibrate(path, rig_profile.path, tmp_path / "o", progress=lambda m: None)
    assert rep["verdict"] == "effect_found" and rep["selected"] == ["sensor_offset"]
    assert rep["params"]["sensor_offset.p_cyl.offset"]["value"] == pytest.approx(15e5, rel=0.15)
    prof = load_profile(tmp_path / "o" / "profile.yaml")
    assert prof.section("sensor_effects")["sensor_offset"]["p_cyl"]["offset"]["unit"] == "Pa"
    rep2 = calibrate(path, tmp_path / "o" / "profile.yaml", tmp_path / "o2", progress=lambda m: None)
    assert rep2["verdict"] == "no_missing_effect"


def test_friction_without_motion_is_flagged_not_identifiable(rig_profile, tmp_path):
    """A session in which the fork never moves cannot tell anything about friction: the fit
    must say so (zero column of the Jacobian), whatever values it returns. (On this rig a
    single lifting speed still separates Coulomb from viscous friction through the
    acceleration transients: Jacobian correlation -0.75, no warning.)"""
    from hil.analysis import fit as ft
    from hil.io.sessions import load_session
    z = np.zeros(6000)
    cmds = {"speed_ref": z, "valve_open": z}
    ov = {"effects.cylinder_friction.on": 1.0, "effects.cylinder_friction.Fc": 1500.0,
          "effects.cylinder_friction.b": 3000.0}
    path = _session(rig_profile, tmp_path, "onespeed", ov, commands=cmds)
    prob = ft.Problem(rig_profile, load_session(path, rig_profile))
    cand = [c for c in ft.plant_candidates(rig_profile, 12.0) if c.effect == "cylinder_friction"][0]
    base = ft.robust_cost(prob.residual(prob.simulate({}), prob.val_rows))
    res = ft.fit_candidate(prob, cand, {}, base, x0={"effects.cylinder_friction.Fc": 1000.0})
    assert any("not identifiable" in w for w in res.warnings), res.warnings
    assert all(math.isnan(v) for lohi in res.ci95.values() for v in lohi)


def _write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")


def test_bad_input_gives_one_clear_line(rig_profile, tmp_path):
    from hil.analysis.calibrate import calibrate
    from hil.errors import HilError
    t = np.arange(0, 10, 0.01)
    # no command column valve_open
    p1 = tmp_path / "nocmd.csv"
    _write_csv(p1, ["t[s]", "speed_ref[rpm]", "p_cyl[bar]"], [(x, 0, 30) for x in t])
    (tmp_path / "nocmd.yaml").write_text("profile: calib_testrig\n")
    with pytest.raises(HilError) as e:
        calibrate(p1, rig_profile.path, tmp_path / "o1", progress=lambda m: None)
    assert "valve_open" in str(e.value) and "\n" not in str(e.value)
    # a channel the profile lacks
    p2 = tmp_path / "extra.csv"
    _write_csv(p2, ["t[s]", "speed_ref[rpm]", "valve_open[-]", "p_cyl[bar]", "p9[bar]"],
               [(x, 0, 0, 30, 1) for x in t])
    with pytest.raises(HilError) as e:
        calibrate(p2, rig_profile.path, tmp_path / "o2", progress=lambda m: None)
    assert "p9" in str(e.value) and "\n" not in str(e.value)
    # too short to split
    p3 = tmp_path / "short.csv"
    _write_csv(p3, ["t[s]", "speed_ref[rpm]", "valve_open[-]", "p_cyl[bar]"],
               [(x, 0, 0, 30) for x in t[:150]])
    with pytest.raises(HilError) as e:
        calibrate(p3, rig_profile.path, tmp_path / "o3", progress=lambda m: None)
    assert "too short" in str(e.value) and "\n" not in str(e.value)


def test_cli_bad_input_exit_code(rig_profile, tmp_path):
    from hil.cli import main
    assert main(["calibrate", str(tmp_path / "missing.csv"), "--profile", str(rig_profile.path),
                 "--out", str(tmp_path / "o")]) == 2


def test_report_says_how_much_of_each_residual_was_removed(rig_profile, tmp_path):
    """A pump leakage and, on p_cyl, a periodic disturbance no effect explains: report.json
    gives each channel's held-out systematic residual before and after and the share the
    selected effect removed, and report.md says which channel the effect explains and which
    only in part (issue 25: a partial explanation must read as partial)."""
    from hil.analysis.calibrate import calibrate
    from tests.calib_cases import periodic_pressure
    ov = {"effects.pump_leakage.on": 1.0, "effects.pump_leakage.K": 3e-12}
    path = _session(rig_profile, tmp_path, "partial", ov,
                    disturb=periodic_pressure(f_hz=7.0, amp=4e5, channel="p_cyl"))
    rep = calibrate(path, rig_profile.path, tmp_path / "o", progress=lambda m: None, plots=False)
    assert "pump_leakage" in rep["selected"], rep["selected"]
    ch = rep["channels"]
    for c, d in ch.items():
        if d["residual_rms_before"] > 0:
            assert d["share_removed"] == pytest.approx(1.0 - d["residual_rms"] / d["residual_rms_before"])
    full = [c for c, d in ch.items() if d["verdict"] == "effect"]
    assert full, ch
    for c in full:
        assert ch[c]["share_removed"] > 0.5
    part = ch["p_cyl"]
    assert part["verdict"] == "unexplained" and part["residual_rms"] > part["tolerance"]
    assert part["share_removed"] < 0.5
    md = (tmp_path / "o" / "report.md").read_text()
    assert "| removed |" in md
    line = next(ln for ln in md.splitlines() if ln.startswith("- p_cyl: "))
    assert "partial" in line or "not explained" in line, line
    assert f"{part['share_removed']:.0%} removed" in line, line
    for c in full:
        ln = next(ln for ln in md.splitlines() if ln.startswith(f"- {c}: "))
        assert "explained: within its tolerance after" in ln and "pump_leakage" in ln, ln
