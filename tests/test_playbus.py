"""A recorded bus played beside a running bench (hil.runtime.playbus, ``hil run
--play-bus``, the scenario step ``play_bus``): the other nodes' frames at their recorded
timing; the frames the contract owns (commands, sensor frames, the ECU's, restbus) never
taken from it; a trace that does not read is one line."""

from __future__ import annotations

import uuid
from pathlib import Path

import can
import pytest

from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.errors import HilError
from hil.runtime.bridge import Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.playbus import PlayBus
from hil.runtime.spec import RunSpec
from hil.testing.scenario import ScenarioError, load_scenario

NET = Path(__file__).resolve().parent / "profiles" / "forklift_net.yaml"


def write_trace(path: Path, frames) -> Path:
    """A trace by python-can's own writer for the suffix (.asc, .log, .blf)."""
    with can.Logger(str(path)) as w:
        for t, fid, data in frames:
            w.on_message_received(can.Message(timestamp=100.0 + t, arbitration_id=fid,
                                              data=bytes(data), is_extended_id=fid > 0x7FF))
    return path


@pytest.fixture
def bench():
    prof = load_profile(str(NET))
    ch = profile_channels(prof)
    c = contract_for(prof, channels=ch, warn=None)
    chan = f"pb-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}))
    bus.open()
    br = Bridge(c, prof.make_plant(), RunSpec.from_profile(prof, mode="fast", realtime_setup=False),
                bus, channels=ch)
    rx = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    yield br, rx
    rx.shutdown()
    bus.close()


RECORDED = [
    (0.000, 0x18FEF100, [1, 2, 3, 4, 5, 6, 7, 8]),     # another machine's frame (29-bit)
    (0.000, 0x0C1, [0] * 8),                            # LIFT_CMD: the ECU's command
    (0.0042, 0x3A0, [9] * 8),                           # HIL_LIFT: the bench's sensor frame
    (0.0050, 0x777, [7, 7]),
    (0.0050, 0x510, [1, 2, 3, 4]),                      # DSP_STATUS: the restbus sends it
    (0.0123, 0x18FEF100, [8, 7, 6, 5, 4, 3, 2, 1]),
]


@pytest.mark.parametrize("suffix", [".asc", ".log", ".blf"])
def test_the_trace_plays_at_its_timing_without_the_contracts_frames(bench, tmp_path, suffix):
    br, rx = bench
    trace = write_trace(tmp_path / f"rec{suffix}", RECORDED)
    br.playbus = PlayBus(br, trace, at_k=100)
    got = []
    for _ in range(130):
        k = br.pacer.k
        br.step_cycle()
        got += [(k, m.arbitration_id, bytes(m.data)) for m in iter(lambda: rx.recv(0), None)
                if m.arbitration_id not in (0x3A0, 0x3A1)]
    assert [(k, i) for k, i, _d in got] == [(100, 0x18FEF100), (105, 0x777), (113, 0x18FEF100)]
    assert got[0][2] == bytes([1, 2, 3, 4, 5, 6, 7, 8])
    rep = br.summary()["play_bus"]
    assert rep["skipped_by_id"] == {"0xC1": 1, "0x3A0": 1, "0x510": 1}
    assert rep["sent"] == 3 and rep["done"]
    kinds = [(e["kind"], e["k"]) for e in br.events if e["kind"].startswith("play_bus")]
    assert kinds == [("play_bus", 100), ("play_bus_end", 113)]


def test_a_command_in_the_trace_never_reaches_the_plant(bench, tmp_path):
    """A recorded LIFT_CMD (valid CRC and counter, pump full speed) is dropped: the
    bench stays in its safe state, its command input untouched."""
    br, rx = bench
    from hil.contract.endpoint import Endpoint
    ep = Endpoint(br.contract.frame("LIFT_CMD"))
    rec = [(i * 0.01, 0x0C1, ep.send({"PumpSpdReq": 300.0, "LiftValve": 1})) for i in range(20)]
    br.playbus = PlayBus(br, write_trace(tmp_path / "cmd.asc", rec))
    for _ in range(250):
        br.step_cycle()
    assert br.playbus.report()["skipped_by_id"] == {"0xC1": 20} and br.playbus.sent == 0
    assert br.commands_report()[0]["received"] == 0 and br.state == 1


@pytest.mark.parametrize("name, text, expected", [
    ("nope.asc", None, "nope.asc: -: no such file"),
    ("x.txt", "hello", "x.txt: -: not a CAN trace"),
    ("bad.log", "(1.0) can0 12Z#zz\n(1.1) can0 123#00\n", "bad.log: line 1: not a .log trace line"),
])
def test_a_trace_that_does_not_read_is_one_line(bench, tmp_path, name, text, expected):
    br, _rx = bench
    p = tmp_path / name
    if text is not None:
        p.write_text(text)
    with pytest.raises(HilError) as e:
        PlayBus(br, p)
    assert expected in str(e.value) and "\n" not in str(e.value)


def test_the_scenario_step_becomes_the_runs_option(tmp_path):
    trace = write_trace(tmp_path / "other.asc", RECORDED)
    p = tmp_path / "s.hil.yaml"
    p.write_text(f"duration: 1.0\nprofile: {NET}\nsteps:\n  - {{at: 0.25, play_bus: {{file: other.asc}}}}\n")
    sc = load_scenario(p)
    assert sc.marker["run_args"] == ["--play-bus", str(trace), "--play-bus-at", "0.25"]
    p.write_text(f"duration: 1.0\nprofile: {NET}\nsteps:\n  - {{at: 0.25, play_bus: {{file: gone.asc}}}}\n")
    with pytest.raises(ScenarioError, match=r"steps\[0\]\.play_bus\.file: gone\.asc: no such file"):
        load_scenario(p)
