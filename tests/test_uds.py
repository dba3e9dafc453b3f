"""UDS over ISO-TP (docs/diagnostics.md): the reference controller's server against
udsoncan's own client (hil.contract.uds), its ISO-TP layer through multi-frame answers and
flow control, its negative responses, and its DTC memory's status bits and debounce.

The server tests run the real ``hil controller`` process on a udp_multicast port of their
own, without a bench: it serves UDS before the first sensor frame (no tick, so every DTC
is as after a clear, 0x50, and the machine stands still). A second bus in the test
process sees every frame on the bus, for the flow-control checks.
"""

import math
import subprocess
import sys
import time

import can
import pytest
from udsoncan.exceptions import NegativeResponseException

from hil.procs import free_udp_port
from hil.profiles import load_profile
from hil.contract.diagnostics import DescriptionError, description_of, load_description
from hil.contract.uds import UdsTester
from hil.ecu.dtc_memory import CDTC, PDTC, TF, TFSLC, TFTOC, TNCSLC, TNCTOC, DtcMemory, channel_results
from hil.errors import HilError
from hil.runtime.bus import bus_config, open_bus

PROFILE = load_profile("forklift")
DESC = description_of(PROFILE)
SEC = PROFILE.diagnostics


@pytest.fixture(scope="module")
def ecu(tmp_path_factory):
    """The reference controller on a port of its own; yields the port."""
    port = free_udp_port()
    err = tmp_path_factory.mktemp("uds") / "ecu.stderr"
    with open(err, "w") as fh:
        p = subprocess.Popen([sys.executable, "-m", "hil.cli", "controller", "--profile", "forklift",
                              "--bus-opt", f"port={port}", "--no-rt", "--wait", "120"],
                             stdout=subprocess.DEVNULL, stderr=fh)
        try:
            end = time.monotonic() + 60
            while "hil controller:" not in err.read_text():
                assert p.poll() is None, err.read_text()
                assert time.monotonic() < end, "hil controller: not ready"
                time.sleep(0.05)
            yield port
        finally:
            p.terminate()
            p.wait(10)


def _bus(port):
    bus, _ = open_bus(bus_config(PROFILE.bridge, None, None, [f"port={port}"], "test"))
    return bus


@pytest.fixture
def tester(ecu):
    bus = _bus(ecu)
    t = UdsTester(bus, SEC, DESC).open()
    yield t
    t.close()
    bus.shutdown()


@pytest.fixture
def spy(ecu):
    """Every frame on the bus, from now on: a bus of its own and a list."""
    bus = _bus(ecu)
    frames = []
    n = can.Notifier(bus, [frames.append], timeout=0.05)
    yield frames
    n.stop()
    bus.shutdown()


def _settle(frames, quiet=0.3):
    """Wait until no frame came for ``quiet`` s."""
    last = len(frames)
    while True:
        time.sleep(quiet)
        if len(frames) == last:
            return
        last = len(frames)


# ---- the services against udsoncan's client --------------------------------------------
def test_session_control_answers_its_timing_and_gates_the_extended_dids(tester):
    c = tester.client
    r = c.change_session(1)
    assert r.service_data.session_echo == 1
    assert r.service_data.p2_server_max == pytest.approx(DESC.p2_s)
    assert r.service_data.p2_star_server_max == pytest.approx(DESC.p2_star_s)
    # the raw input DIDs are of the extended session: 0x31 in the default one
    with pytest.raises(NegativeResponseException) as e:
        tester.read_did("p_cyl_raw")
    assert e.value.response.code == 0x31
    assert tester.read_did("active_session") == 1
    c.change_session(3)
    assert tester.read_did("active_session") == 3
    assert math.isnan(tester.read_did("p_cyl_raw"))      # no sensor frame yet
    c.change_session(1)
    with pytest.raises(NegativeResponseException):
        tester.read_did("p_cyl_raw")


def test_a_did_longer_than_a_frame_comes_whole_and_several_at_once(tester, spy):
    # 26 bytes of software version: first frame and 4 consecutive frames
    assert tester.read_did("software_version") == DESC.software_version
    r = tester.client.read_data_by_identifier(
        [DESC.did(n).id for n in ("ecu_state", "ecu_fault", "target_height", "software_version")])
    v = r.service_data.values
    assert v[DESC.did("ecu_state").id] == "idle"
    assert v[DESC.did("ecu_fault").id] == "none"
    assert v[DESC.did("target_height").id] == pytest.approx(1.5)
    assert v[DESC.did("software_version").id] == DESC.software_version
    _settle(spy)
    resp = [bytes(m.data) for m in spy if m.arbitration_id == SEC.response_id]
    req = [bytes(m.data) for m in spy if m.arbitration_id == SEC.request_id]
    # the 9-byte request came in two frames; the server's flow control: clear to send,
    # the profile's block size 0 and STmin 0
    assert any(d[0] >> 4 == 1 for d in req) and resp.count(bytes((0x30, 0, 0)) + b"\xcc" * 5) == 1
    assert all(len(d) == 8 for d in resp)            # padded to 8 bytes


def test_the_dtc_list_of_all_eighteen_dtcs_comes_over_consecutive_frames(tester):
    dtcs = tester.dtcs(0xFF)
    # before any test ran: every DTC "not completed" since the last clear and this cycle
    assert sorted(n for _, n, _ in dtcs) == sorted(d.number for d in DESC.dtcs.values())
    assert {s for *_, s in dtcs} == {TNCSLC | TNCTOC}
    assert tester.client.get_number_of_dtc_by_status_mask(0xFF).service_data.dtc_count == 18
    assert tester.dtcs(CDTC) == []
    assert tester.client.get_number_of_dtc_by_status_mask(TF).service_data.dtc_count == 0


def test_the_server_keeps_the_testers_block_size_and_stmin(ecu, spy):
    bus = _bus(ecu)
    stmin = 0.010
    with UdsTester(bus, SEC, DESC, stmin_s=stmin, block_size=2) as t:
        assert len(t.dtcs(0xFF)) == 18              # 3 + 18 * 4 = 75 bytes: FF + 10 CFs
    bus.shutdown()
    _settle(spy)
    seq = [m for m in spy if m.arbitration_id in (SEC.request_id, SEC.response_id)]
    first = next(i for i, m in enumerate(seq) if m.arbitration_id == SEC.response_id
                 and m.data[0] >> 4 == 1)
    tail = seq[first + 1:]
    fc = [m for m in tail if m.arbitration_id == SEC.request_id]
    cf = [m for m in tail if m.arbitration_id == SEC.response_id]
    assert len(cf) == 10 and all(m.data[0] >> 4 == 2 for m in cf)
    assert [bytes(m.data[:3]) for m in fc] == [bytes((0x30, 2, 10))] * 5
    # never more than the block size between two flow controls; at least STmin between
    # the consecutive frames of a block
    run = 0
    for m in tail:
        run = 0 if m.arbitration_id == SEC.request_id else run + 1
        assert run <= 2
    gaps = [b.timestamp - a.timestamp for a, b in zip(cf, cf[1:])]
    assert min(gaps) >= 0.9 * stmin, gaps


# ---- negative responses and the suppress bit --------------------------------------------
def _raw(tester, payload, wait=1.0):
    """Send ``payload`` over ISO-TP, return the answers within ``wait`` s."""
    tester.conn.empty_rxqueue()
    tester.conn.send(payload)
    out = []
    end = time.monotonic() + wait
    while time.monotonic() < end:
        f = tester.conn.wait_frame(timeout=0.05)
        if f is not None:
            out.append(bytes(f))
            if f[0] != 0x7F or f[2] != 0x78:         # a final answer: a little longer
                end = min(end, time.monotonic() + 0.2)
    return out


@pytest.mark.parametrize("payload, code", [
    (b"\x27\x01", 0x11),                  # SecurityAccess: not a service of this ECU
    (b"\x10\x02", 0x12),                  # programming session: not supported
    (b"\x11\x02", 0x12),                  # key off/on reset: not supported
    (b"\x19\x0A", 0x12),                  # report supported DTCs: not supported
    (b"\x10\x01\x00", 0x13),              # a sub-function service one byte too long
    (b"\x22\xF1", 0x13),                  # half a DID
    (b"\x14\xFF\xFF", 0x13),              # a DTC group of two bytes
    (b"\x3E\x01", 0x12),                  # tester present has sub-function 0 only
    (b"\x22\x12\x34", 0x31),              # no such DID
    (b"\x19\x04\x1A\x20\x14\x01", 0x31),  # no such DTC
    (b"\x19\x04\x1A\x20\x13\x02", 0x31),  # no snapshot record 2
    (b"\x14\x00\x00\x01", 0x31),          # no such DTC group
])
def test_negative_responses_carry_the_right_code(tester, payload, code):
    assert _raw(tester, payload, wait=0.5) == [bytes((0x7F, payload[0], code))]


def test_tester_present_answers_and_its_suppress_bit_silences_it(tester):
    assert _raw(tester, b"\x3E\x00", wait=0.5) == [b"\x7E\x00"]
    assert _raw(tester, b"\x3E\x80", wait=0.5) == []
    assert _raw(tester, b"\x10\x81", wait=0.5) == []          # also on the session
    assert _raw(tester, b"\x3E\x81", wait=0.5) == [b"\x7F\x3E\x12"]   # an NRC is not suppressed


def test_a_clear_that_takes_longer_than_p2_is_answered_response_pending_first(tester):
    t0 = time.monotonic()
    got = _raw(tester, b"\x14\xFF\xFF\xFF", wait=1.0)
    assert got == [b"\x7F\x14\x78", b"\x54"]
    tester.client.clear_dtc()                  # udsoncan's client waits through the 0x78
    assert time.monotonic() - t0 >= DESC.clear_s


def test_functional_requests_are_answered_on_the_physical_id_and_silent_on_nrc_0x11(ecu, spy):
    bus = _bus(ecu)
    try:
        for data in (b"\x02\x10\x01", b"\x02\x27\x01", b"\x03\x22\x12\x34"):
            bus.send(can.Message(arbitration_id=SEC.functional_id, is_extended_id=False,
                                 data=data + b"\xcc" * (8 - len(data))))
            time.sleep(0.2)
    finally:
        bus.shutdown()
    _settle(spy)
    resp = [bytes(m.data) for m in spy if m.arbitration_id == SEC.response_id]
    assert resp == [b"\x06\x50\x01\x00\x32\x01\xf4\xcc"]


# ---- the DTC memory: status bits and debounce --------------------------------------------
def _mem():
    return DtcMemory(DESC, 1e-3)


def test_the_debounce_sets_test_failed_at_the_fifth_sample_and_confirms_after_100_ms():
    m = _mem()
    key, name = ("p_cyl", "open_wire"), "P_CYL_OPEN_WIRE"
    snap = lambda ch: [(0x0303, b"snap")]
    for k in range(4):
        m.evaluate(k, {key: True}, snap)
    assert m.status_of(name) == TNCSLC | TNCTOC           # 4 bad samples: not a failed test
    m.evaluate(4, {key: True}, snap)
    assert m.status_of(name) == TF | TFTOC | PDTC | TFSLC
    for k in range(5, 104):
        m.evaluate(k, {key: True}, snap)
    assert not m.status_of(name) & CDTC                   # 99 ms failed: still pending
    m.evaluate(104, {key: True}, snap)
    assert m.status_of(name) == TF | TFTOC | PDTC | CDTC | TFSLC
    assert m.states[DESC.dtcs[name].number].snapshot == [(0x0303, b"snap")]
    # the fault goes: testFailed clears after 5 good samples, the rest stays
    for k in range(105, 109):
        m.evaluate(k, {key: False}, snap)
    assert m.status_of(name) & TF
    m.evaluate(109, {key: False}, snap)
    assert m.status_of(name) == TFTOC | PDTC | CDTC | TFSLC
    # a new operation cycle: failed this cycle goes, not completed this cycle comes, and
    # pending stays (the cycle that ended had a failure)
    m.new_operation_cycle()
    assert m.status_of(name) == PDTC | CDTC | TFSLC | TNCTOC
    for k in range(200, 205):
        m.evaluate(k, {key: False}, snap)
    m.new_operation_cycle()                               # a cycle that passed: pending goes
    assert m.status_of(name) == CDTC | TFSLC | TNCTOC
    assert m.clear(0xFFFFFF)
    assert m.status_of(name) == TNCSLC | TNCTOC
    assert m.states[DESC.dtcs[name].number].snapshot is None
    assert not m.clear(0x123456)


def test_the_memory_is_settled_only_while_every_test_passes_for_the_pass_debounce():
    """The controller skips a tick while the memory is settled (nothing would change)."""
    m = _mem()
    keys = [("p_cyl", "open_wire"), ("p_cyl", "stale")]
    for k in range(4):
        m.evaluate(k, {key: False for key in keys}, lambda ch: [])
        assert not m.settled
    m.evaluate(4, {key: False for key in keys}, lambda ch: [])
    assert m.settled and m.status_of("P_CYL_OPEN_WIRE") == 0
    m.evaluate(5, {keys[0]: True, keys[1]: False}, lambda ch: [])
    assert not m.settled                      # one bad sample: the next ticks must run
    for k in range(6, 20):
        m.evaluate(k, {key: False for key in keys}, lambda ch: [])
    assert m.settled
    m.new_operation_cycle()
    assert not m.settled                      # testNotCompletedThisOperationCycle to clear
    m.evaluate(20, {key: False for key in keys}, lambda ch: [])
    assert m.settled and m.status_of("P_CYL_OPEN_WIRE") == 0      # one bad sample: no failure
    assert m.clear(0xFFFFFF) and not m.settled


def test_a_glitch_shorter_than_the_debounce_sets_nothing():
    m = _mem()
    key = ("p_pump", "open_wire")
    for k in range(40):
        m.evaluate(k, {key: k % 5 != 4}, lambda ch: [])     # 4 bad, 1 good, again
    assert not m.status_of("P_PUMP_OPEN_WIRE") & (TF | PDTC | CDTC)


def test_the_fault_classes_of_a_channel_reading():
    from hil.contract.dbc import profile_channels
    ch = profile_channels(PROFILE)["p_cyl"]
    top = ch.adc_max - 0.5 * ch.volts_per_count
    assert channel_results(ch, -1.0, "open_wire", False) == {
        "stale": False, "open_wire": True, "short": False, "out_of_range": False}
    assert channel_results(ch, top, "over_range", False)["short"] is True
    over = channel_results(ch, ch.over_range_at + 0.5 * (ch.adc_max - ch.over_range_at) - 3 * ch.volts_per_count,
                           "over_range", False)
    assert over["out_of_range"] is True and over["short"] is False
    assert channel_results(ch, 5.0, None, False) == {
        "stale": False, "open_wire": False, "short": False, "out_of_range": False}
    assert channel_results(ch, None, None, True) == {"stale": True}


# ---- the description and the profile section: one-line errors ---------------------------
def test_a_broken_description_is_one_line_naming_file_and_place(tmp_path):
    p = tmp_path / "d.yaml"
    cases = [
        ("software_version: x\ndids: {a: {id: 0x10000, source: state, type: uint8}}\n",
         "dids.a.id"),
        ("software_version: x\ndids: {a: {id: 1, source: nope, type: uint8}}\n", "dids.a.source"),
        ("software_version: x\ndids: {a: {id: 1, source: state, type: ascii}}\n", "dids.a.length"),
        ("software_version: x\ndtcs: {A: {number: 1, channel: p_cyl, fault: melted}}\n",
         "dtcs.A.fault"),
        ("software_version: x\ndtcs: {A: {number: 1, channel: p_cly, fault: short}}\n",
         "dtcs.A.channel"),
        ("software_version: x\ndebounce: {confirm: {value: -1, unit: ms}}\n", "debounce.confirm"),
    ]
    for text, place in cases:
        p.write_text(text)
        with pytest.raises(DescriptionError) as e:
            load_description(p, channels=("p_cyl",))
        msg = str(e.value)
        assert msg.startswith(f"{p}: {place}") and "\n" not in msg, msg


# ---- hil uds ---------------------------------------------------------------------------
def _hil_uds(port, *args):
    return subprocess.run([sys.executable, "-m", "hil.cli", "uds", "--profile", "forklift",
                           "--bus-opt", f"port={port}", *args], capture_output=True, text=True,
                          timeout=60)


def test_hil_uds_reads_a_did_and_the_dtcs_and_says_a_negative_response(ecu):
    r = _hil_uds(ecu, "read-did", "software_version")
    assert r.returncode == 0 and r.stdout.strip() == \
        f"software_version (0xF195): {DESC.software_version}", r.stderr
    r = _hil_uds(ecu, "read-dtc")
    lines = r.stdout.strip().splitlines()
    assert r.returncode == 0 and len(lines) == 18
    assert "P_CYL_OPEN_WIRE 0x1A2013 status 0x50 testNotCompletedSinceLastClear " \
           "testNotCompletedThisOperationCycle" in lines
    r = _hil_uds(ecu, "read-did", "p_cyl_raw")         # of the extended session
    assert r.returncode == 2 and r.stderr.strip().endswith(
        "negative response 0x31 (RequestOutOfRange)"), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_hil_uds_without_an_ecu_fails_with_no_answer():
    r = _hil_uds(free_udp_port(), "--timeout", "0.3", "read-dtc")
    assert r.returncode == 2 and "no answer from the ECU" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _hil_uds(free_udp_port(), "read-did", "no_such")
    assert r.returncode == 2 and "no DID named 'no_such'" in r.stderr


def test_the_extended_session_ends_after_s3_without_a_request():
    """The server alone (hil.ecu.uds_server) on a clock of the test's: S3 (5 s) after the
    last request, the session is the default one again; a tester present keeps it."""
    from hil.ecu.uds_server import UdsServer
    now = [0.0]
    sent = []
    srv = UdsServer(DESC, SEC, _mem(), lambda cid, data: sent.append((cid, data)),
                    lambda source: srv.session if source == "session" else 0,
                    clock=lambda: now[0])

    def ask(payload):
        sent.clear()
        srv.on_frame(SEC.request_id, bytes((len(payload),)) + payload + b"\xcc" * (7 - len(payload)))
        srv.service()
        return [d[1:1 + d[0]] for cid, d in sent if cid == SEC.response_id]

    assert ask(b"\x10\x03")[0][:2] == b"\x50\x03"
    now[0] = 4.0
    assert ask(b"\x3E\x80") == []                       # suppressed, but it counts
    now[0] = 8.5
    assert ask(b"\x22\xF1\x86") == [b"\x62\xF1\x86\x03"]
    now[0] = 13.6
    assert ask(b"\x22\xF1\x86") == [b"\x62\xF1\x86\x01"]


# ---- scenario steps --------------------------------------------------------------------
def _scenario(tmp_path, steps):
    from hil.testing.scenario import load_scenario
    p = tmp_path / "s.hil.yaml"
    p.write_text("profile: forklift\nduration: 2.0\nsteps:\n" + "".join(f"  - {s}\n" for s in steps))
    return p, load_scenario


@pytest.mark.parametrize("step, where, problem", [
    ("expect: {dtc: P_CYL_OPEN_WIER, status: confirmed, within: 0.5}", "steps[0].expect.dtc",
     "'P_CYL_OPEN_WIER': not a DTC of profile forklift"),
    ("expect: {dtc: P_CYL_OPEN_WIRE, status: confirmd, within: 0.5}", "steps[0].expect.status",
     "'confirmd' must be failed, pending, confirmed"),
    ("expect: {dtc: P_CYL_OPEN_WIRE, status: confirmed, after: 1.8, within: 0.5}",
     "steps[0].expect.within", "after + within: 2.3 s is after the end"),
    ("{at: 1.0, uds: {clear_dtc: P_CYL}}", "steps[0].uds.clear_dtc",
     "'P_CYL': not a DTC of profile forklift"),
])
def test_a_scenario_dtc_step_is_checked_at_collection(tmp_path, step, where, problem):
    from hil.testing.scenario import ScenarioError
    p, load = _scenario(tmp_path, [step])
    with pytest.raises(ScenarioError) as e:
        load(p)
    assert str(e.value).startswith(f"{p}: {where}: {problem}"), str(e.value)


def test_a_dtc_expectation_fails_when_no_poll_saw_its_bit(tmp_path):
    from hil.testing.bench import HilAssertion
    from hil.testing.scenario import check
    p, load = _scenario(tmp_path, ["expect: {dtc: P_CYL_OPEN_WIRE, status: confirmed, "
                                   "after: 1.0, within: 0.5}"])
    e = load(p).expects[0]
    e["polls"] += [(1.0, TNCSLC | TNCTOC), (1.1, TF | TFTOC | PDTC | TFSLC)]
    with pytest.raises(HilAssertion, match=r"not confirmed within 500 ms after t=1 s "
                                           r"\(2 polls; last status 0x27 at t=1.100 s\)"):
        check(None, e)
    e["polls"].append((1.2, TF | TFTOC | PDTC | CDTC | TFSLC))
    check(None, e)
    e["polls"].clear()
    with pytest.raises(HilAssertion, match="0 polls"):
        check(None, e)


def test_a_profile_on_a_shipped_base_finds_the_shipped_description(tmp_path):
    """``base: forklift`` in a folder of the user's inherits ``diagnostics:``; its
    description is the shipped one (not looked for beside the user's profile only)."""
    p = tmp_path / "mine.yaml"
    p.write_text("name: mine\nbase: forklift\n")
    d = description_of(load_profile(p))
    assert d is not None and d.path == str(DESC.path) and len(d.dtcs) == 18
    (tmp_path / "other.yaml").write_text("name: other\nbase: forklift\n"
                                         "diagnostics: {description: nowhere.yaml}\n")
    with pytest.raises(HilError, match=r"other.yaml: diagnostics.description: nowhere.yaml: "
                                       r"no such file"):
        description_of(load_profile(tmp_path / "other.yaml"))
