"""Reports a person reads: failure text and plots in display units (hil.testing.display), an
HTML report for every test on a bench, passed or failed (hil.testing.html_report), its
figures as JUnit properties, and the page checked in Debian's chromium with selenium.

The end-to-end test runs ``python -m pytest`` on a small failing scenario (1 s of lockstep,
the reference controller with its open-wire detection off) and a passing Python test using
``hil_bench``: two benches, each paying a bench start (two Python processes and the numba
cache, 12-25 s on the shared machine), so it takes about a minute; the rest take seconds.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from selenium.webdriver.common.by import By

from hil.profiles import load_profile
from hil.testing import html_report
from hil.testing.bench import BenchSpec, Signal
from hil.testing.display import Display
from tests.test_live_browser import chromium

ROOT = Path(__file__).resolve().parents[1]


# ---- display units ------------------------------------------------------------------------
def test_display_units_are_the_profiles_and_the_ecu_dbcs():
    d = Display(load_profile("forklift"))
    assert d.fmt("p_cyl", 1.0e7) == "100 bar"                 # channel display_unit
    assert d.fmt("x_fork", 1.5) == "1500 mm"
    assert d.fmt("x_fork", 0.005, delta=True) == "5 mm"
    # our own contract's speed command is rad/s; the profile shows that quantity in rpm
    assert d.fmt("cmd.speed_ref", 314.159265) == "3000 rpm"
    assert d.unit("sensor.p_cyl") == "counts" and d.fmt("sensor.p_cyl", 1234) == "1234 counts"
    assert d.fmt("state", 1) == "1" and d.fmt("nope", 2.5) == "2.5"
    e = Display(load_profile("forklift_ecu"))
    # the ECU's DBC gives the command signal in rpm, the measured fork position goes out in mm
    assert e.unit("cmd.speed_ref") == "rpm" and e.unit("sensor.x_fork") == "mm"
    # p_pump goes out as counts (HIL_PUMP_DIAG, sent first) and as volts (PumpPress_mV)
    assert e.unit("sensor.p_pump") == "counts" and e.unit("sensor.p_pump.volts") == "V"
    assert np.allclose(e.value("u.speed_ref", np.array([0.0, 2 * np.pi])), [0.0, 60.0])
    # run_until's failure names the last values in display units too
    from hil.testing.bench import _short
    assert _short({"p_cyl": 1.0e7, "x_fork": 0.25, "k": 7}, disp=d) == "p_cyl=100 bar, x_fork=250 mm, k=7"


# ---- the page, from a bench's records (no bench run) ---------------------------------------
def _fake_bench(tmp_path, summary: dict):
    out = tmp_path / "hil"
    out.mkdir()
    (out / "bridge.json").write_text(json.dumps(summary))
    (out / "events.jsonl").write_text(json.dumps({"t": 0.55, "k": 550, "kind": "watchdog"}) + "\n")
    prof = load_profile("forklift")
    t = np.arange(0, 1.0, 0.001)
    sig = Signal("p_cyl", t, np.where(t < 0.5, 50e5, 230e5))
    checks = [
        {"n": 1, "kind": "band", "signal": "p_cyl", "ok": False, "expected": "p_cyl within "
         "[0 bar, 200 bar] over [0, 1] s", "measured": "left it at t=0.500 s: 230 bar",
         "message": "", "band": (0.0, 200e5), "window": (0.0, 1.0), "at": 0.5},
        {"n": 2, "kind": "within", "signal": "p_cyl", "ok": True, "expected": "p_cyl above "
         "100 bar within 100 ms after t=0.45 s", "measured": "a reaction of 51 ms against "
         "100 ms allowed", "message": "", "window": (0.45, 0.55), "at": 0.5, "value": 51.0,
         "allowed": 100.0, "unit": "ms"},
    ]
    ns = SimpleNamespace(
        out=out, log_path=out / "run.mcap", summary_path=out / "bridge.json",
        events_path=out / "events.jsonl", profile=prof, spec=BenchSpec(), t=1.0,
        display=Display(prof), asserted={"p_cyl": sig}, seen={}, checks=checks,
        changes=[{"op": "fault", "t": 0.5, "label": "fault p_cyl gain", "channel": "p_cyl",
                  "kind": "gain", "value": "2"}])
    ns.events = lambda kind=None: [json.loads(x) for x in
                                   (out / "events.jsonl").read_text().splitlines()]
    return ns


def test_frame_timing_table_reads_the_summarys_ecu_frames(tmp_path):
    """The timing section reads the bench summary's per-frame timing (``ecu_frames``), one
    row a frame; a summary without it says so; the JUnit properties carry each frame."""
    timing = {"LCU_LiftCmd": {"cycle_ms": 20, "frames": 50, "interval_mean_ms": 20.01,
                              "jitter_p50_ms": 0.1, "jitter_p99_ms": 0.9, "jitter_max_ms": 1.2,
                              "missed": 1, "bursts": 0},
              "LCU_Diag": {"cycle_ms": 100, "frames": 10, "interval_mean_ms": 100.0,
                           "jitter_p50_ms": 0.0, "jitter_p99_ms": 0.2, "jitter_max_ms": 0.3,
                           "missed": 0, "bursts": 0}}
    b = _fake_bench(tmp_path, {"ecu_frames": timing})
    page = html_report.write(b, title="t", outcome="failed").read_text()
    table = re.search(r"<table class='timing'>(.*?)</table>", page, re.S).group(1)
    assert table.count("<tr>") == 3 and "LCU_LiftCmd" in table and "LCU_Diag" in table
    assert "<td>0.9</td>" in table and "timing-none" not in page
    props = dict(html_report.properties(b, None))
    assert props["hil_frame_LCU_LiftCmd"].startswith("cycle_ms 20, frames 50, interval_mean_ms 20.01")
    assert "missed 1" in props["hil_frame_LCU_LiftCmd"]
    assert props["hil_check_1"].startswith("FAIL: p_cyl within [0 bar, 200 bar]")
    assert props["hil_check_2_measured"] == "51 ms" and props["hil_check_2_allowed"] == "100 ms"
    # the fault, the change and the event are on the page
    assert "<td>p_cyl</td><td>gain</td><td>2</td>" in page and "watchdog" in page
    (tmp_path / "b").mkdir()
    b2 = _fake_bench(tmp_path / "b", {})
    page2 = html_report.write(b2, title="t").read_text()
    assert "id='timing-none'" in page2 and "<table class='timing'>" not in page2


# ---- end to end: a failing scenario and a passing Python test, the page in chromium --------
SCENARIO = """\
name: open wire without detection
description: The ECU's open-wire detection is off, so its speed command does not go to 0.
profile: forklift
ecu_args: [--no-fault-detection]
duration: 1.0
steps:
  - {at: 0.5, fault: {channel: p_cyl, kind: open_wire}}
  - expect: {signal: cmd.speed_ref, equals: 0, after: 0.5, within: 0.1}
  - expect: {signal: x_fork, band: [0, 2], from: 0, to: 1.0}
"""

PYTEST = '''\
def test_the_lift_starts(hil_bench):
    """The reference controller starts the lift: the fork passes 50 mm within 1 s."""
    hil_bench.run_for(1.0)
    hil_bench.read("p_cyl")
    hil_bench.assert_reaches("x_fork", 0.05, 0.01, by=1.0)
'''


def _props(case) -> dict:
    return {p.get("name"): p.get("value") for p in case.iter("property")}


def _check_page(drv, path: Path, outcome: str, n_plots: int) -> None:
    drv.get(path.as_uri())
    assert drv.find_element(By.ID, "title").text
    out = drv.find_element(By.ID, "outcome")
    assert outcome in out.get_attribute("class").split() and out.text == outcome.upper()
    imgs = drv.find_elements(By.CSS_SELECTOR, "img.signal-plot")
    assert len(imgs) == n_plots
    for im in imgs:           # drawn: decoded with a size of its own, and laid out
        w, h = drv.execute_script("return [arguments[0].naturalWidth, arguments[0].naturalHeight]",
                                  im)
        assert w > 100 and h > 50, (im.get_attribute("data-signal"), w, h)
        assert im.size["width"] > 0 and im.size["height"] > 0


def test_every_test_gets_an_html_report_in_display_units_checked_in_chromium(tmp_path):
    (tmp_path / "fail.hil.yaml").write_text(SCENARIO)
    (tmp_path / "test_pass.py").write_text(PYTEST)
    junit = tmp_path / "junit.xml"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q",
                        "fail.hil.yaml", "test_pass.py", f"--junitxml={junit}",
                        f"--basetemp={tmp_path / 'bt'}"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=480)
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr[-2000:]
    # the failure text in display units: rpm, not rad/s
    assert "cmd.speed_ref: equals 0 rpm did not hold within 100 ms" in r.stdout
    assert "cmd.speed_ref [rpm] around t=0.600 s" in r.stdout
    # the reports named once per session
    lines = [x for x in r.stdout.splitlines() if x.startswith("hil: HTML reports of")]
    assert len(lines) == 1 and "of 2 tests" in lines[0], r.stdout[-3000:]
    index = Path(lines[0].rsplit(" ", 1)[1])
    assert index.is_file()
    cases = {c.get("name"): c for c in ET.parse(junit).iter("testcase")}
    sc, py = cases["open wire without detection"], cases["test_the_lift_starts"]
    assert sc.find("failure") is not None and py.find("failure") is None
    ps, pp = _props(sc), _props(py)
    rep_sc, rep_py = Path(ps["hil_report"]), Path(pp["hil_report"])
    # beside the run's MCAP log
    assert rep_sc.parent == Path(ps["hil_log"]).parent and rep_sc.name == "report.html"
    assert (rep_py.parent / "run.mcap").is_file()
    assert ps["hil_check_1"].startswith("FAIL: cmd.speed_ref: equals 0 rpm within 100 ms "
                                        "after t=0.5 s: no reaction within 100 ms")
    assert ps["hil_check_1_allowed"] == "100 ms"
    assert ps["hil_check_2"].startswith("PASS: x_fork within [0 mm, 2000 mm] over [0, 1] s")
    m = re.match(r"PASS: x_fork reaches 50 mm \+- 10 mm by t=1 s: reached at t=(\S+) s",
                 pp["hil_check_1"])
    assert m and 0.2 < float(m.group(1)) < 1.0 and pp["hil_check_1_measured"] == f"{float(m.group(1)):.6g} s"
    page = rep_sc.read_text()
    assert "The ECU&#x27;s open-wire detection is off" in page
    assert "<td>0.500</td><td>p_cyl</td><td>open_wire</td>" in page     # the faulted channel
    summary = json.loads((rep_sc.parent / "bridge.json").read_text())
    drv = chromium(tmp_path)
    try:
        _check_page(drv, rep_sc, "failed", 2)
        bad = drv.find_element(By.ID, "check-1")
        assert "fail" in bad.get_attribute("class").split()
        verdict = bad.find_element(By.CSS_SELECTOR, "td.verdict")
        assert verdict.text == "FAILED"
        assert verdict.value_of_css_property("color") in ("rgba(192, 38, 45, 1)", "rgb(192, 38, 45)")
        assert "no reaction within 100 ms" in bad.text and "rpm" in bad.text
        good = drv.find_element(By.ID, "check-2")
        assert "pass" in good.get_attribute("class").split()
        assert good.find_element(By.CSS_SELECTOR, "td.verdict").text == "passed"
        if summary.get("ecu_frames"):
            rows = drv.find_elements(By.CSS_SELECTOR, "table.timing tr")
            assert len(rows) == 1 + len(summary["ecu_frames"])
        else:
            assert drv.find_elements(By.ID, "timing-none")
        # the passing Python test: its docstring, its check, the signal it read plotted too
        _check_page(drv, rep_py, "passed", 2)
        assert "passes 50 mm within 1 s" in drv.find_element(By.ID, "description").text
        plotted = [im.get_attribute("data-signal")
                   for im in drv.find_elements(By.CSS_SELECTOR, "img.signal-plot")]
        assert plotted == ["x_fork", "p_cyl"]
        assert "pass" in drv.find_element(By.ID, "check-1").get_attribute("class").split()
        drv.get(index.as_uri())
        assert len(drv.find_elements(By.CSS_SELECTOR, "a")) == 2
    finally:
        drv.quit()


def test_a_scenarios_description_is_kept_for_its_report(tmp_path):
    from hil.testing.scenario import ScenarioError, load_scenario
    p = tmp_path / "d.hil.yaml"
    p.write_text("description: the fork\n  stays low\nduration: 1.0\nsteps: []\n")
    assert load_scenario(p).description == "the fork stays low"
    p.write_text("description: [1, 2]\nduration: 1.0\nsteps: []\n")
    with pytest.raises(ScenarioError, match=r"d\.hil\.yaml: description: \[1, 2\] must be a text"):
        load_scenario(p)
