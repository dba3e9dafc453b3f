"""YAML scenarios (``*.hil.yaml``, ``hil test SCENARIO.yaml``) for people who do not write
Python. A scenario is one test, run by the same plugin and bench as a Python test, so its
result and its report (log named, plot attached, JUnit XML) are the same.

The format (every key but ``steps`` and ``duration`` optional; times in simulated seconds;
values as ``hil ctl`` takes them, SI numbers or texts with a unit)::

    name: open wire on p_cyl stops the pump      # the test's name (default: the file's)
    profile: forklift                            # else --hil-profile
    mode: fast                                   # fast (lockstep) | realtime
    ecu: reference                               # reference | none (the ECU under test)
    ecu_args: []                                 # for the reference controller
    ecu_expected: true                           # false: no ECU speaks (no ECU verdict)
    duration: 6.0                                # how long the scenario runs
    steps:
      # stimulus: at a time, one action
      - {at: 3.0, fault: {channel: p_cyl, kind: open_wire}}
      - {at: 1.0, clear: {channel: p_cyl}}                   # kind: optional
      - {at: 0.0, set: {name: load.payload, value: 2000 kg}}
      - {at: 0.5, set: {name: ecu.target_height, value: 0.8 m}}   # the reference controller's
      - {at: 2.0, force: {input: speed_ref, value: 0}}
      - {at: 2.5, release: {input: speed_ref}}               # input: optional
      - {at: 1.0, pause_link: 0.2}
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

A scenario that is not of this form fails at collection with one line ``FILE:
steps[I].KEY: PROBLEM``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from hil.config.yamlfile import read_yaml
from hil.errors import HilError
from hil.testing.bench import ECUS, MODES, HilAssertion, HilBench
from hil.testing.report import BENCH_ATTR, VERDICT_ATTR, raise_no_ecu, spec_for

ACTIONS = ("fault", "clear", "set", "force", "release", "pause_link", "stop_ecu", "play")
TOP = ("name", "profile", "mode", "ecu", "ecu_args", "ecu_expected", "duration", "steps",
       "description")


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


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    f = str(path)
    raw = read_yaml(path, ScenarioError)
    raw = _map(raw, f"{f}: -", TOP, ("duration", "steps"))
    marker = {}
    for k in ("profile", "mode", "ecu"):
        if k in raw:
            if not isinstance(raw[k], str):
                raise ScenarioError(f"{f}: {k}: {raw[k]!r} must be a name")
            marker[k] = raw[k]
    if marker.get("mode", "fast") not in MODES:
        raise ScenarioError(f"{f}: mode: {marker['mode']!r} must be {' or '.join(MODES)}")
    if marker.get("ecu", "reference") not in ECUS:
        raise ScenarioError(f"{f}: ecu: {marker['ecu']!r} must be {' or '.join(ECUS)}")
    if "ecu_expected" in raw:
        if not isinstance(raw["ecu_expected"], bool):
            raise ScenarioError(f"{f}: ecu_expected: {raw['ecu_expected']!r} must be true or false")
        marker["ecu_expected"] = raw["ecu_expected"]
    if "ecu_args" in raw:
        if not isinstance(raw["ecu_args"], list):
            raise ScenarioError(f"{f}: ecu_args: expected a list of arguments")
        marker["ecu_args"] = [str(a) for a in raw["ecu_args"]]
    sc = Scenario(path, str(raw.get("name") or path.name.removesuffix(".hil.yaml")),
                  _num(raw["duration"], f"{f}: duration", 0.0), marker=marker)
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
        elif act == "pause_link":
            args = {"seconds": _num(arg, aw, 0.0)}
        elif act == "play":
            _play_args(sc, marker, arg, aw, t, f)
            continue
        else:
            if arg is not True:
                raise ScenarioError(f"{aw}: {arg!r} must be true")
            args = {}
        sc.stimuli.append((t, act, args))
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


def _expect(e, w: str, duration: float) -> dict:
    if isinstance(e, dict) and "event" in e:
        e = _map(e, w, ("event", "after", "within"), ("event", "after", "within"))
        return {"kind": "event", "event": str(e["event"]), "after": _num(e["after"], f"{w}.after", 0),
                "within": _num(e["within"], f"{w}.within", 0)}
    e = _map(e, w, ("signal", "reach", "tol", "by", "hold_until", "band", "from", "to",
                    "equals", "above", "below", "after", "within"), ("signal",))
    sig = str(e["signal"])
    if "reach" in e:
        for k in ("tol", "by"):
            if k not in e:
                raise ScenarioError(f"{w}.{k}: missing (reach needs tol and by)")
        return {"kind": "reach", "signal": sig, "target": _num(e["reach"], f"{w}.reach"),
                "tol": _num(e["tol"], f"{w}.tol", 0), "by": _num(e["by"], f"{w}.by", 0),
                "hold_until": (_num(e["hold_until"], f"{w}.hold_until", 0)
                               if "hold_until" in e else None)}
    if "band" in e:
        b = e["band"]
        if not isinstance(b, list) or len(b) != 2:
            raise ScenarioError(f"{w}.band: expected [lo, hi]")
        lo, hi = _num(b[0], f"{w}.band[0]"), _num(b[1], f"{w}.band[1]")
        if lo > hi:
            raise ScenarioError(f"{w}.band: {b!r} must be [lo, hi] with lo <= hi")
        return {"kind": "band", "signal": sig, "lo": lo, "hi": hi,
                "from": _num(e.get("from", 0.0), f"{w}.from", 0),
                "to": _num(e.get("to", duration), f"{w}.to", 0)}
    conds = [k for k in ("equals", "above", "below") if k in e]
    if len(conds) == 1 and "after" in e and "within" in e:
        return {"kind": "within", "signal": sig, "cond": conds[0],
                "value": _num(e[conds[0]], f"{w}.{conds[0]}"),
                "after": _num(e["after"], f"{w}.after", 0),
                "within": _num(e["within"], f"{w}.within", 0)}
    raise ScenarioError(f"{w}: expected reach+tol+by, band, or one of equals/above/below "
                        f"with after+within")


def run_scenario(sc: Scenario, bench: HilBench) -> None:
    """Schedule the stimuli, run the duration, check every expectation (all of them: the
    failures are reported together)."""
    if sc.play is not None and bench.spec.ecu != "reference":
        raise HilError(f"{sc.path}: play: needs the reference controller as the ECU "
                       f"(--hil-ecu {bench.spec.ecu} was given)")
    for t, act, args in sorted(sc.stimuli, key=lambda x: x[0]):
        bench.at(t, act, **args)
    bench.run_for(sc.duration - bench.t)
    failures = []
    for e in sc.expects:
        try:
            check(bench, e)
        except HilAssertion as err:
            failures.append(str(err))
    if failures:
        raise HilAssertion(f"{len(failures)} of {len(sc.expects)} expectations failed:\n"
                           + "\n".join(failures))


def check(bench: HilBench, e: dict) -> None:
    k = e["kind"]
    if k == "reach":
        bench.assert_reaches(e["signal"], e["target"], e["tol"], e["by"], e["hold_until"])
    elif k == "band":
        bench.assert_in_band(e["signal"], e["lo"], e["hi"], e["from"], e["to"])
    elif k == "within":
        v = e["value"]
        cond = {"equals": lambda x: np.abs(x - v) <= 1e-9 * max(1.0, abs(v)),
                "above": lambda x: x > v, "below": lambda x: x < v}[e["cond"]]
        bench.assert_within(e["signal"], cond, e["after"], e["within"], f"{e['cond']} {v:g}")
    else:
        evs = [ev for ev in bench.events(e["event"])
               if e["after"] - 1e-9 <= ev["t"] <= e["after"] + e["within"] + 1e-9]
        if not evs:
            seen = [(ev["kind"], ev["t"]) for ev in bench.events() if ev["kind"] != "control"]
            raise HilAssertion(f"event {e['event']}: none within {e['within'] * 1e3:g} ms after "
                               f"t={e['after']:g} s (events: {seen or 'none'})")


class ScenarioFile(pytest.File):
    """``*.hil.yaml``: one scenario, one test item."""

    def collect(self):
        sc = load_scenario(self.path)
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


def cmd_test(args) -> int:
    """``hil test SCENARIO.hil.yaml [PYTEST ARGS]``: pytest on the scenario with the plugin;
    pytest's exit code (0 passed, 1 failed, ...)."""
    p = Path(args.scenario)
    if not p.is_file():
        raise HilError(f"{p}: -: no such scenario file")
    if not p.name.endswith(".hil.yaml"):
        raise HilError(f"{p}: -: a scenario file is named *.hil.yaml")
    load_scenario(p)                  # a broken scenario is one line here, not a pytest error
    # pytest loads the plugin by its entry point; with autoloading off, name it
    extra = ["-p", "hil"] if os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD") else []
    return int(pytest.main([str(p), *extra, *args.pytest_args]))
