"""The one entry point, ``hil``.

Each sub-command's parser sets ``target="module:function"``, a module of hil.commands (one
a sub-command: its arguments, then the library); :func:`main` imports that module when the
command runs. This is a dispatch table, not a hidden import loop: nothing
imports this module, and importing a command on use keeps ``hil --help`` instant and makes a
command load only the libraries it needs.

Every command-line number is checked here, by the ``type=`` of its option (finite, in its
range), and every output path (``--log``, ``--summary``, ``--out``, ``-o``, ...) is checked
before the command starts (:func:`check_writable`): a bad value or an unwritable path is one
line (``hil: COMMAND: argument OPTION: VALUE: PROBLEM``, ``hil: OPTION: PATH: PROBLEM``) and
exit 2, before anything runs or is written. An output that fails during the run anyway (a
disk that fills) is one line ``hil: FILE: -: PROBLEM``, exit 2."""

from __future__ import annotations

import argparse
import importlib
import logging
import math
import os
import re
import signal
import sys
from pathlib import Path

from hil.errors import HilError
from hil.procs import Interrupted

# An output path whose disk has less free space than this is refused before the run: the
# smallest output (a summary JSON, an event line) would not fit, or a log would stop at once.
MIN_FREE_BYTES = 1 << 20


class HilArgumentParser(argparse.ArgumentParser):
    """argparse, with its errors as one line ``hil: COMMAND: PROBLEM`` (exit 2, as every
    other bad input), not usage text plus a message."""

    def error(self, message: str):
        cmd = self.prog.removeprefix("hil").strip()
        self.exit(2, f"hil: {cmd + ': ' if cmd else ''}{message}\n")


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def _integer(text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def positive_float(text: str) -> float:
    """A finite number > 0 (a duration, a period, a time scale, a speed)."""
    v = _number(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number > 0")
    return v


def finite_nonneg(text: str) -> float:
    """A finite number >= 0 (a hold or linger time)."""
    v = _number(text)
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number >= 0")
    return v


def finite_float(text: str) -> float:
    """Any finite number (a target position, which may be negative on some rigs)."""
    v = _number(text)
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number")
    return v


def positive_int(text: str) -> int:
    """A whole number >= 1 (a cycle count, a number of processes)."""
    v = _integer(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text}: must be a whole number >= 1")
    return v


def nonneg_int(text: str) -> int:
    """A whole number >= 0 (0 = off)."""
    v = _integer(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text}: must be a whole number >= 0")
    return v


def udp_port(text: str) -> int:
    v = _integer(text)
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text}: must be a UDP port 1..65535")
    return v


_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def bus_option(text: str) -> str:
    """``KEY=VALUE``, KEY a python keyword-argument name (the key is checked against the
    interface's options when the bus is configured, hil.runtime.bus)."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: expected KEY=VALUE")
    k = text.split("=", 1)[0].strip()
    if not _KEY.match(k):
        raise argparse.ArgumentTypeError(f"{text!r}: {k!r} is not an option name")
    return text


def _nearest_existing(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def check_writable(path: str | os.PathLike, what: str, kind: str = "file") -> None:
    """Raise :class:`HilError` unless ``path`` can be written as a ``kind`` ("file" or "dir",
    a folder created on use): its nearest existing ancestor must be a folder we may write
    in, an existing path must be of the right kind and writable, and that disk must have
    MIN_FREE_BYTES free. Nothing is created."""
    p = Path(path)
    where = f"{what}: {path}"
    if str(path) == "":
        raise HilError(f"{what}: '': an empty path")
    if p.exists():
        if kind == "dir" and not p.is_dir():
            raise HilError(f"{where}: exists and is not a folder")
        if kind == "file" and p.is_dir():
            raise HilError(f"{where}: is a folder, expected a file")
        target = p
        base = p if p.is_dir() else p.parent
    else:
        base = _nearest_existing(p.parent if kind == "file" else p)
        if not base.is_dir():
            raise HilError(f"{where}: {base} is a file, not a folder")
        target = base
    if _read_only(target):
        raise HilError(f"{where}: {target} is on a read-only file system")
    if not os.access(target, os.W_OK | (os.X_OK if target.is_dir() else 0)):
        what_fails = "not writable" if target == p else f"cannot create in {target}"
        raise HilError(f"{where}: {what_fails} (permission denied)")
    try:
        st = os.statvfs(base)
    except OSError:
        return
    free = st.f_bavail * st.f_frsize
    if st.f_blocks > 0 and free < MIN_FREE_BYTES:      # f_blocks 0: /proc and the like
        raise HilError(f"{where}: the disk is full ({free // 1024} KiB free at {base})")


def _read_only(p: Path) -> bool:
    try:
        return bool(os.statvfs(p).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def _output(p: argparse.ArgumentParser, *flags: str, kind: str = "file", **kw) -> None:
    """An output option: added to ``p`` and listed for check_writable before dispatch."""
    a = p.add_argument(*flags, **kw)
    p.set_defaults(_outputs=(p.get_default("_outputs") or ()) + ((a.dest, flags[0], kind),))


def check_outputs(args: argparse.Namespace) -> None:
    """check_writable on every output option the command was given (or defaults to)."""
    for dest, flag, kind in getattr(args, "_outputs", None) or ():
        if dest == "out" and getattr(args, "to_bus", False):
            continue                # replay --to-bus writes nothing
        v = getattr(args, dest, None)
        if v is not None:
            check_writable(v, flag, kind)


def _add_bus(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", metavar="IFACE", default=None,
                   help="python-can interface (socketcan, udp_multicast, virtual, ...); default from the profile")
    p.add_argument("--channel", metavar="CH", default=None,
                   help="python-can channel (vcan0, can0, a multicast group, ...); default from the profile")


def _add_live(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", nargs="?", const="", default=None, metavar="HOST:PORT",
                   help="serve the run live: Foxglove WebSocket on HOST:PORT (default 127.0.0.1:8765), "
                        "the page on PORT+1 (hil.live); steering needs the token in the printed URLs")
    p.add_argument("--live-write", action="store_true",
                   help="with --live bound beyond loopback: allow steering (with the token; default read-only)")
    p.add_argument("--live-allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="with --live: also accept WebSocket and page requests from this browser origin, "
                        "e.g. https://lichtblick.example:8080 (repeatable; the page's own and the Foxglove "
                        "web app's are accepted)")


def build_parser() -> argparse.ArgumentParser:
    ap = HilArgumentParser(prog="hil", description="Hardware-in-the-loop bench bridge for electro-hydraulic machines.")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True,
                            parser_class=HilArgumentParser)

    p = sub.add_parser("demo", help="bridge + reference controller over a loopback bus, one lift-hold-lower cycle")
    p.add_argument("--profile", default="forklift")
    _output(p, "--out", kind="dir", default="out/demo", help="folder for the log and the summary")
    p.add_argument("--fast", action="store_true", help="lockstep, as fast as possible, instead of real time")
    p.add_argument("--target", dest="target_height", type=finite_float, default=None, metavar="M", help="lift height in m (default: the profile's)")
    p.add_argument("--hold", type=finite_nonneg, default=None, metavar="S", help="hold time at height in s (default: the profile's)")
    p.add_argument("--port", type=udp_port, default=None, help="UDP port of the loopback multicast bus (default: a free one)")
    _add_live(p)
    p.set_defaults(target="hil.commands.demo:cmd_demo")

    p = sub.add_parser("run", help="run the bridge: plant paced in real time, talking CAN to an ECU")
    p.add_argument("--profile", required=True)
    _add_bus(p)
    p.add_argument("--duration", type=positive_float, default=None, metavar="S", help="seconds to run (default: until Ctrl-C)")
    _output(p, "--log", default=None, metavar="F.mcap", help="MCAP log file")
    p.add_argument("--fast", action="store_true", help="lockstep, as fast as possible")
    p.add_argument("--scale", type=positive_float, default=None, help="scaled time: simulated seconds per wall second")
    p.add_argument("--fault", action="append", default=[], metavar="CH:KIND[=VALUE]",
                   help="insert a fault on a channel at start, e.g. p_cyl:offset=5 (repeatable)")
    p.add_argument("--bus-opt", action="append", default=[], metavar="K=V", type=bus_option,
                   help="extra python-can bus option, e.g. port=43114 or bitrate=500000 (repeatable)")
    _output(p, "--summary", default=None, metavar="F.json", help="write the run's stats, events and trace as JSON")
    p.add_argument("--trace-every", type=nonneg_int, default=0, metavar="N", help="keep every N-th cycle's plant channels in the summary")
    p.add_argument("--period", type=positive_float, default=None, metavar="MS", help="cycle period in ms (default: the profile's)")
    p.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO, CPU affinity or mlockall")
    p.add_argument("--bus-io", choices=("thread", "cycle"), default=None,
                   help="bus I/O in receive/transmit threads between cycles, or in the cycle (default: the profile's bridge.bus_io)")
    p.add_argument("--watchdog-cycles", type=positive_int, default=None, metavar="N", help="safe state after N of a command frame's own cycles without a valid frame, for a frame without its own watchdog time (default: the profile's)")
    _output(p, "--ready-file", default=None, metavar="F", help="write F once the bus is open and the loop starts")
    _output(p, "--events-file", default=None, metavar="F", help="append each event (watchdog, resume, bus) to F as a JSON line when it happens")
    _output(p, "--control", default=None, metavar="PATH",
            help="accept control requests (hil ctl) on this Unix socket while running (default: none)")
    p.add_argument("--control-history", type=finite_nonneg, default=None, metavar="S",
                   help="with --control: keep every cycle's values of the last S simulated seconds for history requests (default 120; 0: none)")
    p.add_argument("--hold", action="store_true",
                   help="with --control: wait before cycle 0 for an advance request; with --fast run only as far as advance requests say")
    _output(p, "--ecu-link", default=None, metavar="PATH",
            help="the reference controller's side channel (hil controller --ecu-link PATH): its targets as parameters (set ecu.NAME), its fault reports as events")
    p.add_argument("--play-bus", default=None, metavar="TRACE",
                   help="play a recorded bus (candump .log, .asc, .blf, .trc, .csv) beside the run as other "
                        "nodes' traffic, at its own timing; frames of the contract are never taken from it")
    p.add_argument("--play-bus-at", type=finite_nonneg, default=0.0, metavar="S",
                   help="simulated time the recorded bus starts playing (default 0)")
    p.add_argument("--no-restbus", action="store_true",
                   help="do not send the frames of the contract's other nodes (the real nodes are on the bus)")
    _add_live(p)
    p.set_defaults(target="hil.commands.run:cmd_run")

    p = sub.add_parser("ctl", help="control a running bridge (hil run --control PATH)")
    p.add_argument("--socket", required=True, metavar="PATH", help="the bridge's control socket")
    p.add_argument("--timeout", type=positive_float, default=30.0, metavar="S",
                   help="wait this long for the acknowledgement (default 30 s)")
    csub = p.add_subparsers(dest="op", metavar="OP", required=True, parser_class=HilArgumentParser)
    c = csub.add_parser("fault", help="insert a fault: CH KIND [VALUE] (VALUE 'off' removes it)")
    c.add_argument("channel")
    c.add_argument("kind")
    c.add_argument("value", nargs="?", default=None)
    c = csub.add_parser("clear", help="remove a channel's fault KIND (or all of its faults)")
    c.add_argument("channel")
    c.add_argument("kind", nargs="?", default=None)
    c = csub.add_parser("set", help="set a tunable plant parameter, or a target of the reference controller as ecu.NAME: NAME VALUE[UNIT]")
    c.add_argument("name")
    c.add_argument("value")
    c = csub.add_parser("force", help="hold a plant input at a value (SI): INPUT VALUE")
    c.add_argument("input")
    c.add_argument("value")
    c = csub.add_parser("release", help="end the force of INPUT (or of all inputs)")
    c.add_argument("input", nargs="?", default=None)
    c = csub.add_parser("pause-link", help="send no sensor frames for S simulated seconds")
    c.add_argument("seconds", type=finite_nonneg)
    c = csub.add_parser("net-fault", help="a network fault on one of the bench's frames: FRAME KIND "
                        "[VALUE] [--count N | --seconds S] (FRAME '-' for bus_off; hil.runtime.netfaults)")
    c.add_argument("frame")
    c.add_argument("kind")
    c.add_argument("value", nargs="?", default=None)
    c.add_argument("--count", type=positive_int, default=None, help="for this many of the frame's frames")
    c.add_argument("--seconds", type=positive_float, default=None, help="for this many simulated seconds")
    c.add_argument("--seed", type=nonneg_int, default=None, help="jitter: the draw's seed (default 0)")
    c = csub.add_parser("net-clear", help="end the network faults of FRAME (of KIND), or every one")
    c.add_argument("frame", nargs="?", default=None)
    c.add_argument("kind", nargs="?", default=None)
    c = csub.add_parser("restbus", help="switch a restbus node off or on: NODE on|off")
    c.add_argument("node")
    c.add_argument("state", choices=("on", "off"))
    c = csub.add_parser("stimulus", help="a waveform on u.INPUT, param.NAME or restbus.FRAME.SIGNAL: "
                        "TARGET ramp|sine|steps|table KEY=VALUE ... (from= to= seconds=; offset= amplitude= "
                        "period= seconds=; values=a,b,c every=; file=T.csv; hil.runtime.stimuli)")
    c.add_argument("target")
    c.add_argument("kind")
    c.add_argument("args", nargs="*", metavar="KEY=VALUE")
    c = csub.add_parser("stimulus-stop", help="end the stimulus on TARGET (or every one)")
    c.add_argument("target", nargs="?", default=None)
    c = csub.add_parser("read", help="print the current values (all, or the NAMEs given)")
    c.add_argument("names", nargs="*")
    c = csub.add_parser("advance", help="wait until the bridge has run S more simulated seconds (with --hold: run them)")
    c.add_argument("seconds", type=finite_nonneg)
    csub.add_parser("stop", help="end the run")
    p.set_defaults(target="hil.commands.ctl:cmd_ctl")

    p = sub.add_parser("test", help="run YAML scenarios (*.hil.yaml) through the pytest plugin",
                       description="Run YAML scenarios (hil.testing.scenario) with pytest and the "
                                   "hil plugin; every further argument goes to pytest "
                                   "(--junitxml F, --hil-mode realtime, --hil-ecu none, ...).")
    p.add_argument("scenario", metavar="SCENARIO.hil.yaml")
    p.add_argument("pytest_args", nargs=argparse.REMAINDER, metavar="...")
    p.set_defaults(target="hil.commands.test:cmd_test")

    p = sub.add_parser("export", help="a run's MCAP log as MF4, BLF or ASC (CANape, CANoe, asammdfgui, Vector viewers)")
    p.add_argument("mcap", metavar="RUN.mcap")
    p.add_argument("--to", required=True, choices=("mf4", "blf", "asc"),
                   help="mf4: frames, decoded signals and plant channels; blf, asc: the frames")
    _output(p, "-o", "--output", default=None, metavar="OUT",
            help="the file to write (default: beside RUN.mcap, its suffix changed)")
    p.set_defaults(target="hil.commands.export:cmd_export")

    p = sub.add_parser("controller", help="the reference controller (ECU stand-in), its own process")
    p.add_argument("--profile", required=True)
    _add_bus(p)
    p.add_argument("--cycle", default=None, metavar="NAME", help="which cycle to run (default: the profile's)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S")
    p.add_argument("--bus-opt", action="append", default=[], metavar="K=V", type=bus_option,
                   help="extra python-can bus option (repeatable)")
    p.add_argument("--target", dest="target_height", type=finite_float, default=None, metavar="M", help="lift height (forklift) or top dl (wheel loader) in m")
    p.add_argument("--hold", type=finite_nonneg, default=None, metavar="S", help="hold time in s")
    p.add_argument("--linger", type=finite_nonneg, default=0.5, metavar="S", help="keep commanding this long after the cycle ends (simulated s)")
    p.add_argument("--wait", type=positive_float, default=60.0, metavar="S", help="give up after S wall seconds without a sensor frame")
    _output(p, "--record", default=None, metavar="F.json", help="write the controller's counts and decoded positions as JSON")
    p.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO")
    p.add_argument("--join-after-watchdog", action="store_true",
                   help="stay silent until the bench falls from running into its safe state (another ECU stopped), then take over")
    p.add_argument("--no-fault-detection", action="store_true",
                   help="do not stop on a faulted input (open wire, short): a deliberately broken ECU for tests")
    p.add_argument("--no-frame-timeout", action="store_true",
                   help="do not stop when a sensor frame stays away or is rejected (E2E) beyond its timeout: a deliberately broken ECU for tests")
    p.add_argument("--ecu-link", default=None, metavar="PATH",
                   help="the bench's side channel (hil run --ecu-link PATH): targets settable while running, fault reports")
    p.add_argument("--play", default=None, metavar="SESSION",
                   help="play a recorded session's commands (session CSV or MCAP log) as this ECU's, from --play-at on")
    p.add_argument("--play-at", type=finite_nonneg, default=0.0, metavar="S",
                   help="simulated time the playback starts (before it: the cycle; default 0)")
    p.add_argument("--play-from", type=finite_nonneg, default=0.0, metavar="S",
                   help="where in the recording to start (s from its start; default 0)")
    p.add_argument("--play-to", type=positive_float, default=None, metavar="S",
                   help="where in the recording to end (default: its end); the last command is then held")
    _output(p, "--a2l", default=None, metavar="F.a2l",
            help="write the A2L of the XCP slave's variables (the profile's xcp: section) at start")
    p.set_defaults(target="hil.commands.controller:cmd_controller")

    p = sub.add_parser("uds", help="UDS diagnostics (ISO 14229) with any ECU on the bus: DTCs, DIDs, sessions")
    p.add_argument("--profile", required=True)
    _add_bus(p)
    p.add_argument("--bus-opt", action="append", default=[], metavar="K=V", type=bus_option,
                   help="extra python-can bus option (repeatable)")
    p.add_argument("--timeout", type=positive_float, default=2.0, metavar="S",
                   help="the longest wait for an answer (default 2 s)")
    usub = p.add_subparsers(dest="uds_cmd", required=True, parser_class=HilArgumentParser)
    q = usub.add_parser("read-dtc", help="the DTCs with a status bit of --mask (0x19 0x02)")
    q.add_argument("--mask", type=lambda x: int(x, 0), default=0xFF, metavar="0xMM",
                   help="status mask (default 0xFF: every DTC with a status bit set)")
    usub.add_parser("clear-dtc", help="clear all DTCs (0x14 0xFFFFFF)")
    q = usub.add_parser("read-did", help="one DID of the description by name (0x22)")
    q.add_argument("name")
    q = usub.add_parser("session", help="change the session (0x10): 1 default, 3 extended")
    q.add_argument("session", type=lambda x: int(x, 0), metavar="N")
    p.set_defaults(target="hil.commands.uds:cmd_uds")

    p = sub.add_parser("dbc", help="export the profile's DBC (the ECU contract)")
    p.add_argument("--profile", required=True)
    _output(p, "-o", "--output", default=None, metavar="F.dbc")
    p.set_defaults(target="hil.commands.dbc:cmd_dbc")

    p = sub.add_parser("contract", help="the ECU contract of a profile")
    csub = p.add_subparsers(dest="contract_cmd", required=True, parser_class=HilArgumentParser)
    p = csub.add_parser("check", help="the mapped frame set, its bus load and any problem")
    p.add_argument("--profile", required=True)
    p.set_defaults(target="hil.commands.contract:cmd_contract_check")

    p = sub.add_parser("fmu", help="FMI plants: an FMU's variables, the forklift as an FMU")
    fsub = p.add_subparsers(dest="fmu_cmd", required=True, parser_class=HilArgumentParser)
    p = fsub.add_parser("info", help="an FMU's variables, units and ranges (and its problems)")
    p.add_argument("file", metavar="FILE.fmu")
    p.add_argument("--profile", default=None,
                   help="also the profile's mapping onto it (checked as the profile loads)")
    p.set_defaults(target="hil.commands.fmu:cmd_info")
    p = fsub.add_parser("export", help="a rig as an FMI 2.0 co-simulation FMU (pythonfmu, offline)")
    p.add_argument("--profile", required=True)
    _output(p, "-o", "--output", required=True, metavar="F.fmu")
    p.add_argument("--fmi", choices=["2", "3"], default="2",
                   help="FMI version: 2 (pythonfmu, default) or 3 (pythonfmu3)")
    p.set_defaults(target="hil.commands.fmu:cmd_export")

    p = sub.add_parser("tables", help="the papers' tables, measured beside ours")
    _output(p, "--out", kind="dir", default="out/tables", metavar="DIR")
    p.add_argument("--only", default=None, help="comma list of tables (table_I, forklift_fig_8_9, table_4, table_5)")
    p.add_argument("--calibrate", action="store_true", help="also run calibration on the papers' measured tables")
    p.set_defaults(target="hil.commands.tables:cmd_tables")

    p = sub.add_parser("sweep", help="parameter studies")
    p.add_argument("study", choices=["accumulator"])
    p.add_argument("--profile", default="wheel_loader")
    _output(p, "--out", kind="dir", default="out/sweep", metavar="DIR")
    p.add_argument("--jobs", type=positive_int, default=None, help="parallel processes (default: cores)")
    p.add_argument("--scheduler", default=None, metavar="local|ADDR",
                   help="run the cases on Dask: 'local' (a local cluster of --jobs workers) or a scheduler's address")
    p.set_defaults(target="hil.commands.sweep:cmd_sweep")

    p = sub.add_parser("replay", help="replay a recorded session to a bus or to the plant")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--profile", required=True)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--to-bus", action="store_true")
    g.add_argument("--to-plant", action="store_true")
    _add_bus(p)
    p.add_argument("--speed", type=positive_float, default=1.0, help="time scale for --to-bus (2 = twice as fast)")
    _output(p, "--out", kind="dir", default="out/replay", metavar="DIR", help="folder for --to-plant's results")
    p.add_argument("--bus-opt", action="append", default=[], metavar="K=V", type=bus_option,
                   help="extra python-can bus option for --to-bus (repeatable)")
    p.set_defaults(target="hil.commands.replay:cmd_replay")

    p = sub.add_parser("calibrate", help="residual -> missing effect -> fit -> error before and after")
    p.add_argument("session", metavar="SESSION", nargs="+",
                   help="session files or folders; more than one (or a folder): a fleet run on Dask")
    p.add_argument("--profile", required=True)
    _output(p, "--out", kind="dir", required=True, metavar="DIR")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="Dask scheduler of a fleet run (default: a local cluster; 'serial': in this process)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="workers of the local cluster (default: cores)")
    p.add_argument("--no-plots", action="store_true",
                   help="no fit.png and residual.png (a few CPU seconds a session)")
    p.add_argument("--adopt", action="store_true",
                   help="write the proposed laws (beyond the catalogue) into profile.yaml as learned terms")
    p.set_defaults(target="hil.commands.calibrate:cmd_calibrate")

    p = sub.add_parser("bench", help="benchmarks: print figures and write one flat JSON")
    p.add_argument("--only", default=None, metavar="NAME,...")
    _output(p, "--out", default="out/bench.json", metavar="F.json")
    _output(p, "--report", default=None, metavar="F.md",
            help="also write the benchmarks page from the JSON (bench/report.py), e.g. docs/benchmarks.md")
    p.set_defaults(target="hil.commands.bench:cmd_bench")
    return ap


class _Stderr(logging.StreamHandler):
    """A handler on whatever ``sys.stderr`` is when a record comes (not when it was made)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value):
        pass


def configure_logging() -> None:
    """The library's diagnostics (module loggers under ``hil``) on stderr, one line each as
    the library words them (``hil: warning: ...``, the summary on SIGUSR1): what a user of
    the command line sees. A script that imports hil chooses its own."""
    handler = _Stderr()
    handler.setFormatter(logging.Formatter("%(message)s"))
    top = logging.getLogger("hil")
    top.handlers[:] = [h for h in top.handlers if not isinstance(h, _Stderr)] + [handler]
    top.setLevel(logging.INFO)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging()
    module, func = args.target.split(":")
    try:
        check_outputs(args)
        fn = getattr(importlib.import_module(module), func)
        rc = fn(args)
    except HilError as e:
        print(f"hil: {e}", file=sys.stderr)
        return 2
    except OSError as e:            # a disk that fills, a folder that vanishes, during the run
        print(f"hil: {e.filename or 'output'}: -: {e.strerror or e}", file=sys.stderr)
        return 2
    except Interrupted as e:        # a stop signal, passed on to the children (hil.procs)
        try:
            print(f"hil: interrupted ({signal.Signals(e.signum).name})", file=sys.stderr)
        except OSError:             # a stderr that went away with its terminal (SIGHUP)
            pass
        return 128 + e.signum
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
