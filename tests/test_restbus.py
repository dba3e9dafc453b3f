"""The restbus (hil.runtime.restbus): the frames of the DBC's other nodes (a display, an
engine controller: tests/profiles/forklift_net.dbc) sent by the bench at their cycle times
with their own alive counters and CRCs (ours, AUTOSAR profile 2) and the DBC's initial
values; a node switched off and on while the bench runs; the contract's checks of the
``direction: restbus`` entries; an hour of cycles checked frame by frame."""

from __future__ import annotations

import time
import uuid
from pathlib import Path

import can
import pytest

from hil.profiles import load_profile
from hil.contract import e2e
from hil.contract.dbc import contract_for, profile_channels
from hil.errors import HilError
from hil.runtime.bridge import Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.control import Control
from hil.runtime.restbus import Restbus
from hil.runtime.spec import RunSpec

HERE = Path(__file__).resolve().parent
NET = HERE / "profiles" / "forklift_net.yaml"
DSP, ENG, TEMP = 0x510, 0x520, 0x521


def contract():
    prof = load_profile(str(NET))
    return prof, contract_for(prof, channels=profile_channels(prof), warn=None)


class Checker:
    """What a receiving node checks of each restbus frame: its E2E (CRC and an alive
    counter that steps by exactly one) and its values, as the DBC decodes them."""

    def __init__(self, c):
        self.rf = {r.frame_id: r for r in c.restbus}
        self.last = {}
        self.frames = {fid: 0 for fid in self.rf}
        self.bad = []
        self.values = {}

    def take(self, k, msg, decode=True):
        rf = self.rf[msg.arbitration_id]
        self.frames[rf.frame_id] += 1
        sch = rf.scheme
        if sch.name != "none":
            if not sch.crc_ok(msg.data):
                self.bad.append((k, rf.name, "crc"))
            ctr = sch.counter(msg.data)
            last = self.last.get(rf.frame_id)
            if last is not None and (ctr - last) % sch.mod != 1:
                self.bad.append((k, rf.name, f"counter {last} -> {ctr}"))
            self.last[rf.frame_id] = ctr
        if decode:
            self.values[rf.name] = rf.message.decode(msg.data)


@pytest.fixture
def bench():
    prof, c = contract()
    chan = f"rb-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}))
    bus.open()
    ch = profile_channels(prof)
    br = Bridge(c, prof.make_plant(), RunSpec.from_profile(prof, mode="fast", realtime_setup=False),
                bus, channels=ch)
    ctl = Control(br.port, history_s=0)
    br.restbus = Restbus(br, c.restbus)
    rx = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    yield br, ctl, rx, Checker(c)
    rx.shutdown()
    bus.close()


def _run(br, ctl, rx, chk, n):
    sent = []
    for _ in range(n):
        k = br.pacer.k
        br.step_cycle(ctl)
        for m in iter(lambda: rx.recv(0), None):
            if m.arbitration_id in chk.rf:
                chk.take(k, m)
                sent.append((k, m.arbitration_id))
    return sent


def test_the_other_nodes_frames_go_at_their_cycle_times_with_counters_crcs_and_values(bench):
    br, ctl, rx, chk = bench
    sent = _run(br, ctl, rx, chk, 2000)
    assert [k for k, i in sent if i == DSP][:3] == [0, 10, 20]
    assert chk.frames == {DSP: 200, ENG: 40, TEMP: 20}
    assert chk.bad == []
    assert chk.values["DSP_STATUS"]["DspBright"] == 80 and chk.values["DSP_STATUS"]["DspMode"] == 2
    assert chk.values["ENG_DATA"]["EngSpeed"] == 800.0
    assert chk.values["ENG_TEMP"]["CoolantTemp"] == 90
    # the counters wrap: 200 DSP frames through a 4-bit counter
    assert chk.last[DSP] == (200 - 1) % 16
    rep = br.summary()["restbus"]
    assert rep["frames"]["ENG_DATA"]["e2e"] == "profile2" and rep["frames"]["DSP_STATUS"]["sent"] == 200


def test_a_receiver_with_another_data_id_refuses_every_frame(bench):
    """The CRCs are the contract's: profile 2 over data id 0x42; a receiver that assumes
    another data id refuses them (so the check above can fail)."""
    br, ctl, rx, chk = bench
    chk.rf[ENG].scheme = e2e.scheme("profile2", ENG, (0x43,) * 16)
    _run(br, ctl, rx, chk, 100)
    assert [b for b in chk.bad if b[1] == "ENG_DATA" and b[2] == "crc"] != []


def test_a_node_switched_off_and_on_mid_run(bench):
    br, ctl, rx, chk = bench
    _run(br, ctl, rx, chk, 500)
    off = ctl.submit({"op": "restbus", "node": "ENG", "on": False})
    sent = _run(br, ctl, rx, chk, 500)
    assert off.ack["ok"] and off.ack["was_on"] is True
    assert {i for _k, i in sent} == {DSP}
    on = ctl.submit({"op": "restbus", "node": "ENG", "on": True})
    chk.last.pop(ENG)                 # a node powering up: the receiver syncs again
    sent = _run(br, ctl, rx, chk, 500)
    assert on.ack["ok"] and [k for k, i in sent if i == ENG][:2] == [1000, 1050]
    assert chk.last[ENG] == 9 and chk.bad == []     # restarted at 0: 10 frames
    evs = [(e["k"], e["node"], e["on"]) for e in br.events if e["kind"] == "restbus_node"]
    assert evs == [(500, "ENG", False), (1000, "ENG", True)]
    bad = ctl.submit({"op": "restbus", "node": "TV", "on": False})
    _run(br, ctl, rx, chk, 1)
    assert bad.ack["error"] == "restbus: node 'TV': not a restbus node (nodes: DSP, ENG)"


def test_an_hour_of_restbus_cycles_keeps_every_counter_and_crc_right():
    """3.6 million bench cycles (an hour at 1 kHz) of the restbus alone, in lockstep on a
    bus that checks each of its 468,000 frames as it is sent: every CRC right, every
    counter one up: the issue's soak, frame by frame. Longer than the other tests here
    (seconds to tens of seconds with the machine's load): an hour of cycles is 3.6 million
    calls of the restbus and every frame's CRC computed twice."""
    prof, c = contract()
    chk = Checker(c)

    class Bus:
        n = 0
        k = 0

        def send(self, msg):
            chk.take(self.k, msg, decode=False)
            return True

    class Stub:
        period_s = 1e-3
        contract = c
        bus = Bus()

        def event(self, *a, **kw):
            pass

    st = Stub()
    rb = Restbus(st, c.restbus)
    t0 = time.monotonic()
    for k in range(3_600_000):
        st.bus.k = k
        rb.send(k)
    assert chk.frames == {DSP: 360_000, ENG: 72_000, TEMP: 36_000}
    assert chk.bad == []
    assert time.monotonic() - t0 < 120


def _net_profile(tmp_path, frames_yaml: str, bench_node: str = "HIL"):
    dbc = tmp_path / "forklift_net.dbc"
    dbc.write_text((HERE / "profiles" / "forklift_net.dbc").read_text())
    text = (HERE / "profiles" / "forklift_net.yaml").read_text()
    head, _sep, _rest = text.partition("    DSP_STATUS:")
    head = head.replace("bench_node: HIL", f"bench_node: {bench_node}")
    p = tmp_path / "p.yaml"
    p.write_text(head + frames_yaml)
    return p


@pytest.mark.parametrize("frames, expected", [
    ("    LIFT_CMD2:\n      direction: restbus\n", "contract.frames.LIFT_CMD2: no such frame"),
    ("    DSP_STATUS:\n      direction: restbus\n      e2e: ours\n      signals:\n"
     "        Dsp_Crc: {role: crc}\n",
     "contract.frames.DSP_STATUS.signals: e2e ours needs the counter signal mapped"),
    ("    DSP_STATUS:\n      direction: restbus\n      e2e: ours\n      signals:\n"
     "        DspBright: {role: crc}\n        Dsp_Ctr: {role: counter}\n",
     "contract.frames.DSP_STATUS.signals.DspBright: the ours crc is bits 0..7"),
    ("    DSP_STATUS:\n      direction: restbus\n      signals:\n        Dsp_Crc: {role: crc}\n",
     "contract.frames.DSP_STATUS.signals.Dsp_Crc: a restbus frame maps only its E2E signals "
     "(role crc, counter) and only with an e2e scheme"),
])
def test_restbus_entries_are_checked_against_the_dbc(tmp_path, frames, expected):
    p = _net_profile(tmp_path, frames)
    with pytest.raises(HilError) as e:
        prof = load_profile(str(p))
        contract_for(prof, channels=profile_channels(prof), warn=None)
    assert expected in str(e.value), str(e.value)


def test_the_benchs_own_frame_cannot_be_restbus(tmp_path):
    p = _net_profile(tmp_path, "")
    text = p.read_text().replace("    HIL_DRIVE:                     # bench -> VCU, 10 ms\n"
                                 "      direction: sensor", "    HIL_DRIVE:\n      direction: restbus")
    p.write_text(text)
    prof = load_profile(str(p))
    with pytest.raises(HilError, match="HIL_DRIVE.direction: restbus, but forklift_net.dbc has "
                                       "HIL sending it"):
        contract_for(prof, channels=profile_channels(prof), warn=None)


def test_without_e2e_entries_the_other_nodes_frames_go_unprotected(tmp_path):
    p = _net_profile(tmp_path, "")
    prof = load_profile(str(p))
    c = contract_for(prof, channels=profile_channels(prof), warn=None)
    assert [(r.name, r.node, r.scheme.name) for r in c.restbus] == [
        ("DSP_STATUS", "DSP", "none"), ("ENG_DATA", "ENG", "none"), ("ENG_TEMP", "ENG", "none")]
    # and the bench does not take them for the ECU's own frames
    assert [e.name for e in c.ecu_frames] == ["LIFT_CMD"]


def test_the_restbus_goes_on_through_a_pause_link_and_stops_in_a_bus_off(bench):
    br, ctl, rx, chk = bench
    _run(br, ctl, rx, chk, 10)
    ctl.submit({"op": "pause_link", "seconds": 0.1})
    sent = _run(br, ctl, rx, chk, 100)
    assert [k for k, i in sent if i == DSP] == list(range(10, 110, 10))
    ctl.submit({"op": "net_fault", "kind": "bus_off", "seconds": 0.1})
    sent = _run(br, ctl, rx, chk, 120)
    assert [k for k, i in sent if i == DSP] == [210, 220]     # silent 110..209
    assert chk.bad == []
