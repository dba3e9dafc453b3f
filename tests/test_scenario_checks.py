"""YAML scenarios checked when they are collected (hil.testing.scenario): an expectation
names exactly one check; every signal, channel, fault kind, input, parameter (with its
unit), target and event name, and every window, is checked against the profile the
scenario names before a bench starts; the profile is found relative to the scenario."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from hil.profiles import PROFILE_DIR
from hil.runtime.run import open_bench
from hil.runtime.spec import RunSpec
from hil.testing.scenario import EVENTS, ScenarioError, bench_names, load_scenario

ROOT = Path(__file__).resolve().parent.parent


def _write(tmp_path: Path, steps: str, head: str = "duration: 3.5\n") -> Path:
    p = tmp_path / "s.hil.yaml"
    p.write_text(f"{head}steps:\n{steps}\n")
    return p


BAD = [
    # 1. two checks in one expectation: one of them was silently ignored
    ("  - expect: {signal: x_fork, equals: 7, band: [0, 2], after: 0, within: 1}",
     "steps[0].expect: an expectation names exactly one check (reach, band, equals, above "
     "or below), got band and equals"),
    ("  - expect: {signal: x_fork, reach: 0.5, tol: 0.01, by: 3, band: [0, 1]}",
     "steps[0].expect: an expectation names exactly one check (reach, band, equals, above "
     "or below), got reach and band"),
    # a key of another check, ignored before
    ("  - expect: {signal: x_fork, band: [0, 1], after: 1.0}",
     "steps[0].expect.after: not a key of a band check (its keys: band, from, to)"),
    ("  - expect: {signal: x_fork, above: 0.1}",
     "steps[0].expect.after: missing (above needs after and within)"),
    # 2. names and values, against the profile
    ("  - expect: {signal: cmd.nope, band: [0, 1]}",
     "steps[0].expect.signal: 'cmd.nope': not a signal of profile forklift (signals: "),
    ("  - {at: 1.0, fault: {channel: p_cyl, kind: melted}}",
     "steps[0].fault.kind: 'melted': unknown fault kind (kinds: stuck, offset, gain, noise, "
     "open_wire, short, delay)"),
    ("  - {at: 1.0, fault: {channel: p_nope, kind: open_wire}}",
     "steps[0].fault.channel: 'p_nope': not a channel of the profile (channels: "),
    ("  - {at: 1.0, fault: {channel: p_cyl, kind: offset, value: 5 kg}}",
     "steps[0].fault: p_cyl:offset=5 kg: "),
    ("  - {at: 1.0, fault: {channel: p_cyl, kind: gain}}",
     "steps[0].fault: p_cyl:gain: fault 'gain' needs a finite value"),
    ("  - {at: 1.0, fault: {channel: p_cyl, kind: open_wire, value: 1}}",
     "steps[0].fault: p_cyl:open_wire=1: fault 'open_wire' takes no value"),
    ("  - {at: 1.0, clear: {channel: p_nope}}",
     "steps[0].clear.channel: 'p_nope': not a channel of profile forklift (channels: "),
    ("  - {at: 0.0, set: {name: load.payload, value: abc kg}}",
     "steps[0].set.value: 'abc kg' is not a number with an optional unit"),
    ("  - {at: 0.0, set: {name: load.payload, value: 5 bar}}",
     "steps[0].set.value: '5 bar': "),
    ("  - {at: 0.0, set: {name: load.payload, value: -5 kg}}",
     "steps[0].set.value: value -5 kg"),
    ("  - {at: 0.0, set: {name: pump.Vth, value: 1}}",
     "steps[0].set.name: pump.Vth: not tunable (profile forklift's bridge.tunable: "),
    ("  - {at: 0.0, set: {name: ecu.nope, value: 1}}",
     "steps[0].set.name: ecu.nope: not a target of the reference controller (targets: "
     "ecu.target_height, "),
    ("  - {at: 0.0, set: {name: ecu.target_height, value: 3 bar}}",
     "steps[0].set.value: '3 bar': "),
    ("  - {at: 0.5, force: {input: nope, value: 0}}",
     "steps[0].force.input: 'nope': not an input of profile forklift (inputs: "),
    ("  - {at: 0.5, force: {input: speed_ref, value: 3 rpm}}",
     "steps[0].force.value: '3 rpm': give the value in SI, without a unit"),
    ("  - {at: 0.5, release: {input: nope}}",
     "steps[0].release.input: 'nope': not an input of profile forklift (inputs: "),
    ("  - expect: {event: watchdg, after: 1, within: 0.1}",
     "steps[0].expect.event: 'watchdg': not an event of the bench (events: watchdog, "),
    # windows after the end of the run
    ("  - expect: {signal: x_fork, band: [0, 1], from: 4, to: 5}",
     "steps[0].expect.to: 5 s is after the end (duration 3.5 s)"),
    ("  - expect: {signal: x_fork, band: [0, 1], from: 3}",
     None),
    ("  - expect: {signal: x_fork, band: [0, 1], from: 3, to: 2}",
     "steps[0].expect.from: 3 s is after to (2 s)"),
    ("  - expect: {signal: x_fork, reach: 0.5, tol: 0.01, by: 9}",
     "steps[0].expect.by: 9 s is after the end (duration 3.5 s)"),
    ("  - expect: {signal: x_fork, reach: 0.5, tol: 0.01, by: 3, hold_until: 4}",
     "steps[0].expect.hold_until: 4 s is after the end (duration 3.5 s)"),
    ("  - expect: {signal: state, equals: 1, after: 3.45, within: 0.1}",
     "steps[0].expect.within: after + within: 3.55 s is after the end (duration 3.5 s)"),
    ("  - expect: {event: watchdog, after: 4, within: 0.06}",
     "steps[0].expect.within: after + within: 4.06 s is after the end (duration 3.5 s)"),
]


@pytest.mark.parametrize("steps, expected", BAD, ids=[f"{i}" for i in range(len(BAD))])
def test_every_name_value_and_window_is_checked_at_load(tmp_path, steps, expected):
    p = _write(tmp_path, steps)
    if expected is None:                   # the band to the end: a good window
        load_scenario(p)
        return
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: {expected}"), msg


def test_good_names_pass_and_the_ecu_targets_follow_the_ecu(tmp_path):
    """The names a scenario may use pass (each kind of step once), and a target of the
    reference controller is refused when the scenario has no reference controller."""
    steps = "\n".join([
        "  - {at: 0.0, set: {name: load.payload, value: 900 kg}}",
        "  - {at: 0.0, set: {name: ecu.target_height, value: 800 mm}}",
        "  - {at: 1.0, fault: {channel: p_cyl, kind: offset, value: 5 bar}}",
        "  - {at: 1.5, clear: {channel: p_cyl, kind: offset}}",
        "  - {at: 2.0, force: {input: speed_ref, value: 0}}",
        "  - {at: 2.5, release: {input: speed_ref}}",
        "  - {at: 2.6, release: {}}",
        "  - expect: {signal: sensor.p_cyl, above: 0, after: 0.5, within: 1}",
        "  - expect: {signal: u.speed_ref, band: [-1, 1], from: 2.1, to: 2.4}",
        "  - expect: {signal: x_fork, reach: 0.5, tol: 0.3, by: 3.5, hold_until: 3.5}",
        "  - expect: {event: control, after: 0, within: 3.5}",
    ])
    sc = load_scenario(_write(tmp_path, steps))
    assert [a for _t, a, _x in sc.stimuli] == ["set", "set", "fault", "clear", "force",
                                                "release", "release"]
    assert sc.places[2] == f"{tmp_path / 's.hil.yaml'}: steps[2].fault"
    with pytest.raises(ScenarioError, match=r"steps\[1\]\.set\.name: ecu\.target_height: a "
                                            r"target of the reference controller, and the ECU is none"):
        load_scenario(_write(tmp_path, steps, "duration: 3.5\necu: none\n"))
    # the same with the ECU of the options (--hil-ecu none): the scenario does not say
    with pytest.raises(ScenarioError, match="the ECU is none"):
        load_scenario(_write(tmp_path, steps), ecu="none")


def test_a_scenario_is_checked_against_the_profile_it_names(tmp_path):
    """The wheel loader's names are not the forklift's: ``x_fork`` is refused there, the
    profile's own pass; and --hil-profile counts when the scenario names none."""
    steps = "  - expect: {signal: x_fork, band: [0, 1]}"
    with pytest.raises(ScenarioError, match="'x_fork': not a signal of profile wheel_loader"):
        load_scenario(_write(tmp_path, steps, "duration: 1\nprofile: wheel_loader\n"))
    with pytest.raises(ScenarioError, match="'x_fork': not a signal of profile wheel_loader"):
        load_scenario(_write(tmp_path, steps), profile="wheel_loader")
    load_scenario(_write(tmp_path, steps), profile="forklift")


@pytest.mark.parametrize("profile", ["forklift", "forklift_ecu", "forklift_fd", "wheel_loader",
                                     "wheel_loader_j1939"])
def test_the_names_checked_are_the_running_bridges(profile):
    """bench_names gives the names the control path of a bridge of that profile answers to
    (read and history: Control.columns, k and t) and its channels: built here in-process on
    a virtual bus, as hil run builds it."""
    spec = RunSpec.from_profile(profile, bus="virtual", channel=f"n-{uuid.uuid4().hex[:8]}",
                                mode="fast", control_history_s=0.01)
    with open_bench(spec) as run:
        nm = bench_names(profile)
        ecu = run.port.ecu.names()
        assert sorted(nm.signals) == sorted([*run.control.columns(), "k", "t", *ecu])
        assert sorted(nm.channels) == sorted(run.port.channels)


def test_every_event_the_sources_book_is_known_to_the_scenarios():
    """The event names an expectation may use are every kind the bench books: read from
    the sources (``event("KIND"``, ``_emit("KIND"``, ``on_event("KIND"``, the J1939 node's
    ``"j1939_..."``), so a new kind cannot be refused by the scenarios' check."""
    pat = re.compile(r"""(?:\bevent|_emit|on_event)\(\s*["']([a-z0-9_]+)["']|["'](j1939_[a-z_]+)["']""")
    booked = set()
    for p in list((ROOT / "hil" / "runtime").glob("*.py")) + [ROOT / "hil" / "contract" / "j1939.py"]:
        for m in pat.finditer(p.read_text()):
            booked.add(m.group(1) or m.group(2))
    booked.discard("stop")          # the logger's own last record, not an event of the bridge
    assert {"watchdog", "control", "ecu_fault", "j1939_address_lost"} <= booked
    assert booked <= set(EVENTS), sorted(booked - set(EVENTS))


def _forklift_copy(folder: Path, name: str, tunable: str = "[]") -> Path:
    """The shipped forklift profile as a file of the user's (its DBC and sensors beside the
    shipped ones, by absolute path), with its own bridge.tunable."""
    folder.mkdir(parents=True, exist_ok=True)
    text = (PROFILE_DIR / "forklift.yaml").read_text()
    text, n = re.subn(r"(?m)^(\s*)tunable:.*$", rf"\1tunable: {tunable}", text, count=1)
    assert n == 1
    p = folder / name
    p.write_text(text)
    return p


def test_the_profile_is_found_relative_to_the_scenario(tmp_path, monkeypatch):
    """``profile: my_rig.yaml`` beside the scenario is that file whatever the working
    folder; the checks use it (its bridge.tunable is empty, so a set is refused); a shipped
    profile's name still works; a missing profile is one line at load."""
    scen = tmp_path / "tests"
    prof = _forklift_copy(scen / "rigs", "my_rig.yaml")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    steps = "  - {at: 0.0, set: {name: load.payload, value: 900 kg}}"
    p = _write(scen, steps, "duration: 1\nprofile: rigs/my_rig.yaml\n")
    with pytest.raises(ScenarioError, match=r"steps\[0\]\.set\.name: load\.payload: not "
                                            r"tunable \(profile forklift's bridge\.tunable: none\)"):
        load_scenario(p)
    sc = load_scenario(_write(scen, "  - expect: {signal: x_fork, band: [0, 1]}",
                              "duration: 1\nprofile: rigs/my_rig.yaml\n"))
    assert sc.marker["profile"] == str(prof.resolve())
    # a shipped name
    sc = load_scenario(_write(scen, steps, "duration: 1\nprofile: forklift\n"))
    assert sc.marker["profile"] == str((PROFILE_DIR / "forklift.yaml").resolve())
    # missing: one line, the folder it was looked for in
    p = _write(scen, steps, "duration: 1\nprofile: rigs/nope.yaml\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(e.value) == (f"{p}: profile: rigs/nope.yaml: no such profile file (relative to "
                            f"{scen}) nor a shipped profile (crane, forklift, forklift_ecu, "
                            f"forklift_fd, wheel_loader, wheel_loader_j1939)")


def test_a_bad_name_fails_collection_and_hil_test_before_any_bench(pytester):
    """Under pytest a scenario with an unknown signal is a collection error of one line,
    and ``hil test`` says the same line with exit 2; no bench is started (no log, no
    events file is written)."""
    p = pytester.path / "bad.hil.yaml"
    p.write_text("duration: 1.0\nsteps:\n  - {at: 0.5, fault: {channel: p_cyl, kind: melted}}\n"
                 "  - expect: {signal: x_fork, band: [0, 1]}\n")
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--basetemp", str(pytester.path / "bt"))
    r.assert_outcomes(errors=1)
    line = (f"hil: {p}: steps[0].fault.kind: 'melted': unknown fault kind (kinds: stuck, "
            f"offset, gain, noise, open_wire, short, delay)")
    r.stdout.fnmatch_lines([line.replace("[", "[[]")])
    assert not list((pytester.path / "bt").rglob("*.mcap"))
    q = subprocess.run([sys.executable, "-m", "hil.cli", "test", str(p)], capture_output=True,
                       text=True, timeout=120)
    assert q.returncode == 2 and q.stderr == line + "\n"
    # the profile of the options: --hil-profile wheel_loader has no channel p_cyl
    p.write_text("duration: 1.0\nsteps:\n  - {at: 0.5, fault: {channel: p_cyl, kind: open_wire}}\n")
    q = subprocess.run([sys.executable, "-m", "hil.cli", "test", str(p), "--hil-profile",
                        "wheel_loader"], capture_output=True, text=True, timeout=120)
    assert q.returncode == 2 and "steps[0].fault.channel: 'p_cyl': not a channel" in q.stderr
