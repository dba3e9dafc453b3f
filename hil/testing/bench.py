"""A bench for one ECU test: ``hil run`` with its control socket and log in the test's
folder, optionally the reference controller as the ECU, and the calls a test makes.

:class:`HilBench` is what the pytest fixture ``hil_bench`` gives (hil.testing.plugin) and
what a YAML scenario runs on (hil.testing.scenario). It talks to the bridge only through
hil.runtime.control, the same requests as ``hil ctl``.

Time. ``bench.t`` is simulated time, ``k * period``. In lockstep (``mode="fast"``, the
default) the bridge runs with ``--hold``: it runs only as far as the bench asks, so
``run_for``, ``run_until`` and actions scheduled with ``at`` happen at exact cycles, the
same on every run. In real time (``mode="realtime"``) the bridge's loop starts at the first
``run_for`` (``--hold``: the test's time 0 is when it begins) and then runs on its own clock;
``run_for`` waits until the simulated time has passed, and ``at`` applies an action at the
first cycle boundary after its time that the bench reaches (the acknowledgement, kept in
``bench.actions``, names the cycle).

Assertions (``assert_in_band``, ``assert_reaches``, ``assert_within``; ``assert_cycle_time``
on the timing of an ECU frame) take tolerances and time windows; a failing one raises :class:`HilAssertion` whose message prints the signal
around the failure, and the signal is kept for the report's plot (``bench.asserted``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from hil.commands.demo import free_udp_port
from hil.config.profile import load_profile
from hil.contract.diagnostics import description_of
try:        # the diag extra (udsoncan, can-isotp): hil_bench.uds
    from hil.contract.uds import UdsTester
    DIAG_MISSING = None
except ModuleNotFoundError as e:
    UdsTester, DIAG_MISSING = None, e.name
from hil.errors import HilError
from hil.runtime.bus import bus_config, open_bus
from hil.runtime.control import ControlClient

MODES = ("fast", "realtime")
ECUS = ("reference", "none")
START_TIMEOUT_S = 120.0       # hil run's start: profile, numba cache, bus (a cold cache compiles)


class HilAssertion(AssertionError):
    """An ECU test's expectation that did not hold (the message shows the signal)."""


@dataclass
class Signal:
    """One signal's history: simulated time ``t`` [s] and values ``v``, numpy arrays."""
    name: str
    t: np.ndarray
    v: np.ndarray

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.v, dtype=dtype)

    def __len__(self) -> int:
        return len(self.v)

    def window(self, t0: float | None = None, t1: float | None = None) -> "Signal":
        m = np.ones(len(self.t), dtype=bool)
        if t0 is not None:
            m &= self.t >= t0 - 1e-9
        if t1 is not None:
            m &= self.t <= t1 + 1e-9
        return Signal(self.name, self.t[m], self.v[m])

    def at(self, t: float) -> float:
        """The value of the cycle at (or just before) simulated time ``t``."""
        i = int(np.searchsorted(self.t, t + 1e-9)) - 1
        if i < 0:
            raise HilError(f"{self.name}: no sample at or before t={t:g} s")
        return float(self.v[i])


@dataclass
class BenchSpec:
    """What to start: profile, bus, ECU, mode and extra arguments."""
    profile: str = "forklift"
    bus: str | None = None
    channel: str | None = None
    bus_opts: list[str] = field(default_factory=list)
    ecu: str = "reference"
    ecu_args: list[str] = field(default_factory=list)
    mode: str = "fast"
    run_args: list[str] = field(default_factory=list)

    def check(self) -> None:
        if self.mode not in MODES:
            raise HilError(f"hil bench: mode {self.mode!r}: must be {' or '.join(MODES)}")
        if self.ecu not in ECUS:
            raise HilError(f"hil bench: ecu {self.ecu!r}: must be {' or '.join(ECUS)}")


def _hil(*args) -> list[str]:
    return [sys.executable, "-m", "hil.cli", *args]


class HilBench:
    """One running bench in the folder ``out`` (the log ``run.mcap``, the socket, the
    events, the processes' stderr). Use as a context manager, or :meth:`start` and
    :meth:`close`."""

    def __init__(self, spec: BenchSpec, out: str | os.PathLike):
        spec.check()
        self.spec = spec
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.log_path = self.out / "run.mcap"
        self.sock_path = self.out / "control.sock"
        self._sock_dir = None
        if len(str(self.sock_path)) > 100:
            # a Unix socket's path has at most 107 bytes; a deep test folder gets a short one
            self._sock_dir = tempfile.mkdtemp(prefix="hil-")
            self.sock_path = Path(self._sock_dir) / "control.sock"
        # the reference controller's side channel (hil.runtime.ecu_link): its targets as
        # ``set("ecu.NAME", ...)``, its fault reports as events; beside the control socket
        self.link_path = self.sock_path.parent / "ecu.sock" if spec.ecu == "reference" else None
        self.events_path = self.out / "events.jsonl"
        self.summary_path = self.out / "bridge.json"
        self.profile = load_profile(spec.profile)
        self.period_s = self.profile.bridge.period_s
        self.k = 0
        self.asserted: dict[str, Signal] = {}
        self.marks: list[tuple[float, str]] = []       # (t, label): shown on the plot
        self.actions: list[dict] = []                  # every acknowledged change
        self._scheduled: list[tuple[int, int, str, Callable]] = []
        self._n_sched = 0
        self.run_proc = self.ecu_proc = None
        self.client: ControlClient | None = None
        self._silenced: list[tuple[float, float]] = []  # (from, to): the test silenced the ECU
        self._closed = False
        self._uds: UdsTester | None = None
        self.bus_args: list[str] = []

    # ---- start and stop ---------------------------------------------------------------
    @property
    def fast(self) -> bool:
        return self.spec.mode == "fast"

    def _bus_args(self) -> list[str]:
        s = self.spec
        args = []
        if s.bus:
            args += ["--bus", s.bus]
        if s.channel:
            args += ["--channel", s.channel]
        opts = list(s.bus_opts)
        iface = s.bus or (self.profile.bridge.bus or {}).get("interface")
        if iface == "udp_multicast" and not any(o.startswith("port=") for o in opts):
            # a port of its own: tests running side by side do not hear each other
            opts.append(f"port={free_udp_port()}")
        for o in opts:
            args += ["--bus-opt", o]
        return args

    def start(self) -> "HilBench":
        s = self.spec
        bus = self.bus_args = self._bus_args()
        args = ["run", "--profile", s.profile, *bus, "--control", str(self.sock_path),
                "--log", str(self.log_path), "--events-file", str(self.events_path),
                "--summary", str(self.summary_path), *s.run_args]
        if self.link_path is not None:
            args += ["--ecu-link", str(self.link_path)]
        # --hold: lockstep runs only as far as the bench asks; real time starts its loop
        # at the first run_for, so that the test's t = 0 is when it begins
        args += ["--fast", "--hold"] if self.fast else ["--hold"]
        self.run_err = open(self.out / "bridge.stderr", "w")
        self.run_proc = subprocess.Popen(_hil(*args), stdout=subprocess.DEVNULL,
                                         stderr=self.run_err)
        if s.ecu == "reference":
            # started beside the bridge, not after it: in lockstep the bridge holds before
            # cycle 0 until the first advance, and in real time it is safe until the ECU
            # speaks; the ECU waits for the bench's first sensor frame
            self.ecu_err_path = self.out / "ecu.stderr"
            self.ecu_err = open(self.ecu_err_path, "w")
            # in real time the ECU stand-in asks for SCHED_FIFO (below the bridge's), as an
            # ECU has its own CPU: a normal process answers 1000 ticks a second only when the
            # machine has time for it, and under `nice` or load it has not (docs/ecu_tests.md)
            rt = ["--no-rt"] if self.fast else []
            self.ecu_proc = subprocess.Popen(
                _hil("controller", "--profile", s.profile, *bus, *rt, "--linger", "1e6",
                     "--wait", "600", "--record", str(self.out / "ecu.json"),
                     "--ecu-link", str(self.link_path), *s.ecu_args),
                stdout=subprocess.DEVNULL, stderr=self.ecu_err)
        end = time.monotonic() + START_TIMEOUT_S
        while not self.sock_path.exists():
            if self.run_proc.poll() is not None:
                raise HilError(f"hil run exited at start (rc {self.run_proc.returncode}): "
                               f"{self._tail(self.out / 'bridge.stderr')}")
            if time.monotonic() > end:
                raise HilError(f"hil run: no control socket after {START_TIMEOUT_S:g} s")
            time.sleep(0.05)
        self.client = ControlClient(self.sock_path, timeout=None)
        self.k = self._call("read", names=["k"])["k"]
        if self.ecu_proc is not None:
            # ready when it says so: its bus is open, so it hears the first sensor frame
            while "hil controller:" not in self.ecu_err_path.read_text():
                if self.ecu_proc.poll() is not None:
                    raise HilError(f"hil controller exited at start (rc "
                                   f"{self.ecu_proc.returncode}): {self._tail(self.ecu_err_path)}")
                if time.monotonic() > end:
                    raise HilError(f"hil controller: not ready after {START_TIMEOUT_S:g} s")
                time.sleep(0.02)
            # and connected to the bench's ECU link: its targets can be set from t = 0 on
            while not (self._call("read", names=["k"]).get("ecu") or {}).get("connected"):
                if self.ecu_proc.poll() is not None or time.monotonic() > end:
                    raise HilError(f"hil controller: no hello on the ECU link "
                                   f"{self.link_path}: {self._tail(self.ecu_err_path)}")
                time.sleep(0.02)
        return self

    @staticmethod
    def _tail(p: Path, n: int = 5) -> str:
        try:
            return " | ".join(p.read_text().strip().splitlines()[-n:])
        except OSError:
            return ""

    def stop_ecu(self) -> None:
        """End the ECU process at once (SIGKILL): the ECU goes silent, as a crashed one."""
        self._silenced.append((self.t, float("inf")))
        if self.ecu_proc is not None and self.ecu_proc.poll() is None:
            self.ecu_proc.kill()
            self.ecu_proc.wait()

    @property
    def diagnostics(self):
        """The profile's diagnostic description (hil.contract.diagnostics)."""
        desc = description_of(self.profile)
        if desc is None:
            raise HilError(f"{self.profile.path}: diagnostics: missing (no UDS on this profile)")
        return desc

    @property
    def uds(self):
        """A UDS tester on the bench's bus (udsoncan's Client over can-isotp,
        hil.contract.uds), opened at first use, closed with the bench."""
        if self._uds is None:
            if UdsTester is None:
                raise HilError(f"hil_bench.uds: {DIAG_MISSING} is not installed (pip install "
                               f"'hil-bench-bridge[diag]')")
            opts = [self.bus_args[i + 1] for i, a in enumerate(self.bus_args) if a == "--bus-opt"]
            cfg = bus_config(self.profile.bridge, self.spec.bus, self.spec.channel, opts,
                             str(self.profile.path))
            bus, _ = open_bus(cfg)
            try:
                self._uds = UdsTester(bus, self.profile.diagnostics, self.diagnostics).open()
            except BaseException:
                bus.shutdown()
                raise
        return self._uds.client

    def close(self) -> None:
        """Stop the bridge (its log is finished and kept) and the ECU."""
        if self._closed:
            return
        self._closed = True
        if self._uds is not None:
            self._uds.close()
            self._uds.bus.shutdown()
        if self.client is not None:
            try:
                self.client.request({"op": "stop"}, timeout=10)
            except HilError:
                pass
            self.client.close()
        if self.run_proc is not None:
            try:
                self.run_proc.wait(30)
            except subprocess.TimeoutExpired:
                self.run_proc.terminate()
        if self.ecu_proc is not None and self.ecu_proc.poll() is None:
            self.ecu_proc.terminate()       # the bench has stopped: nothing more to answer
        for p in (self.run_proc, self.ecu_proc):
            if p is None:
                continue
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for fh in (getattr(self, "run_err", None), getattr(self, "ecu_err", None)):
            if fh is not None:
                fh.close()
        if self._sock_dir is not None:
            shutil.rmtree(self._sock_dir, ignore_errors=True)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    # ---- requests ---------------------------------------------------------------------
    def _call(self, op: str, **args) -> dict:
        if self.client is None:
            raise HilError("the bench is not started")
        ack = self.client.request({"op": op, **args})
        if not ack.get("ok"):
            raise HilError(f"{op}: {ack.get('error')}")
        if ack.get("k") is not None:
            self.k = max(self.k, int(ack["k"]))
        return ack

    def _change(self, op: str, label: str, **args) -> dict:
        ack = self._call(op, **args)
        self.actions.append(ack)
        self.marks.append((ack["t"], label))
        return ack

    @property
    def t(self) -> float:
        """Simulated time the bench has reached [s]."""
        return self.k * self.period_s

    def _k_of(self, t: float) -> int:
        return int(round(t / self.period_s))

    def _advance_to(self, k: int) -> None:
        """Run to cycle ``k``, applying the actions scheduled on the way at their cycles."""
        while True:
            due = sorted(x for x in self._scheduled if x[0] <= k)
            if not due:
                break
            ks, _n, _label, fn = due[0]
            self._scheduled.remove(due[0])
            if ks > self.k:
                self._call("advance", until_k=ks)
            fn()
        if k > self.k:
            self._call("advance", until_k=k)

    def run_for(self, seconds: float) -> None:
        """Run ``seconds`` of simulated time (lockstep: exactly; real time: at least)."""
        self._advance_to(self.k + self._k_of(seconds))

    def run_until(self, cond: Callable[[dict], bool], timeout: float, names=None,
                  step: float = 0.01) -> float:
        """Run until ``cond(values)`` holds, checked every ``step`` simulated seconds on a
        ``read`` (``names``: the names it needs, default all); the simulated time it held
        at. Raises :class:`HilAssertion` after ``timeout`` simulated seconds."""
        k_end = self.k + self._k_of(timeout)
        n = max(1, self._k_of(step))
        while True:
            vals = self.read(*(names or ()))
            if cond(vals):
                return self.t
            if self.k >= k_end:
                raise self._fail(f"run_until: the condition did not hold within {timeout:g} s "
                                   f"(t={self.t:.3f} s; last values {_short(vals)})")
            self._advance_to(min(self.k + n, k_end))

    def read(self, *names) -> dict:
        """The current values (all, or ``names``): see hil.runtime.control."""
        return self._call("read", names=list(names) or None)["values"]

    def history(self, name: str, since: float = 0.0) -> Signal:
        """Every cycle's value of ``name`` from ``since`` [s] on (a plant output such as
        ``p_cyl``, ``sensor.p_cyl``, ``u.speed_ref``, ``cmd.speed_ref``, ``state``, or a
        signal of a frame the ECU sends, ``ecu.FRAME.SIGNAL``, in the DBC's units)."""
        ack = self._call("history", names=["t", name], since=self._k_of(since))
        c = ack["columns"]
        return Signal(name, np.asarray(c["t"]), np.asarray(c[name]))

    def events(self, kind: str | None = None) -> list[dict]:
        """The bridge's events so far (watchdog, resume, control, ...)."""
        if not self.events_path.exists():
            return []
        evs = [json.loads(line) for line in self.events_path.read_text().splitlines() if line]
        return [e for e in evs if kind is None or e["kind"] == kind]

    # ---- changes, now or at a time ----------------------------------------------------
    def fault(self, channel: str, kind: str, value=None) -> dict:
        return self._change("fault", f"fault {channel} {kind}", channel=channel, kind=kind,
                            value=value)

    def clear(self, channel: str, kind: str | None = None) -> dict:
        return self._change("clear", f"clear {channel}", channel=channel, kind=kind)

    def set(self, name: str, value) -> dict:
        """A tunable plant parameter (``load.payload``), or with the reference controller
        one of its targets (``ecu.target_height``, ``ecu.hold``; hil.runtime.ecu_link)."""
        return self._change("set", f"set {name}", name=name, value=value)

    def ecu(self) -> dict:
        """What the reference controller reported over the ECU link: ``connected``,
        ``cycle``, ``targets`` (SI), ``faults`` (the input fault it latched)."""
        return self._call("read", names=["k"]).get("ecu") or {}

    def force(self, input: str, value) -> dict:
        return self._change("force", f"force {input}", input=input, value=value)

    def release(self, input: str | None = None) -> dict:
        return self._change("release", f"release {input or 'all'}", input=input)

    def pause_link(self, seconds: float) -> dict:
        ack = self._change("pause_link", f"pause link {seconds:g} s", seconds=seconds)
        self._silenced.append((ack["t"], ack["t"] + float(ack["seconds"])))
        return ack

    def at(self, t: float, action: str | Callable, *args, **kw) -> None:
        """Schedule ``action`` (a bench method name such as ``"fault"``, or a callable) at
        simulated time ``t``; it runs when run_for/run_until pass that time."""
        fn = getattr(self, action) if isinstance(action, str) else action
        k = self._k_of(t)
        if k < self.k:
            raise HilError(f"at: t={t:g} s is already past (t={self.t:g} s)")
        self._n_sched += 1
        self._scheduled.append((k, self._n_sched, str(action), lambda: fn(*args, **kw)))

    # ---- assertions -------------------------------------------------------------------
    def _hist_for(self, name: str) -> Signal:
        s = self.history(name)
        self.asserted[name] = s
        return s

    def assert_in_band(self, name: str, lo: float, hi: float, t0: float | None = None,
                       t1: float | None = None) -> None:
        """``name`` stays within [lo, hi] over the window [t0, t1] (default: all)."""
        s = self._hist_for(name)
        w = s.window(t0, t1)
        if not len(w):
            raise self._fail(f"{name}: no samples in [{t0}, {t1}] s (the run reached "
                               f"t={self.t:.3f} s)")
        bad = np.flatnonzero(~((w.v >= lo) & (w.v <= hi)))
        if len(bad):
            i = int(bad[0])
            raise self._fail(f"{name} left [{lo:g}, {hi:g}] at t={w.t[i]:.3f} s: {w.v[i]:.6g} "
                               f"({len(bad)} of {len(w)} samples in [{_w(t0)}, {_w(t1)}] s "
                               f"outside)\n{_around(s, w.t[i], lo, hi)}")

    def assert_reaches(self, name: str, target: float, tol: float, by: float,
                       hold_until: float | None = None) -> float:
        """``name`` comes within ``tol`` of ``target`` by simulated time ``by`` and, with
        ``hold_until``, stays there until then; the time it first got there."""
        s = self._hist_for(name)
        inside = np.abs(s.v - target) <= tol
        hit = np.flatnonzero(inside & (s.t <= by + 1e-9))
        if not len(hit):
            w = s.window(None, by)
            best = int(np.argmin(np.abs(w.v - target))) if len(w) else None
            near = (f"; closest {w.v[best]:.6g} at t={w.t[best]:.3f} s" if best is not None
                    else "")
            raise self._fail(f"{name} did not reach {target:g} +- {tol:g} by t={by:g} s{near}"
                               f"\n{_around(s, by, target - tol, target + tol)}")
        t_hit = float(s.t[hit[0]])
        if hold_until is not None:
            self.assert_in_band(name, target - tol, target + tol, t_hit, hold_until)
        return t_hit

    def assert_within(self, name: str, cond: Callable[[np.ndarray], np.ndarray], after: float,
                      within: float, what: str = "the condition") -> float:
        """``cond(values)`` (elementwise on the signal) holds at some cycle in
        [after, after + within]; the delay from ``after`` to the first such cycle."""
        s = self._hist_for(name)
        w = s.window(after, after + within)
        ok = np.flatnonzero(np.asarray(cond(w.v), dtype=bool))
        if not len(ok):
            raise self._fail(f"{name}: {what} did not hold within {within * 1e3:g} ms after "
                               f"t={after:g} s\n{_around(s, after + within, None, None)}")
        return float(w.t[ok[0]] - after)

    def frame_timing(self, frame: str | None = None) -> dict:
        """Each ECU frame's timing so far (hil.runtime.ecu_frames): ``frames``,
        ``cycle_ms`` (the DBC's), ``interval_mean_ms``, ``jitter_p50_ms``, ``jitter_p99_ms``,
        ``jitter_max_ms``, ``missed``, ``bursts``; ``frame``: that frame's only."""
        frames = (self._call("read", names=["k"], timing=True).get("ecu") or {}).get("frames") or {}
        if frame is None:
            return frames
        if frame not in frames:
            raise HilError(f"frame_timing: {frame}: not a frame the ECU sends (the ECU sends "
                           f"{', '.join(frames) or 'none'})")
        return frames[frame]

    def assert_cycle_time(self, frame: str, cycle: float, jitter: float,
                          missed: int = 0, bursts: int = 0, min_frames: int = 2) -> dict:
        """The ECU sends ``frame`` every ``cycle`` seconds: the mean of its intervals within
        ``jitter`` of ``cycle``, the p99 and the largest of ``|interval - cycle|`` within
        ``jitter``, at most ``missed`` missed cycles and ``bursts`` bursts, and at least
        ``min_frames`` frames. (The timing is measured against the DBC's cycle time, which
        must be ``cycle``.) Returns the timing."""
        tm = self.frame_timing(frame)
        where = f"{frame}: cycle {cycle * 1e3:g} ms +- {jitter * 1e3:g} ms"
        n = tm.get("frames", 0)
        if n < min_frames or "interval_mean_ms" not in tm:
            raise self._fail(f"{where}: {n} frames by t={self.t:.3f} s (at least "
                             f"{min_frames} needed): the ECU did not send it")
        dbc = tm.get("cycle_ms")
        if dbc is None or abs(dbc * 1e-3 - cycle) > 1e-9:
            raise self._fail(f"{where}: the DBC gives it "
                             f"{'no cycle time' if dbc is None else f'{dbc:g} ms'}")
        mean = tm["interval_mean_ms"] * 1e-3
        probs = []
        if abs(mean - cycle) > jitter:
            probs.append(f"mean interval {tm['interval_mean_ms']:g} ms")
        for key in ("jitter_p99_ms", "jitter_max_ms"):
            if tm[key] * 1e-3 > jitter + 1e-12:
                probs.append(f"{key[:-3].replace('_', ' ')} {tm[key]:g} ms")
        if tm["missed"] > missed:
            probs.append(f"{tm['missed']} missed cycles (allowed {missed})")
        if tm["bursts"] > bursts:
            probs.append(f"{tm['bursts']} bursts (allowed {bursts})")
        if probs:
            raise self._fail(f"{where}: {'; '.join(probs)} over {n} frames "
                             f"(intervals {tm['interval_min_ms']:g}..{tm['interval_max_ms']:g} ms, "
                             f"jitter p50 {tm['jitter_p50_ms']:g} ms)")
        return tm

    # ---- real time: what a failure may owe to the machine --------------------------------
    def lost_real_time(self) -> list[dict]:
        """The watchdog events the test did not cause (no ``stop_ecu``, no ``pause_link``
        before them): the ECU's commands stopped coming while the test let it run. In
        lockstep the bench waits for every answer, so there are none unless the ECU failed;
        in real time a machine that does not give the bridge and the ECU their CPU in time
        causes them as well (docs/ecu_tests.md, real time)."""
        wd = self.profile.bridge.watchdog_cycles * self.period_s
        out = []
        for e in self.events("watchdog"):
            t_last = e.get("last_valid_k", e["k"]) * self.period_s
            if not any(t0 - 1e-9 <= t_last and e["t"] <= t1 + wd + 1e-9 for t0, t1 in self._silenced):
                out.append(e)
        return out

    def _fail(self, msg: str) -> HilAssertion:
        """The assertion to raise; in real time it says when the bench lost real time
        before it (then the failure may be the machine's, not the ECU's)."""
        if not self.fast:
            lost = self.lost_real_time()
            if lost:
                ts = ", ".join(f"{e['t']:.3f}" for e in lost[:8]) + (" ..." if len(lost) > 8 else "")
                msg += (f"\n  note: real time was not held: the bench's watchdog fired at t={ts} s "
                        f"without the test silencing the ECU (its commands came too late: a "
                        f"machine that did not run the bridge and the ECU in time); run it in "
                        f"lockstep (--hil-mode fast) to tell the ECU's failure from the machine's")
        return HilAssertion(msg)

    # ---- the report ---------------------------------------------------------------------
    def plot(self, path: str | os.PathLike, names=None) -> Path | None:
        """A PNG of the asserted signals (or ``names``), the changes marked; None when
        there is nothing to plot."""
        sigs = dict(self.asserted)
        for n in names or ():
            if n not in sigs:
                try:
                    sigs[n] = self.history(n)
                except HilError:
                    pass
        if not sigs:
            return None
        import matplotlib            # heavy: only when a report needs a plot
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(len(sigs), 1, figsize=(8, 2.2 * len(sigs)), sharex=True,
                                 squeeze=False)
        for ax, (n, s) in zip(axes[:, 0], sigs.items()):
            ax.plot(s.t, s.v, lw=1)
            ax.set_ylabel(n)
            for t, label in self.marks:
                ax.axvline(t, color="r", lw=0.8, ls="--")
            ax.grid(True, lw=0.3)
        for t, label in self.marks:
            axes[0, 0].annotate(label, (t, 1.0), xycoords=("data", "axes fraction"),
                                fontsize=7, color="r", rotation=90, va="top")
        axes[-1, 0].set_xlabel("simulated time [s]")
        fig.tight_layout()
        path = Path(path)
        fig.savefig(path, dpi=80)
        plt.close(fig)
        return path


def _w(x):
    return "start" if x is None else f"{x:g}"


def _short(vals: dict, n: int = 6) -> str:
    items = list(vals.items())[:n]
    return ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in items)


def _around(s: Signal, t: float, lo, hi, n: int = 6) -> str:
    """The signal's samples around ``t``, every 10th cycle, as lines ``t  value  [flag]``."""
    i = int(np.clip(np.searchsorted(s.t, t), 0, max(len(s.t) - 1, 0)))
    idx = sorted(set(int(j) for j in np.clip(np.arange(i - 10 * n, i + 10 * n + 1, 10), 0,
                                             len(s.t) - 1)))
    lines = [f"  {s.name} around t={t:.3f} s:"]
    for j in idx:
        v = s.v[j]
        flag = ""
        if lo is not None and hi is not None and not (lo <= v <= hi):
            flag = "  <- outside"
        lines.append(f"    t={s.t[j]:9.3f} s  {v: .6g}{flag}")
    return "\n".join(lines)
