"""hil calibrate on sessions as they come from a rig (forklift, hil.analysis.synthetic):

- verdicts per channel, and one rule for a leftover with no structure (a plain imperfection
  of the model, reported with its size whether or not an effect was selected);
- commands logged at a lower rate than the samples: held or interpolated as the profile's
  ``logging.commands`` says, and the report says which;
- a session cut from a longer recording (it starts lifted, the line under pressure): the
  initial position from the first samples, a warning for what still differs.
"""

import csv

import numpy as np
import yaml

from hil.analysis.calibrate import calibrate
from hil.analysis.synthetic import generate
from hil.profiles import load_profile
from tests import calib_cases as cc


def _unstructured(channel, rms, seed=7):
    """Outside the catalogue and without structure: a smooth random error on one channel
    (white noise low-passed at about 5 Hz, so the noise estimate from second differences
    does not see it), ``rms`` in SI."""
    from scipy.signal import butter, sosfiltfilt

    def disturb(t, channels, Y):
        Y = Y.copy()
        rng = np.random.default_rng(seed)
        sos = butter(2, 5.0, fs=1.0 / (t[1] - t[0]), output="sos")
        e = sosfiltfilt(sos, rng.standard_normal(t.size))
        Y[:, channels.index(channel)] += rms * e / e.std()
        return Y
    return disturb


def test_a_plain_imperfection_is_reported_the_same_way_with_or_without_an_effect(tmp_path):
    # p_el 45 W rms off with no structure (tolerance 25 W) on a control and on a pump
    # leakage session: the same channel verdict, the same size, the overall verdict from
    # the other channels
    dist = _unstructured("p_el", 45.0)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    ctrl, _ = cc.run_case("forklift", tmp_path / "a", "imp_ctrl", None, {}, disturb=dist, seed=3)
    cid, effect, ov, truth = next(c for c in cc.FORKLIFT_CASES if c[0] == "pl_hi")
    eff, _ = cc.run_case("forklift", tmp_path / "b", "imp_pl", effect, ov, disturb=dist)
    assert ctrl["verdict"] == "no_missing_effect", (ctrl["selected"], ctrl["unexplained"])
    assert eff["verdict"] == "effect_found" and eff["selected"] == [effect]
    for rep in (ctrl, eff):
        d = rep["channels"]["p_el"]
        assert d["verdict"] == "imperfection", d
        assert 30.0 < d["residual_rms"] < 60.0, d["residual_rms"]
        assert "p_el" in rep["imperfections"] and rep["unexplained"] == {}
    assert abs(ctrl["channels"]["p_el"]["residual_rms"] - eff["channels"]["p_el"]["residual_rms"]) < 5.0
    # the control names the channels it holds for; the leakage session the channels that
    # carry the effect
    assert all(d["verdict"] in ("within_tolerance", "imperfection") for d in ctrl["channels"].values())
    carried = [c for c, d in eff["channels"].items() if d["verdict"] == "effect"]
    assert carried and all(eff["channels"][c]["effects"] == [effect] for c in carried)
    assert "x_fork" in carried or "p_pump" in carried
    # how each tolerance was set
    tol = eff["method"]["tolerance"]
    assert tol["p_el"]["set_by"].startswith("half the stated accuracy")
    assert abs(tol["p_el"]["value"] - 25.0) < 1e-6


def _blank_command(path, name, every):
    """Leave only every ``every``-th cell of a command column (a recorder logging it at a
    lower rate; the reader holds the last value over the empty cells)."""
    rows = list(csv.reader(path.open()))
    j = next(i for i, h in enumerate(rows[0]) if h.startswith(name + "["))
    for k, row in enumerate(rows[1:]):
        if k % every:
            row[j] = ""
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def _profile_with(tmp_path, **logging):
    pp = cc.profile_without("forklift", None, tmp_path)
    raw = yaml.safe_load(pp.read_text())
    raw.setdefault("logging", {}).update(logging)
    pp.write_text(yaml.safe_dump(raw, sort_keys=False))
    return pp


def test_commands_logged_at_100_hz_are_interpolated_as_the_profile_says(tmp_path):
    pp = _profile_with(tmp_path, commands="interpolate")
    prof = load_profile(pp)
    path = tmp_path / "cmd100.csv"
    generate(prof, cc.forklift_commands(), 500.0, path, seed=3)
    _blank_command(path, "speed_ref", 5)
    rep = calibrate(path, str(pp), tmp_path / "out", progress=lambda m: None)
    note = rep["method"]["commands"]["speed_ref"]
    assert note.startswith("logged at 100 Hz (every 5th sample") and "interpolated" in note
    assert "held" in rep["method"]["commands"]["valve_open"] or \
        rep["method"]["commands"]["valve_open"] == "logged at the session's rate"
    assert rep["verdict"] == "no_missing_effect", (rep["selected"], rep["unexplained"])
    # held instead (the default), the report says so in its method and its warnings
    raw = yaml.safe_load(pp.read_text())
    raw["logging"]["commands"] = "hold"
    pp2 = tmp_path / "hold.yaml"
    pp2.write_text(yaml.safe_dump(raw, sort_keys=False))
    rep2 = calibrate(path, str(pp2), tmp_path / "out2", progress=lambda m: None)
    assert "held for each logged sample" in rep2["method"]["commands"]["speed_ref"]
    assert any(w.startswith("command speed_ref: logged at 100 Hz") for w in rep2["warnings"])


def test_a_session_cut_at_height_starts_from_its_first_samples(tmp_path):
    # the first lift (3.7 s) cut off: the session starts at rest at about 0.45 m, the
    # cylinder holding the load and the line still under pressure
    pp = cc.profile_without("forklift", None, tmp_path)
    prof = load_profile(pp)
    cmd = cc.forklift_commands()
    full = tmp_path / "full.csv"
    generate(prof, cmd, 500.0, full, seed=3)
    cut = 1850
    rows = list(csv.reader(full.open()))
    out = tmp_path / "cut.csv"
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(rows[0])
        t0 = float(rows[1 + cut][0])
        for row in rows[1 + cut:]:
            w.writerow([repr(float(row[0]) - t0)] + row[1:])
    (tmp_path / "cut.yaml").write_text((tmp_path / "full.yaml").read_text())
    rep = calibrate(out, str(pp), tmp_path / "out", progress=lambda m: None)
    note = rep["method"]["initial_state"]
    assert note.startswith("at rest at init.x0 = "), note
    x0_mm = float(note.split("init.x0 = ")[1].split()[0])
    assert 400.0 < x0_mm < 500.0, note
    # the line of the stopped pump is still under pressure, a state init.x0 does not set:
    # a warning names it (and what follows from it), not the position
    w = [w for w in rep["warnings"] if w.startswith("the session does not start")]
    assert len(w) == 1 and "p_pump" in w[0] and "x_fork" not in w[0], rep["warnings"]
    # and no offset is invented for the start
    assert "sensor_offset" not in rep["selected"], rep["selected"]
