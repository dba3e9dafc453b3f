"""Foundation pieces every area relies on: units, parameter tables, metrics, README/CI."""

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from hil.analysis.metrics import indices
from hil.config.units import UnitError, convert, from_si, to_si
from plant.effects import CATALOGUE, effect_params
from plant.params import Param, ParamTable

ROOT = Path(__file__).resolve().parent.parent


def test_units_round_trip_and_dimension_check():
    assert to_si(250.0, "bar") == pytest.approx(25e6)
    assert to_si(3000.0, "rpm") == pytest.approx(314.159, rel=1e-5)
    assert to_si(64.0, "L/min") == pytest.approx(64e-3 / 60)
    assert from_si(to_si(13.3, "cm^3/rev"), "cm^3/rev") == pytest.approx(13.3)
    assert to_si(20.0, "degC") == pytest.approx(293.15)
    with pytest.raises(UnitError, match="expected a unit of Pa"):
        convert(1.0, "mm", "Pa")
    with pytest.raises(UnitError, match="unknown unit 'furlong'"):
        convert(1.0, "furlong", "m")


def test_param_table_refuses_non_physical_and_missing():
    t = ParamTable([Param("m", "kg", "mass", positive=True), Param("k", "-", "k", default=2.0)])
    assert t.get("m").check(-1.0) == "value -1 kg must be > 0"
    assert t.get("m").check(float("nan")).startswith("value nan")
    with pytest.raises(KeyError):
        t.vector({})
    v = t.vector({"m": 3.0})
    assert list(v) == [3.0, 2.0]
    with pytest.raises(ValueError, match="declared twice"):
        ParamTable([Param("a", "-", ""), Param("a", "-", "")])


def test_effect_declarations_default_to_none():
    ps = effect_params(("pump_leakage", "sensor_lag"), channels=("p1", "p2"))
    names = [p.name for p in ps]
    assert names == ["effects.pump_leakage.on", "effects.pump_leakage.K",
                     "effects.sensor_lag.on", "effects.sensor_lag.p1.tau",
                     "effects.sensor_lag.p2.tau"]
    flags = [p for p in ps if p.name.endswith(".on")]
    assert all(p.default == 0.0 for p in flags)
    assert {"cylinder_friction", "pump_leakage", "cylinder_leakage", "fluid_compliance",
            "sensor_lag", "sensor_offset", "valve_deadband", "base_compliance",
            "viscosity_drift", "accumulator_heat"} <= set(CATALOGUE)


def test_metrics_against_hand_values():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    m = np.array([1.5, 2.0, 2.5, 4.0])
    r = indices(y, m)
    assert r["mae"] == pytest.approx(0.25)
    assert r["mean_rel"] == pytest.approx((0.5 + 0 + 0.5 / 3 + 0) / 4)
    assert r["fit_pct"] == pytest.approx(100 * (1 - math.sqrt(0.5) / math.sqrt(5.0)))
    assert r["k_ps"] == pytest.approx(np.corrcoef(y, m)[0, 1])
    # NaN samples are left out, not counted as errors
    r2 = indices(np.r_[y, np.nan], np.r_[m, 7.0])
    assert r2["n"] == 4 and r2["mae"] == pytest.approx(0.25)
    assert indices(y, y)["fit_pct"] == pytest.approx(100.0)


def _readme_command(marker):
    """The line after ``<!-- marker -->`` in README.md, extracted as .ci/run does."""
    return subprocess.run(
        ["awk", f'/<!-- {marker} -->/{{getline; while ($0 ~ /^```/) getline; print; exit}}',
         str(ROOT / "README.md")], capture_output=True, text=True, check=True).stdout.strip()


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    assert "<!-- test-command -->" in readme and "<!-- main-command -->" in readme
    # pytest is not a runtime dependency: the test command installs the test extra
    out = _readme_command("test-command")
    assert re.search(r"pip install (-e )?'\.\[test\]'", out) and "pytest" in out
    # the user's command is a plain install (package data, no checkout needed) and the demo
    main = _readme_command("main-command")
    assert re.search(r"pip install \. ", main) and main.endswith("hil demo")
    ci = (ROOT / ".ci" / "run").read_text()
    assert "test-command" in ci and "README.md" in ci
