"""The Python surface: ``import hil`` gives what a script needs, the README's script runs as
written from another folder, the run specification is built once and frozen, and the run
builds its parts in one order and closes them in reverse, a failure on the way included.

The README's script runs a paced half second of the forklift bench in a child process (the
plant's compiled step loaded from numba's cache); on the shared CI machine that takes tens
of seconds of wall time, most of it the start."""

from __future__ import annotations

import ast
import dataclasses
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

import hil
from hil.profiles import load_profile
from hil.contract.dbc import profile_channels
from hil.errors import HilError
from hil.io.mcap_read import read_mcap
from hil.runtime.run import Run, spec_from_args
from hil.runtime.spec import RunSpec

ROOT = Path(__file__).resolve().parents[1]


def readme_script() -> str:
    """The code block after ``<!-- python-script -->`` in README.md, exactly as written."""
    text = (ROOT / "README.md").read_text()
    head, sep, rest = text.partition("<!-- python-script -->\n```python\n")
    assert sep, "README.md has no python-script block"
    return rest.split("\n```", 1)[0] + "\n"


def test_import_hil_exports_what_a_script_needs():
    from hil.runtime import control, run, spec
    assert sorted(hil.__all__) == sorted(["Control", "ControlClient", "HilError", "Profile",
                                          "Run", "RunSpec", "load_profile", "open_bench"])
    assert (hil.Run, hil.RunSpec, hil.open_bench) == (run.Run, spec.RunSpec, run.open_bench)
    assert (hil.Control, hil.ControlClient) == (control.Control, control.ControlClient)
    assert hil.HilError is HilError and hil.load_profile("forklift").name == "forklift"
    with pytest.raises(AttributeError, match="no attribute 'Bridge'"):
        hil.Bridge                                  # noqa: B018 (not a name of the surface)


def test_import_hil_stays_light():
    """``import hil`` (every ``hil.*`` module imports it first) loads none of the runtime:
    a live server or a controller process does not pay for the bridge."""
    code = ("import sys, hil, hil.errors; "
            "print(sorted(m for m in sys.modules if m.startswith(('hil.runtime', 'numba', 'can'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    assert out.strip() == "[]"


def test_the_readme_script_runs_as_written_from_another_folder(tmp_path):
    script = tmp_path / "bench.py"
    script.write_text(readme_script())
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr
    vals = ast.literal_eval(p.stdout.strip().splitlines()[-1])
    assert set(vals) == {"t", "x_fork", "p_cyl", "sensor.p_cyl"}
    assert vals["t"] >= 0.5 - 1e-9                  # it ran as far as it was asked
    assert vals["x_fork"] > 0.01                    # the forced pump and valve lifted the fork
    # the transducer sends the true pressure 20 bar high: its counts read back through the
    # channel's own inverse path (lag and accuracy: well within 5 bar; without the fault
    # it would be 20 bar off)
    ch = profile_channels(load_profile("forklift"))["p_cyl"]
    assert ch.from_counts(vals["sensor.p_cyl"]) == pytest.approx(vals["p_cyl"] + 20e5, abs=5e5)


def test_the_spec_is_the_profile_with_overrides_and_frozen():
    prof = load_profile("forklift")
    s = RunSpec.from_profile(prof, mode="fast", period_s=2e-3, faults=["p_cyl:open_wire"])
    b = prof.bridge
    assert (s.watchdog_cycles, s.resume_frames, s.spin_s, s.tunable) == \
        (b.watchdog_cycles, b.resume_frames, b.spin_s, tuple(b.tunable))
    assert s.period_ns == 2_000_000 and s.faults == ("p_cyl:open_wire",)
    assert s.lockstep_idle_s == pytest.approx(b.lockstep_timeout_s / 10)   # one place
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.mode = "realtime"
    assert s.history_s == 0.0 and dataclasses.replace(s, control_path="x").history_s == 120.0
    with pytest.raises(HilError, match=r"^run spec: watchdog_cycles: 0: must be >= 1$"):
        dataclasses.replace(s, watchdog_cycles=0)
    with pytest.raises(HilError, match=r"^run spec: perod_s: not a field of a run"):
        RunSpec.from_profile(prof, perod_s=1e-3)
    with pytest.raises(HilError, match=r"^run spec: live: None: live_write"):
        RunSpec.from_profile(prof, live_write=True)


def test_hil_run_s_flags_are_the_spec_s_fields():
    import argparse
    from hil.cli import build_parser
    args = build_parser().parse_args(["run", "--profile", "forklift", "--bus", "virtual",
                                      "--period", "0.5", "--fast", "--watchdog-cycles", "7",
                                      "--fault", "p_cyl:open_wire", "--control", "/tmp/c.sock",
                                      "--control-history", "3", "--hold", "--no-rt"])
    s = spec_from_args(args)
    assert (s.mode, s.period_ns, s.watchdog_cycles, s.faults, s.control_path, s.history_s,
            s.hold, s.realtime_setup, s.bus) == \
        ("fast", 500_000, 7, ("p_cyl:open_wire",), "/tmp/c.sock", 3.0, True, False, "virtual")
    bad = argparse.Namespace(**{**vars(args), "watchdog_cycles": 0})
    with pytest.raises(HilError, match=r"^--watchdog-cycles: 0: must be >= 1$"):
        spec_from_args(bad)
    with pytest.raises(HilError, match=r"^--hold: needs --control"):
        spec_from_args(argparse.Namespace(**{**vars(args), "control": None}))


def test_a_run_that_fails_to_build_closes_what_it_opened(tmp_path):
    """The control socket's folder is refused after the bus, the bridge and the log were
    made: the error is the socket's (naming it, not a flag), the bus is closed and the log
    finished with the end of the run booked, not left half-written."""
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    spec = RunSpec.from_profile("forklift", bus="virtual", channel=f"b-{uuid.uuid4().hex[:8]}",
                                mode="fast", log_path=str(tmp_path / "run.mcap"),
                                control_path=str(shared / "c.sock"))
    run = Run(spec)
    with pytest.raises(HilError, match=r"^control socket .*c\.sock: its folder .* writable"):
        with run:
            pass
    assert run.logger is not None and not run.bus.up
    log = read_mcap(tmp_path / "run.mcap")
    assert log.complete and [e["kind"] for _, e in log.messages["/events"]] == ["stop"]


def test_a_stepped_bench_in_process_answers_the_control_path():
    """open_bench: the bench built as hil run builds it, stepped by hand; a force reaches
    the plant's inputs at the next boundary and the port's snapshot shows it."""
    spec = RunSpec.from_profile("forklift", bus="virtual", channel=f"s-{uuid.uuid4().hex[:8]}",
                                mode="fast")
    with hil.open_bench(spec) as run:
        req = run.control.submit({"op": "force", "input": "speed_ref", "value": 100.0})
        run.bridge.step_cycle(run.control)
        assert req.wait(0)["k"] == 0
        snap = run.port.snapshot()
        assert snap.inputs["speed_ref"] == 100.0 and snap.forced == {"speed_ref": 100.0}
        assert snap.k == 1 and snap.state == 1            # no ECU: the safe state
        run.control.submit({"op": "release"})
        run.bridge.step_cycle(run.control)
        assert run.port.snapshot().inputs["speed_ref"] == 0.0
