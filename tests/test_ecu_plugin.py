"""The pytest plugin itself (hil.testing), tested with pytest's pytester: a failing ECU test's
JUnit XML names the log and attaches the plot; an ECU without the open-wire detection fails
the example open-wire test; YAML scenarios pass, fail with the same report, and a broken one
is one line."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "ecu_tests"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _props(xml_path: Path) -> tuple[ET.Element, dict[str, str]]:
    tc = ET.parse(xml_path).getroot().find(".//testcase")
    props = {p.get("name"): p.get("value") for p in tc.iter("property")}
    return tc, props


def test_a_failing_ecu_test_names_its_log_and_attaches_a_plot(pytester):
    pytester.makepyfile(test_lift="""
        def test_fork_stays_low(hil_bench):
            hil_bench.run_for(1.5)
            # wrong on purpose: the reference cycle lifts from 0.2 s on
            hil_bench.assert_in_band("x_fork", 0.0, 0.01, 0.0, 1.5)
    """)
    r = pytester.runpytest_subprocess("--junitxml=report.xml", "-o", "junit_logging=system-out",
                                      "-p", "no:cacheprovider")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*x_fork left [[]0, 0.01[]] at t=*", "*x_fork around t=*",
                            "*MCAP log: *run.mcap*"])
    tc, props = _props(pytester.path / "report.xml")
    assert tc.find("failure") is not None
    log, png = Path(props["hil_log"]), Path(props["hil_plot"])
    assert log.name == "run.mcap" and log.stat().st_size > 0
    assert png.read_bytes()[:8] == PNG_MAGIC
    # the JUnit attachment convention on the test's stdout (junit_logging=system-out)
    assert f"[[ATTACHMENT|{png}]]" in (tc.findtext("system-out") or "")


def test_an_ecu_without_open_wire_detection_fails_the_open_wire_test(pytester):
    test = EXAMPLES / "test_forklift.py"
    r = pytester.runpytest_subprocess(
        f"{test}::test_open_wire_on_p_cyl_the_ecu_stops_the_pump_within_100_ms",
        "--hil-ecu-arg=--no-fault-detection", "--junitxml=report.xml", "-p", "no:cacheprovider")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*cmd.speed_ref: speed command 0 did not hold within 100 ms*"])
    _tc, props = _props(pytester.path / "report.xml")
    assert Path(props["hil_plot"]).read_bytes()[:8] == PNG_MAGIC


def test_a_failing_scenario_reports_like_a_python_test(pytester):
    (pytester.path / "low.hil.yaml").write_text("""
name: fork stays low
duration: 1.0
steps:
  - {at: 0.5, set: {name: load.payload, value: 900 kg}}
  - expect: {signal: x_fork, band: [0, 0.01], from: 0, to: 1.0}
  - expect: {event: watchdog, after: 0.5, within: 0.1}
""")
    r = pytester.runpytest_subprocess("--junitxml=report.xml", "-p", "no:cacheprovider")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*fork stays low: 2 of 2 expectations failed*",
                            "*x_fork left [[]0, 0.01[]]*", "*event watchdog: none within 100 ms*"])
    tc, props = _props(pytester.path / "report.xml")
    assert tc.get("name") == "fork stays low"
    assert Path(props["hil_log"]).exists()
    assert Path(props["hil_plot"]).read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize("steps, expected", [
    ("  - {at: 9, fault: {channel: p_cyl, kind: open_wire}}",
     "steps[0].at: 9 s is after the end (duration 1 s)"),
    ("  - {at: 0.5, faultt: {channel: p_cyl}}",
     "steps[0]: expected one action of fault, clear, set, force, release, pause_link, "
     "stop_ecu, play, uds, got faultt"),
    ("  - expect: {signal: x_fork, reach: 1.0}",
     "steps[0].expect.tol: missing (reach needs tol and by)"),
])
def test_a_broken_scenario_is_one_line(pytester, steps, expected):
    p = pytester.path / "bad.hil.yaml"
    p.write_text(f"duration: 1.0\nsteps:\n{steps}\n")
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    r.assert_outcomes(errors=1)
    r.stdout.fnmatch_lines([f"hil: {p}: {expected}".replace("[", "[[]")])
    # and hil test says the same in one line before pytest starts
    import subprocess
    import sys
    q = subprocess.run([sys.executable, "-m", "hil.cli", "test", str(p)], capture_output=True,
                       text=True, timeout=60)
    assert q.returncode == 2 and q.stderr == f"hil: {p}: {expected}\n"


def test_lockstep_runs_are_the_same_to_the_last_bit(tmp_path):
    """run_for and at in lockstep: two runs with a fault at a time give identical signals
    (the bench's cycle is decided by the test, not by the wall clock)."""
    from hil.testing.bench import BenchSpec, HilBench
    runs = []
    for i in range(2):
        with HilBench(BenchSpec(profile="forklift"), tmp_path / f"run{i}") as b:
            b.at(0.6, "fault", "p_cyl", "offset", "50bar")
            b.run_for(0.8)
            assert b.actions[0]["k"] == 600
            runs.append({n: b.history(n).v for n in ("x_fork", "sensor.p_cyl", "cmd.speed_ref")})
    for n in runs[0]:
        assert len(runs[0][n]) == 800
        assert (runs[0][n] == runs[1][n]).all(), n
    # and the fault shows at its cycle: 50 bar are ~2700 counts (the sensor's 1 ms lag: most of it at once)
    d = abs(float(runs[0]["sensor.p_cyl"][600]) - float(runs[0]["sensor.p_cyl"][599]))
    assert d > 1000
