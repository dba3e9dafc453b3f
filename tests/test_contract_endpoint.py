"""A frame's identity (id, id type, FD-ness) and length at both ends of the bus: the bridge
obeys a command only when all three match the contract, the reference controller uses a
sensor frame only when it has the contract's DLC; the rest is counted, not used. The
bridge steps the real compiled tiny rig (tests/bridge_tiny.py) over python-can's virtual
bus; the controller runs its real receive loop on the same kind of bus."""

from __future__ import annotations

import dataclasses

import uuid

import can
import pytest

from hil.contract import e2e
from hil.contract.endpoint import Endpoint
from hil.ecu.controller import Controller
from hil.runtime.bridge import STATE_ACTIVE, Bridge
from hil.runtime.spec import RunSpec
from hil.runtime.bus import BusConfig, ManagedBus

import bridge_tiny


@pytest.fixture
def rig():
    chan = f"t-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="fast", realtime_setup=False), bus)
    ecu = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    yield br, ecu, c
    ecu.shutdown()
    bus.close()


def _cmd(f, sender, speed_ref):
    d = bytearray(f.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 1,
                                    "speed_ref": speed_ref}, scaling=True, padding=False,
                                   strict=False))
    return sender.protect(d)


def test_a_command_obeys_only_with_its_id_type_and_fd_ness(rig):
    br, ecu, c = rig
    f = c.frame("T_Cmd")
    assert f.identity == (0x100, False, False)
    snd = e2e.Sender(f.frame_id)
    for _ in range(3):
        ecu.send(can.Message(arbitration_id=0x100, data=_cmd(f, snd, 10.0), is_extended_id=False))
        br.step_cycle()
    assert br.state == STATE_ACTIVE and br.u[0] == pytest.approx(10.0)
    # a 29-bit frame with id 0x100 and a CRC that is valid for that id: not FL_Cmd
    ecu.send(can.Message(arbitration_id=0x100, data=_cmd(f, snd, 300.0), is_extended_id=True))
    br.step_cycle()
    assert br.stats.rejected == {"id_type": 1}
    assert br.u[0] == pytest.approx(10.0)
    # a CAN FD frame with id 0x100, standard id, valid CRC: not FL_Cmd either
    ecu.send(can.Message(arbitration_id=0x100, data=_cmd(f, snd, 300.0), is_extended_id=False,
                         is_fd=True))
    br.step_cycle()
    assert br.stats.rejected == {"id_type": 1, "fd": 1}
    assert br.u[0] == pytest.approx(10.0)
    s = br.summary()["frames"]
    assert s["rejected_total"] == 2 and s["commands_valid"] == 2
    # the real one still gets through (its counter skipped the two rejected frames: one
    # jump, then in sequence again)
    for _ in range(2):
        ecu.send(can.Message(arbitration_id=0x100, data=_cmd(f, snd, 20.0), is_extended_id=False))
        br.step_cycle()
    assert br.u[0] == pytest.approx(20.0)


class _Idle:
    """A cycle that always commands zero (the controller's receive path is under test)."""
    name = "idle"
    position = "x_fork"
    done = False

    def step(self, t, meas):
        return {}

    def report(self):
        return {}


def _sens(f, tick, x):
    return f.message.encode({"speed": 0.0, "x_fork": x, "bench_state": 0, "tick": tick},
                            scaling=True, padding=False, strict=False)


def test_controller_rejects_a_short_sensor_frame_and_counts_it():
    chan = f"t-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    bench = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    try:
        f = c.frame("T_Sens")
        bench.send(can.Message(arbitration_id=f.frame_id, data=_sens(f, 1, 1.0), is_extended_id=False))
        # DLC 2 where the contract says 8: the first two bytes would decode as a speed and
        # the rest as zeros (x_fork 0, tick 0)
        bench.send(can.Message(arbitration_id=f.frame_id, data=bytes(_sens(f, 2, 2.0))[:2],
                               is_extended_id=False))
        # a 29-bit frame with the sensor's id
        bench.send(can.Message(arbitration_id=f.frame_id, data=_sens(f, 2, 3.0), is_extended_id=True))
        bench.send(can.Message(arbitration_id=f.frame_id, data=_sens(f, 2, 2.5), is_extended_id=False))
        ctl = Controller(c, None, _Idle(), bus, 1e-3)
        s = ctl.run(wait_first_s=0.3, record_every=1)
        assert s["rejected"] == {"dlc": 1, "id_type": 1}
        assert s["sensor_frames"] == 2 and s["tick_gaps"] == 0
        assert [r[0] for r in s["record"]["rows"]] == [1, 2]       # ticks 1 and 2 only
        assert ctl.meas["x_fork"] == pytest.approx(2.5, abs=1e-4)
        assert s["commands_sent"] == 2
        # the commands it sent are valid for the bridge's endpoint (encode, clamp, E2E)
        rx = Endpoint(c.frame("T_Cmd"), ["speed_ref", "valve_open"])
        got = []
        while (m := bench.recv(0)) is not None:
            got.append(rx.receive(m.data, m.is_extended_id, m.is_fd))
        assert got == ["resync", None] and rx.values == {"speed_ref": 0.0, "valve_open": 0.0}
    finally:
        bench.shutdown()
        bus.close()


def test_endpoint_send_clamps_and_protects():
    c = bridge_tiny.contract()
    f = c.frame("T_Cmd")
    tx, rx = Endpoint(f), Endpoint(f, ["speed_ref", "valve_open"])
    seen = []
    for v in (1000.0, 1000.0, -5.0):
        p = tx.send({"speed_ref": v, "valve_open": 1})
        assert len(p) == 4 and e2e.crc_ok(f.frame_id, p)
        seen.append((rx.receive(p), dict(rx.values)))
    assert seen[0][0] == "resync"
    assert seen[1] == (None, {"speed_ref": 471.0, "valve_open": 1.0})     # clamped at send
    assert seen[2] == (None, {"speed_ref": -5.0, "valve_open": 1.0})
    assert rx.clamped == {}                                               # nothing beyond range arrived
