"""The child processes of a run, supervised in one place: started in a process group of
their own, ready when they say so, stopped in order, and never left behind.

``hil demo`` (the bridge and the reference controller), the pytest plugin's bench (the
same two, for every ``hil_bench`` test and every scenario of ``hil test``) and the
benchmarks (a bridge and a peer) all start their children as a :class:`Child`:

- **Its own process group** (its own session). A signal meant for the parent (a terminal's
  Ctrl-C, a CI job's SIGTERM to the parent's group) does not reach the child behind the
  parent's back; the parent passes it on (below) and the child stops in its own order
  (the bridge ends its loop after the cycle, finishes its log, prints its summary).
- **Dies with its parent.** The child asks the kernel (Linux ``prctl(PR_SET_PDEATHSIG,
  SIGTERM)``, set between fork and exec) for a SIGTERM when its parent dies, however it
  dies (SIGKILL included), so a bridge with no duration or a controller with ``--linger
  1e6`` does not run on, orphaned; a parent that died before the child could ask is seen
  at once (the child's parent is no longer the one that started it) and the child exits.
  The kernel sends that signal when the *thread* that started the child ends: start
  children from a thread that lives as long as they do (the main thread, as every caller
  here does). The bridge's own child, the MCAP writer (hil.io.mcap_log), watches its pipe
  instead: it finishes the file at end-of-file, which the kernel gives it when the bridge
  is gone.
- **Signals passed on.** While a child runs, SIGTERM, SIGHUP and SIGINT to the parent (in
  its main thread) are sent on to every running child's group, and the first one raises
  :class:`Interrupted` (a KeyboardInterrupt) in the parent, so its ``finally`` blocks stop
  the children and wait for them (pytest tears the fixtures down); later ones are only
  passed on, so that clean-up is not cut short. ``hil``'s entry point ends on it by the
  same signal (a shell sees 143 for SIGTERM). A signal the parent ignored (``nohup``) stays
  ignored. When the last child has ended, the parent's own handlers are back.
- **Stopped in order** (:meth:`Child.stop`): SIGINT to the group, a wait, SIGTERM, a wait,
  SIGKILL; then whatever is left of the group is killed.
- **Its stderr kept** in a file (given, or a temporary one removed at the end), and its last
  lines (with a traceback's last line) go into every error about the child
  (:meth:`Child.why`): a bench that dies says why.

The command line of a child (:func:`hil_command`: ``hil`` run with this interpreter) and a
free port for the children's loopback bus (:func:`free_udp_port`) are here too, for every
caller that starts a bridge and its peer.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable

from hil.errors import HilError

FORWARDED = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
PR_SET_PDEATHSIG = 1

try:                                            # resolved here: nothing is looked up after fork
    _prctl = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):               # not Linux: the signals passed on still hold
    _prctl = None


class Interrupted(KeyboardInterrupt):
    """A stop signal reached a parent with children: they were told, and the parent's
    clean-up stops them. ``signum``: the signal."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _die_with_parent(parent: int) -> Callable[[], None]:
    """The function run in the child between fork and exec."""
    def preexec() -> None:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, FORWARDED)   # blocked around the start
        # a stop's first word is SIGINT: a child must hear it even when this process was
        # started with SIGINT ignored (a shell's background job, nohup, a pytest-xdist
        # worker), a disposition exec would otherwise hand on
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        if _prctl is not None:
            _prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:              # the parent died before the request
            os._exit(128 + int(signal.SIGTERM))
    return preexec


def hil_command(*args) -> list[str]:
    """A ``hil`` command line run with this interpreter (no console script needed). Run it in
    this process's directory (the default): the child then imports the same ``hil`` (installed,
    or found from this directory) and reads relative ``--out``/``--profile`` paths as we do."""
    return [sys.executable, "-m", "hil.cli", *args]


def free_udp_port() -> int:
    """A UDP port nobody on this host uses now (for the loopback multicast bus)."""
    with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
        s.bind(("::", 0))
        return s.getsockname()[1]


def error_tail(text: str, n: int = 5) -> str:
    """The last ``n`` non-empty lines of a child's stderr joined by `` | ``; when a traceback
    is there and its last line (the exception) is not among them, that line first."""
    lines = [ln.rstrip() for ln in text.splitlines() if ln.strip()]
    tail = lines[-n:]
    for i in range(len(lines) - 1, -1, -1):
        if lines[i].startswith("Traceback (most recent call last)"):
            exc = next((ln for ln in lines[i + 1:] if not ln.startswith(" ")), None)
            if exc is not None and exc not in tail:
                tail = [exc, "...", *tail]
            break
    return " | ".join(tail)


# ---- the running children of this process, and the signals passed on to them -------------
_running: dict[int, "Child"] = {}
_saved: dict[int, object] = {}          # the parent's own handlers while children run
_lock = threading.Lock()
_interrupted: list[int] = []            # the first signal, once one came


def _forward(signum, frame) -> None:
    kids = list(_running.values())
    if not kids:          # none left (ended unseen): the parent's own handling, as before
        _restore()
        old = signal.getsignal(signum)
        if callable(old):
            return old(signum, frame)
        if old != signal.SIG_IGN:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        return None
    for c in kids:
        c.send(signum)
    if not _interrupted:
        _interrupted.append(signum)
        raise Interrupted(signum)
    return None


def _install() -> None:
    if _saved or threading.current_thread() is not threading.main_thread():
        return
    for sig in FORWARDED:
        old = signal.getsignal(sig)
        _saved[sig] = old
        if old is not signal.SIG_IGN:
            signal.signal(sig, _forward)


def _restore() -> None:
    if not _saved or threading.current_thread() is not threading.main_thread():
        return
    for sig, old in _saved.items():
        if signal.getsignal(sig) is _forward:
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
    _saved.clear()
    _interrupted.clear()


def running() -> list["Child"]:
    """The children of this process that are running now."""
    return list(_running.values())


@atexit.register
def _stop_all() -> None:
    """At exit: no child is left behind, whatever path the parent took out."""
    for c in list(_running.values()):
        c.stop(grace_s=10.0, term_s=5.0, first=signal.SIGTERM)


class Child:
    """One child process: ``Child(name, cmd, log=PATH)``, :meth:`start`, wait for it to be
    ready (:meth:`wait_until`), :meth:`stop` (or use it as a context manager).

    ``name`` is how errors call it (``hil run``); ``log`` the file its stderr goes to
    (default: a temporary file, removed at :meth:`stop`); ``stdout`` as for Popen
    (default: discarded); ``cwd``, ``env`` as for Popen."""

    def __init__(self, name: str, cmd: list[str], *, log: str | os.PathLike | None = None,
                 stdout=subprocess.DEVNULL, cwd=None, env: dict | None = None):
        self.name = name
        self.cmd = [str(c) for c in cmd]
        self.log = Path(log) if log is not None else None
        self._own_log = log is None
        self.stdout = stdout
        self.cwd = cwd
        self.env = env
        self.proc: subprocess.Popen | None = None
        self._err = None

    # ---- start ----------------------------------------------------------------------
    def start(self) -> "Child":
        if self.log is None:
            fd, path = tempfile.mkstemp(prefix=f"hil-{self.name.replace(' ', '-')}-",
                                        suffix=".stderr")
            os.close(fd)
            self.log = Path(path)
        else:
            self.log.parent.mkdir(parents=True, exist_ok=True)
        self._err = open(self.log, "wb")
        # no stop signal between the fork and the child's registration: it would not be
        # passed on to a child that is not yet known
        main = threading.current_thread() is threading.main_thread()
        if main:
            signal.pthread_sigmask(signal.SIG_BLOCK, FORWARDED)
        try:
            with _lock:
                _install()
                try:
                    self.proc = subprocess.Popen(self.cmd, stdout=self.stdout, stderr=self._err,
                                                 cwd=self.cwd, env=self.env,
                                                 start_new_session=True,
                                                 preexec_fn=_die_with_parent(os.getpid()))
                except BaseException:
                    self._err.close()
                    if not _running:
                        _restore()
                    raise
                _running[self.proc.pid] = self
        finally:
            if main:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, FORWARDED)
        return self

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    @property
    def returncode(self) -> int | None:
        return self.poll()

    def poll(self) -> int | None:
        if self.proc is None:
            return None
        rc = self.proc.poll()
        if rc is not None:
            self._ended()
        return rc

    def running(self) -> bool:
        return self.proc is not None and self.poll() is None

    def stderr_text(self) -> str:
        try:
            return self.log.read_text(errors="replace") if self.log is not None else ""
        except OSError:
            return ""

    def why(self, n: int = 5) -> str:
        """The last lines of its stderr (a traceback's last line among them)."""
        return error_tail(self.stderr_text(), n)

    def exited(self, when: str = "") -> str:
        """``NAME exited (rc N)[ WHEN]: LAST LINES`` (``by SIGNAL``), once it has ended."""
        rc = self.poll()
        how = (f"by {signal.Signals(-rc).name}" if rc is not None and rc < 0 else f"(rc {rc})")
        tail = self.why()
        return f"{self.name} exited {how}{' ' + when if when else ''}" + (f": {tail}" if tail else "")

    def wait_until(self, ready: Callable[[], bool], timeout_s: float, what: str,
                   poll_s: float = 0.05) -> None:
        """Wait until ``ready()``; HilError when the child ends first (with why) or after
        ``timeout_s`` (``NAME: WHAT after T s``)."""
        end = time.monotonic() + timeout_s
        while not ready():
            if self.poll() is not None:
                raise HilError(self.exited(f"before it was ready ({what})"))
            if time.monotonic() > end:
                tail = self.why()
                raise HilError(f"{self.name}: not ready ({what}) after {timeout_s:g} s"
                               + (f": {tail}" if tail else ""))
            time.sleep(poll_s)

    def wait(self, timeout_s: float | None = None) -> int:
        """Wait for it to end by itself; its return code (HilError after ``timeout_s``)."""
        try:
            rc = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise HilError(f"{self.name}: still running after {timeout_s:g} s") from None
        self._ended()
        return rc

    # ---- signals and stop -----------------------------------------------------------
    def send(self, sig: int) -> None:
        """Send ``sig`` to the child's process group (nothing when it has ended)."""
        if self.proc is None or self.proc.returncode is not None:
            return
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def _wait_for(self, timeout_s: float) -> bool:
        try:
            self.proc.wait(timeout_s)
            return True
        except subprocess.TimeoutExpired:
            return False

    def stop(self, grace_s: float = 30.0, term_s: float = 10.0,
             first: int | None = signal.SIGINT) -> int | None:
        """Stop it: ``first`` (SIGINT; None: only wait, for a child told to stop another
        way) and up to ``grace_s``, then SIGTERM and up to ``term_s``, then SIGKILL; then
        kill what is left of its group. Its return code; idempotent."""
        if self.proc is None:
            return None
        if self.proc.returncode is None:
            if first is not None:
                self.send(first)
            if not self._wait_for(grace_s):
                self.send(signal.SIGTERM)
                if not self._wait_for(term_s):
                    self.send(signal.SIGKILL)
                    self.proc.wait()
        try:                               # a grandchild left in the group: not kept either
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self._ended()
        if self._own_log and self.log is not None:
            self.log.unlink(missing_ok=True)
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL to the group at once (a crashed child), and reaped."""
        self.send(signal.SIGKILL)
        if self.proc is not None:
            self.proc.wait()
            self._ended()

    def _ended(self) -> None:
        if self.proc is None:
            return
        with _lock:
            if _running.pop(self.proc.pid, None) is not None and not _running:
                _restore()
        if self._err is not None:
            self._err.close()
            self._err = None

    def __enter__(self) -> "Child":
        return self.start() if self.proc is None else self

    def __exit__(self, *exc) -> None:
        self.stop()
