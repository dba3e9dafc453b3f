"""YAML scenarios (``*.hil.yaml``, ``hil test SCENARIO.yaml``) for people who do not write
Python. A scenario is one test, run by the same plugin and bench as a Python test, so its
result and its report (log named, plot attached, JUnit XML) are the same.

The format (every key but ``steps`` and ``duration`` optional; times in simulated seconds;
values as ``hil ctl`` takes them, SI numbers or texts with a unit)::

    name: open wire on p_cyl stops the pump      # the test's name (default: the file's)
    description: the ECU detects ...             # what the test shows (in its HTML report)
    profile: forklift                            # a file relative to this one, or shipped; else --hil-profile
    mode: fast                                   # fast (lockstep) | realtime
    ecu: reference                               # reference | none (the ECU under test)
    ecu_args: []                                 # for the reference controller (or appended to ecu_cmd)
    ecu_expected: true                           # false: no ECU speaks (no ECU verdict)
    ecu_cmd: "{python} lcu.py --port {port}"     # the ECU under test as a command, run in this file's folder
    ecu_ready: 10                                # wall seconds for its first valid command frame
    duration: 6.0                                # how long the scenario runs
    steps:
      # stimulus: at a time, one action
      - {at: 3.0, fault: {channel: p_cyl, kind: open_wire}}
      - {at: 1.0, clear: {channel: p_cyl}}                   # kind: optional
      - {at: 0.0, set: {name: load.payload, value: 2000 kg}}
      - {at: 0.5, set: {name: ecu.target_height, value: 0.8 m}}   # the reference controller's (not while it plays)
      - {at: 2.0, force: {input: speed_ref, value: 0}}
      - {at: 2.5, release: {input: speed_ref}}               # input: optional
      - {at: 1.0, pause_link: 0.2}
      # a network fault on one of the bench's frames (hil.runtime.netfaults; kinds drop,
      # delay, jitter, cycle, crc, counter_freeze, counter_jump, stale, dlc, id_type, fd,
      # burst; bus_off without a frame), for count frames or seconds; its end
      - {at: 1.0, net_fault: {frame: HIL_LIFT, kind: crc, seconds: 0.6}}
      - {at: 1.5, net_clear: {frame: HIL_LIFT}}                # frame, kind: optional
      - {at: 2.0, restbus: {node: DSP, send: false}}           # a restbus node off (true: on)
      # a recorded bus (candump .log, .asc, .blf, relative to this file) played beside the
      # run from ``at`` on, as other nodes' traffic (hil.runtime.playbus; the contract's
      # frames are never taken from it); at most one play_bus step
      - {at: 0.5, play_bus: {file: other_machine.asc}}
      # a waveform on u.IN, param.NAME or restbus.FRAME.SIGNAL (hil.runtime.stimuli):
      # ramp (from, to, seconds), sine (offset, amplitude, period, seconds), steps (values,
      # every, seconds), table (file: a CSV t,value relative to this file; or t and v)
      - {at: 1.0, stimulus: {target: param.load.payload, kind: ramp, from: 0, to: 500, seconds: 2}}
      - {at: 3.0, stimulus_stop: {target: param.load.payload}}
      - {at: 4.0, stop_ecu: true}                            # the ECU goes silent
      # the ECU's commands from a recording (a session CSV or an MCAP log, relative to this
      # file) instead of its own cycle, from ``at`` on; ``from``/``to`` cut the recording
      # (s from its start); after its end the last command is held. The reference
      # controller plays it (ecu: reference), as its own frames; at most one play step
      - {at: 0.0, play: {session: recorded_lift.csv, from: 0.0, to: 3.5}}
      # expectations, checked on the whole run once it has ended
      - expect: {signal: x_fork, reach: 1.5, tol: 0.005, by: 6.0}      # within tol by a time
      - expect: {signal: u.speed_ref, band: [-1, 1], from: 3.1, to: 6} # stays in a band
      - expect: {signal: state, equals: 1, after: 4.0, within: 0.06}   # an event within a delay
      - expect: {event: watchdog, after: 4.0, within: 0.06}            # a bridge event
      # diagnostics over UDS (the profile's diagnostics:, docs/diagnostics.md): a DTC of
      # the description with a status bit (confirmed, pending, failed) within a delay,
      # polled every 10 ms from ``after`` (default 0) on; a clear (all, or a DTC's name)
      - expect: {dtc: P_CYL_OPEN_WIRE, status: confirmed, after: 3.0, within: 0.5}
      - {at: 5.0, uds: {clear_dtc: all}}
      # XCP (the profile's xcp:, docs/diagnostics.md): measure the ECU's variables by their
      # A2L names every ``rate`` s on its control tick (then ``xcp.NAME`` is a signal of the
      # expectations), calibrate a characteristic (checked against the A2L's limits)
      - {at: 0.0, xcp: {measure: [PosError, PidInt], rate: 0.01}}
      - {at: 0.0, xcp: {download: {Kp: 4.0}}}
      - expect: {signal: xcp.PosError, band: [-0.010, 0.010], from: 3.5, to: 4.0}
      # J1939 (docs/diagnostics.md): a DM1 the bench decoded (from any ECU, or from
      # source_address) holding the DTC SPN/FMI at some time from ``after`` (default 0)
      # to ``after + within``; a DTC of the profile's description when it gives SPNs
      - expect: {dm1: {spn: 520192, fmi: 19}, after: 1.0, within: 1.0}

An expectation names exactly one check (reach, band, or one of equals/above/below) and only
that check's keys; its window lies within the run (``by``, ``to``, ``after + within`` at most
``duration``).

``profile:`` is a file relative to the scenario (like ``play:`` sessions) or the name of a
shipped profile. Every name and value a scenario holds is checked against that profile (or
``--hil-profile``) and its contract when it is collected, before any bench starts: the
signals (the control path's names: plant outputs, ``u.IN``, ``cmd.IN``, ``sensor.CH``,
``state``), the fault channels and kinds and their values, the inputs, the tunable
parameters with their units and bounds, the reference controller's targets, the event
names (:data:`EVENTS`).

A scenario that is not of this form fails at collection with one line ``FILE:
steps[I].KEY: PROBLEM``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from drivers.faults import FAULT_KINDS
from hil.config.channels import parse_fault
from hil.profiles import PROFILE_DIR, load_profile
from hil.config.yamlfile import read_yaml
from hil.contract.diagnostics import description_of
from hil.contract.dbc import contract_for, profile_channels
from hil.contract.model import SignalKind
from hil.contract.xcp import read_a2l
from hil.ecu.controller import check_target, cycle_targets, make_cycle
from hil.ecu.xcp_memory import variables_for
from hil.errors import HilError
from hil.profiles import shipped_profiles
from hil.io.cantrace import TRACE_SUFFIXES
from hil.io.stimulus_table import read_table
from hil.runtime.control import ECU_PREFIX, si_value, sensor_slots
from hil.runtime.netfaults import KINDS as NET_KINDS, check_request, frame_named
from hil.runtime.stimuli import Waveform
from hil.testing.bench import ECUS, MODES, PLACEHOLDERS, HilAssertion, HilBench, ecu_command
from hil.testing.report import BENCH_ATTR, VERDICT_ATTR, raise_no_ecu, spec_for

ACTIONS = ("fault", "clear", "set", "force", "release", "pause_link", "net_fault",
           "net_clear", "restbus", "stimulus", "stimulus_stop", "stop_ecu", "play", "play_bus",
           "uds", "xcp")
TOP = ("name", "profile", "mode", "ecu", "ecu_args", "ecu_expected", "ecu_cmd", "ecu_ready",
       "duration", "steps", "description")
# the kinds of event a bench run books (--events-file, the MCAP's /events): what an
# ``expect: {event: ...}`` may name (tests/test_scenario_names.py reads the sources for
# every kind booked, so a new one cannot be missing here)
EVENTS = ("watchdog", "resume", "ecu_connected", "second_bench", "log_failed", "control",
          "fault", "bus_failed", "bus_reopen_failed", "bus_reopened", "ecu_link", "ecu_param",
          "ecu_refused", "ecu_fault", "live_refused", "j1939_address_defended",
          "j1939_address_lost", "sensor_failed", "sensor_recovered", "dm1", "dm2", "net_fault",
          "net_fault_end", "restbus_node", "play_bus", "play_bus_end", "stimulus",
          "stimulus_end")
# the keys of each kind of expectation (an expectation names exactly one check)
CHECKS = {"reach": ("reach", "tol", "by", "hold_until"), "band": ("band", "from", "to"),
          "equals": ("equals", "after", "within"), "above": ("above", "after", "within"),
          "below": ("below", "after", "within")}


# a DTC expectation's status: the ISO 14229-1 bit it asks for (docs/diagnostics.md)
DTC_STATUS = {"failed": 0x01, "pending": 0x04, "confirmed": 0x08}
DTC_POLL_S = 0.01


class ScenarioError(HilError):
    """A scenario file that is not of the documented form (one line)."""


@dataclass
class Scenario:
    path: Path
    name: str
    duration: float
    stimuli: list[tuple[float, str, dict]] = field(default_factory=list)
    expects: list[dict] = field(default_factory=list)
    marker: dict = field(default_factory=dict)
    play: dict | None = None             # the play step: the reference controller's --play
    places: list[str] = field(default_factory=list)   # each stimulus's place (FILE: steps[I].ACT)
    description: str = ""                # ``description:``, shown in the test's HTML report


def _num(v, where: str, lo: float = -math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < lo:
        raise ScenarioError(f"{where}: {v!r} must be a number" + (f" >= {lo:g}" if lo > -math.inf else ""))
    return float(v)


def _map(v, where: str, keys: tuple[str, ...], need: tuple[str, ...] = ()) -> dict:
    if not isinstance(v, dict):
        raise ScenarioError(f"{where}: expected a mapping with {', '.join(keys)}, got {v!r}")
    for k in v:
        if k not in keys:
            raise ScenarioError(f"{where}.{k}: unknown key (known: {', '.join(keys)})")
    for k in need:
        if k not in v:
            raise ScenarioError(f"{where}.{k}: missing")
    return v


def _profile_path(path: Path, name: str) -> str:
    """A scenario's ``profile:``: a file relative to the scenario, else a shipped profile's
    name; its absolute path (the bench's processes run elsewhere)."""
    for cand in (path.parent / name, path.parent / f"{name}.yaml",
                 PROFILE_DIR / f"{name}.yaml", PROFILE_DIR / name):
        if cand.is_file():
            return str(cand.resolve())
    shipped = shipped_profiles()
    raise ScenarioError(f"{path}: profile: {name}: no such profile file (relative to "
                        f"{path.parent}) nor a shipped profile ({', '.join(shipped)})")


def load_scenario(path: str | Path, profile: str | None = None, ecu: str | None = None,
                  ecu_args=(), ecu_cmd: str | None = None) -> Scenario:
    """The scenario of ``path``, its form checked and then every name and value in it
    against its profile (``profile:``, else ``profile``: the ``--hil-profile`` given) and
    ECU (``ecu:``, else ``ecu``; ``ecu_args``: the ``--hil-ecu-arg`` given; an ECU command,
    ``ecu_cmd:`` or ``--hil-ecu-cmd``, or ``--hil-ecu none``: not the reference
    controller)."""
    sc = _load_form(path)
    the_ecu = sc.marker.get("ecu") or ecu or "reference"
    if ecu == "none" or sc.marker.get("ecu_cmd") or ecu_cmd:
        the_ecu = "none"
    check_names(sc, sc.marker.get("profile") or profile or "forklift", the_ecu,
                list(ecu_args) + list(sc.marker.get("ecu_args", [])))
    return sc


def _load_form(path: str | Path) -> Scenario:
    path = Path(path)
    f = str(path)
    raw = read_yaml(path, ScenarioError)
    raw = _map(raw, f"{f}: -", TOP, ("duration", "steps"))
    marker = {}
    for k in ("profile", "mode", "ecu"):
        if k in raw:
            if not isinstance(raw[k], str) or not raw[k]:
                raise ScenarioError(f"{f}: {k}: {raw[k]!r} must be a name")
            marker[k] = raw[k]
    if "profile" in marker:
        marker["profile"] = _profile_path(path, marker["profile"])
    if marker.get("mode", "fast") not in MODES:
        raise ScenarioError(f"{f}: mode: {marker['mode']!r} must be {' or '.join(MODES)}")
    if marker.get("ecu", "reference") not in ECUS:
        raise ScenarioError(f"{f}: ecu: {marker['ecu']!r} must be {' or '.join(ECUS)}")
    if "ecu_expected" in raw:
        if not isinstance(raw["ecu_expected"], bool):
            raise ScenarioError(f"{f}: ecu_expected: {raw['ecu_expected']!r} must be true or false")
        marker["ecu_expected"] = raw["ecu_expected"]
    if "ecu_cmd" in raw:
        if not isinstance(raw["ecu_cmd"], str) or not raw["ecu_cmd"].strip():
            raise ScenarioError(f"{f}: ecu_cmd: {raw['ecu_cmd']!r} must be a command line")
        try:
            ecu_command(raw["ecu_cmd"], dict.fromkeys(PLACEHOLDERS, ""))
        except HilError as e:
            raise ScenarioError(f"{f}: {str(e).removeprefix('hil bench: ')}") from None
        marker["ecu_cmd"] = raw["ecu_cmd"]
        marker["ecu_cwd"] = str(path.parent.resolve())     # relative to the scenario
    if "ecu_ready" in raw:
        marker["ecu_ready"] = _num(raw["ecu_ready"], f"{f}: ecu_ready", 0.0)
        if not marker["ecu_ready"] > 0:
            raise ScenarioError(f"{f}: ecu_ready: must be > 0 s")
    if "ecu_args" in raw:
        if not isinstance(raw["ecu_args"], list):
            raise ScenarioError(f"{f}: ecu_args: expected a list of arguments")
        marker["ecu_args"] = [str(a) for a in raw["ecu_args"]]
    sc = Scenario(path, str(raw.get("name") or path.name.removesuffix(".hil.yaml")),
                  _num(raw["duration"], f"{f}: duration", 0.0), marker=marker)
    if raw.get("description") is not None:
        if not isinstance(raw["description"], str):
            raise ScenarioError(f"{f}: description: {raw['description']!r} must be a text")
        sc.description = raw["description"].strip()
    if not isinstance(raw["steps"], list):
        raise ScenarioError(f"{f}: steps: expected a list of steps")
    for i, st in enumerate(raw["steps"]):
        w = f"{f}: steps[{i}]"
        if not isinstance(st, dict):
            raise ScenarioError(f"{w}: expected a mapping (at + an action, or expect)")
        if "expect" in st:
            if len(st) != 1:
                raise ScenarioError(f"{w}: an expect step has no other keys")
            sc.expects.append(_expect(st["expect"], f"{w}.expect", sc.duration))
            continue
        acts = [k for k in st if k != "at"]
        if "at" not in st:
            raise ScenarioError(f"{w}.at: missing (the time of the action)")
        if len(acts) != 1 or acts[0] not in ACTIONS:
            raise ScenarioError(f"{w}: expected one action of {', '.join(ACTIONS)}, got "
                                f"{', '.join(map(str, acts)) or 'none'}")
        t = _num(st["at"], f"{w}.at", 0.0)
        if t > sc.duration:
            raise ScenarioError(f"{w}.at: {t:g} s is after the end (duration {sc.duration:g} s)")
        act, arg = acts[0], st[acts[0]]
        aw = f"{w}.{act}"
        if act == "fault":
            args = dict(_map(arg, aw, ("channel", "kind", "value"), ("channel", "kind")))
        elif act == "clear":
            args = dict(_map(arg, aw, ("channel", "kind"), ("channel",)))
        elif act == "set":
            args = dict(_map(arg, aw, ("name", "value"), ("name", "value")))
        elif act == "force":
            args = dict(_map(arg, aw, ("input", "value"), ("input", "value")))
        elif act == "release":
            args = dict(_map(arg or {}, aw, ("input",)))
        elif act == "uds":
            args = dict(_map(arg, aw, ("clear_dtc",), ("clear_dtc",)))
            if not isinstance(args["clear_dtc"], str) or not args["clear_dtc"]:
                raise ScenarioError(f"{aw}.clear_dtc: {args['clear_dtc']!r} must be all or "
                                    f"a DTC's name")
        elif act == "xcp":
            args = _xcp_args(arg, aw)
        elif act == "pause_link":
            args = {"seconds": _num(arg, aw, 0.0)}
        elif act == "net_fault":
            args = dict(_map(arg, aw, ("frame", "kind", "value", "count", "seconds", "seed"),
                             ("kind",)))
        elif act == "net_clear":
            args = dict(_map(arg or {}, aw, ("frame", "kind")))
        elif act == "restbus":
            # ``send``, not ``on``: YAML reads a key on as true
            a = _map(arg, aw, ("node", "send"), ("node", "send"))
            if not isinstance(a["send"], bool):
                raise ScenarioError(f"{aw}.send: {a['send']!r} must be true or false")
            args = {"node": a["node"], "on": a["send"]}
        elif act == "play":
            _play_args(sc, marker, arg, aw, t, f)
            continue
        elif act == "play_bus":
            _play_bus_args(sc, marker, arg, aw, t)
            continue
        elif act == "stimulus":
            args = dict(_map(arg, aw, ("target", "kind", "from", "to", "seconds", "offset",
                                       "amplitude", "period", "values", "every", "t", "v", "file"),
                             ("target", "kind")))
            if "file" in args:          # the table read now, the run gets its points
                fp = (sc.path.parent / str(args.pop("file"))).resolve()
                try:
                    args["t"], args["v"] = read_table(str(fp), f"{aw}.file")
                except HilError as e:
                    raise ScenarioError(f"{aw}.file: {e}") from None
        elif act == "stimulus_stop":
            args = dict(_map(arg or {}, aw, ("target",)))
        else:
            if arg is not True:
                raise ScenarioError(f"{aw}: {arg!r} must be true")
            args = {}
        sc.stimuli.append((t, act, args))
        sc.places.append(aw)
    return sc


def _play_args(sc: Scenario, marker: dict, arg, aw: str, t: float, f: str) -> None:
    """A ``play`` step: the reference controller's ``--play`` arguments (the recording is
    loaded by the controller when the bench starts: a recording that does not fit the
    profile fails the start with the loader's one line)."""
    a = _map(arg, aw, ("session", "from", "to"), ("session",))
    if sc.play is not None:
        raise ScenarioError(f"{aw}: a scenario has at most one play step")
    if marker.get("ecu", "reference") != "reference":
        raise ScenarioError(f"{aw}: needs ecu: reference (the reference controller plays the "
                            f"recording as its commands)")
    if not isinstance(a["session"], str) or not a["session"]:
        raise ScenarioError(f"{aw}.session: {a['session']!r} must be a file name")
    path = (sc.path.parent / a["session"]).resolve()
    if not path.is_file():
        raise ScenarioError(f"{aw}.session: {a['session']}: no such file (relative to "
                            f"{sc.path.parent})")
    if path.suffix.lower() not in (".csv", ".mcap"):
        raise ScenarioError(f"{aw}.session: {a['session']}: a session CSV or an MCAP log")
    args = ["--play", str(path), "--play-at", repr(t)]
    lo = _num(a.get("from", 0.0), f"{aw}.from", 0.0)
    args += ["--play-from", repr(lo)]
    if "to" in a:
        hi = _num(a["to"], f"{aw}.to", 0.0)
        if hi <= lo:
            raise ScenarioError(f"{aw}.to: {hi:g} s must be after from ({lo:g} s)")
        args += ["--play-to", repr(hi)]
    sc.play = {"session": str(path), "at": t, "args": args}
    marker["ecu_args"] = list(marker.get("ecu_args", [])) + args


def _play_bus_args(sc: Scenario, marker: dict, arg, aw: str, t: float) -> None:
    """A ``play_bus`` step: ``hil run --play-bus FILE --play-bus-at T`` (the trace is read
    by the bench before its loop starts; a trace that does not read fails the start with
    the reader's one line)."""
    a = _map(arg, aw, ("file",), ("file",))
    if any(x == "--play-bus" for x in marker.get("run_args", [])):
        raise ScenarioError(f"{aw}: a scenario has at most one play_bus step")
    if not isinstance(a["file"], str) or not a["file"]:
        raise ScenarioError(f"{aw}.file: {a['file']!r} must be a file name")
    path = (sc.path.parent / a["file"]).resolve()
    if not path.is_file():
        raise ScenarioError(f"{aw}.file: {a['file']}: no such file (relative to {sc.path.parent})")
    if path.suffix.lower() not in TRACE_SUFFIXES:
        raise ScenarioError(f"{aw}.file: {a['file']}: not a CAN trace ({', '.join(TRACE_SUFFIXES)})")
    marker["run_args"] = list(marker.get("run_args", [])) + ["--play-bus", str(path),
                                                             "--play-bus-at", repr(t)]


def _end(x: float, where: str, duration: float) -> float:
    """A window's end, which must lie within the run."""
    if x > duration + 1e-9:
        raise ScenarioError(f"{where}: {x:g} s is after the end (duration {duration:g} s)")
    return x


def _xcp_args(arg, aw: str) -> dict:
    """An ``xcp:`` step: ``{measure: [NAME, ...], rate: S}`` or ``{download: {NAME: V}}``."""
    if isinstance(arg, dict) and "download" in arg:
        a = _map(arg, aw, ("download",), ("download",))
        d = a["download"]
        if not isinstance(d, dict) or len(d) != 1:
            raise ScenarioError(f"{aw}.download: {d!r} must be one {{NAME: value}}")
        (name, v), = d.items()
        return {"op": "download", "name": str(name), "value": _num(v, f"{aw}.download.{name}")}
    a = _map(arg, aw, ("measure", "rate"), ("measure", "rate"))
    names = a["measure"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) and n
                                                           for n in names):
        raise ScenarioError(f"{aw}.measure: {names!r} must be a list of A2L names")
    return {"op": "measure", "names": list(names), "rate": _num(a["rate"], f"{aw}.rate", 0.0)}


def _expect(e, w: str, duration: float) -> dict:
    if isinstance(e, dict) and "dtc" in e:
        e = _map(e, w, ("dtc", "status", "after", "within"), ("dtc", "status", "within"))
        if not isinstance(e["dtc"], str) or not e["dtc"]:
            raise ScenarioError(f"{w}.dtc: {e['dtc']!r} must be a DTC's name")
        if e["status"] not in DTC_STATUS:
            raise ScenarioError(f"{w}.status: {e['status']!r} must be "
                                f"{', '.join(DTC_STATUS)}")
        after = _num(e.get("after", 0.0), f"{w}.after", 0)
        within = _num(e["within"], f"{w}.within", 0)
        _end(after + within, f"{w}.within: after + within", duration)
        return {"kind": "dtc", "dtc": e["dtc"], "status": e["status"], "after": after,
                "within": within, "where": w, "polls": []}
    if isinstance(e, dict) and "dm1" in e:
        e = _map(e, w, ("dm1", "after", "within"), ("dm1", "within"))
        d = _map(e["dm1"], f"{w}.dm1", ("spn", "fmi", "source_address"), ("spn", "fmi"))
        for key, hi in (("spn", (1 << 19) - 1), ("fmi", 31), ("source_address", 0xFD)):
            v = d.get(key, 0)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
                raise ScenarioError(f"{w}.dm1.{key}: {v!r} must be an integer 0..{hi}")
        after = _num(e.get("after", 0.0), f"{w}.after", 0)
        within = _num(e["within"], f"{w}.within", 0)
        _end(after + within, f"{w}.within: after + within", duration)
        return {"kind": "dm1", "spn": d["spn"], "fmi": d["fmi"],
                "source_address": d.get("source_address"), "after": after, "within": within,
                "where": w}
    if isinstance(e, dict) and "event" in e:
        e = _map(e, w, ("event", "after", "within"), ("event", "after", "within"))
        if not isinstance(e["event"], str) or not e["event"]:
            raise ScenarioError(f"{w}.event: {e['event']!r} must be an event name")
        after, within = _num(e["after"], f"{w}.after", 0), _num(e["within"], f"{w}.within", 0)
        _end(after + within, f"{w}.within: after + within", duration)
        return {"kind": "event", "event": e["event"], "after": after, "within": within,
                "where": w}
    keys = ("signal",) + tuple(dict.fromkeys(k for ks in CHECKS.values() for k in ks))
    e = _map(e, w, keys, ("signal",))
    if not isinstance(e["signal"], str) or not e["signal"]:
        raise ScenarioError(f"{w}.signal: {e['signal']!r} must be a signal name")
    sig = e["signal"]
    named = [c for c in CHECKS if c in e]
    if len(named) != 1:
        raise ScenarioError(
            f"{w}: an expectation names exactly one check (reach, band, equals, above or "
            f"below), got {' and '.join(named) if named else 'none'}")
    check = named[0]
    for k in e:
        if k != "signal" and k not in CHECKS[check]:
            raise ScenarioError(f"{w}.{k}: not a key of a {check} check (its keys: "
                                f"{', '.join(CHECKS[check])})")
    if check == "reach":
        for k in ("tol", "by"):
            if k not in e:
                raise ScenarioError(f"{w}.{k}: missing (reach needs tol and by)")
        by = _end(_num(e["by"], f"{w}.by", 0), f"{w}.by", duration)
        hold = None
        if "hold_until" in e:
            hold = _end(_num(e["hold_until"], f"{w}.hold_until", 0), f"{w}.hold_until", duration)
        return {"kind": "reach", "signal": sig, "target": _num(e["reach"], f"{w}.reach"),
                "tol": _num(e["tol"], f"{w}.tol", 0), "by": by, "hold_until": hold, "where": w}
    if check == "band":
        b = e["band"]
        if not isinstance(b, list) or len(b) != 2:
            raise ScenarioError(f"{w}.band: expected [lo, hi]")
        lo, hi = _num(b[0], f"{w}.band[0]"), _num(b[1], f"{w}.band[1]")
        if lo > hi:
            raise ScenarioError(f"{w}.band: {b!r} must be [lo, hi] with lo <= hi")
        t0 = _num(e.get("from", 0.0), f"{w}.from", 0)
        t1 = _end(_num(e.get("to", duration), f"{w}.to", 0), f"{w}.to", duration)
        if t0 > t1:
            raise ScenarioError(f"{w}.from: {t0:g} s is after to ({t1:g} s)")
        return {"kind": "band", "signal": sig, "lo": lo, "hi": hi, "from": t0, "to": t1,
                "where": w}
    for k in ("after", "within"):
        if k not in e:
            raise ScenarioError(f"{w}.{k}: missing ({check} needs after and within)")
    after, within = _num(e["after"], f"{w}.after", 0), _num(e["within"], f"{w}.within", 0)
    _end(after + within, f"{w}.within: after + within", duration)
    return {"kind": "within", "signal": sig, "cond": check,
            "value": _num(e[check], f"{w}.{check}"), "after": after, "within": within,
            "where": w}


@dataclass
class Names:
    """What a scenario may name on a bench of one profile (its contract, its channels) and
    ECU: the control path's names (hil.runtime.control, ``read``/``history``)."""
    profile: object
    signals: tuple[str, ...]
    channels: dict                       # name -> a transducer channel of its own (a fault is tried on it)
    targets: dict | None                 # the reference controller's targets; None: no ECU link
    contract: object = None              # the bench's contract (its frames, its restbus)


def bench_names(profile: str, ecu: str = "reference", ecu_args=()) -> Names:
    """The names of a bench of ``profile`` (a name or a file) with ``ecu``; the reference
    controller's targets those of the cycle ``ecu_args`` choose (``--cycle``; none while
    it plays a recording, ``--play``)."""
    prof = load_profile(profile)
    channels = profile_channels(prof)
    contract = contract_for(prof, channels=channels, warn=None)
    # the control path's sensor names (hil.runtime.control.sensor_slots): sensor.CH and
    # sensor.CH.FORM for each form a frame carries the channel in
    forms = dict.fromkeys((s.ref, s.channel_form) for f in contract.sensors
                          for s in f.by_kind(SignalKind.CHANNEL))
    sensors = sensor_slots({key: i for i, key in enumerate(forms)})
    m = prof.model
    signals = (tuple(m.outputs) + tuple(f"u.{n}" for n in m.inputs)
               + tuple(f"cmd.{n}" for n in m.inputs) + tuple(sensors)
               + ("state", "k", "t")
               + tuple(f"ecu.{e.name}.{sig}" for e in contract.ecu_frames or ()
                       for sig in e.signal_names))
    targets = None
    if ecu == "reference":
        args = list(ecu_args)
        cycle = None
        for i, a in enumerate(args):
            if a == "--cycle" and i + 1 < len(args):
                cycle = args[i + 1]
            elif a.startswith("--cycle="):
                cycle = a.split("=", 1)[1]
        playing = any(a == "--play" or a.startswith("--play=") for a in args)
        targets = {} if playing else cycle_targets(make_cycle(prof, cycle))
    return Names(prof, signals, channels, targets, contract)


def check_names(sc: Scenario, profile: str, ecu: str = "reference", ecu_args=()) -> None:
    """Every name and value of ``sc`` against a bench of ``profile`` with ``ecu`` (see
    :func:`bench_names`); the first problem as one line ``FILE: steps[I].KEY: PROBLEM``."""
    nm = bench_names(profile, ecu, ecu_args)
    prof = nm.profile
    inputs = tuple(prof.model.inputs)
    pname = f"profile {prof.name}"
    for (_t, act, a), w in zip(sc.stimuli, sc.places):
        if act == "fault":
            _check_fault(nm.channels, a, w)
        elif act == "clear":
            if a["channel"] not in nm.channels:
                raise ScenarioError(f"{w}.channel: {a['channel']!r}: not a channel of {pname} "
                                    f"(channels: {', '.join(nm.channels) or 'none'})")
            if a.get("kind") is not None and a["kind"] not in FAULT_KINDS:
                raise ScenarioError(f"{w}.kind: {a['kind']!r}: unknown fault kind (kinds: "
                                    f"{', '.join(FAULT_KINDS)})")
        elif act == "set":
            _check_set(nm, a, w, ecu)
        elif act in ("net_fault", "net_clear", "restbus"):
            _check_net(nm, act, a, w, sc.duration)
        elif act == "stimulus":
            _check_stimulus(nm, a, w)
        elif act in ("force", "release"):
            name = a.get("input")
            if name is None and act == "release":
                continue
            if name not in inputs:
                raise ScenarioError(f"{w}.input: {name!r}: not an input of {pname} (inputs: "
                                    f"{', '.join(inputs)})")
            if act == "force":
                try:
                    si_value(a["value"], None, f"{w}.value")
                except HilError as e:
                    raise ScenarioError(str(e)) from None
    xcp_vars = None
    measured: set[str] = set()
    for (_t, act, a), w in zip(sc.stimuli, sc.places):
        if act == "xcp":
            xcp_vars = _xcp_vars(prof, ecu, ecu_args, w) if xcp_vars is None else xcp_vars
            _check_xcp(xcp_vars, a, w, prof.bridge.period_s, measured)
    dtc_names = None
    for (_t, act, a), w in zip(sc.stimuli, sc.places):
        if act == "uds":
            dtc_names = _dtc_names(prof, w) if dtc_names is None else dtc_names
            if a["clear_dtc"] != "all" and a["clear_dtc"] not in dtc_names:
                raise ScenarioError(f"{w}.clear_dtc: {a['clear_dtc']!r}: not a DTC of "
                                    f"{pname} (all, or one of {', '.join(dtc_names)})")
    for e in sc.expects:
        w = e["where"]
        if e["kind"] == "dtc":
            dtc_names = _dtc_names(prof, w) if dtc_names is None else dtc_names
            if e["dtc"] not in dtc_names:
                raise ScenarioError(f"{w}.dtc: {e['dtc']!r}: not a DTC of {pname} "
                                    f"(DTCs: {', '.join(dtc_names)})")
        elif e["kind"] == "dm1":
            _check_dm1(prof, e, w, pname)
        elif e["kind"] == "event":
            if e["event"] not in EVENTS:
                raise ScenarioError(f"{w}.event: {e['event']!r}: not an event of the bench "
                                    f"(events: {', '.join(EVENTS)})")
        elif e["signal"].startswith("xcp."):
            if e["signal"][4:] not in measured:
                raise ScenarioError(f"{w}.signal: {e['signal']!r}: not measured by an xcp "
                                    f"step (measured: {', '.join(sorted(measured)) or 'none'})")
        elif e["signal"] not in nm.signals:
            raise ScenarioError(f"{w}.signal: {e['signal']!r}: not a signal of {pname} "
                                f"(signals: {', '.join(nm.signals)})")


def _xcp_vars(prof, ecu: str, ecu_args, w: str) -> dict:
    """The XCP variables of the bench's ECU (name -> (kind, lo, hi)): the reference
    controller's table for its cycle (the same its A2L is written from), or the A2L the
    profile's ``xcp.a2l`` names (read with pya2ldb)."""
    if prof.xcp is None:
        raise ScenarioError(f"{w}: profile {prof.name} has no xcp: section (no XCP)")
    if prof.xcp.a2l is not None:
        try:
            vs = read_a2l(Path(prof.path).parent / prof.xcp.a2l)
        except HilError as e:
            raise ScenarioError(f"{w}: {e}") from None
        return {n: (v.kind, v.lo, v.hi) for n, v in vs.items()}
    if ecu != "reference":
        raise ScenarioError(f"{w}: profile {prof.name}: xcp.a2l: missing (the A2L of the "
                            f"ECU under test)")
    args = list(ecu_args)
    cycle = next((args[i + 1] for i, x in enumerate(args[:-1]) if x == "--cycle"), None)
    shim = SimpleNamespace(cycle=make_cycle(prof, cycle), meas={}, k=0)
    return {v.name: (v.kind, v.lo, v.hi) for v in variables_for(shim)}


def _check_xcp(vs: dict, a: dict, w: str, period_s: float, measured: set) -> None:
    if a["op"] == "download":
        kind, lo, hi = vs.get(a["name"], (None, 0, 0))
        if kind != "characteristic":
            have = sorted(n for n, x in vs.items() if x[0] == "characteristic")
            raise ScenarioError(f"{w}.download.{a['name']}: not a characteristic of the ECU "
                                f"(characteristics: {', '.join(have) or 'none'})")
        if not lo <= a["value"] <= hi:
            raise ScenarioError(f"{w}.download.{a['name']}: {a['value']:g} is outside its "
                                f"limits {lo:g} to {hi:g}")
        return
    for n in a["names"]:
        if vs.get(n, (None,))[0] != "measurement":
            have = sorted(m for m, x in vs.items() if x[0] == "measurement")
            raise ScenarioError(f"{w}.measure: {n!r}: not a measurement of the ECU "
                                f"(measurements: {', '.join(have)})")
    r = a["rate"] / period_s
    if not (r >= 1 and abs(r - round(r)) < 1e-6 and round(r) <= 255):
        raise ScenarioError(f"{w}.rate: {a['rate']:g} s must be 1 to 255 bench cycles "
                            f"({period_s * 1e3:g} ms each)")
    if measured:
        raise ScenarioError(f"{w}: a second xcp measure (one DAQ list a bench)")
    measured.update(a["names"])


def _check_dm1(prof, e: dict, w: str, pname: str) -> None:
    """A DM1 expectation's SPN/FMI: a DTC of the profile's description when the description
    gives SPNs (an ECU of its own, undescribed, may send any)."""
    try:
        desc = description_of(prof)
    except HilError as err:
        raise ScenarioError(str(err)) from None
    pairs = {(d.spn, d.fmi): n for n, d in (desc.dtcs.items() if desc else ()) if d.spn is not None}
    if pairs and (e["spn"], e["fmi"]) not in pairs:
        have = ", ".join(f"{s}/{f} ({n})" for (s, f), n in sorted(pairs.items()))
        raise ScenarioError(f"{w}.dm1: SPN {e['spn']} FMI {e['fmi']}: not a DTC of {pname} "
                            f"(SPN/FMI: {have})")


def _check_net(nm: Names, act: str, a: dict, w: str, duration: float) -> None:
    """A net_fault step as the control path checks it (hil.runtime.netfaults.check_request:
    the frame, the kind, its value, count or seconds and their bounds); a net_clear's frame
    and kind; a restbus step's node."""
    c = nm.contract
    try:
        if act == "net_fault":
            check_request(c.sensors, nm.profile.bridge.period_s, a.get("kind"), a.get("frame"),
                          a.get("value"), a.get("count"), a.get("seconds"), run_s=duration)
        elif act == "net_clear":
            if a.get("frame") not in (None, "*"):
                frame_named(c.sensors, a["frame"])
            if a.get("kind") is not None and a["kind"] not in NET_KINDS:
                raise HilError(f"kind {a['kind']!r}: unknown (kinds: {', '.join(NET_KINDS)})")
        else:
            nodes = sorted({r.node for r in c.restbus})
            if a["node"] not in nodes:
                raise HilError(f"node {a['node']!r}: not a restbus node of profile "
                               f"{nm.profile.name} (nodes: {', '.join(nodes) or 'none'})")
    except HilError as e:
        raise ScenarioError(f"{w}: {e}") from None


def _check_stimulus(nm: Names, a: dict, w: str) -> None:
    """A stimulus step: its waveform (hil.runtime.stimuli.Waveform, the run's own check)
    and its target's name and bounds against the profile."""
    args = {k: v for k, v in a.items() if k not in ("target", "kind")}
    try:
        wf = Waveform(str(a["kind"]), args, f"stimulus: {a['target']}")
    except HilError as e:
        raise ScenarioError(f"{w}: {e}") from None
    target = str(a["target"])
    prof = nm.profile
    if target.startswith("u."):
        name = target[2:]
        if name not in prof.model.inputs:
            raise ScenarioError(f"{w}.target: {target}: not an input of profile {prof.name} "
                                f"(inputs: {', '.join(prof.model.inputs)})")
        for f in nm.contract.commands:
            for s in f.by_kind(SignalKind.INPUT):
                if s.ref == name and (wf.lo < s.minimum or wf.hi > s.maximum):
                    raise ScenarioError(f"{w}: {wf.lo:g}..{wf.hi:g} {s.unit} out of the input's "
                                        f"bounds ({s.minimum:g}..{s.maximum:g} {s.unit})")
    elif target.startswith("param."):
        name = target[6:]
        if name not in prof.bridge.tunable:
            raise ScenarioError(f"{w}.target: {name}: not tunable (profile {prof.name}'s "
                                f"bridge.tunable: {', '.join(prof.bridge.tunable) or 'none'})")
        decl = prof.model.params.get(name)
        for v in (wf.lo, wf.hi):
            problem = decl.check(v)
            if problem:
                raise ScenarioError(f"{w}: {problem}")
    elif target.startswith("restbus."):
        parts = target.split(".")
        frames = {r.name: r for r in nm.contract.restbus}
        if len(parts) != 3 or parts[1] not in frames or parts[2] not in frames[parts[1]].values:
            have = ", ".join(f"restbus.{r.name}.{s}" for r in nm.contract.restbus
                             for s in r.values if s not in r.e2e_names) or "none"
            raise ScenarioError(f"{w}.target: {target}: not a restbus signal (signals: {have})")
    else:
        raise ScenarioError(f"{w}.target: {target!r}: u.INPUT, param.NAME or restbus.FRAME.SIGNAL")


def _dtc_names(prof, w: str) -> tuple[str, ...]:
    """The DTC names of the profile's diagnostic description (a step that needs them)."""
    try:
        desc = description_of(prof)
    except HilError as e:
        raise ScenarioError(str(e)) from None
    if desc is None:
        raise ScenarioError(f"{w}: profile {prof.name} has no diagnostics: section (no UDS)")
    return tuple(desc.dtcs)


def _check_fault(channels: dict, a: dict, w: str) -> None:
    """A fault step, parsed as the control path parses it and tried on a channel of its own
    (a kind that needs a value, a value the channel refuses)."""
    ch, kind, val = a["channel"], a["kind"], a.get("value")
    if not isinstance(ch, str) or ch not in channels:
        raise ScenarioError(f"{w}.channel: {ch!r}: not a channel of the profile (channels: "
                            f"{', '.join(channels) or 'none'})")
    if not isinstance(kind, str) or kind not in FAULT_KINDS:
        raise ScenarioError(f"{w}.kind: {kind!r}: unknown fault kind (kinds: "
                            f"{', '.join(FAULT_KINDS)})")
    text = f"{ch}:{kind}" + ("" if val is None else f"={val}")
    try:
        name, kind, value, remove = parse_fault(text, channels, where=w)
    except HilError as e:
        raise ScenarioError(str(e)) from None
    chan = channels[name]
    try:
        if remove:
            chan.clear_fault(kind)
        else:
            chan.insert_fault(kind, value)
            chan.clear_fault(kind)
    except ValueError as e:
        raise ScenarioError(f"{w}: {text}: {e}") from None


def _check_set(nm: Names, a: dict, w: str, ecu: str) -> None:
    """A set step: a tunable parameter (its unit, its bounds) or a target of the reference
    controller (``ecu.NAME``), as the control path takes it."""
    name, v = a["name"], a["value"]
    prof = nm.profile
    if not isinstance(name, str):
        raise ScenarioError(f"{w}.name: {name!r} must be a name")
    try:
        if name.startswith(ECU_PREFIX):
            if nm.targets is None:
                raise ScenarioError(f"{w}.name: {name}: a target of the reference controller, "
                                    f"and the ECU is {ecu}")
            spec = nm.targets.get(name[len(ECU_PREFIX):])
            if spec is None:
                have = ", ".join(ECU_PREFIX + n for n in nm.targets) or "none"
                raise ScenarioError(f"{w}.name: {name}: not a target of the reference "
                                    f"controller (targets: {have})")
            why = check_target(spec, si_value(v, spec["unit"], f"{w}.value"))
            if why:
                raise ScenarioError(f"{w}.value: {why}")
            return
        tun = prof.bridge.tunable
        if name not in tun:
            raise ScenarioError(f"{w}.name: {name}: not tunable (profile {prof.name}'s "
                                f"bridge.tunable: {', '.join(tun) or 'none'})")
        decl = prof.model.params.get(name)
        value = si_value(v, decl.unit, f"{w}.value")
    except ScenarioError:
        raise
    except HilError as e:
        raise ScenarioError(str(e)) from None
    problem = decl.check(value)          # as the control path checks it (hil.runtime.control)
    if problem:
        raise ScenarioError(f"{w}.value: {problem}")


def run_scenario(sc: Scenario, bench: HilBench) -> None:
    """Schedule the stimuli, run the duration, check every expectation (all of them: the
    failures are reported together)."""
    if sc.play is not None and not bench.spec.reference:
        raise HilError(f"{sc.path}: play: needs the reference controller as the ECU "
                       f"(--hil-ecu {bench.spec.ecu} was given)")
    for t, act, args in sorted(sc.stimuli, key=lambda x: x[0]):
        if act == "uds":
            group = args["clear_dtc"]
            bench.at(t, lambda g=group: bench.uds.clear_dtc(
                0xFFFFFF if g == "all" else bench.diagnostics.dtcs[g].number))
        elif act == "xcp" and args["op"] == "download":
            bench.at(t, lambda a=args: bench.xcp.download(a["name"], a["value"]))
        elif act == "xcp":
            bench.at(t, lambda a=args: bench.xcp.measure(a["names"], a["rate"]))
        else:
            bench.at(t, act, **args)
    for e in sc.expects:
        if e["kind"] == "dtc":
            e["polls"].clear()
            n = int(round(e["within"] / DTC_POLL_S))
            for i in range(n + 1):
                bench.at(e["after"] + i * DTC_POLL_S, lambda e=e: _poll_dtc(bench, e))
    bench.run_for(sc.duration - bench.t)
    failures = []
    for e in sc.expects:
        n0 = len(bench.checks)
        try:
            check(bench, e)
        except HilAssertion as err:
            failures.append(str(err))
        for c in bench.checks[n0:]:         # the report names the expectation's place
            c["where"] = e["where"].rsplit(": ", 1)[-1]
            if e["kind"] == "within":
                c["level"] = e["value"]     # the value the report draws in the window
    if failures:
        raise HilAssertion(f"{len(failures)} of {len(sc.expects)} expectations failed:\n"
                           + "\n".join(failures))


def _poll_dtc(bench: HilBench, e: dict) -> None:
    """One poll of a DTC expectation: (t, status) by 0x19 0x02 (0 when not reported)."""
    number = bench.diagnostics.dtcs[e["dtc"]].number
    r = bench.uds.get_dtc_by_status_mask(0xFF)
    status = {d.id: d.status.get_byte_as_int() for d in r.service_data.dtcs}.get(number, 0)
    e["polls"].append((bench.t, status))


def check(bench: HilBench, e: dict) -> None:
    k = e["kind"]
    if k == "dtc":
        bit = DTC_STATUS[e["status"]]
        hit = [t for t, st in e["polls"] if st & bit]
        if not hit:
            last = e["polls"][-1] if e["polls"] else None
            raise HilAssertion(
                f"DTC {e['dtc']}: not {e['status']} within {e['within'] * 1e3:g} ms after "
                f"t={e['after']:g} s ({len(e['polls'])} polls; last status "
                + (f"0x{last[1]:02X} at t={last[0]:.3f} s)" if last else "none)"))
        return
    if k == "dm1":
        bench.assert_dm1(e["spn"], e["fmi"], e["after"], e["within"], e["source_address"])
        return
    if k == "reach":
        bench.assert_reaches(e["signal"], e["target"], e["tol"], e["by"], e["hold_until"])
    elif k == "band":
        bench.assert_in_band(e["signal"], e["lo"], e["hi"], e["from"], e["to"])
    elif k == "within":
        v = e["value"]
        cond = {"equals": lambda x: np.abs(x - v) <= 1e-9 * max(1.0, abs(v)),
                "above": lambda x: x > v, "below": lambda x: x < v}[e["cond"]]
        bench.assert_within(e["signal"], cond, e["after"], e["within"],
                            f"{e['cond']} {bench.display.fmt(e['signal'], v)}")
    else:
        evs = [ev for ev in bench.events(e["event"])
               if e["after"] - 1e-9 <= ev["t"] <= e["after"] + e["within"] + 1e-9]
        expected = f"event {e['event']} within {e['within'] * 1e3:g} ms after t={e['after']:g} s"
        fig = dict(window=(e["after"], e["after"] + e["within"]), unit="ms",
                   allowed=e["within"] * 1e3)
        if not evs:
            seen = [(ev["kind"], ev["t"]) for ev in bench.events() if ev["kind"] != "control"]
            msg = (f"event {e['event']}: none within {e['within'] * 1e3:g} ms after "
                   f"t={e['after']:g} s (events: {seen or 'none'})")
            bench.record_check("event", False, expected, "none in the window", message=msg,
                               **fig)
            raise HilAssertion(msg)
        delay = evs[0]["t"] - e["after"]
        bench.record_check("event", True, expected,
                           f"at t={evs[0]['t']:.3f} s: {delay * 1e3:.4g} ms against "
                           f"{e['within'] * 1e3:g} ms allowed", at=evs[0]["t"],
                           value=delay * 1e3, **fig)


class ScenarioFile(pytest.File):
    """``*.hil.yaml``: one scenario, one test item."""

    def collect(self):
        opt = self.config.getoption
        sc = load_scenario(self.path, opt("--hil-profile"), opt("--hil-ecu"),
                           opt("--hil-ecu-arg"), opt("--hil-ecu-cmd"))
        yield ScenarioItem.from_parent(self, name=sc.name, scenario=sc)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, HilError):
            return f"hil: {excinfo.value}"
        return super().repr_failure(excinfo, style)


class ScenarioItem(pytest.Item):
    def __init__(self, *, scenario: Scenario, **kw):
        super().__init__(**kw)
        self.scenario = scenario
        self.add_marker(pytest.mark.hil(**scenario.marker))

    def runtest(self):
        tmp = self.config._tmp_path_factory.mktemp(self.name[:30].replace(" ", "_") or "scenario")
        bench = HilBench(spec_for(self.config, self.get_closest_marker("hil")), tmp / "hil")
        setattr(self, BENCH_ATTR, bench)
        try:
            bench.start()
            try:
                run_scenario(self.scenario, bench)
            finally:
                # did the ECU take part? taken while the bench runs (hil.testing.report)
                try:
                    setattr(self, VERDICT_ATTR, bench.ecu_verdict())
                except (HilError, OSError):
                    pass
        finally:
            bench.close()

    def teardown(self):
        raise_no_ecu(self)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, (HilAssertion, HilError)):
            return f"{self.scenario.path}: {self.name}: {excinfo.value}"
        return super().repr_failure(excinfo, style)

    def reportinfo(self):
        return self.path, 0, f"scenario: {self.name}"
