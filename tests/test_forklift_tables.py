"""Minav 2011 Table I reproduced, and the uncalibrated Figure 8-9 comparison."""

import json
import math
import subprocess
import sys

import pytest

from hil.analysis import tables_forklift as T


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
    from hil.config.profile import load_profile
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
    assert set(data) == {"table_I", "forklift_fig_8_9"}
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
