"""A bench for one ECU test: ``hil run`` with its control socket and log in the test's
folder, optionally the reference controller or an ECU command (``ecu_cmd``: the ECU under
test started as a program, its bus handed over by placeholders, :func:`ecu_command`;
connected at its first valid command frame) as the ECU, and the calls a test makes.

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
on the timing of an ECU frame) take tolerances and time windows; a failing one raises
:class:`HilAssertion` whose message prints the signal around the failure in the signal's
display unit (hil.testing.display: bar, mm, rpm), the signal is kept for the report's plot
(``bench.asserted``), and each check, passed or failed, is booked with what it measured
(``bench.checks``: the HTML report and the JUnit properties read them,
hil.testing.html_report).
"""

from __future__ import annotations

import json
import math
import os
import shlex
import shutil
import signal
import string
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import can
import numpy as np
from mcap.writer import Writer as McapWriter

from hil.profiles import load_profile
from hil.contract import dm as j1939_dm
from hil.contract.diagnostics import description_of
try:        # the diag extra (udsoncan, can-isotp): hil_bench.uds
    from hil.contract.uds import UdsTester
    DIAG_MISSING = None
except ModuleNotFoundError as e:
    UdsTester, DIAG_MISSING = None, e.name
from hil.contract.xcp import XcpMaster, need_xcp, read_a2l
from hil.errors import HilError
from hil.io.stimulus_table import read_table
from hil.procs import Child, error_tail, free_udp_port
from hil.runtime.bridge import all_rejected_lines
from hil.runtime.bus import bus_config, open_bus
from hil.runtime.control import ControlClient
from hil.testing import html_report
from hil.testing.display import Display

MODES = ("fast", "realtime")
ECUS = ("reference", "none")
ECU_READY_S = 10.0            # an ECU command's first valid command frame, wall time
ECU_STOP_S = 5.0              # an ECU command's stop: SIGINT, this long, SIGTERM, this long, SIGKILL
START_TIMEOUT_S = 120.0       # hil run's start: profile, numba cache, bus (a cold cache compiles)
DIED_WAIT_S = 30.0            # a bridge that refused a request because its run ended: its exit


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
    ecu_expected: bool = True      # False: no ECU is expected to speak (no ECU verdict)
    ecu_cmd: str | None = None     # the ECU under test as a command (placeholders: ecu_command)
    ecu_cwd: str | None = None     # where it runs (a scenario's folder, a test file's)
    ecu_ready: float = ECU_READY_S  # wall seconds for its first valid command frame

    @property
    def reference(self) -> bool:
        """The reference controller is the ECU (not an ECU command, not ``none``)."""
        return self.ecu == "reference" and not self.ecu_cmd

    def check(self) -> None:
        if self.mode not in MODES:
            raise HilError(f"hil bench: mode {self.mode!r}: must be {' or '.join(MODES)}")
        if self.ecu not in ECUS:
            raise HilError(f"hil bench: ecu {self.ecu!r}: must be {' or '.join(ECUS)}")
        if self.ecu_cmd is not None and not str(self.ecu_cmd).strip():
            raise HilError("hil bench: ecu_cmd: empty command")
        if not self.ecu_ready > 0:
            raise HilError(f"hil bench: ecu_ready: {self.ecu_ready!r}: must be > 0 s")


PLACEHOLDERS = ("python", "bus", "channel", "port", "profile", "dbc", "mode", "out")


def ecu_command(template: str, values: dict[str, str]) -> list[str]:
    """The argument list of an ECU command: ``template`` split as a shell would
    (``shlex``), each word's placeholders (``{port}``, ... :data:`PLACEHOLDERS`) filled from
    ``values``; an unknown placeholder or a broken template is one line."""
    try:
        words = shlex.split(template)
    except ValueError as e:
        raise HilError(f"hil bench: ecu_cmd: {template!r}: {e}") from None
    out = []
    for w in words:
        try:
            names = [f for _, f, _, _ in string.Formatter().parse(w) if f is not None]
        except ValueError as e:
            raise HilError(f"hil bench: ecu_cmd: {w!r}: {e} (a literal brace is {{{{ or }}}})") from None
        for n in names:
            if n not in PLACEHOLDERS:
                raise HilError(f"hil bench: ecu_cmd: {{{n}}}: not a placeholder (placeholders: "
                               f"{', '.join('{' + p + '}' for p in PLACEHOLDERS)})")
        out.append(w.format_map(values))
    if not out:
        raise HilError("hil bench: ecu_cmd: empty command")
    return out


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
        self.link_path = self.sock_path.parent / "ecu.sock" if spec.reference else None
        self.events_path = self.out / "events.jsonl"
        self.summary_path = self.out / "bridge.json"
        self.profile = load_profile(spec.profile)
        self.period_s = self.profile.bridge.period_s
        self.k = 0
        self.asserted: dict[str, Signal] = {}
        # for the report (hil.testing.html_report): every check with what it measured, every
        # change with its arguments, the names read and the histories fetched
        self.checks: list[dict] = []
        self.changes: list[dict] = []
        self.read_names: dict[str, None] = {}
        self.seen: dict[str, Signal] = {}
        self._display: Display | None = None
        self.marks: list[tuple[float, str]] = []       # (t, label): shown on the plot
        self.actions: list[dict] = []                  # every acknowledged change
        self._scheduled: list[tuple[int, int, str, Callable]] = []
        self._n_sched = 0
        self.run_proc = self.ecu_proc = None
        self.ecu_log_path = self.out / "ecu.log"          # an ECU command's stdout + stderr
        self.port: int | None = None                      # udp_multicast's port, once started
        self.ecu_argv: list[str] | None = None
        self._ecu_out = None
        self.client: ControlClient | None = None
        self._silenced: list[tuple[float, float]] = []  # (from, to): the test silenced the ECU
        self._closed = False
        self._uds: UdsTester | None = None
        self._j1939_bus = None
        self._xcp: BenchXcp | None = None
        # the A2L of the reference controller's XCP slave (it writes it at start)
        self.a2l_path = self.out / "ecu.a2l"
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
            opts.append(f"port={self.port or free_udp_port()}")
        for o in opts:
            if o.startswith("port="):
                self.port = int(o.split("=", 1)[1])
        self._bus_opts = opts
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
        # supervised (hil.procs): own process groups, dying with this process, a stop
        # signal to it passed on to them; their stderr kept beside the log
        self.run_proc = Child("hil run", _hil(*args), log=self.out / "bridge.stderr").start()
        if s.reference:
            # started beside the bridge, not after it: in lockstep the bridge holds before
            # cycle 0 until the first advance, and in real time it is safe until the ECU
            # speaks; the ECU waits for the bench's first sensor frame
            self.ecu_err_path = self.out / "ecu.stderr"
            # in real time the ECU stand-in asks for SCHED_FIFO (below the bridge's), as an
            # ECU has its own CPU: a normal process answers 1000 ticks a second only when the
            # machine has time for it, and under `nice` or load it has not (docs/ecu_tests.md)
            rt = ["--no-rt"] if self.fast else []
            self.ecu_proc = Child(
                "hil controller",
                _hil("controller", "--profile", s.profile, *bus, *rt, "--linger", "1e6",
                     "--wait", "600", "--record", str(self.out / "ecu.json"),
                     "--ecu-link", str(self.link_path),
                     *(["--a2l", str(self.a2l_path)] if self.profile.xcp is not None else []),
                     *s.ecu_args),
                log=self.ecu_err_path).start()
        if s.ecu_cmd:
            self._start_ecu_cmd()
        self.run_proc.wait_until(self.sock_path.exists, START_TIMEOUT_S, "no control socket")
        self.client = ControlClient(self.sock_path, timeout=None)
        self.k = self._call("read", names=["k"])["k"]
        if s.ecu_cmd:
            self._wait_ecu_connected()
        if self.ecu_proc is not None and s.reference:
            # ready when it says so: its bus is open, so it hears the first sensor frame
            self.ecu_proc.wait_until(lambda: "hil controller:" in self.ecu_proc.stderr_text(),
                                     START_TIMEOUT_S, "no start line")
            # and connected to the bench's ECU link: its targets can be set from t = 0 on
            self.ecu_proc.wait_until(
                lambda: (self._call("read", names=["k"]).get("ecu") or {}).get("connected"),
                START_TIMEOUT_S, f"no hello on the ECU link {self.link_path}", poll_s=0.02)
        return self

    # ---- the ECU under test as a command ----------------------------------------------
    def ecu_values(self) -> dict[str, str]:
        """What an ECU command's placeholders stand for (docs/ecu_tests.md)."""
        s, prof = self.spec, self.profile
        bus = prof.bridge.bus or {}
        dbc = ""
        if prof.contract is not None and prof.contract.file:
            dbc = str((Path(prof.path).parent / prof.contract.file).resolve())
        return {"python": sys.executable, "bus": str(s.bus or bus.get("interface") or ""),
                "channel": str(s.channel or bus.get("channel") or ""),
                "port": "" if self.port is None else str(self.port),
                "profile": str(Path(prof.path).resolve()), "dbc": dbc, "mode": s.mode,
                "out": str(self.out)}

    def ecu_name(self) -> str:
        """How errors call the ECU command: ``the ECU (python lcu.py --port 40001)``."""
        text = shlex.join(self.ecu_argv) if self.ecu_argv else (self.spec.ecu_cmd or "")
        return f"the ECU ({text if len(text) <= 80 else text[:77] + '...'})"

    def ecu_output(self, n: int = 5) -> str:
        """The last lines of the ECU command's output (stdout and stderr, ``ecu.log``)."""
        try:
            text = self.ecu_log_path.read_text(errors="replace")
        except OSError:
            return ""
        return error_tail(text, n)

    def _start_ecu_cmd(self) -> None:
        s = self.spec
        vals = self.ecu_values()
        self.ecu_argv = ecu_command(s.ecu_cmd, vals) + list(s.ecu_args)
        env = dict(os.environ, PYTHONUNBUFFERED="1", HIL_BUS=vals["bus"],
                   HIL_CHANNEL=vals["channel"], HIL_PORT=vals["port"],
                   HIL_BUS_OPTS=" ".join(self._bus_opts), HIL_PROFILE=vals["profile"],
                   HIL_DBC=vals["dbc"], HIL_MODE=vals["mode"], HIL_OUT=vals["out"])
        # its stdout and stderr in one file beside the log, in the order written
        self._ecu_out = open(self.ecu_log_path, "wb")
        try:
            self.ecu_proc = Child(self.ecu_name(),
                                  ["/bin/sh", "-c", 'exec "$@" 2>&1', "ecu", *self.ecu_argv],
                                  log=self.out / "ecu.stderr", stdout=self._ecu_out,
                                  cwd=s.ecu_cwd, env=env).start()
        except OSError as e:
            raise HilError(f"{self.ecu_name()}: cannot start: {e}") from None

    def _ecu_connected(self) -> bool:
        """A command frame of the ECU's has been accepted (its first valid command)."""
        frames = (self._call("read", names=["k"], timing=True).get("ecu") or {}).get("frames") or {}
        return any(f.get("mapped") and f.get("accepted", 0) > 0 for f in frames.values())

    def _ecu_gone(self, what: str) -> HilError:
        out = self.ecu_output()
        return HilError(f"{self.ecu_name()} exited (rc {self.ecu_proc.poll()}) {what}"
                        + (f"; its last output: {out}" if out else "; it wrote nothing"))

    def _wait_ecu_connected(self) -> None:
        """Ready when the ECU has spoken: its first line of output (its bus is open; an ECU
        that writes nothing is given the ready time for it), then, the bench running, its
        first valid command frame within the ready time (wall seconds)."""
        s, p = self.spec, self.ecu_proc
        end = time.monotonic() + s.ecu_ready
        while not self.ecu_log_path.stat().st_size and time.monotonic() < end:
            if p.poll() is not None:
                raise self._ecu_gone("before it sent a command frame")
            time.sleep(0.02)
        end = time.monotonic() + s.ecu_ready
        while not self._ecu_connected():
            if p.poll() is not None:
                raise self._ecu_gone("before it sent a valid command frame")
            if time.monotonic() > end:
                out = self.ecu_output()
                raise HilError(f"{self.ecu_name()} sent no valid command frame within "
                               f"{s.ecu_ready:g} s (the bench at t={self.t:.3f} s)"
                               + (f"; its last output: {out}" if out else "; it wrote nothing"))
            # on in steps of 20 ms (the bench holds between requests: a request a cycle
            # would cost a wait each)
            self._advance_to(self.k + max(1, self._k_of(0.020)))

    def _died(self) -> str:
        """Why the bridge is gone, once it is (``; hil run exited (rc 1): ... | ValueError:
        ...``), waiting a little for a bridge that is ending; empty while it runs on."""
        p = self.run_proc
        if p is None:
            return ""
        end = time.monotonic() + DIED_WAIT_S
        while p.poll() is None and time.monotonic() < end:
            time.sleep(0.05)
        return "" if p.poll() is None else f"; {p.exited()}"

    def stop_ecu(self) -> None:
        """End the ECU process at once (SIGKILL): the ECU goes silent, as a crashed one."""
        self._silenced.append((self.t, float("inf")))
        if self.ecu_proc is not None and self.ecu_proc.running():
            self.ecu_proc.kill()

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

    @property
    def xcp(self) -> "BenchXcp":
        """The bench's XCP master (pyxcp, hil.contract.xcp) on the bench's bus, to the ECU's
        slave on the profile's ``xcp:`` ids, by the names of its A2L; opened at first use,
        closed with the bench (its measurements then written to ``xcp.mcap``)."""
        if self._xcp is None:
            self._xcp = BenchXcp(self)
        return self._xcp

    def _open_bus(self):
        opts = [self.bus_args[i + 1] for i, a in enumerate(self.bus_args) if a == "--bus-opt"]
        cfg = bus_config(self.profile.bridge, self.spec.bus, self.spec.channel, opts,
                         str(self.profile.path))
        return open_bus(cfg)[0]

    # ---- J1939 diagnostic messages (hil.contract.dm; the bridge decodes them) -----------
    def dm_history(self, kind: str = "dm1", source_address: int | None = None) -> list:
        """Every DM1 that changed (``kind`` dm1) or every DM2 (dm2) the bridge decoded,
        from any ECU or from ``source_address``: ``[(t, DmMessage)]`` on the plant's clock."""
        pgn = j1939_dm.PGN_DM1 if kind == "dm1" else j1939_dm.PGN_DM2
        out = []
        for ev in self.events(kind):
            if source_address is not None and ev["source_address"] != source_address:
                continue
            out.append((ev["t"], j1939_dm.DmMessage(
                pgn, ev["source_address"], ev["lamps"],
                tuple(j1939_dm.J1939Dtc(d["spn"], d["fmi"], d["oc"]) for d in ev["dtcs"]),
                ev["transport"])))
        return out

    def dm1(self, source_address: int | None = None):
        """The last DM1 (active DTCs, lamps) the bench decoded, from any ECU or from
        ``source_address`` (hil.contract.dm.DmMessage); None before the first."""
        h = self.dm_history("dm1", source_address)
        return h[-1][1] if h else None

    def dm2(self, source_address: int | None = None):
        """The last DM2 (previously active DTCs) the bench decoded; None before one."""
        h = self.dm_history("dm2", source_address)
        return h[-1][1] if h else None

    def j1939_request(self, pgn: str | int, destination: int = 0xFF) -> None:
        """Send a J1939 Request (PGN 59904) for ``pgn`` (DM1, DM2, DM3, DM11 or a number)
        to ``destination`` (default all), from the bench's J1939 address (0xF9, the
        off-board diagnostic tool's, on a contract without one), on the bench's bus."""
        names = {v: k for k, v in j1939_dm.DM_NAMES.items()}
        if isinstance(pgn, str):
            if pgn not in names:
                raise HilError(f"j1939_request: {pgn!r}: not {', '.join(names)} or a PGN")
            pgn = names[pgn]
        node = getattr(self.profile.contract, "j1939", None) if self.profile.contract else None
        sa = node[0] if isinstance(node, (tuple, list)) else 0xF9
        if self._j1939_bus is None:
            opts = [self.bus_args[i + 1] for i, a in enumerate(self.bus_args) if a == "--bus-opt"]
            cfg = bus_config(self.profile.bridge, self.spec.bus, self.spec.channel, opts,
                             str(self.profile.path))
            self._j1939_bus, _ = open_bus(cfg)
        fid, data = j1939_dm.request_frame(pgn, sa, destination)
        self._j1939_bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=True))

    def assert_dm1(self, spn: int, fmi: int, after: float, within: float,
                   source_address: int | None = None) -> float:
        """A DM1 (from any ECU, or ``source_address``) holds SPN/FMI at some time in
        [after, after + within]: the first time it does."""
        t1 = after + within
        h = self.dm_history("dm1", source_address)
        # the DM1 in force at ``after`` (the last change before it), then each change in
        hit = None
        before = [m for t, m in h if t < after - 1e-9]
        if before and before[-1].has(spn, fmi):
            hit = after
        else:
            hit = next((t for t, m in h if after - 1e-9 <= t <= t1 + 1e-9 and m.has(spn, fmi)),
                       None)
        who = "any ECU" if source_address is None else f"0x{source_address:02X}"
        expected = f"DM1 of {who} with SPN {spn} FMI {fmi} within {within * 1e3:g} ms after t={after:g} s"
        fig = dict(window=(after, t1), unit="ms", allowed=within * 1e3)
        if hit is None:
            seen = [(round(t, 3), [(d.spn, d.fmi) for d in m.dtcs]) for t, m in h]
            msg = (f"DM1 SPN {spn} FMI {fmi}: not seen from {who} in [{after:g}, {t1:g}] s "
                   f"(DM1 changes (t, [(SPN, FMI)]): {seen or 'none: no DM1 decoded'})")
            self.record_check("dm1", False, expected, "not in the window", message=msg, **fig)
            raise HilAssertion(msg)
        self.record_check("dm1", True, expected,
                          f"at t={hit:.3f} s: {(hit - after) * 1e3:.4g} ms against "
                          f"{within * 1e3:g} ms allowed", at=hit, value=(hit - after) * 1e3, **fig)
        return hit

    def close(self) -> None:
        """Stop the bridge (its log is finished and kept) and the ECU."""
        if self._closed:
            return
        self._closed = True
        if self._uds is not None:
            self._uds.close()
            self._uds.bus.shutdown()
        if self._j1939_bus is not None:
            self._j1939_bus.shutdown()
        if self._xcp is not None:
            self._xcp.close()
        try:
            if self.client is not None:
                try:
                    self.client.request({"op": "stop"}, timeout=10)
                except HilError:
                    pass
                self.client.close()
        finally:
            if self.run_proc is not None:
                # told to stop above: wait for it, then SIGTERM, then SIGKILL
                self.run_proc.stop(grace_s=30.0, term_s=10.0, first=None)
            if self.ecu_proc is not None and self.spec.ecu_cmd:
                # the ECU under test: SIGINT, SIGTERM, SIGKILL to its process group
                self.ecu_proc.stop(grace_s=ECU_STOP_S, term_s=ECU_STOP_S, first=signal.SIGINT)
                self._ecu_out.close()
            elif self.ecu_proc is not None:
                # the bench has stopped: nothing more to answer
                self.ecu_proc.stop(grace_s=10.0, term_s=10.0, first=signal.SIGTERM)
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
        try:
            ack = self.client.request({"op": op, **args})
        except HilError as e:               # the socket went away with the bridge
            raise HilError(f"{op}: {e}{self._died()}") from None
        if not ack.get("ok"):
            err = str(ack.get("error"))
            # a request the run could not take because it ended: say why it ended
            gone = "run ended" in err or "run has ended" in err
            raise HilError(f"{op}: {err}{self._died() if gone else ''}")
        if ack.get("k") is not None:
            self.k = max(self.k, int(ack["k"]))
        return ack

    def _change(self, op: str, label: str, **args) -> dict:
        ack = self._call(op, **args)
        self.actions.append(ack)
        self.marks.append((ack["t"], label))
        self.changes.append({"op": op, "t": ack["t"], "label": label, **args})
        return ack

    @property
    def display(self) -> Display:
        """The display unit of each signal (hil.testing.display)."""
        if self._display is None:
            self._display = Display(self.profile)
        return self._display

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
                raise self._failed("until", None, f"run_until: the condition within "
                                   f"{timeout:g} s", "it did not hold",
                                   f"run_until: the condition did not hold within {timeout:g} s "
                                   f"(t={self.t:.3f} s; last values {_short(vals, disp=self.display)})",
                                   window=(self.t - timeout, self.t))
            self._advance_to(min(self.k + n, k_end))

    def read(self, *names) -> dict:
        """The current values (all, or ``names``): see hil.runtime.control."""
        self.read_names.update(dict.fromkeys(names))
        return self._call("read", names=list(names) or None)["values"]

    def history(self, name: str, since: float = 0.0) -> Signal:
        """Every cycle's value of ``name`` from ``since`` [s] on (a plant output such as
        ``p_cyl``, ``sensor.p_cyl``, ``u.speed_ref``, ``cmd.speed_ref``, ``state``, or a
        signal of a frame the ECU sends, ``ecu.FRAME.SIGNAL``, in the DBC's units)."""
        ack = self._call("history", names=["t", name], since=self._k_of(since))
        c = ack["columns"]
        s = Signal(name, np.asarray(c["t"]), np.asarray(c[name]))
        if since <= 0.0:
            self.seen[name] = s
        return s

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

    def net_fault(self, frame: str | None = None, kind: str | None = None, value=None, *,
                  count: int | None = None, seconds=None, seed: int | None = None) -> dict:
        """A network fault on one of the bench's frames (hil.runtime.netfaults: drop, delay,
        jitter, cycle, crc, counter_freeze, counter_jump, stale, dlc, id_type, fd, burst;
        ``bus_off`` with frame None), for ``count`` frames or ``seconds``, or until
        :meth:`net_clear`. A fault of the link may stop the ECU's commands (it waits for a
        tick that does not come): the bench's watchdog while it lasts is the test's doing,
        as with pause_link."""
        args = {k: v for k, v in (("frame", frame), ("value", value), ("count", count),
                                  ("seconds", seconds), ("seed", seed)) if v is not None}
        ack = self._change("net_fault", f"net fault {frame or 'bus'} {kind}", kind=kind, **args)
        f = ack["fault"]
        t0 = ack["t"]
        if f.get("seconds") is not None:
            t1 = t0 + float(f["seconds"])
        elif f.get("count") is not None and frame is not None:
            t1 = t0 + f["count"] * float(f["frame_cycle_ms"]) * 1e-3
        else:
            t1 = float("inf")           # until net_clear
        self._silenced.append((t0, t1))
        return ack

    def net_clear(self, frame: str | None = None, kind: str | None = None) -> dict:
        """End the network faults of ``frame`` (of ``kind``; none given: every one)."""
        return self._change("net_clear", f"net clear {frame or 'all'}", frame=frame, kind=kind)

    def restbus(self, node: str, on: bool) -> dict:
        """Switch a restbus node (another node of the DBC the bench sends for,
        hil.runtime.restbus) off (False) or on (True)."""
        return self._change("restbus", f"restbus {node} {'on' if on else 'off'}", node=node,
                            on=bool(on))

    def stimulus(self, target: str, kind: str, file: str | None = None, **args) -> dict:
        """A waveform on ``u.IN``, ``param.NAME`` or ``restbus.FRAME.SIGNAL``
        (hil.runtime.stimuli: ``ramp`` from, to, seconds; ``sine`` offset, amplitude, period,
        seconds; ``steps`` values, every, seconds; ``table`` t, v, or ``file``: a CSV read
        here, before it is sent)."""
        if file is not None:
            args["t"], args["v"] = read_table(str(file), "stimulus")
        return self._change("stimulus", f"stimulus {target} {kind}", target=target, kind=kind,
                            **args)

    def stimulus_stop(self, target: str | None = None) -> dict:
        return self._change("stimulus_stop", f"stimulus stop {target or 'all'}", target=target)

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
        # ``xcp.NAME``: a variable measured in the ECU over XCP (hil_bench.xcp)
        s = self.xcp.signal(name[4:]) if name.startswith("xcp.") else self.history(name)
        self.asserted[name] = s
        return s

    def record_check(self, kind: str, ok: bool, expected: str, measured: str, *,
                     signal: str | None = None, message: str = "", **figures) -> dict:
        """Book one check for the report (``bench.checks``): its kind, whether it held,
        what it expected and what was measured (texts in display units) and the figures
        the report draws and the JUnit properties carry (``window``, ``band``, ``at``,
        ``value``: the figure measured, ``allowed``, ``unit``: theirs...)."""
        c = {"n": len(self.checks) + 1, "kind": kind, "signal": signal, "ok": bool(ok),
             "expected": expected, "measured": measured, "message": message, **figures}
        self.checks.append(c)
        return c

    def _failed(self, kind: str, name: str, expected: str, measured: str, msg: str,
                **figures) -> HilAssertion:
        err = self._fail(msg)
        self.record_check(kind, False, expected, measured, signal=name, message=str(err),
                          **figures)
        return err

    def assert_in_band(self, name: str, lo: float, hi: float, t0: float | None = None,
                       t1: float | None = None) -> None:
        """``name`` stays within [lo, hi] over the window [t0, t1] (default: all)."""
        s = self._hist_for(name)
        d = self.display
        w = s.window(t0, t1)
        span = f"[{_w(t0)}, {_w(t1)}] s"
        expected = f"{name} within [{d.fmt(name, lo)}, {d.fmt(name, hi)}] over {span}"
        fig = dict(band=(lo, hi), window=(t0, t1), unit=d.unit(name))
        if not len(w):
            raise self._failed("band", name, expected, "no samples",
                               f"{name}: no samples in [{t0}, {t1}] s (the run reached "
                               f"t={self.t:.3f} s)", **fig)
        vmin, vmax = float(np.min(w.v)), float(np.max(w.v))
        seen = f"min {d.fmt(name, vmin)}, max {d.fmt(name, vmax)} over {len(w)} samples"
        bad = np.flatnonzero(~((w.v >= lo) & (w.v <= hi)))
        if len(bad):
            i = int(bad[0])
            raise self._failed(
                "band", name, expected,
                f"left it at t={w.t[i]:.3f} s: {d.fmt(name, w.v[i])} ({len(bad)} of {len(w)} "
                f"samples outside); {seen}",
                f"{name} left [{d.fmt(name, lo)}, {d.fmt(name, hi)}] at t={w.t[i]:.3f} s: "
                f"{d.fmt(name, w.v[i])} ({len(bad)} of {len(w)} samples in {span} "
                f"outside)\n{_around(s, w.t[i], lo, hi, disp=d)}",
                at=float(w.t[i]), value=d.value(name, float(w.v[i])), **fig)
        self.record_check("band", True, expected, seen, signal=name, min=d.value(name, vmin),
                          max=d.value(name, vmax), **fig)

    def assert_reaches(self, name: str, target: float, tol: float, by: float,
                       hold_until: float | None = None) -> float:
        """``name`` comes within ``tol`` of ``target`` by simulated time ``by`` and, with
        ``hold_until``, stays there until then; the time it first got there."""
        s = self._hist_for(name)
        d = self.display
        inside = np.abs(s.v - target) <= tol
        hit = np.flatnonzero(inside & (s.t <= by + 1e-9))
        goal = f"{d.fmt(name, target)} +- {d.fmt(name, tol, delta=True)}"
        expected = f"{name} reaches {goal} by t={by:g} s"
        fig = dict(band=(target - tol, target + tol), window=(None, by), unit="s",
                   allowed=by)
        if not len(hit):
            w = s.window(None, by)
            best = int(np.argmin(np.abs(w.v - target))) if len(w) else None
            near = (f"closest {d.fmt(name, w.v[best])} at t={w.t[best]:.3f} s"
                    if best is not None else "no samples")
            raise self._failed("reach", name, expected, f"not reached; {near}",
                               f"{name} did not reach {goal} by t={by:g} s; {near}"
                               f"\n{_around(s, by, target - tol, target + tol, disp=d)}",
                               at=float(w.t[best]) if best is not None else None, **fig)
        t_hit = float(s.t[hit[0]])
        self.record_check("reach", True, expected,
                          f"reached at t={t_hit:.3f} s against t={by:g} s allowed",
                          signal=name, at=t_hit, value=t_hit, **fig)
        if hold_until is not None:
            self.assert_in_band(name, target - tol, target + tol, t_hit, hold_until)
        return t_hit

    def assert_within(self, name: str, cond: Callable[[np.ndarray], np.ndarray], after: float,
                      within: float, what: str = "the condition") -> float:
        """``cond(values)`` (elementwise on the signal) holds at some cycle in
        [after, after + within]; the delay from ``after`` to the first such cycle."""
        s = self._hist_for(name)
        d = self.display
        w = s.window(after, after + within)
        ok = np.flatnonzero(np.asarray(cond(w.v), dtype=bool))
        expected = f"{name}: {what} within {within * 1e3:g} ms after t={after:g} s"
        fig = dict(window=(after, after + within), unit="ms", allowed=within * 1e3)
        if not len(ok):
            last = f"; last value {d.fmt(name, w.v[-1])}" if len(w) else ""
            raise self._failed("within", name, expected,
                               f"no reaction within {within * 1e3:g} ms{last}",
                               f"{name}: {what} did not hold within {within * 1e3:g} ms after "
                               f"t={after:g} s\n{_around(s, after + within, None, None, disp=d)}",
                               **fig)
        delay = float(w.t[ok[0]] - after)
        self.record_check("within", True, expected,
                          f"a reaction of {delay * 1e3:.4g} ms against {within * 1e3:g} ms "
                          f"allowed", signal=name, at=after + delay, value=delay * 1e3, **fig)
        return delay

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
        expected = (f"{where}, at most {missed} missed cycles and {bursts} bursts, at least "
                    f"{min_frames} frames")
        fig = dict(frame=frame, unit="ms", allowed=jitter * 1e3)
        n = tm.get("frames", 0)
        if n < min_frames or "interval_mean_ms" not in tm:
            raise self._failed("cycle_time", None, expected, f"{n} frames",
                               f"{where}: {n} frames by t={self.t:.3f} s (at least "
                               f"{min_frames} needed): the ECU did not send it", **fig)
        dbc = tm.get("cycle_ms")
        if dbc is None or abs(dbc * 1e-3 - cycle) > 1e-9:
            got = 'no cycle time' if dbc is None else f'{dbc:g} ms'
            raise self._failed("cycle_time", None, expected, f"the DBC gives it {got}",
                               f"{where}: the DBC gives it {got}", **fig)
        seen = (f"mean interval {tm['interval_mean_ms']:g} ms, jitter p50/p99/max "
                f"{tm['jitter_p50_ms']:g}/{tm['jitter_p99_ms']:g}/{tm['jitter_max_ms']:g} ms, "
                f"missed {tm['missed']}, bursts {tm['bursts']} over {n} frames")
        fig["value"] = float(tm["jitter_max_ms"])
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
            raise self._failed("cycle_time", None, expected, f"{'; '.join(probs)}; {seen}",
                               f"{where}: {'; '.join(probs)} over {n} frames "
                               f"(intervals {tm['interval_min_ms']:g}..{tm['interval_max_ms']:g} ms, "
                               f"jitter p50 {tm['jitter_p50_ms']:g} ms)", **fig)
        self.record_check("cycle_time", True, expected, seen, **fig)
        return tm

    # ---- did the ECU take part? ---------------------------------------------------------
    def commands(self) -> list[dict]:
        """Each command frame as the bridge heard it so far: ``received``, ``valid``,
        ``rejected`` by reason and their ``causes``, ``first_valid_k`` (None: never),
        ``last_valid_k``, ``timeout_s`` (hil.runtime.bridge.Bridge.commands_report); of a
        closed bench, from the summary it wrote at its end."""
        if self.client is not None and not self._closed:
            cmds = self._call("read", names=["k"]).get("commands") or []
        else:
            # the bench has been closed (by the test itself): the summary it wrote
            try:
                cmds = json.loads(self.summary_path.read_text())["frames"]["commands_by_frame"]
            except (OSError, ValueError, KeyError) as e:
                raise HilError(f"{self.summary_path}: -: no command counts of the closed "
                               f"bench ({type(e).__name__}: {e})") from None
        self._watchdog_s = max((c.get("timeout_s") or 0.0 for c in cmds), default=None)
        return cmds

    def ecu_verdict(self) -> str | None:
        """Why the ECU under test did not take part (one line), or None when it did or
        when the test expects no ECU (``ecu_expected=False``). An expectation such as "the
        speed command stays 0 after the fault" holds when nobody commands anything, so a
        test whose ECU never connected (connected: its first valid command frame), whose
        command frames were all rejected, or whose ECU fell silent (the bench's watchdog)
        without a ``stop_ecu`` or ``pause_link`` before it is an error, not a pass."""
        if not self.spec.ecu_expected:
            return None
        cmds = self.commands()
        rejected = all_rejected_lines(cmds)
        hint = ("; a test without an ECU says so (@pytest.mark.hil(ecu_expected=False), "
                "scenario key ecu_expected: false)")
        if not any(c["first_valid_k"] is not None for c in cmds):
            heard = ", ".join(f"{c['frame']} {c['received']} received" for c in cmds)
            return (f"the ECU under test never connected: no valid command frame in "
                    f"{self.t:.3f} s ({heard})" + "".join(f"; {r}" for r in rejected)
                    + ("" if any(c["received"] for c in cmds) else hint))
        if rejected:
            return "the ECU under test: " + "; ".join(rejected)
        lost = self.lost_real_time()
        if lost:
            ts = ", ".join(f"{e['t']:.3f}" for e in lost[:8]) + (" ..." if len(lost) > 8 else "")
            note = ("" if self.fast else " (in real time this may be the machine's: it did not "
                    "run the bridge and the ECU in time; lockstep, --hil-mode fast, tells)")
            return (f"the ECU under test fell silent: the bench's watchdog fired at t={ts} s "
                    f"without the test silencing it (stop_ecu, pause_link){note}")
        return None

    # ---- real time: what a failure may owe to the machine --------------------------------
    def lost_real_time(self) -> list[dict]:
        """The watchdog events the test did not cause (no ``stop_ecu``, no ``pause_link``
        before them): the ECU's commands stopped coming while the test let it run. In
        lockstep the bench waits for every answer, so there are none unless the ECU failed;
        in real time a machine that does not give the bridge and the ECU their CPU in time
        causes them as well (docs/ecu_tests.md, real time)."""
        # the longest command watchdog (a 10 ms command frame times out after 10 x
        # watchdog_cycles bench cycles), as the bridge reported it
        wd = getattr(self, "_watchdog_s", None) or self.profile.bridge.watchdog_cycles * self.period_s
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
        """A PNG of the asserted signals (and those read, or ``names``) in display units,
        the expected bands and the changes marked (hil.testing.html_report); None when
        there is nothing to plot."""
        return html_report.plot_png(self, path, names)


def _w(x):
    return "start" if x is None else f"{x:g}"


def _short(vals: dict, n: int = 6, disp: Display | None = None) -> str:
    items = list(vals.items())[:n]
    if disp is not None:
        return ", ".join(f"{k}={disp.fmt(k, v)}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in items)
    return ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in items)


def _around(s: Signal, t: float, lo, hi, n: int = 6, disp: Display | None = None) -> str:
    """The signal's samples around ``t``, every 10th cycle, as lines ``t  value  [flag]``
    (in the display unit of ``disp``)."""
    i = int(np.clip(np.searchsorted(s.t, t), 0, max(len(s.t) - 1, 0)))
    idx = sorted(set(int(j) for j in np.clip(np.arange(i - 10 * n, i + 10 * n + 1, 10), 0,
                                             len(s.t) - 1)))
    unit = f" [{disp.unit(s.name)}]" if disp is not None and disp.unit(s.name) else ""
    lines = [f"  {s.name}{unit} around t={t:.3f} s:"]
    for j in idx:
        v = s.v[j]
        flag = ""
        if lo is not None and hi is not None and not (lo <= v <= hi):
            flag = "  <- outside"
        shown = disp.value(s.name, float(v)) if disp is not None else v
        lines.append(f"    t={s.t[j]:9.3f} s  {shown: .6g}{flag}")
    return "\n".join(lines)


class BenchXcp:
    """XCP in an ECU test (``hil_bench.xcp``): measure the ECU's variables by their A2L
    names on a DAQ list of its control tick, read and calibrate them.

    The samples carry the slave's timestamp; the reference controller's counts bench cycles,
    so a sample's time is the plant's clock (``k * period``, the time of ``hil_bench.t``).
    They are kept in memory and written to ``xcp.mcap`` beside the bridge's ``run.mcap``
    when the bench closes (the bridge owns its log): topic ``/xcp/daq`` (one JSON message
    per sample: ``t`` and each variable) and ``/xcp/download`` (each calibration), each
    message's log time the plant's time."""

    WAIT_S = 5.0            # wall seconds for the samples of the ticks the bench has run

    def __init__(self, bench: HilBench):
        need_xcp("hil_bench.xcp")
        sec = bench.profile.xcp
        if sec is None:
            raise HilError(f"{bench.profile.path}: xcp: missing (no XCP on this profile)")
        self.bench = bench
        if sec.a2l is not None:
            self.a2l_path = (Path(bench.profile.path).parent / sec.a2l)
        elif bench.spec.reference:
            self.a2l_path = bench.a2l_path
        else:
            raise HilError(f"{bench.profile.path}: xcp.a2l: missing (the A2L of the ECU "
                           f"under test)")
        self.variables = read_a2l(self.a2l_path)
        self.bus = bench._open_bus()
        try:
            self.master = XcpMaster(self.bus, sec.cmd_id, sec.res_id, self.variables,
                                    where="hil_bench.xcp")
        except BaseException:
            self.bus.shutdown()
            raise
        self.period_s = bench.period_s
        self.rate = None
        self.downloads: list[dict] = []
        self.mcap_path = bench.out / "xcp.mcap"

    def measure(self, names: list[str], rate: float) -> None:
        """Measure ``names`` every ``rate`` seconds (a whole number of bench cycles: the
        DAQ list's prescaler on the control tick) from now on."""
        n = rate / self.period_s
        if not (n >= 1 and abs(n - round(n)) < 1e-6):
            raise HilError(f"hil_bench.xcp.measure: rate {rate:g} s is not a whole number of "
                           f"bench cycles ({self.period_s * 1e3:g} ms)")
        self.master.measure(list(names), int(round(n)))
        self.rate = rate
        self.k_start = self.bench.k

    def upload(self, name: str) -> float:
        return self.master.upload(name)

    def download(self, name: str, value: float) -> None:
        """Calibrate the characteristic ``name``: the ECU computes with it from its next
        tick on (the bench holds in lockstep while it is written)."""
        self.master.download(name, value)
        rec = {"name": name, "value": float(value), "t": self.bench.t}
        self.downloads.append(rec)
        self.bench.changes.append({"op": "xcp_download", "t": self.bench.t,
                                   "label": f"xcp {name} = {value:g}", "name": name,
                                   "value": float(value)})
        self.bench.marks.append((self.bench.t, f"xcp {name} = {value:g}"))

    def _rows(self):
        ts, rows = self.master.samples()
        return np.asarray(ts, dtype=np.int64), rows

    def signal(self, name: str) -> Signal:
        """The samples of ``name`` so far, on the plant's clock; waits (wall time) for the
        samples of the ticks the bench has run, and fails if they do not come."""
        if name not in self.master.names:
            raise HilError(f"hil_bench.xcp: {name}: not measured (measure({self.master.names}))")
        b = self.bench
        want = b.k - self.master.prescaler - 1     # the newest due sample the ECU has answered
        deadline = time.monotonic() + self.WAIT_S
        while True:
            ts, rows = self._rows()
            k_last = int(round(ts[-1] * 1e-9 / self.period_s)) if len(ts) else -1
            if k_last >= want or time.monotonic() > deadline:
                break
            time.sleep(0.01)
        if k_last < want:
            raise HilError(f"hil_bench.xcp: {name}: the DAQ's last sample is at "
                           f"{'none' if k_last < 0 else f't={k_last * self.period_s:.3f} s'}, "
                           f"the bench at t={b.t:.3f} s")
        i = self.master.names.index(name)
        return Signal(f"xcp.{name}", ts * 1e-9, np.asarray([r[i] for r in rows], dtype=float))

    def close(self) -> None:
        try:
            ts, rows = self._rows()
            self.master.close()
        finally:
            self.bus.shutdown()
        self._write_mcap(ts, rows)

    def _write_mcap(self, ts, rows) -> None:
        if not len(ts) and not self.downloads:
            return
        from_names = list(self.master.names)
        with open(self.mcap_path, "wb") as f:
            w = McapWriter(f)
            w.start(profile="hil-bench", library="hil.testing.bench (xcp)")
            sid = w.register_schema(name="hil.xcp.Sample", encoding="jsonschema", data=json.dumps(
                {"type": "object", "properties": {"t": {"type": "number"}, **{
                    n: {"type": "number", "description": self.variables[n].unit}
                    for n in from_names}}}).encode())
            daq = w.register_channel(topic="/xcp/daq", message_encoding="json", schema_id=sid,
                                     metadata={"rate_s": str(self.rate),
                                               "a2l": str(self.a2l_path)})
            for t_ns, row in zip(ts.tolist(), rows):
                msg = {"t": t_ns * 1e-9, **{n: _json_num(v) for n, v in zip(from_names, row)}}
                w.add_message(channel_id=daq, log_time=t_ns, publish_time=t_ns, sequence=0,
                              data=json.dumps(msg).encode())
            if self.downloads:
                sd = w.register_schema(name="hil.xcp.Download", encoding="jsonschema",
                                       data=b'{"type": "object"}')
                dl = w.register_channel(topic="/xcp/download", message_encoding="json",
                                        schema_id=sd)
                for d in self.downloads:
                    t_ns = int(round(d["t"] * 1e9))
                    w.add_message(channel_id=dl, log_time=t_ns, publish_time=t_ns, sequence=0,
                                  data=json.dumps(d).encode())
            w.finish()


def _json_num(v):
    v = float(v)
    return v if math.isfinite(v) else None
