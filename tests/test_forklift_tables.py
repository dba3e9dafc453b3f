"""Minav 2011 Table I reproduced; the Figure 8-9 comparison before and after the loop on it
(the no_load_loss effect fitted on the training points, scored on the test points)."""

import json
import math
import subprocess
import sys

import pytest

from hil.analysis import tables_forklift as T
from hil.profiles import load_profile


@pytest.fixture(scope="module")
def tables():
    return T.build()


def test_table_i_energies_within_1pct_and_efficiencies_within_1pt(tables):
    rows = tables["table_I"]
    assert [r["name"] for r in rows] == [n for n, *_ in T.TABLE_I]
    for r in rows:
        for k in ("name", "unit", "measured", "paper", "ours", "err_ours", "err_paper"):
            assert k in r
        if r["unit"] == "%":
            assert abs(r["ours"] - r["measured"]) <= 1.0, r
        else:
            assert abs(r["ours"] - r["measured"]) <= 0.01 * r["measured"], r
        # the paper's own error column is what the paper's numbers say
        if r["unit"] == "%":
            assert r["err_paper"] == pytest.approx(r["paper"] - r["measured"])


def test_efficiency_rows_are_ratios_of_our_energies(tables):
    v = {r["name"]: r["ours"] for r in tables["table_I"]}
    assert v["total lifting efficiency"] == pytest.approx(
        100 * v["potential energy"] / v["motor (electric) energy"])
    assert v["hydraulic pump efficiency"] == pytest.approx(
        100 * v["hydraulic energy"] / v["shaft energy (to hydraulic-mechanical conversion)"])


def test_fig_8_9_rows_without_calibration(tables):
    rows = tables["forklift_fig_8_9"]
    assert len(rows) >= 8
    computed = [r for r in rows if r["ours"] is not None]
    assert len(computed) >= 4
    for r in computed:
        assert 0 < r["ours"] < 100, r
    missing = [r for r in rows if r["ours"] is None]
    assert all(r["note"] for r in missing)


def test_calibration_recovers_the_profile_values():
    pr = load_profile("forklift")
    fitted = T.calibrate(pr, rounds=1, verbose=False)
    for k, v in fitted.items():
        assert v == pytest.approx(pr.values[k], rel=2e-3), k


def test_hil_tables_cli_writes_json(tmp_path):
    out = tmp_path / "t"
    r = subprocess.run([sys.executable, "-m", "hil.cli", "tables", "--only",
                        "table_I,forklift_fig_8_9", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "tables.json").read_text())
    assert set(data) == {"table_I", "forklift_fig_8_9", "_forklift_fig_8_9_summary"}
    assert "ours_after" in r.stdout and "| train |" in r.stdout
    assert "total lifting efficiency" in r.stdout
    assert math.isfinite(data["table_I"][-1]["ours"])


# Figures 8-9 of Minav 2011: today's error of ours against the measured efficiency [%-points]
# (the profile calibrated on Table I only; the paper gives no simulated values for these).
# A change that moves a row further from the measurement turns red; the margin is 5 % of the
# error plus 0.2 points (numerics across machines).
FIG_8_9_ERROR_TODAY = {
    "0 kg, gear + 4.5 kW: average lifting efficiency": 6.46,
    "0 kg, gear + 4.5 kW: average lowering efficiency": 20.54,
    "0 kg, gear + 10 kW: minimum lifting efficiency (0.1 m/s)": 31.19,
    "920 kg, above 0.3 m/s: average lifting efficiency": 0.58,
    "920 kg, above 0.3 m/s: average lowering efficiency": 1.33,
}


def test_fig_8_9_against_the_measurements_at_todays_error(tables):
    """Today: 61.5 % against 55 % (0 kg lifting, 4.5 kW), 55.5 % against 35 % (0 kg
    lowering), 66.2 % against 35 % (0 kg, the 10 kW machine at 0.1 m/s), 60.6 % against 60 %
    and 53.7 % against 55 % (920 kg above 0.3 m/s). The rows without a value of ours (the axial
    piston machine, 0.55 m/s) are not compared."""
    rows = {r["name"]: r for r in tables["forklift_fig_8_9"] if r["ours"] is not None}
    assert set(rows) == set(FIG_8_9_ERROR_TODAY)
    for name, today in FIG_8_9_ERROR_TODAY.items():
        r = rows[name]
        assert abs(r["ours"] - r["measured"]) <= 1.05 * today + 0.2, (name, r["ours"], r["measured"])


# The loop on Figures 8-9: the no_load_loss effect fitted on the lifts of the 4.5 kW machine
# (train), with Table I matched; the lowerings and the 10 kW machine (test) are predictions.
# Today's values of ours after the fit [%]; the margin, 0.3 points, is the numerics across
# machines. A changed sign or speed law of the effect, another split or another Table I
# budget moves them.
FIG_8_9_AFTER_TODAY = {
    "0 kg, gear + 4.5 kW: average lifting efficiency": 58.65,
    "0 kg, gear + 4.5 kW: average lowering efficiency": 41.67,
    "0 kg, gear + 10 kW: minimum lifting efficiency (0.1 m/s)": 49.21,
    "920 kg, above 0.3 m/s: average lifting efficiency": 60.76,
    "920 kg, above 0.3 m/s: average lowering efficiency": 49.73,
}
SPLIT = {"0 kg, gear + 4.5 kW: average lifting efficiency": "train",
         "920 kg, above 0.3 m/s: average lifting efficiency": "train",
         "0 kg, gear + 4.5 kW: average lowering efficiency": "test",
         "0 kg, gear + 10 kW: minimum lifting efficiency (0.1 m/s)": "test",
         "920 kg, above 0.3 m/s: average lowering efficiency": "test"}


def test_fig_8_9_after_the_no_load_fit(tables):
    rows = {r["name"]: r for r in tables["forklift_fig_8_9"] if r["ours"] is not None}
    assert {n: r["split"] for n, r in rows.items()} == SPLIT
    for name, today in FIG_8_9_AFTER_TODAY.items():
        r = rows[name]
        assert r["ours_after"] == pytest.approx(today, abs=0.3), name
        assert r["err_after"] == pytest.approx(r["ours_after"] - r["measured"])
    # the loss makes every point less efficient than before (a loss, lifting and lowering),
    # except where the converter loss it replaces was larger (920 kg lifting, 0.18 points)
    for name, r in rows.items():
        if not name.startswith("920 kg, above 0.3 m/s: average lifting"):
            assert r["ours_after"] < r["ours"] - 2.0, name
    s = tables["_forklift_fig_8_9_summary"]
    assert s["test_mean_abs_err_pt"]["before"] == pytest.approx(17.69, abs=0.3)
    assert s["test_mean_abs_err_pt"]["after"] == pytest.approx(8.72, abs=0.3)
    assert s["train_mean_abs_err_pt"]["after"] < s["train_mean_abs_err_pt"]["before"]


def test_no_load_fit_takes_table_is_whole_budget_as_a_constant_loss(tables):
    """The training points want more no-load loss than Table I leaves: the fit ends at its
    bounds, all of the drive loss beyond copper (share 1, U_loss 0) and no rise with speed
    (n = 0): 641 W, the 10 kW machine's 10/4.5 times that."""
    f = tables["_forklift_fig_8_9_summary"]["fitted"]
    assert f["at_bound"] == {"share": True, "n": True}
    assert f["share"] == pytest.approx(1.0, abs=1e-4) and f["n"] == pytest.approx(0.0, abs=1e-3)
    assert f["P_ref_W"] == pytest.approx(641.0, rel=0.01)
    assert f["U_loss_V"] < 1e-3
    assert f["P_ref_10kw_W"] == pytest.approx(f["P_ref_W"] * 10.0 / 4.5)
    # a loss that rises with speed does worse on the 0 kg lifts than none at all: at 0 kg the
    # shaft turns slower than at Table I's 3000 rpm while the current is 70 % of Table I's
    sens = tables["_forklift_fig_8_9_summary"]["sensitivity"]
    before = {r["name"]: r["err_ours"] for r in tables["forklift_fig_8_9"]}
    lift_0 = before["0 kg, gear + 4.5 kW: average lifting efficiency"]
    assert sens["share_1_n_1"]["err_pt"]["lift_0kg"] > lift_0
    assert sens["share_1_n_2"]["err_pt"]["lift_0kg"] > sens["share_1_n_1"]["err_pt"]["lift_0kg"]


def test_table_i_still_matched_with_the_no_load_loss(tables):
    for r in tables["table_I"]:
        if r["unit"] == "%":
            assert abs(r["err_after"]) < 0.1, r          # the rounding of the printed ratios
        else:
            assert abs(r["err_after"]) < 0.001, r        # % of the measured energy
    el = [r for r in tables["table_I"] if r["name"] == "motor (electric) energy"][0]
    assert abs(el["err_after"]) < 1e-6                   # re-matched by U_loss (linear)


def test_no_load_fit_reads_only_the_training_points():
    """The fit with a stand-in model (linear in share and n, optimum inside the bounds): it asks
    only for the training points, a test point's measured value does not change it, a
    training point's does."""
    pr = load_profile("forklift")
    asked = set()
    model = {"lift_0kg": (60.0, -8.0, -2.0), "lift_920kg": (60.0, -3.0, 1.0)}

    def points(profile, keys, ov, ov10):
        asked.update(keys)
        s, n = ov[T.NL + "P_ref"] / 1000.0, ov[T.NL + "n"]
        return {k: model[k][0] + model[k][1] * s + model[k][2] * n for k in keys}

    def overrides(profile, share, n, _cache=None):
        ov = {T.NL + "on": 1.0, T.NL + "P_ref": 1000.0 * share, T.NL + "n": n,
              "conv.U_loss": 10.0 * (1.0 - share)}
        return ov, dict(ov)

    base = T.fit_no_load(pr, points=points, overrides=overrides)
    assert asked == {"lift_0kg", "lift_920kg"}
    # 60 - 8 s - 2 n = 55 and 60 - 3 s + n = 60: s = 5/14, n = 15/14
    assert base["share"] == pytest.approx(5 / 14, abs=1e-4)
    assert base["n"] == pytest.approx(15 / 14, abs=1e-3)
    moved_test = T.fit_no_load(pr, {"lower_0kg": 99.0, "lift_0kg_10kw": 1.0, "lower_920kg": 0.0},
                               points=points, overrides=overrides)
    assert (moved_test["share"], moved_test["n"]) == (base["share"], base["n"])
    moved_train = T.fit_no_load(pr, {"lift_0kg": 56.0}, points=points, overrides=overrides)
    assert abs(moved_train["share"] - base["share"]) > 0.01
