"""Rudzki 2025 Tables 4 and 5 through the real command line (`hil tables --only
table_4,table_5`, a subprocess): the report's structure, that what it calls calibrated hits
its targets, that its error summaries are the errors of its own rows, and the physics of the
two damping forms it reports (the cap chamber's pressure force rises with the load, both
chambers' together do not)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from hil.analysis.tables_wheel_loader import CASES, COLS, T4, T5, T5_COLS, T7_DP


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("t45")
    r = subprocess.run([sys.executable, "-m", "hil.cli", "tables", "--only", "table_4,table_5",
                        "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "tables.md").read_text().count("G3.zeta") == 1
    return json.loads((out / "tables.json").read_text())


def test_table_4_rows_and_cv_summary(report):
    rows = {r["name"]: r for r in report["table_4"]}
    assert set(rows) == {f"{c}.{k}" for c in CASES for k in COLS}
    for c in CASES:
        for k, col in enumerate(COLS):
            assert rows[f"{c}.{col}"]["measured"] == T4[c][k]
    assert report["_table_4_summary"]["n_calibrated"] == len(report["_table_4_summary"]["calibrated"])
    cv = report["_table_4_summary"]["cv_summary"]
    for col in ("dp1", "dp2"):                      # the summary is the rows' own error
        err = np.mean([abs(rows[f"{c}.{col}"]["ours"] - T4[c][COLS.index(col)]) for c in CASES])
        assert cv[col]["mae"] == pytest.approx(err, rel=1e-9)
    # held-out cases are predicted no better than the fitted ones
    ins = report["_table_4_summary"]["in_sample_summary"]
    assert cv["dp1"]["mae"] >= ins["dp1"]["mae"]


def test_table_5_calibrated_on_g2_and_predicted_errors_are_the_rows(report):
    rows = {r["name"]: r for r in report["table_5"]}
    s = report["_table_5_summary"]
    assert s["calibrated"]["calibration_converged"]
    assert [n for n, r in rows.items() if r["calibrated_on_this"]] == [f"G2.{c}" for c in T5_COLS]
    assert rows["G2.T"]["ours"] == pytest.approx(T5["G2"][0], abs=2e-3)
    assert rows["G2.zeta"]["ours"] == pytest.approx(T5["G2"][3], abs=1e-3)
    for k, col in enumerate(T5_COLS):
        err = np.mean([abs(rows[f"{g}.{col}"]["ours"] - T5[g][k]) / T5[g][k] for g in ("G1", "G3")])
        assert s["summary"][col]["mean_rel_predicted_G1_G3"] == pytest.approx(err, rel=1e-9)


def test_table_5_damping_forms(report):
    rows = {r["name"]: r for r in report["table_5"]}
    forms = report["_table_5_summary"]["damping_forms"]
    cap, both = forms["w_rod_0_cap_chamber"], forms["w_rod_1_both_chambers"]
    for f in (cap, both):
        assert f["calibration_converged"]
        assert f["G2"]["zeta"] == pytest.approx(T5["G2"][3], abs=1e-3)
    for g in ("G1", "G2", "G3"):                  # the reported form is the table's
        assert cap[g]["zeta"] == pytest.approx(rows[f"{g}.zeta"]["ours"], rel=1e-9)
    assert cap["G3"]["zeta"] > cap["G1"]["zeta"]   # rises with the load, as measured
    assert both["G3"]["zeta"] < both["G1"]["zeta"]  # both chambers: falls slightly
    # counting the rod chamber's pressure force lowers the friction per unit of it: to give
    # G2 the same zeta, the both-chambers form needs the larger v_ref
    assert both["v_ref_m/s"] > cap["v_ref_m/s"]


# Table 4's accuracy against the measurements: today's leave-one-case-out mean absolute
# error of each column (hil tables: fit on 11 cases, predict the 12th), with a margin of 5 %
# (the fit is deterministic; numerics across machines).
T4_CV_MAE_TODAY = {"dp1": 2.244, "dp2": 1.015, "v1": 1.725, "v2": 1.912, "Q1": 0.445, "Q2": 0.572}


def test_table_4_held_out_error_against_the_measurements(report):
    """Today's held-out mean absolute errors: dp1 2.24 bar, dp2 1.02 bar, v1 1.72 mm/s, v2
    1.91 mm/s, Q1 0.44 L/min, Q2 0.57 L/min. The paper's own model (Table 7, the mean over
    the 12 cases of its traces' mean absolute error) has 3.38 bar on dp1 and 2.75 bar on dp2:
    our predictions of cases they were not fitted on stay within the paper's own error."""
    cv = report["_table_4_summary"]["cv_summary"]
    for col, today in T4_CV_MAE_TODAY.items():
        assert cv[col]["mae"] <= 1.05 * today, (col, cv[col]["mae"])
    for k, col in enumerate(("dp1", "dp2")):
        paper = np.mean([T7_DP[c][k] for c in CASES])
        assert cv[col]["mae"] < paper, (col, cv[col]["mae"], paper)
