"""Recorded commands as the ECU's (``hil controller --play``, the scenario step ``play``):
the playback cycle's sample and hold on the bench's cycles, its window, and the scenario
step's checks. The closed loop is the example scenario examples/ecu_tests/recorded_lift.hil.yaml."""

from __future__ import annotations

import numpy as np
import pytest

from hil.ecu.controller import PlaybackCycle
from hil.errors import HilError
from hil.io.session import Session
from hil.testing.scenario import ScenarioError, load_scenario


class Inner:
    """A cycle that says which tick it computed (speed_ref = -t)."""
    name = "inner"
    phase = "idle"
    position = "x_fork"

    def step(self, t, meas):
        return {"speed_ref": -t, "valve_open": 0.0}

    def report(self):
        return {"cycle": self.name}


def _session():
    # samples every 10 ms; the value tells the sample's time: speed_ref = 1000 * t
    t = np.arange(0.0, 1.0 + 1e-9, 0.01) + 5.0          # a recording's clock need not start at 0
    return Session(name="rec", t=t, commands={"speed_ref": 1000 * (t - 5.0),
                                              "valve_open": np.ones_like(t)},
                   measurements={}, source="rec.csv")


def _play(**kw):
    return PlaybackCycle(Inner(), _session(), inputs=("speed_ref", "valve_open"), period=1e-3, **kw)


def test_the_answer_to_a_tick_is_the_recordings_command_of_the_next_cycle():
    c = _play(at=0.5)
    # before at: the cycle's own commands
    assert c.step(0.499, {}) == {"speed_ref": -0.499, "valve_open": 0.0} and c.phase == "idle"
    # the answer to the tick at t is applied from t + 1 ms on: the recording at t + 1 ms - at,
    # held between samples (sample 0 for t + 1 ms - at in [0, 10 ms))
    got = {round(t, 3): c.step(t, {})["speed_ref"] for t in (0.5, 0.508, 0.509, 0.518, 0.519)}
    assert got == {0.5: 0.0, 0.508: 0.0, 0.509: pytest.approx(10.0), 0.518: pytest.approx(10.0),
                   0.519: pytest.approx(20.0)}
    assert c.phase == "play" and not c.done
    # the end: the last sample held, the cycle done
    assert c.step(1.499, {})["speed_ref"] == pytest.approx(1000.0) and c.done
    assert c.step(3.0, {})["speed_ref"] == pytest.approx(1000.0) and c.phase == "done"
    assert c.report()["play"]["ticks"] == 7          # every tick from at on


def test_a_window_of_the_recording_and_what_does_not_fit():
    c = _play(at=0.0, from_s=0.2, to_s=0.3)
    assert c.step(0.0, {})["speed_ref"] == pytest.approx(200.0)        # 0.2 s + 1 ms: sample 0.20
    assert c.step(0.098, {})["speed_ref"] == pytest.approx(290.0)
    assert c.step(0.099, {})["speed_ref"] == pytest.approx(300.0) and c.done
    assert c.step(0.5, {})["speed_ref"] == pytest.approx(300.0)        # held at to, not 1000
    with pytest.raises(HilError, match=r"from 0\.5 s to 2 s is not inside the recording \(0 to 1 s\)"):
        _play(from_s=0.5, to_s=2.0)
    with pytest.raises(HilError, match="no command pump_cmd in the recording"):
        PlaybackCycle(Inner(), _session(), inputs=("speed_ref", "pump_cmd"))
    # the fault stop ends the playback (the controller then sends 0 itself)
    c = _play(at=0.0)
    c.step(0.0, {})
    c.phase = "fault"
    assert c.phase == "fault" and not c.playing


def _scenario(tmp_path, step, extra=""):
    (tmp_path / "rec.csv").write_text("t[s],speed_ref[rpm],valve_open[-]\n0,0,0\n1,0,0\n")
    f = tmp_path / "s.hil.yaml"
    f.write_text(f"duration: 2.0\n{extra}steps:\n  - {step}\n")
    return f


def test_a_play_step_becomes_the_reference_controllers_arguments(tmp_path):
    sc = load_scenario(_scenario(tmp_path, "{at: 0.5, play: {session: rec.csv, from: 0.1, to: 0.9}}"))
    assert sc.stimuli == [] and sc.play["at"] == 0.5
    assert sc.marker["ecu_args"] == ["--play", str((tmp_path / "rec.csv").resolve()),
                                     "--play-at", "0.5", "--play-from", "0.1", "--play-to", "0.9"]


@pytest.mark.parametrize("step, extra, why", [
    ("{at: 0, play: {session: nope.csv}}", "", r"steps\[0\]\.play\.session: nope.csv: no such file"),
    ("{at: 0, play: {session: rec.csv}}", "ecu: none\n", r"steps\[0\]\.play: needs ecu: reference"),
    ("{at: 0, play: {session: rec.csv, from: 0.5, to: 0.5}}", "",
     r"steps\[0\]\.play\.to: 0\.5 s must be after from"),
    ("{at: 0, play: {file: rec.csv}}", "", r"steps\[0\]\.play\.file: unknown key"),
])
def test_a_bad_play_step_is_one_line(tmp_path, step, extra, why):
    with pytest.raises(ScenarioError, match=why):
        load_scenario(_scenario(tmp_path, step, extra))


def test_at_most_one_play_step(tmp_path):
    f = _scenario(tmp_path, "{at: 0, play: {session: rec.csv}}")
    f.write_text(f.read_text() + "  - {at: 1, play: {session: rec.csv}}\n")
    with pytest.raises(ScenarioError, match=r"steps\[1\]\.play: a scenario has at most one play step"):
        load_scenario(f)


def test_a_bench_runs_mcap_log_plays_back_on_the_same_cycles(tmp_path):
    """Bench A plays the example's CSV recording; bench B plays A's own MCAP log (the inputs
    A applied, 1 kHz): B's inputs and fork are A's, cycle for cycle, to the last bit (lockstep
    and a deterministic plant: a playback one cycle off would differ at every step of the
    speed command)."""
    from pathlib import Path
    from hil.testing.bench import BenchSpec, HilBench
    rec = Path(__file__).resolve().parents[1] / "examples" / "ecu_tests" / "recorded_lift.csv"
    runs = {}
    for name, src in (("a", rec), ("b", tmp_path / "a" / "run.mcap")):
        with HilBench(BenchSpec(ecu_args=["--play", str(src)]), tmp_path / name) as b:
            b.run_for(3.5)
            runs[name] = {n: b.history(n) for n in ("u.speed_ref", "u.valve_open", "x_fork")}
    a, b = runs["a"], runs["b"]
    assert np.ptp(a["u.speed_ref"].v) > 300          # the lift ran
    for n in a:
        assert np.array_equal(a[n].t, b[n].t)
        assert np.array_equal(a[n].v, b[n].v), (n, np.flatnonzero(a[n].v != b[n].v)[:5])
