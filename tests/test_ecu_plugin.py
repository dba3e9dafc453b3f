"""The pytest plugin itself (hil.testing), tested with pytest's pytester: a failing ECU test's
JUnit XML names the log and attaches the plot; an ECU without the open-wire detection fails
the example open-wire test; YAML scenarios pass, fail with the same report, and a broken one
is one line."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from hil.profiles import PROFILE_DIR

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
    # in display units: x_fork's channel shows mm (the test's limits are SI, 0..0.01 m)
    r.stdout.fnmatch_lines(["*x_fork left [[]0 mm, 10 mm[]] at t=*", "*x_fork [[]mm[]] around t=*",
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
                            "*x_fork left [[]0 mm, 10 mm[]]*", "*event watchdog: none within 100 ms*"])
    tc, props = _props(pytester.path / "report.xml")
    assert tc.get("name") == "fork stays low"
    assert Path(props["hil_log"]).exists()
    assert Path(props["hil_plot"]).read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize("steps, expected", [
    ("  - {at: 9, fault: {channel: p_cyl, kind: open_wire}}",
     "steps[0].at: 9 s is after the end (duration 1 s)"),
    ("  - {at: 0.5, faultt: {channel: p_cyl}}",
     "steps[0]: expected one action of fault, clear, set, force, release, pause_link, "
     "net_fault, net_clear, restbus, stimulus, stimulus_stop, stop_ecu, play, play_bus, uds, xcp, "
     "got faultt"),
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


def test_a_test_whose_ecu_did_not_take_part_is_an_error_not_a_pass(pytester):
    """Expectations such as "the speed command stays 0" hold when nobody commands anything:
    a test whose ECU never connected (no ECU on the bus), or fell silent while the test did
    not silence it (the ECU process killed behind the bench's back, not by stop_ecu), is an
    error in the terminal and in JUnit XML, not a pass; a Python test and a scenario alike;
    so is one whose every command was rejected (the ECU, the reference controller on a copy
    of forklift_fd with another data id, sends; the bench's mapping refuses each CRC). A test
    that says no ECU is expected passes; a stop_ecu is the test's own doing."""
    pytester.makepyfile(test_v="""
        import pytest

        @pytest.mark.hil(ecu="none")
        def test_nobody_commands(hil_bench):
            hil_bench.run_for(0.1)
            hil_bench.assert_in_band("cmd.speed_ref", 0.0, 0.0)

        @pytest.mark.hil(ecu="none", ecu_expected=False)
        def test_no_ecu_expected(hil_bench):
            hil_bench.run_for(0.1)
            hil_bench.assert_in_band("cmd.speed_ref", 0.0, 0.0)

        def test_the_ecu_dies_behind_the_bench(hil_bench):
            hil_bench.run_for(0.4)
            hil_bench.ecu_proc.kill()
            hil_bench.run_for(0.2)
            hil_bench.assert_in_band("u.speed_ref", 0.0, 0.0, 0.58, 0.6)   # the safe state

        def test_the_test_stops_its_ecu(hil_bench):
            hil_bench.run_for(0.4)
            hil_bench.stop_ecu()
            hil_bench.run_for(0.2)
            hil_bench.assert_in_band("u.speed_ref", 0.0, 0.0, 0.58, 0.6)

        # the ECU protects its commands with another profile 5 data id than the mapping's
        @pytest.mark.hil(profile="forklift_fd", ecu_args=["--profile", "wrong_id.yaml"])
        def test_every_command_rejected(hil_bench):
            hil_bench.run_for(0.1)
            hil_bench.assert_in_band("cmd.speed_ref", 0.0, 0.0)
    """)
    fd = yaml.safe_load((PROFILE_DIR / "forklift_fd.yaml").read_text())
    fd["contract"]["frames"]["LIFT_CTRL_FD"]["data_id"] = 0x0A51
    (pytester.path / "wrong_id.yaml").write_text(yaml.safe_dump(fd, sort_keys=False))
    (pytester.path / "forklift_fd.dbc").write_text((PROFILE_DIR / "forklift_fd.dbc").read_text())
    (pytester.path / "nobody.hil.yaml").write_text("""
name: speed command stays 0 after the fault
ecu: none
duration: 0.1
steps:
  - {at: 0.05, fault: {channel: p_cyl, kind: open_wire}}
  - expect: {signal: cmd.speed_ref, band: [0, 0], from: 0.05, to: 0.1}
""")
    r = pytester.runpytest_subprocess("--junitxml=report.xml", "-p", "no:cacheprovider", "-rA")
    r.assert_outcomes(passed=2, errors=4)
    out = r.stdout.str()
    assert "every LIFT_CTRL_FD rejected: crc (" in out and \
        "frames); profile5 data id 0x00C1 in the mapping" in out
    assert "the ECU under test never connected: no valid command frame in 0.100 s " \
           "(FL_Cmd 0 received)" in out
    # each case's own error, from the JUnit XML (the terminal repeats a message in its short
    # summary, cut to the terminal's width or, with CI set, whole)
    cases = {tc.get("name"): tc for tc in ET.parse(pytester.path / "report.xml").iter("testcase")}
    never = {name for name, tc in cases.items() if tc.find("error") is not None
             and "the ECU under test never connected" in (tc.find("error").get("message") or "")
             + (tc.find("error").text or "")}
    assert never == {"test_nobody_commands", "test_every_command_rejected",
                     "speed command stays 0 after the fault"}, never
    assert "the ECU under test fell silent: the bench's watchdog fired at t=0.4" in out
    for name in ("test_nobody_commands", "test_the_ecu_dies_behind_the_bench",
                 "test_every_command_rejected", "speed command stays 0 after the fault"):
        assert cases[name].find("error") is not None, name
    for name in ("test_no_ecu_expected", "test_the_test_stops_its_ecu"):
        assert cases[name].find("error") is None and cases[name].find("failure") is None, name


RIGS = ("forklift", "wheel_loader", "forklift_ecu", "forklift_fd", "wheel_loader_j1939")


@pytest.mark.parametrize("mode", ["fast", "realtime"])
def test_every_shipped_profile_runs_under_the_plugin_and_hil_test(pytester, mode):
    """Every shipped rig profile, through ``hil test`` (a scenario) and the ``hil_bench``
    fixture of a Python test in the same session, 0.3 s each: the bench starts, its ECU (the
    reference controller) connects, every ``sensor.*`` name reads a finite value and the
    history records every cycle. forklift_ecu, which carries p_pump as volts and counts,
    crashed the control path at cycle 1. Ten benches per mode (a bench start is some 10 s
    here: two Python processes loading the compiled plant), hence the minutes; in real time
    the ECU verdict is off (a loaded machine's stall is not the ECU's silence) and the test
    checks the connection itself."""
    import subprocess
    import sys
    expected = mode == "fast"
    pytester.makepyfile(test_rig=f"""
        import math
        import pytest

        @pytest.mark.hil(ecu_expected={expected})
        def test_the_rig_runs(hil_bench):
            hil_bench.run_for(0.3)
            cmds = hil_bench.commands()
            assert cmds and all(c["first_valid_k"] is not None for c in cmds), cmds
            vals = hil_bench.read()
            sensors = [n for n in vals if n.startswith("sensor.")]
            assert sensors and all(math.isfinite(vals[n]) for n in sensors), vals
            for n in sensors:
                s = hil_bench.history(n)       # every cycle recorded, none missing
                assert len(s) >= vals["k"] and all(math.isfinite(v) for v in s.v), n
                if {expected}:                 # lockstep: held, the history ends at the read
                    assert len(s) == vals["k"] and s.v[-1] == vals[n], n
    """)
    pytester.path.joinpath("rig.hil.yaml").write_text(f"""
name: the rig runs
ecu_expected: {str(expected).lower()}
duration: 0.3
steps:
  - expect: {{signal: state, equals: 0, after: 0.0, within: 0.3}}   # the ECU connected
""")
    failed = []
    for rig in RIGS:
        r = subprocess.run([sys.executable, "-m", "hil.cli", "test", "rig.hil.yaml", "test_rig.py",
                            f"--hil-profile={rig}", f"--hil-mode={mode}", "-p", "no:cacheprovider",
                            "-q"], cwd=pytester.path, capture_output=True, text=True, timeout=600)
        if r.returncode != 0 or "2 passed" not in r.stdout:
            failed.append(f"{rig}: rc {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-2000:]}")
    assert not failed, "\n".join(failed)
