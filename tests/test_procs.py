"""The child processes of a run (hil.procs): stopped in order, dying with their parent,
signals passed on, the stderr's last lines in the error; and, end to end, a `hil demo` or a
pytest run of a `hil_bench` test stopped by SIGTERM, SIGHUP or SIGKILL leaves no process of
the run behind and its log readable.

A process "of the run" is found by an environment variable only that run carries (every
child inherits its parent's environment): /proc/PID/environ, no psutil. A zombie (reaped
later by whoever adopted it) runs nothing and is not counted."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest

from hil.errors import HilError
from hil.io.mcap_read import read_mcap
from hil.procs import Child, error_tail, running

ROOT = Path(__file__).resolve().parent.parent
MARK = "HIL_TEST_RUN_MARK"
PY = sys.executable


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _of_the_run(mark: str) -> list[tuple[int, str]]:
    """The running processes whose environment carries ``MARK=mark``: (pid, command line)."""
    key = f"{MARK}={mark}".encode()
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit() or int(d) == os.getpid():
            continue
        try:
            env = Path(f"/proc/{d}/environ").read_bytes().split(b"\0")
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if key in env and _alive(int(d)):
            out.append((int(d), cmd.strip()))
    return out


def _gone(mark: str, timeout_s: float) -> list[tuple[int, str]]:
    """Wait up to ``timeout_s`` for the run's processes to end; those still running."""
    end = time.monotonic() + timeout_s
    while True:
        left = _of_the_run(mark)
        if not left or time.monotonic() > end:
            return left
        time.sleep(0.2)


def _kill_the_run(mark: str) -> None:
    for pid, _cmd in _of_the_run(mark):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _wait_for(cond, timeout_s: float, what: str, proc=None) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the process ended first (rc {proc.returncode})")
        assert time.monotonic() < end, what
        time.sleep(0.05)


# ---- the module on its own (seconds) ------------------------------------------------------
def _sleeper(tmp_path, ignore=()) -> Child:
    code = ("import signal, sys, time\n"
            f"for s in {tuple(int(s) for s in ignore)}: signal.signal(s, signal.SIG_IGN)\n"
            "print('up', file=sys.stderr, flush=True)\n"
            "time.sleep(60)\n")
    c = Child("sleeper", [PY, "-c", code], log=tmp_path / "sleeper.stderr").start()
    c.wait_until(lambda: "up" in c.stderr_text(), 30.0, "no start line")
    return c


@pytest.mark.parametrize("ignore,ends_by", [
    ((), -signal.SIGINT),                                   # SIGINT is enough
    ((signal.SIGINT,), -signal.SIGTERM),                    # then SIGTERM
    ((signal.SIGINT, signal.SIGTERM), -signal.SIGKILL),     # then SIGKILL
], ids=["sigint", "sigterm", "sigkill"])
def test_stop_goes_sigint_sigterm_sigkill(tmp_path, ignore, ends_by):
    c = _sleeper(tmp_path, ignore)
    assert c in running()
    t0 = time.monotonic()
    # a signal the child ignores is waited out (0.5 s); one it obeys gets time to end by it
    # (tests never fail on a timing)
    rc = c.stop(grace_s=0.5 if signal.SIGINT in ignore else 20.0,
                term_s=0.5 if signal.SIGTERM in ignore else 20.0)
    # a Python child ends on SIGINT by KeyboardInterrupt, which it turns into a SIGINT death
    assert rc == ends_by
    assert time.monotonic() - t0 < 45.0 and c not in running() and not _alive(c.pid)


def test_a_child_hears_sigint_when_its_parent_ignores_it(tmp_path):
    """Started by a process that ignores SIGINT (a shell's background job, a pytest-xdist
    worker), which exec would hand on to the child, the child still ends by the stop's
    SIGINT: the supervisor gives it SIGINT's default back."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        c = _sleeper(tmp_path, ())
    finally:
        signal.signal(signal.SIGINT, old)
    assert c.stop(grace_s=20.0, term_s=0.5) == -signal.SIGINT


def test_a_process_left_in_the_group_is_killed_with_it(tmp_path):
    c = Child("sh", ["sh", "-c", "sleep 60 & echo $! >&2; exit 0"], log=tmp_path / "sh.stderr").start()
    assert c.wait(30.0) == 0
    grandchild = int(c.stderr_text().split()[0])
    assert _alive(grandchild)
    c.stop()
    _wait_for(lambda: not _alive(grandchild), 10.0, "the grandchild still runs")


PARENT = """
import signal, sys, time
from hil.procs import Child, Interrupted
c = Child("sleeper", [sys.executable, "-c",
          "import signal, sys, time\\n"
          "def term(*_):\\n"
          "    open(sys.argv[1], 'w').write('TERM'); sys.exit(0)\\n"
          "signal.signal(signal.SIGTERM, term)\\n"
          "print('up', file=sys.stderr, flush=True)\\n"
          "time.sleep(60)\\n", sys.argv[1]]).start()
c.wait_until(lambda: "up" in c.stderr_text(), 30.0, "no start line")
try:
    print(c.pid, flush=True)
    time.sleep(60)
except Interrupted as e:
    print("interrupted", e.signum, flush=True)
    sys.exit(128 + e.signum)
finally:
    c.stop(grace_s=10.0, first=None)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL],
                         ids=["sigterm", "sighup", "sigkill"])
def test_a_child_stops_with_its_parent(tmp_path, sig):
    """SIGTERM or SIGHUP to the parent: passed on to the child (it stops by its own handler,
    here on SIGTERM: the kernel's death signal for SIGKILL is SIGTERM too; a SIGHUP passed
    on ends it by the default action) and waited for; SIGKILL of the parent: the kernel
    tells the child (PR_SET_PDEATHSIG)."""
    flag = tmp_path / "flag"
    p = subprocess.Popen([PY, "-c", PARENT, str(flag)], stdout=subprocess.PIPE, text=True,
                         cwd=ROOT, start_new_session=True)
    try:
        child = int(p.stdout.readline())
        assert _alive(child)
        p.send_signal(sig)
        rc = p.wait(30)
        _wait_for(lambda: not _alive(child), 10.0, "the child still runs")
    finally:
        if p.poll() is None:
            p.kill()
    if sig == signal.SIGKILL:
        assert rc == -signal.SIGKILL
        assert flag.read_text() == "TERM"             # the death signal: its handler ran
    else:
        assert rc == 128 + sig                        # the parent's clean-up ran to its end
        assert p.stdout.read().split() == ["interrupted", str(int(sig))]
        if sig == signal.SIGTERM:
            assert flag.read_text() == "TERM"


def test_with_no_child_left_the_parent_handles_its_signals_as_before(tmp_path):
    code = ("import sys, time\n"
            "from hil.procs import Child\n"
            "c = Child('x', [sys.executable, '-c', 'pass']).start()\n"
            "c.wait(30)\n"
            "print('ended', flush=True)\n"
            "time.sleep(60)\n")
    p = subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert p.stdout.readline().strip() == "ended"
        p.send_signal(signal.SIGTERM)
        assert p.wait(30) == -signal.SIGTERM         # the default action: not swallowed
    finally:
        if p.poll() is None:
            p.kill()


def test_error_tail_keeps_the_traceback_line():
    err = ("hil run: forklift on udp_multicast ...\nTraceback (most recent call last):\n"
           '  File "x.py", line 1, in <module>\n    f()\nValueError: could not broadcast\n'
           + "".join(f"summary line {i}\n" for i in range(8)))
    tail = error_tail(err, 3)
    assert tail.startswith("ValueError: could not broadcast | ... | summary line 5")
    assert tail.endswith("summary line 7")
    assert error_tail("a\n\nb\n", 5) == "a | b"


def test_a_child_that_dies_before_it_is_ready_says_why(tmp_path):
    c = Child("hil run", [PY, "-c", "import sys; print('hil: a.yaml: bridge.x: bad', file=sys.stderr); sys.exit(2)"],
              log=tmp_path / "e.stderr").start()
    with pytest.raises(HilError) as e:
        c.wait_until(lambda: False, 30.0, "no control socket")
    assert str(e.value) == ("hil run exited (rc 2) before it was ready (no control socket): "
                            "hil: a.yaml: bridge.x: bad")
    c.stop()


# ---- a whole run stopped by its harness ---------------------------------------------------
SIGNALS = [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL]


def _check_log(path: Path) -> None:
    """The log is finished (or at least readable) and its last event is the bridge's stop."""
    back = read_mcap(path)
    assert back.complete, path
    assert back.messages["/events"][-1][1]["kind"] == "stop"


@pytest.mark.parametrize("sig", SIGNALS, ids=["sigterm", "sighup", "sigkill"])
def test_a_stopped_demo_leaves_no_process_and_its_log_readable(tmp_path, sig):
    """`hil demo` (the bridge, the reference controller, the MCAP writer) stopped mid-cycle
    as a CI job's cancel stops it. Each case starts a demo (a bench start: 10-25 s on a
    shared machine), so the three take a minute."""
    mark = uuid.uuid4().hex
    out = tmp_path / "demo"
    p = subprocess.Popen([PY, "-m", "hil.cli", "demo", "--out", str(out)], cwd=tmp_path,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, MARK: mark}, start_new_session=True)
    try:
        # the controller is running: both children are up, the bridge in its loop
        _wait_for(lambda: any("hil.cli controller" in c for _, c in _of_the_run(mark)), 240.0,
                  "the demo's controller did not start", p)
        time.sleep(1.0)
        assert len(_of_the_run(mark)) >= 4          # demo, bridge, writer, controller
        p.send_signal(sig)
        _o, err = p.communicate(timeout=180)
        left = _gone(mark, 60.0)
        assert not left, left
    finally:
        if p.poll() is None:
            p.kill()
        _kill_the_run(mark)
    assert p.returncode == (-sig if sig == signal.SIGKILL else 128 + sig), err
    _check_log(out / "demo.mcap")


LONG_TEST = """
import os
from pathlib import Path


def test_runs_until_stopped(hil_bench):
    Path(os.environ["HIL_TEST_STARTED"]).write_text(str(hil_bench.log_path))
    while True:
        hil_bench.run_for(0.05)
"""


LONG_SCENARIO = """
name: runs long
duration: 10000
steps:
  - expect: {signal: x_fork, band: [-1, 10]}
"""


@pytest.mark.parametrize("how", ["pytest", "hil test"])
@pytest.mark.parametrize("sig", SIGNALS, ids=["sigterm", "sighup", "sigkill"])
def test_a_stopped_test_run_leaves_no_process_and_its_log_readable(tmp_path, sig, how):
    """A pytest run of a `hil_bench` test, or `hil test` of a scenario (the bridge with no
    end, the reference controller with ``--linger 1e6``), stopped while the test runs. A
    bench start each: a minute or two for the six."""
    mark = uuid.uuid4().hex
    bt = tmp_path / "bt"
    extra = ["-p", "hil"] if os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD") else []
    if how == "pytest":
        (tmp_path / "test_long.py").write_text(textwrap.dedent(LONG_TEST))
        cmd = [PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", *extra, "--basetemp",
               str(bt), "test_long.py"]
    else:
        (tmp_path / "long.hil.yaml").write_text(LONG_SCENARIO)
        cmd = [PY, "-m", "hil.cli", "test", "long.hil.yaml", "-q", "-p", "no:cacheprovider",
               "--basetemp", str(bt)]
    started = tmp_path / "started"

    def up() -> bool:
        # the test's bench is up: its bridge and its controller run, the log is open
        procs = " ".join(c for _, c in _of_the_run(mark))
        return ("hil.cli run" in procs and "hil.cli controller" in procs
                and bool(list(bt.glob("*/hil/run.mcap"))) and (how != "pytest" or started.exists()))
    p = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, env={**os.environ, MARK: mark, "HIL_TEST_STARTED": str(started)},
                         start_new_session=True)
    try:
        _wait_for(up, 240.0, "the test's bench did not start", p)
        time.sleep(1.0)
        assert len(_of_the_run(mark)) >= 4          # pytest, bridge, writer, controller
        p.send_signal(sig)
        out, _ = p.communicate(timeout=180)
        left = _gone(mark, 60.0)
        assert not left, left
    finally:
        if p.poll() is None:
            p.kill()
        _kill_the_run(mark)
    if sig == signal.SIGKILL:
        assert p.returncode == -signal.SIGKILL
    else:
        assert p.returncode == 2 and "Interrupted" in out, out[-2000:]   # pytest: interrupted
    (log,) = {x.resolve() for x in bt.glob("*/hil/run.mcap")}     # (pytest's "current" links)
    _check_log(log)


# ---- a bench that dies says why ------------------------------------------------------------
CRASH = """
import hil.runtime.control as _c

_record = _c.Control.record


def _crash(self, k, *a, **kw):
    if k >= 1:
        raise ValueError(f"injected crash at cycle {k}")
    return _record(self, k, *a, **kw)


_c.Control.record = _crash
"""


def test_a_bench_that_dies_says_why_in_the_tests_failure(tmp_path, monkeypatch):
    """The bridge dies of an exception in its loop (injected into the child by a
    sitecustomize): the test's failure carries the traceback's last line from the bridge's
    stderr, not only that the run ended."""
    from hil.testing.bench import BenchSpec, HilBench
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(CRASH)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(site), str(ROOT),
                                                      os.environ.get("PYTHONPATH", "")]))
    bench = HilBench(BenchSpec(ecu="none"), tmp_path / "hil")
    try:
        bench.start()
        with pytest.raises(HilError) as e:
            bench.run_for(0.5)
    finally:
        bench.close()
    msg = str(e.value)
    assert re.match(r"advance: the run ended at cycle \d+ before it got there; "
                    r"hil run exited \(rc 1\): ", msg), msg
    assert msg.endswith("ValueError: injected crash at cycle 1"), msg
