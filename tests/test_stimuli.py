"""Stimuli (hil.runtime.stimuli): ramp, sine, step train and table on a plant input, a
tunable parameter and a restbus signal, cycle by cycle; their bounds; their events; the
scenario step checked at collection. On tests/profiles/forklift_net.yaml in lockstep."""

from __future__ import annotations

import math
import uuid
from pathlib import Path

import can
import pytest

from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.runtime.bridge import Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.control import Control
from hil.runtime.restbus import Restbus
from hil.runtime.spec import RunSpec
from hil.testing.scenario import ScenarioError, load_scenario

NET = Path(__file__).resolve().parent / "profiles" / "forklift_net.yaml"


@pytest.fixture
def bench():
    prof = load_profile(str(NET))
    ch = profile_channels(prof)
    c = contract_for(prof, channels=ch, warn=None)
    chan = f"st-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}))
    bus.open()
    br = Bridge(c, prof.make_plant(), RunSpec.from_profile(prof, mode="fast", realtime_setup=False),
                bus, channels=ch)
    ctl = Control(br.port, history_s=0)
    br.restbus = Restbus(br, c.restbus)
    rx = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    yield br, ctl, rx
    rx.shutdown()
    bus.close()


def _steps(br, ctl, n, what):
    out = []
    for _ in range(n):
        br.step_cycle(ctl)
        out.append(what())
    return out


def test_a_ramp_on_an_input_then_the_input_is_released(bench):
    br, ctl, _rx = bench
    i = list(br.model.inputs).index("speed_ref")
    br.step_cycle(ctl)
    r = ctl.submit({"op": "stimulus", "target": "u.speed_ref", "kind": "ramp", "from": 0,
                    "to": "100", "seconds": "100 ms"})
    u = _steps(br, ctl, 120, lambda: float(br.u[i]))
    assert r.ack["ok"] and r.ack["k"] == 1
    assert u[0] == 0.0 and u[50] == pytest.approx(50.0) and u[99] == pytest.approx(99.0)
    assert u[100] == 0.0 and br.forced == {}       # ended: the safe state's 0 again
    evs = [(e["kind"], e["k"]) for e in br.events if e["kind"].startswith("stimulus")]
    assert evs == [("stimulus", 1), ("stimulus_end", 101)]


def test_a_sine_on_a_tunable_parameter(bench):
    br, ctl, _rx = bench
    j = br.model.params.index("load.payload")
    ctl.submit({"op": "stimulus", "target": "param.load.payload", "kind": "sine",
                "offset": 500, "amplitude": 200, "period": 0.2, "seconds": 1})
    p = _steps(br, ctl, 300, lambda: float(br.plant.p[j]))
    for k in (0, 25, 50, 133, 299):
        want = 500 + 200 * math.sin(2 * math.pi * k * 1e-3 / 0.2) if k < 1000 else None
        assert p[k] == pytest.approx(want, abs=1e-9), k


def test_a_step_train_on_a_restbus_signal_keeps_its_counter_and_crc(bench):
    br, ctl, rx = bench
    rf = {r.name: r for r in br.contract.restbus}["DSP_STATUS"]
    r = ctl.submit({"op": "stimulus", "target": "restbus.DSP_STATUS.DspBright", "kind": "steps",
                    "values": [10, 50, 90], "every": 0.05, "seconds": 0.3})
    got = []
    for _ in range(400):
        k = br.pacer.k
        br.step_cycle(ctl)
        got += [(k, m) for m in iter(lambda: rx.recv(0), None) if m.arbitration_id == 0x510]
    assert r.ack["ok"], r.ack
    bright = {k: rf.message.decode(m.data)["DspBright"] for k, m in got}
    assert [bright[k] for k in (0, 40, 50, 100, 140, 150, 250, 290, 350)] == \
        [10, 10, 50, 90, 90, 10, 90, 90, 90]      # repeated for 0.3 s, then the last value stays
    assert all(rf.scheme.crc_ok(m.data) for _k, m in got)
    ctr = [rf.scheme.counter(m.data) for _k, m in got]
    assert all((b - a) % 16 == 1 for a, b in zip(ctr, ctr[1:]))


def test_a_table_from_a_csv(bench, tmp_path):
    from hil.io.stimulus_table import read_table
    br, ctl, _rx = bench
    p = tmp_path / "valve.csv"
    p.write_text("t,valve\n0,0\n0.01,1\n0.05,1\n0.06,0\n")
    t, v = read_table(str(p), "x")
    ctl.submit({"op": "stimulus", "target": "u.valve_open", "kind": "table", "t": t, "v": v})
    i = list(br.model.inputs).index("valve_open")
    u = _steps(br, ctl, 80, lambda: float(br.u[i]))
    assert u[5] == pytest.approx(0.5) and u[30] == 1.0 and u[55] == pytest.approx(0.5)
    assert u[61] == 0.0 and br.forced == {}


@pytest.mark.parametrize("msg, error", [
    ({"target": "u.speed_ref", "kind": "ramp", "from": 0, "to": 1000, "seconds": 1},
     "stimulus: u.speed_ref: 1000 rad/s out of bounds (>= -471.239, <= 471.239 rad/s)"),
    ({"target": "u.nope", "kind": "ramp", "from": 0, "to": 1, "seconds": 1},
     "stimulus: u.nope: unknown input 'nope'"),
    ({"target": "param.load.payload", "kind": "sine", "amplitude": 20000, "period": 1, "seconds": 1},
     "stimulus: param.load.payload: -20000 kg out of bounds"),
    ({"target": "param.pump.D", "kind": "ramp", "from": 0, "to": 1, "seconds": 1}, "not tunable"),
    ({"target": "restbus.DSP_STATUS.DspBright", "kind": "ramp", "from": 0, "to": 120, "seconds": 1},
     "120 % out of bounds (>= 0, <= 100 %)"),
    ({"target": "restbus.DSP_STATUS.Nope", "kind": "ramp", "from": 0, "to": 1, "seconds": 1},
     "DSP_STATUS.Nope"),
    ({"target": "u.speed_ref", "kind": "zigzag"}, "kind 'zigzag': unknown (kinds: ramp, sine, steps, table)"),
    ({"target": "u.speed_ref", "kind": "ramp", "from": 0, "to": 1}, "ramp: missing 'seconds'"),
    ({"target": "u.speed_ref", "kind": "ramp", "from": 0, "to": 1, "seconds": 5000},
     "5000 s out of bounds (> 0, <= 3600 s; the stated maximum)"),
    ({"target": "u.speed_ref", "kind": "table", "t": [0, 0], "v": [1, 2]}, "t: starts at 0 and rises"),
])
def test_bad_stimuli_are_refused_in_one_line(bench, msg, error):
    br, ctl, _rx = bench
    r = ctl.submit({"op": "stimulus", **msg})
    br.step_cycle(ctl)
    assert not r.ack["ok"] and error in r.ack["error"], r.ack
    assert not br.stimuli.active and br.forced == {}


def test_a_bad_table_file_is_one_line(tmp_path):
    from hil.errors import HilError
    from hil.io.stimulus_table import read_table
    p = tmp_path / "t.csv"
    p.write_text("t,v\n0,1\n0.1,x\n")
    with pytest.raises(HilError, match=r"t\.csv: line 3: not two numbers: '0\.1,x'"):
        read_table(str(p), "x")


def test_stimulus_steps_are_checked_when_the_scenario_is_collected(tmp_path):
    (tmp_path / "tab.csv").write_text("0,0\n0.5,100\n")

    def load(step):
        p = tmp_path / "s.hil.yaml"
        p.write_text(f"duration: 2.0\nprofile: {NET}\nsteps:\n  - {step}\n")
        return load_scenario(p)
    sc = load("{at: 0.5, stimulus: {target: u.speed_ref, kind: table, file: tab.csv}}")
    assert sc.stimuli[0][2] == {"target": "u.speed_ref", "kind": "table", "t": [0.0, 0.5],
                                "v": [0.0, 100.0]}
    with pytest.raises(ScenarioError, match=r"steps\[0\]\.stimulus: .*1000 rad/s out of the input's"):
        load("{at: 0.5, stimulus: {target: u.speed_ref, kind: ramp, from: 0, to: 1000, seconds: 1}}")
    with pytest.raises(ScenarioError, match=r"steps\[0\]\.stimulus\.target: restbus\.DSP_STATUS\.X: "
                                            r"not a restbus signal \(signals: restbus\.DSP_STATUS\.DspBright"):
        load("{at: 0.5, stimulus: {target: restbus.DSP_STATUS.X, kind: ramp, from: 0, to: 1, seconds: 1}}")
    with pytest.raises(ScenarioError, match=r"steps\[0\]\.stimulus\.file: .*gone\.csv"):
        load("{at: 0.5, stimulus: {target: u.speed_ref, kind: table, file: gone.csv}}")
