"""Safety toward a real ECU, cycle by cycle: E2E rejection, clamping, unknown ids, error
frames, the watchdog's timing and its recovery. The bridge steps a real compiled rig
(tests/bridge_tiny.py) and talks over a real python-can virtual bus to a peer bus object
playing the ECU; the virtual bus delivers synchronously, so each cycle sees exactly the
frames sent before it."""

from __future__ import annotations

import dataclasses

import uuid

import can
import pytest

from hil.contract import e2e
from hil.runtime.bridge import STATE_ACTIVE, STATE_SAFE, Bridge
from hil.runtime.spec import RunSpec
from hil.runtime.bus import BusConfig, ManagedBus

import bridge_tiny

WD = 20


class Ecu:
    """The ECU side: encodes T_Cmd with its own counter and CRC."""

    def __init__(self, contract, channel):
        self.f = contract.frame("T_Cmd")
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.sender = e2e.Sender(self.f.frame_id)

    def payload(self, speed_ref=0.0, valve=0.0, raw_speed=None):
        data = bytearray(self.f.message.encode(
            {"CRC": 0, "AliveCounter": 0, "valve_open": valve, "speed_ref": speed_ref},
            scaling=True, padding=False, strict=False))
        if raw_speed is not None:
            data[2:4] = int(raw_speed).to_bytes(2, "little", signed=True)
        return data

    def send(self, data, protect=True, frame_id=None):
        if protect:
            self.sender.protect(data)
        self.bus.send(can.Message(arbitration_id=frame_id or self.f.frame_id, data=data,
                                  is_extended_id=False))

    def cmd(self, speed_ref=0.0, valve=0.0, **kw):
        self.send(self.payload(speed_ref, valve, **kw))


@pytest.fixture
def rig():
    chan = f"t-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="fast", realtime_setup=False), bus)
    ecu = Ecu(c, chan)
    yield br, ecu
    ecu.bus.shutdown()
    bus.close()


def connect(br, ecu, n=3, **kw):
    for _ in range(n):
        ecu.cmd(**kw)
        br.step_cycle()
    assert br.state == STATE_ACTIVE


def test_starts_safe_and_connects_after_resync_plus_resume_frames(rig):
    br, ecu = rig
    br.step_cycle()
    assert br.state == STATE_SAFE
    ecu.cmd(100.0, 1)          # resync: not applied
    br.step_cycle()
    ecu.cmd(100.0, 1)          # 1st valid
    br.step_cycle()
    assert br.state == STATE_SAFE and list(br.u) == [0.0, 0.0]
    ecu.cmd(100.0, 1)          # 2nd valid: resume_frames = 2
    br.step_cycle()
    assert br.state == STATE_ACTIVE
    assert list(br.u) == pytest.approx([100.0, 1.0])
    assert [e["kind"] for e in br.events] == ["ecu_connected"]
    assert sum(br.stats.rejected.values()) == 0


def test_crc_and_counter_rejection(rig):
    br, ecu = rig
    connect(br, ecu, speed_ref=10.0, valve=1)
    # wrong CRC: a bit flipped after protection (the sender does not count it as sent,
    # so the next good frame is in sequence)
    d = ecu.payload(50.0, 1)
    ecu.sender.protect(d)
    ecu.sender.counter = (ecu.sender.counter - 1) % 16
    d[3] ^= 0x01
    ecu.send(d, protect=False)
    br.step_cycle()
    assert br.stats.rejected == {"crc": 1}
    assert br.u[0] == pytest.approx(10.0)          # the bad frame did not reach the plant
    # stale counter: the same (good) frame twice
    d = ecu.payload(20.0, 1)
    ecu.sender.protect(d)
    ecu.send(bytearray(d), protect=False)
    ecu.send(bytearray(d), protect=False)
    br.step_cycle()
    assert br.stats.rejected.get("counter_stale") == 1
    assert br.u[0] == pytest.approx(20.0)          # the first copy was valid
    # jumping counter: skip three
    ecu.sender.counter = (ecu.sender.counter + 3) % 16
    ecu.cmd(30.0, 1)
    br.step_cycle()
    assert br.stats.rejected.get("counter_jump") == 1
    assert br.u[0] == pytest.approx(20.0)
    ecu.cmd(31.0, 1)                               # resynchronised on the jump
    br.step_cycle()
    assert br.u[0] == pytest.approx(31.0)
    # wrong DLC
    ecu.bus.send(can.Message(arbitration_id=0x100, data=b"\x00\x01\x02", is_extended_id=False))
    br.step_cycle()
    assert br.stats.rejected.get("dlc") == 1
    s = br.summary()["frames"]
    assert s["rejected_total"] == 4


def test_out_of_range_command_is_clamped_and_counted(rig):
    br, ecu = rig
    connect(br, ecu)
    # raw 30000 * 0.02 = 600 rad/s: above the DBC maximum 471
    ecu.cmd(valve=1, raw_speed=30000)
    br.step_cycle()
    assert br.u[0] == pytest.approx(471.0)
    assert br.clamped == {"speed_ref": 1}
    ecu.cmd(valve=1, raw_speed=-32768)             # -655.36 -> -471
    br.step_cycle()
    assert br.u[0] == pytest.approx(-471.0)
    assert br.clamped == {"speed_ref": 2}
    ecu.cmd(400.0, 1)                              # inside: untouched
    br.step_cycle()
    assert br.u[0] == pytest.approx(400.0) and br.clamped == {"speed_ref": 2}
    assert sum(br.stats.rejected.values()) == 0


def test_unknown_ids_echo_and_error_frames_are_counted_not_applied(rig):
    br, ecu = rig
    tap = can.Bus(interface="virtual", channel=br.bus.cfg.channel)   # sees what the bridge sends
    connect(br, ecu, speed_ref=5.0, valve=1)
    own = [m for m in iter(lambda: tap.recv(0), None) if m.arbitration_id == 0x200][-1]
    tap.shutdown()
    for fid in (0x123, 0x7FF, 0x101):
        ecu.bus.send(can.Message(arbitration_id=fid, data=bytes(8), is_extended_id=False))
    # the bridge's own last sensor frame, as a loopback bus echoes it
    ecu.bus.send(can.Message(arbitration_id=0x200, data=own.data, is_extended_id=False))
    # a sensor id with a payload the bridge never sent: another bench's
    ecu.bus.send(can.Message(arbitration_id=0x200, data=bytes(8), is_extended_id=False))
    ecu.bus.send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))
    ecu.cmd(6.0, 1)
    br.step_cycle()
    assert br.unknown_ids == 3
    assert br.echo_frames == 1
    assert br.foreign_frames == 1 and br.second_bench is None    # one frame is not a bench
    assert br.error_frames == 1
    assert br.u[0] == pytest.approx(6.0)
    assert sum(br.stats.rejected.values()) == 0


def test_watchdog_timing_safe_state_and_recovery(rig):
    br, ecu = rig
    connect(br, ecu, speed_ref=200.0, valve=1)
    for _ in range(50):
        ecu.cmd(200.0, 1)
        br.step_cycle()
    x_before = float(br.plant.y[1])
    assert x_before > 0
    k_last = br.pacer.k - 1                        # the last cycle with a valid command
    for i in range(1, WD):
        br.step_cycle()                            # WD - 1 cycles without a command
        assert br.state == STATE_ACTIVE, i
        assert br.u[0] == pytest.approx(200.0)     # the last valid command holds meanwhile
    br.step_cycle()                                # the WD-th: safe state
    assert br.state == STATE_SAFE
    assert list(br.u) == [0.0, 0.0]                # model.safe_inputs
    ev = br.events[-1]
    assert ev["kind"] == "watchdog" and ev["k"] == k_last + WD
    assert ev["cycles_without_command"] == WD
    # the plant keeps its state: the valve is closed, the position holds exactly
    x_wd = float(br.plant.y[1])
    for _ in range(30):
        br.step_cycle()
    x_safe = float(br.plant.y[1])
    assert x_safe == x_wd and x_safe >= x_before
    assert abs(float(br.plant.y[0])) < 200.0 * 0.6    # the speed decays toward 0
    # the ECU comes back with a fresh counter: resync, then resume_frames valid frames
    ecu.sender.counter = 9
    for _ in range(3):
        ecu.cmd(150.0, 1)
        br.step_cycle()
    assert br.state == STATE_ACTIVE
    assert br.events[-1]["kind"] == "resume"
    assert br.u[0] == pytest.approx(150.0)
    for _ in range(100):
        ecu.cmd(150.0, 1)
        br.step_cycle()
    assert float(br.plant.y[1]) > x_safe            # moving again
    assert sum(br.stats.rejected.values()) == 0


def test_sensor_frames_due_by_cycle_time(rig):
    br, ecu = rig
    rx = can.Bus(interface="virtual", channel=br.bus.cfg.channel)
    for _ in range(30):
        br.step_cycle()
    got = {}
    while (m := rx.recv(0)) is not None:
        got[m.arbitration_id] = got.get(m.arbitration_id, 0) + 1
    rx.shutdown()
    assert got == {0x200: 30, 0x201: 3}            # 1 ms frame every cycle, 10 ms every 10th
    assert br.stats.frames_out == 33
