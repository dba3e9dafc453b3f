"""The ECU under test started as a command (hil.testing.bench: ``ecu_cmd``, the plugin's
``--hil-ecu-cmd``, the marker's and the scenario's ``ecu_cmd``): its placeholders and
environment, its ready wait (connected at its first valid command frame, else one line),
its output kept beside the log, its stop (its process group gone); and the LCU of
examples/ecu_tests (an ECU the bench did not write) turning the open-wire scenario red
without its open-wire detection. Each bench start costs 10-25 s here (two Python
processes, the numba cache)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hil.errors import HilError
from hil.testing.bench import BenchSpec, HilBench, ecu_command
from hil.testing.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples" / "ecu_tests"
LCU = "{python} lcu/lcu.py --interface {bus} --channel {channel} --port {port}"


def test_ecu_command_fills_its_placeholders_per_word_and_names_an_unknown_one():
    vals = {"python": "/py", "port": "4711", "channel": "ff15::1", "bus": "udp_multicast"}
    assert ecu_command("{python} 'my ecu.py' --port {port} -c={channel}", vals) == \
        ["/py", "my ecu.py", "--port", "4711", "-c=ff15::1"]
    with pytest.raises(HilError, match=r"ecu_cmd: \{prot\}: not a placeholder \(placeholders: "
                                       r"\{python\}, \{bus\}, \{channel\}, \{port\}"):
        ecu_command("lcu --port {prot}", vals)
    with pytest.raises(HilError, match="ecu_cmd: .*No closing quotation"):
        ecu_command("lcu 'open", vals)


def test_a_scenario_s_ecu_cmd_is_checked_at_load(tmp_path):
    f = tmp_path / "s.hil.yaml"
    f.write_text("profile: forklift\necu_cmd: 'lcu --port {prot}'\nduration: 1\nsteps: []\n")
    with pytest.raises(ScenarioError, match=r"s\.hil\.yaml: ecu_cmd: \{prot\}: not a placeholder"):
        load_scenario(f)
    # with an ECU command the reference controller's targets are not names of the bench
    f.write_text("profile: forklift\necu_cmd: 'lcu'\nduration: 1\n"
                 "steps: [{at: 0.5, set: {name: ecu.target_height, value: 0.8 m}}]\n")
    with pytest.raises(ScenarioError, match=r"steps\[0\]\.set"):
        load_scenario(f)


def test_an_ecu_that_sends_no_command_fails_the_start_in_one_line_with_its_output(tmp_path):
    cmd = ("{python} -c \"import os, time; print('ecu up on', os.environ['HIL_BUS'], "
           "os.environ['HIL_PORT']); time.sleep(600)\"")
    bench = HilBench(BenchSpec(ecu_cmd=cmd, ecu_ready=2.0), tmp_path / "hil")
    try:
        with pytest.raises(HilError) as e:
            bench.start()
        pid = bench.ecu_proc.pid
    finally:
        bench.close()
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"the ECU ({sys.executable} -c")
    assert " sent no valid command frame within 2 s " in msg
    assert msg.endswith(f"its last output: ecu up on udp_multicast {bench.port}")
    with pytest.raises(ProcessLookupError):       # its process group is gone
        os.killpg(pid, 0)


def test_the_lcu_is_connected_at_its_first_valid_command_its_output_kept_and_stopped_by_sigint(tmp_path):
    bench = HilBench(BenchSpec(profile=str(EX / "lcu" / "lcu.yaml"), ecu_cmd=LCU,
                               ecu_cwd=str(EX)), tmp_path / "hil")
    try:
        bench.start()
        # connected: the first command (tick 0) re-synchronises the E2E counter, the
        # second (tick 20) is the first valid one; the bench's start ran to it
        assert 0.02 <= bench.t <= 0.1
        assert bench.frame_timing("LCU_LiftCmd")["accepted"] >= 1
        pid = bench.ecu_proc.pid
        bench.run_for(0.1)
    finally:
        bench.close()
    out = (tmp_path / "hil" / "ecu.log").read_text()
    assert out.startswith("lcu: on udp_multicast ")
    # SIGINT first: the LCU's KeyboardInterrupt ends it in its own order
    assert out.rstrip().endswith("lcu: stopped (state 0, DTC 0x000000)")
    with pytest.raises(ProcessLookupError):
        os.killpg(pid, 0)


def test_the_lcu_scenario_fails_without_its_open_wire_detection_naming_the_expectations():
    """The scenario passes in examples/ecu_tests (CI); here the LCU runs with
    --no-open-wire-detection (appended to its command by --hil-ecu-arg)."""
    r = subprocess.run([sys.executable, "-m", "hil.cli", "test",
                        str(EX / "lcu_open_wire.hil.yaml"), "-q", "-p", "no:cacheprovider",
                        "--hil-ecu-arg=--no-open-wire-detection"],
                       capture_output=True, text=True, timeout=400, cwd=ROOT)
    out = r.stdout + r.stderr
    assert r.returncode == 1, out[-3000:]
    assert "5 of 7 expectations failed" in out
    assert "cmd.speed_ref: equals 0 rpm did not hold within 100 ms after t=1 s" in out
    assert "ecu.LCU_Diag.LcuActiveDtc: equals 1.26487e+07 did not hold within 150 ms" in out
    # and it was the LCU without its detection that ran: its output, kept beside the log
    log = Path(next(ln.split("MCAP log: ", 1)[1].strip() for ln in out.splitlines()
                    if ln.startswith("MCAP log: ")))
    assert "open-wire detection off" in (log.parent / "ecu.log").read_text()


def test_a_plugin_test_whose_ecu_never_sends_a_command_is_an_error_in_one_line(pytester):
    pytester.makepyfile(test_mute="""
        import pytest

        @pytest.mark.hil(ecu_cmd="{python} -c \\"print('up'); import time; time.sleep(600)\\"",
                         ecu_ready=2)
        def test_lift(hil_bench):
            hil_bench.run_for(0.5)
    """)
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    r.assert_outcomes(errors=1)
    out = r.stdout.str()
    line = next(ln for ln in out.splitlines() if "sent no valid command frame" in ln)
    assert line.startswith("E   hil: the ECU (") or line.startswith("hil: the ECU (")
    assert " sent no valid command frame within 2 s (the bench at t=" in line
    assert line.rstrip().endswith("; its last output: up")
    assert "Traceback" not in out


def test_the_lcu_scenario_passes_in_real_time():
    """The same scenario on the 1 ms loop (hil test --hil-mode realtime): the LCU answers
    the bench's ticks in real time."""
    r = subprocess.run([sys.executable, "-m", "hil.cli", "test",
                        str(EX / "lcu_open_wire.hil.yaml"), "-q", "-p", "no:cacheprovider",
                        "--hil-mode", "realtime"],
                       capture_output=True, text=True, timeout=400, cwd=ROOT)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    assert "1 passed" in r.stdout


class _Config:
    def __init__(self, **opts):
        self.opts = {"--hil-profile": "forklift", "--hil-bus": None, "--hil-channel": None,
                     "--hil-bus-opt": [], "--hil-ecu": "reference", "--hil-ecu-arg": [],
                     "--hil-mode": "fast", "--hil-ecu-cmd": None, "--hil-ecu-ready": 10.0}
        self.opts.update(opts)

    def getoption(self, name):
        return self.opts[name]


def test_a_marker_s_ecu_cmd_runs_in_the_test_s_folder_and_hil_ecu_none_puts_the_ecu_on_the_bus(tmp_path):
    from hil.testing.report import spec_for
    mark = pytest.mark.hil(ecu_cmd="{python} lcu.py", ecu_ready=3).mark
    s = spec_for(_Config(), mark, where=tmp_path)
    assert (s.ecu_cmd, s.ecu_cwd, s.ecu_ready, s.reference) == ("{python} lcu.py", str(tmp_path), 3, False)
    # the option's command runs in the current folder
    s = spec_for(_Config(**{"--hil-ecu-cmd": "lcu --port {port}"}), None, where=tmp_path)
    assert (s.ecu_cmd, s.ecu_cwd, s.reference) == ("lcu --port {port}", None, False)
    # --hil-ecu none: the ECU under test is on the bus, the marker's command is not started
    s = spec_for(_Config(**{"--hil-ecu": "none"}), mark, where=tmp_path)
    assert (s.ecu, s.ecu_cmd, s.reference) == ("none", None, False)
    assert spec_for(_Config(), None).reference


def test_an_ecu_whose_commands_all_fail_their_e2e_check_is_not_connected(tmp_path):
    """Connected means a valid command: the LCU with the wrong profile 5 data id sends its
    frames on time, every one rejected (crc), and the start fails."""
    bench = HilBench(BenchSpec(profile=str(EX / "lcu" / "lcu.yaml"), ecu_cmd=LCU + " --data-id 0x0A52",
                               ecu_cwd=str(EX), ecu_ready=3.0), tmp_path / "hil")
    try:
        with pytest.raises(HilError, match=r"sent no valid command frame within 3 s .*its last "
                                           r"output: lcu: on udp_multicast"):
            bench.start()
        tm = bench.frame_timing("LCU_LiftCmd")
        assert tm["frames"] >= 2 and tm["accepted"] == 0
    finally:
        bench.close()
