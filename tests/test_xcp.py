"""XCP on CAN: the reference controller's slave (hil.ecu.xcp_slave) command by command and
its error packets, its DAQ on the control tick, the A2L of its table read back by pya2ldb,
pyxcp's master against the `hil controller` process over udp_multicast, and the scenarios'
xcp steps checked at collection (docs/diagnostics.md, XCP)."""

import json
import math
import struct
import time
from types import SimpleNamespace

import can
import numpy as np
import pytest
from mcap.reader import make_reader

from hil.profiles import load_profile
from hil.contract.xcp import read_a2l
from hil.ecu.cycles import make_cycle
from hil.ecu.xcp_memory import CHAR_BASE, MEAS_BASE, XcpMemory, a2l_text, variables_for
from hil.ecu.xcp_slave import XcpSlave
from hil.errors import HilError
from hil.testing.bench import BenchSpec, HilBench
from hil.testing.scenario import ScenarioError, load_scenario

CMD, RES = 0x6E0, 0x6E1


@pytest.fixture(scope="module")
def forklift():
    return load_profile("forklift")


def _slave(prof):
    """A slave over the forklift cycle's table, its frames kept in ``sent``."""
    ctl = SimpleNamespace(cycle=make_cycle(prof), meas={"x_fork": 0.25}, k=0)
    sent = []
    mem = XcpMemory(variables_for(ctl), {0: b"HIL-REF-CTL forklift", 1: b"hil_ref_forklift"})
    slave = XcpSlave(mem, CMD, RES, lambda i, d: sent.append((i, bytes(d))) or True, 1e-3)
    return slave, ctl, sent


def _ask(slave, sent, *frame):
    n = len(sent)
    slave.on_frame(bytes(frame))
    assert len(sent) == n + 1, f"no answer to {bytes(frame).hex()}"
    assert sent[-1][0] == RES
    return sent[-1][1]


def _addr(slave, name):
    return slave.mem.by_name[name].address


def test_the_slave_answers_each_command_of_a_session(forklift):
    slave, ctl, sent = _slave(forklift)
    # silent before CONNECT (a master finds slaves by CONNECT)
    slave.on_frame(bytes([0xFD]))
    assert sent == [] and slave.counts["ignored"] == 1
    # CONNECT: CAL/PAG and DAQ, Intel, byte granularity, optional commands; MAX_CTO 8, MAX_DTO 8
    assert _ask(slave, sent, 0xFF, 0x00) == bytes([0xFF, 0x05, 0x80, 8, 8, 0, 1, 1])
    assert _ask(slave, sent, 0xFD) == bytes([0xFF, 0x00, 0, 0, 0, 0])          # GET_STATUS
    assert _ask(slave, sent, 0xFB)[0] == 0xFF                                   # GET_COMM_MODE_INFO
    # GET_ID 0: the text by UPLOAD from where GET_ID set the MTA
    r = _ask(slave, sent, 0xFA, 0x00)
    n = struct.unpack_from("<I", r, 4)[0]
    text = b""
    while len(text) < n:
        text += _ask(slave, sent, 0xF5, min(7, n - len(text)))[1:]
    assert text == b"HIL-REF-CTL forklift"
    # an identification it has not: length 0
    assert struct.unpack_from("<I", _ask(slave, sent, 0xFA, 0x04), 4)[0] == 0
    # SHORT_UPLOAD of the position error: the target (1.5 m) minus the decoded 0.25 m
    r = _ask(slave, sent, 0xF4, 4, 0, 0, *struct.pack("<I", _addr(slave, "PosError")))
    assert struct.unpack("<f", r[1:])[0] == pytest.approx(1.25)
    # SET_MTA + DOWNLOAD into Kp: the cycle computes with it; UPLOAD reads it back
    assert _ask(slave, sent, 0xF6, 0, 0, 0, *struct.pack("<I", _addr(slave, "Kp"))) == b"\xff"
    assert _ask(slave, sent, 0xF0, 4, *struct.pack("<f", 4.0)) == b"\xff"
    assert ctl.cycle.kp == 4.0
    assert _ask(slave, sent, 0xF6, 0, 0, 0, *struct.pack("<I", _addr(slave, "Kp"))) == b"\xff"
    assert struct.unpack("<f", _ask(slave, sent, 0xF5, 4)[1:])[0] == 4.0
    assert _ask(slave, sent, 0xFE) == b"\xff"                                   # DISCONNECT
    slave.on_frame(bytes([0xFD]))
    assert slave.counts["ignored"] == 2                                         # silent again


def _daq(slave, sent, names, prescaler, ts=True):
    """FREE_DAQ .. START_STOP_SYNCH for one list: ODT 0 the timestamp, then one ODT per
    variable."""
    for f in ([0xD6], [0xD5, 0, 1, 0], [0xD4, 0, 0, 0, 1 + len(names)]):
        assert _ask(slave, sent, *f) == b"\xff"
    assert _ask(slave, sent, 0xD3, 0, 0, 0, 0, 0) == b"\xff"
    for j in range(len(names)):
        assert _ask(slave, sent, 0xD3, 0, 0, 0, j + 1, 1) == b"\xff"
    for j, n in enumerate(names):
        v = slave.mem.by_name[n]
        assert _ask(slave, sent, 0xE2, 0, 0, 0, j + 1, 0) == b"\xff"
        assert _ask(slave, sent, 0xE1, 0xFF, v.size, 0, *struct.pack("<I", v.address)) == b"\xff"
    assert _ask(slave, sent, 0xE0, 0x10 if ts else 0, 0, 0, 0, 0, prescaler, 0) == b"\xff"
    assert _ask(slave, sent, 0xDE, 2, 0, 0) == bytes([0xFF, 0])        # select; first PID 0
    assert _ask(slave, sent, 0xDD, 1) == b"\xff"                        # start the selected


def test_daq_samples_on_the_control_tick_every_prescaler_ticks_stamped_with_the_tick(forklift):
    slave, ctl, sent = _slave(forklift)
    _ask(slave, sent, 0xFF, 0x00)
    # the processor: dynamic, prescaler, timestamps; resolution: 4-byte stamp in 1 us x 1000
    assert _ask(slave, sent, 0xDA) == bytes([0xFF, 0x13, 8, 0, 1, 0, 0, 0])
    assert _ask(slave, sent, 0xD9) == bytes([0xFF, 1, 7, 1, 0, 0x34]) + struct.pack("<H", 1000)
    _daq(slave, sent, ["PosError", "Tick"], prescaler=10)
    assert _ask(slave, sent, 0xFD)[1] & 0x40                             # DAQ running
    n0 = len(sent)
    for k in range(100, 130):
        ctl.k = k
        ctl.meas["x_fork"] = 0.001 * k
        slave.tick(k)
    frames = sent[n0:]
    # ticks 100, 110, 120: three samples of three ODTs (PIDs 0, 1, 2)
    assert [f[1][0] for f in frames] == [0, 1, 2] * 3
    stamps = [struct.unpack_from("<I", f[1], 1)[0] for f in frames[0::3]]
    assert stamps == [100, 110, 120]
    errs = [struct.unpack_from("<f", f[1], 1)[0] for f in frames[1::3]]
    assert errs == pytest.approx([1.5 - 0.1, 1.5 - 0.11, 1.5 - 0.12], abs=1e-6)
    assert [struct.unpack_from("<I", f[1], 1)[0] for f in frames[2::3]] == [100, 110, 120]
    # stopped: the tick sends nothing
    _ask(slave, sent, 0xDD, 0)
    n1 = len(sent)
    slave.tick(130)
    assert len(sent) == n1 and not slave.running


# (commands before, the command, the error code): each refused with its XCP error packet
ERRORS = [
    ([], [0xC0], 0x20),                                        # not a command it has
    ([], [0xF8, 0, 0], 0x20),                                  # BUILD_CHECKSUM: not served
    ([], [0xF6, 0, 0], 0x21),                                  # SET_MTA cut short
    ([], [0xE1, 0xFF], 0x21),                                  # WRITE_DAQ cut short
    ([], [0xF5, 8], 0x22),                                     # UPLOAD more than a frame holds
    ([], [0xF4, 4, 0, 1, 0, 0, 1, 0], 0x22),                   # an address extension it has not
    ([], [0xF4, 4, 0, 0, *struct.pack("<I", 0x0005_0000)], 0x24),     # no memory there
    ([[0xF6, 0, 0, 0, *struct.pack("<I", MEAS_BASE + 0xC)]], [0xF0, 4, 0, 0, 0, 0], 0x25),
    ([[0xF6, 0, 0, 0, *struct.pack("<I", CHAR_BASE)]], [0xF0, 4, *struct.pack("<f", math.nan)], 0x22),
    ([[0xF6, 0, 0, 0, *struct.pack("<I", CHAR_BASE)]], [0xF0, 4, *struct.pack("<f", -1.0)], 0x22),
    ([[0xF6, 0, 0, 0, *struct.pack("<I", 0x0003_0000)]], [0xF0, 1, 0], 0x24),
    ([[0xD6]], [0xD4, 0, 0, 0, 1], 0x29),                      # ALLOC_ODT before ALLOC_DAQ
    ([[0xD6], [0xD5, 0, 1, 0]], [0xD4, 0, 1, 0, 1], 0x22),     # ALLOC_ODT of list 1 of 1
    ([[0xD6], [0xD5, 0, 1, 0], [0xD4, 0, 0, 0, 1], [0xD3, 0, 0, 0, 0, 1]], [0xD5, 0, 1, 0], 0x29),
    ([[0xD6]], [0xD5, 0, 9, 0], 0x30),                         # more lists than it holds
    ([[0xD6], [0xD5, 0, 1, 0]], [0xE0, 0x10, 0, 0, 1, 0, 1, 0], 0x22),   # event 1: none
    ([[0xD6], [0xD5, 0, 1, 0]], [0xE0, 0x02, 0, 0, 0, 0, 1, 0], 0x22),   # STIM
    ([[0xD6], [0xD5, 0, 1, 0]], [0xE0, 0x10, 0, 0, 0, 0, 0, 0], 0x22),   # prescaler 0
    ([[0xD6], [0xD5, 0, 1, 0], [0xD4, 0, 0, 0, 1], [0xD3, 0, 0, 0, 0, 1], [0xE2, 0, 0, 0, 0, 0]],
     [0xE1, 0xFF, 4, 0, *struct.pack("<I", 0x0005_0000)], 0x24),         # WRITE_DAQ: no memory
    # a timestamped ODT 0 of 4 data bytes: 1 + 4 + 4 > 8, refused at the start
    ([[0xD6], [0xD5, 0, 1, 0], [0xD4, 0, 0, 0, 1], [0xD3, 0, 0, 0, 0, 1], [0xE2, 0, 0, 0, 0, 0],
      [0xE1, 0xFF, 4, 0, *struct.pack("<I", MEAS_BASE + 0xC)], [0xE0, 0x10, 0, 0, 0, 0, 1, 0]],
     [0xDE, 1, 0, 0], 0x26),
]


@pytest.mark.parametrize("before,frame,code", ERRORS,
                         ids=[f"{bytes(f).hex()}->{c:02x}" for _, f, c in ERRORS])
def test_a_malformed_or_refused_command_gets_its_error_packet(forklift, before, frame, code):
    slave, ctl, sent = _slave(forklift)
    _ask(slave, sent, 0xFF, 0x00)
    for f in before:
        assert _ask(slave, sent, *f)[0] == 0xFF, bytes(f).hex()
    kp = ctl.cycle.kp
    assert _ask(slave, sent, *frame) == bytes([0xFE, code])
    assert ctl.cycle.kp == kp                # a refused value never reaches the cycle
    assert _ask(slave, sent, 0xFD)[0] == 0xFF           # and the session goes on


def test_the_a2l_written_from_the_table_reads_back_with_pya2ldb(forklift, tmp_path):
    """pya2ldb (an independent A2L parser) reads the A2L the table writes with each
    variable's address, type, unit and limits; ~5 s, most of it pya2ldb's import."""
    ctl = SimpleNamespace(cycle=make_cycle(forklift), meas={}, k=0)
    table = XcpMemory(variables_for(ctl), {}).table
    path = tmp_path / "ecu.a2l"
    path.write_text(a2l_text(table, project="hil_ref_forklift", can={"cmd_id": CMD, "res_id": RES},
                             daq={"event": "tick", "period_s": 1e-3, "ticks": 1000},
                             ecu_id="hil_ref_forklift"))
    got = read_a2l(path)
    assert set(got) == {v.name for v in table}
    for v in table:
        g = got[v.name]
        assert (g.kind, g.address, g.dtype, g.unit) == (v.kind, v.address, v.dtype, v.unit)
    assert (got["Kp"].lo, got["Kp"].hi) == (0.1, 1000.0)
    assert got["PosError"].address == MEAS_BASE + 0xC and got["Kp"].address == CHAR_BASE
    bad = tmp_path / "bad.a2l"
    bad.write_text("/begin PROJECT x \"\"\n")
    with pytest.raises(HilError, match="bad.a2l"):
        read_a2l(bad)


def test_pyxcp_measures_and_calibrates_the_reference_controller_over_udp_multicast(tmp_path):
    """pyxcp's master against the `hil controller` process on the bench's bus: GET_ID, an
    upload, a download, a DAQ list at 5 ms on the control tick, and a malformed command
    sent raw on the bus answered with its error packet. One lockstep bench: its start
    (bridge, controller, pya2ldb's import) is most of the ~30 s this takes."""
    with HilBench(BenchSpec(profile="forklift", ecu_args=["--target", "0.5"]), tmp_path) as b:
        xcp = b.xcp
        assert xcp.master.master.identifier(0) == "HIL-REF-CTL forklift lift_hold_lower"
        assert xcp.upload("TargetHeight") == pytest.approx(0.5)
        xcp.download("Ki", 2.0)
        assert xcp.upload("Ki") == 2.0
        with pytest.raises(HilError, match="outside the A2L's limits"):
            xcp.download("Kp", 5000.0)
        xcp.measure(["State", "PosError"], rate=0.005)
        b.run_for(0.6)
        state, err = xcp.signal("State"), xcp.signal("PosError")
        assert np.allclose(np.diff(err.t), 0.005, atol=1e-9) and err.t[0] == 0.0
        assert state.at(0.1) == 0 and state.at(0.5) == 1          # idle 0.2 s, then lift
        # a raw malformed command on the slave's id: its error packet on the answer id
        raw = b._open_bus()
        try:
            raw.send(can.Message(arbitration_id=CMD, data=[0xC0], is_extended_id=False))
            deadline = time.monotonic() + 5.0
            answer = None
            while time.monotonic() < deadline and answer is None:
                m = raw.recv(0.2)
                if m is not None and m.arbitration_id == RES and m.data[0] == 0xFE:
                    answer = bytes(m.data)
        finally:
            raw.shutdown()
        assert answer == bytes([0xFE, 0x20])
    rep = json.loads((tmp_path / "ecu.json").read_text())["xcp"]
    assert rep["errors"] == 1 and rep["downloads"] == 1 and rep["daq_lost"] == 0
    # the samples logged on the plant's clock beside the run's log
    with open(tmp_path / "xcp.mcap", "rb") as f:
        msgs = [(c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages()]
    daq = [t for topic, t in msgs if topic == "/xcp/daq"]
    assert daq[:3] == [0, 5_000_000, 10_000_000] and len(daq) >= 100
    assert any(topic == "/xcp/download" for topic, _ in msgs)


def _scenario(tmp_path, steps):
    p = tmp_path / "s.hil.yaml"
    p.write_text("profile: forklift\nduration: 2.0\nsteps:\n" + "".join(f"  - {s}\n" for s in steps))
    return p


@pytest.mark.parametrize("steps,match", [
    (["{at: 0.0, xcp: {download: {Kq: 4.0}}}"], r"xcp.download.Kq: not a characteristic.*Ki, Kp"),
    (["{at: 0.0, xcp: {download: {Kp: -1}}}"], r"xcp.download.Kp: -1 is outside its limits"),
    (["{at: 0.0, xcp: {download: {PosError: 1}}}"], r"not a characteristic"),
    (["{at: 0.0, xcp: {measure: [PosErr], rate: 0.01}}"], r"xcp.measure: 'PosErr': not a measurement"),
    (["{at: 0.0, xcp: {measure: [PosError], rate: 0.0015}}"], r"xcp.rate: 0.0015 s"),
    (["expect: {signal: xcp.PosError, band: [0, 1], from: 0.5, to: 1.0}"], r"xcp.PosError.*not measured"),
])
def test_a_scenario_xcp_step_is_checked_at_collection(tmp_path, steps, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_scenario(tmp_path, steps))


def test_a_scenario_xcp_step_of_the_right_form_loads(tmp_path):
    sc = load_scenario(_scenario(tmp_path, [
        "{at: 0.0, xcp: {download: {Kp: 4.0}}}",
        "{at: 0.0, xcp: {measure: [PosError], rate: 0.01}}",
        "expect: {signal: xcp.PosError, band: [0, 1], from: 0.5, to: 1.0}"]))
    assert [a for _, act, a in sc.stimuli if act == "xcp"] == [
        {"op": "download", "name": "Kp", "value": 4.0},
        {"op": "measure", "names": ["PosError"], "rate": 0.01}]


def test_random_frames_never_break_the_slave(forklift):
    """20,000 random frames (random command codes and lengths, seeded) after CONNECT: each
    answered with a positive answer or an error packet, or ignored after a DISCONNECT,
    never an exception in the control task; the cycle's gains stay finite and in their
    limits."""
    slave, ctl, sent = _slave(forklift)
    rng = np.random.default_rng(27)
    codes = list(range(0xC0, 0x100))
    for i in range(20_000):
        if not slave.connected:
            slave.on_frame(bytes([0xFF, 0]))
        n = int(rng.integers(1, 9))
        frame = bytes([codes[int(rng.integers(len(codes)))]]) + rng.bytes(n - 1)
        before = len(sent)
        slave.on_frame(frame)
        if slave.running:
            slave.tick(i)
        assert all(f[1][:1] in (b"\xff", b"\xfe") or f[1][0] < 0xFC for f in sent[before:])
    assert slave.counts["errors"] > 1000 and slave.counts["commands"] > 19_000
    assert 0.1 <= ctl.cycle.kp <= 1000 and 0.0 <= ctl.cycle.ki <= 1000
