"""`hil bench` and `hil sweep` end to end (each in a subprocess, as a user runs them), and the
sweep's figures against Rudzki 2025 Table 9.

The Table 9 bounds are today's errors against the paper's figures (the sweep is
deterministic: the same commands on the same plant), with a margin of 5 % of the error plus a
small absolute amount for numerics across machines; a change that moves a figure further
from the paper turns this red, one that brings it closer does not. Today (1400 kg, 34 L/min,
the Figure 11 cycle at our plant):

    criterion   p0 bar  V0 L   paper    ours     note
    E_rec kJ      60    2.0   524.74    7.85     the paper's figure is 31x the storage bound
    E_rec kJ      60    0.5   271.96    2.16       of that accumulator (isothermal, 17.1 kJ)
    E_rec kJ     100    0.5   185.16    1.60       and above the energy the load releases
    eta_uoe       20    1.5    0.998    0.261
    eta_uoe       20    1.0    0.998    0.284
    eta_uoe      100    0.5    0.96     0.986
    soc_mean      40    1.0    0.65     0.529
    soc_mean     100    0.5    0.37     0.612
    i_uoe         40    2.0    0.28     0.039
    i_uoe         40    0.5    0.08     0.006
    E_8h MJ       60    2.0   697.7     6.75
    E_8h MJ       60    0.5   381.3     1.83
    E_8h MJ      100    0.5   247.6     1.36
    saving        40    2.0    0.11     0.052
    saving        40    0.5    0.044    0.019
    saving       100    0.5    0.0013   0.029

(docs/notes-wheel-loader.md, Table 9, gives the reasons.) Where ours agrees with the paper
it is pinned exactly: the pre-charge that recovers the most energy in the 2 L accumulator
is 60 bar in both.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# (criterion, pre-charge bar, volume L) -> today's |ours - paper|
TABLE_9_ERROR_TODAY = {
    ("E_rec_kJ", 60.0, 2.0): 516.89, ("E_rec_kJ", 60.0, 0.5): 269.80, ("E_rec_kJ", 100.0, 0.5): 183.56,
    ("eta_uoe", 20.0, 1.5): 0.7375, ("eta_uoe", 20.0, 1.0): 0.7141, ("eta_uoe", 100.0, 0.5): 0.0264,
    ("soc_mean", 40.0, 1.0): 0.1211, ("soc_mean", 100.0, 0.5): 0.2415,
    ("i_uoe", 40.0, 2.0): 0.2410, ("i_uoe", 40.0, 0.5): 0.0743,
    ("E_8h_MJ", 60.0, 2.0): 690.95, ("E_8h_MJ", 60.0, 0.5): 379.47, ("E_8h_MJ", 100.0, 0.5): 246.24,
    ("saving", 40.0, 2.0): 0.0584, ("saving", 40.0, 0.5): 0.0247, ("saving", 100.0, 0.5): 0.0275,
}


def _hil(*args, timeout=600):
    r = subprocess.run([sys.executable, "-m", "hil.cli", *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def test_hil_bench_only_forklift_writes_finite_figures(tmp_path):
    out = tmp_path / "bench.json"
    r = _hil("bench", "--only", "forklift", "--out", str(out))
    fig = json.loads(out.read_text())
    for k in ("machine_cores", "machine_cpu", "python_version", "numba_version"):
        assert k in fig, k
    want = ("forklift_rtf", "forklift_rtf_median", "forklift_rtf_cpu", "forklift_step_ns",
            "forklift_dt_us", "forklift_torque_rise_ms")
    for k in want:
        assert isinstance(fig[k], (int, float)) and math.isfinite(fig[k]) and fig[k] > 0, (k, fig.get(k))
        assert f"{k} = " in r.stdout                  # printed as well as written
    # the figures that are not timings are the plant's own, and known
    from hil.profiles import load_profile
    pr = load_profile("forklift")
    assert fig["forklift_dt_us"] == pytest.approx(pr.dt * 1e6)
    assert pr.values["conv.T_mod"] * 1e3 <= fig["forklift_torque_rise_ms"] < 3.0


def test_hil_bench_unknown_name_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hil.cli", "bench", "--only", "nosuch", "--out",
                        str(tmp_path / "b.json")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("hil: --only: nosuch: unknown benchmark")
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def sweep_json(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    _hil("sweep", "accumulator", "--out", str(out))
    assert (out / "sweep.png").stat().st_size > 0
    return json.loads((out / "sweep.json").read_text())


def test_hil_sweep_runs_the_25_cases_within_the_bounds(sweep_json):
    cases = sweep_json["cases"]
    assert len(cases) == 25
    assert {(c["precharge_bar"], c["volume_L"]) for c in cases} == {
        (p, v) for p in (20.0, 40.0, 60.0, 80.0, 100.0) for v in (2.0, 1.5, 1.0, 0.7, 0.5)}
    for c in cases:
        for k in ("E_rec_kJ", "eta_uoe", "soc_mean", "i_uoe", "E_8h_MJ", "saving"):
            assert math.isfinite(c[k]), (k, c)
    ours = sweep_json["audit"]["ours"]
    assert ours["all_cycles_complete"] and ours["all_within_storage_bound"] and ours["all_within_released_pe"]


def test_hil_sweep_figures_against_table_9_at_todays_error(sweep_json):
    figs = sweep_json["audit"]["paper_figures"]
    assert {(f["criterion"], f["precharge_bar"], f["volume_L"]) for f in figs} == set(TABLE_9_ERROR_TODAY)
    for f in figs:
        key = (f["criterion"], f["precharge_bar"], f["volume_L"])
        err = abs(f["ours"] - f["paper"])
        bound = 1.05 * TABLE_9_ERROR_TODAY[key] + 0.002 * abs(f["paper"]) + 1e-3
        assert err <= bound, (key, f["ours"], f["paper"], err, bound)
    # the paper's energy figures break the physical bounds; ours do not (audit)
    for f in figs:
        if f["criterion"] in ("E_rec_kJ", "E_8h_MJ"):
            assert f["breaks_storage_bound"] and f["breaks_pe_bound"], f
    # where we agree with the paper: the 2 L accumulator recovers the most at 60 bar
    opt = sweep_json["ours_optimum"]
    assert opt["E_rec_kJ"]["2L"]["best_precharge_bar"] == 60.0 == sweep_json["paper_optimum_precharge_bar"]["E_rec_kJ"]
    assert opt["E_8h_MJ"]["2L"]["best_precharge_bar"] == 60.0
