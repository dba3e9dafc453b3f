"""J1939 diagnostic messages (hil.contract.dm, hil.ecu.dm_server) and the bench's reading of
the diagnostic traffic (hil.contract.diag_trace): the DM1/DM2 layout of J1939-73 byte by
byte, the transport protocol's BAM both ways, the stand-in's DM server tick by tick (once
a second, on change, 50 ms between packets, DM2, DM3, DM11, ACK and NACK), the description's
SPN/FMI checks, the UDS messages put back together and decoded, the scenario step checked
at collection, and a lockstep bench's MCAP topics on the plant's clock (docs/diagnostics.md).
"""

from __future__ import annotations

import textwrap

import pytest
from udsoncan.exceptions import NegativeResponseException

from hil.profiles import PROFILE_DIR, load_profile
from hil.contract import dm
from hil.contract.diag_trace import TOPIC_DM, TOPIC_UDS, DiagTrace, decode_uds
from hil.contract.diagnostics import DescriptionError, load_description
from hil.ecu.dm_server import DmServer
from hil.ecu.dtc_memory import DtcMemory

DESC = load_description(PROFILE_DIR / "wheel_loader_j1939_diag.yaml")
ECU = 0x27


# ---- the codec ------------------------------------------------------------------------
def test_a_dm1_with_one_dtc_is_one_frame_in_j1939_73s_layout():
    # SPN 520192 = 0x7F000: bits 1-8 0x00, 9-16 0xF0, 17-19 0b111 in byte 5's top bits
    # with FMI 19 = 0b10011 below them; OC 1 in byte 6; the amber lamp is bits 3-4 of byte 1
    data = dm.encode_dm([dm.J1939Dtc(520192, 19, 1)], {"amber": dm.LAMP_ON})
    assert data == bytes([0x04, 0xFF, 0x00, 0xF0, 0xE0 | 19, 0x01, 0xFF, 0xFF])
    m = dm.decode_dm(dm.PGN_DM1, ECU, data)
    assert m.dtcs == (dm.J1939Dtc(520192, 19, 1),) and m.name == "DM1"
    assert m.lamps == {"protect": 0, "amber": 1, "red": 0, "mil": 0}
    # no DTC: SPN 0, FMI 0, and decoded as none
    none = dm.encode_dm([], {})
    assert none == bytes([0, 0xFF, 0, 0, 0, 0, 0xFF, 0xFF])
    assert dm.decode_dm(dm.PGN_DM1, ECU, none).dtcs == ()
    # the red stop lamp and the MIL: bits 5-6 and 7-8
    assert dm.encode_dm([], {"red": 1, "mil": 1})[0] == 0b01010000
    with pytest.raises(dm.DmError, match="SPN 524288 FMI 1"):
        dm.encode_dm([(1 << 19, 1, 0)])
    with pytest.raises(dm.DmError, match="DM1 from 0x27: 4 bytes"):
        dm.decode_dm(dm.PGN_DM1, ECU, b"\x00\xff\x00\x00")


def test_three_dtcs_go_as_a_bam_and_come_back_whole():
    dtcs = [dm.J1939Dtc(520192 + i, 19, i + 1) for i in range(3)]
    payload = dm.encode_dm(dtcs, {"amber": 1})
    assert len(payload) == 14
    frames = dm.dm_frames(dm.PGN_DM1, ECU, payload)
    assert len(frames) == 3
    cm_id, cm = frames[0]
    # TP.CM to the global address at priority 7: BAM, 14 bytes, 2 packets, PGN 0xFECA
    assert cm_id == 0x1CECFF27 and cm == bytes([32, 14, 0, 2, 0xFF, 0xCA, 0xFE, 0x00])
    assert [f[0] for f in frames[1:]] == [0x1CEBFF27] * 2
    assert frames[1][1] == bytes([1]) + payload[:7]
    assert frames[2][1] == bytes([2]) + payload[7:]          # 14 bytes: two full packets
    two = dm.dm_frames(dm.PGN_DM1, ECU, dm.encode_dm(dtcs[:2]))
    assert two[2][1] == bytes([2]) + dm.encode_dm(dtcs[:2])[7:] + b"\xff" * 4   # padded
    rx = dm.BamReceiver()
    got = [rx.feed(fid, data, 0.05 * i) for i, (fid, data) in enumerate(frames)]
    assert got[:2] == [None, None] and got[2] == (dm.PGN_DM1, ECU, payload)
    m = dm.decode_dm(dm.PGN_DM1, ECU, got[2][2], "bam")
    assert m.dtcs == tuple(dtcs)


def test_a_bam_late_or_out_of_sequence_is_dropped_and_counted():
    payload = dm.encode_dm([(520192, 19, 1), (520193, 9, 1)])
    frames = dm.dm_frames(dm.PGN_DM1, ECU, payload)
    rx = dm.BamReceiver()
    rx.feed(*frames[0], 0.0)
    assert rx.feed(*frames[1], 0.8) is None           # more than T1 (750 ms) after the CM
    assert rx.aborted == {"timeout": 1} and not rx.open
    rx.feed(*frames[0], 1.0)
    assert rx.feed(frames[2][0], frames[2][1], 1.05) is None    # packet 2 before packet 1
    assert rx.aborted == {"timeout": 1, "sequence": 1}
    rx.feed(*frames[0], 2.0)
    rx.feed(*frames[1], 2.05)
    assert rx.feed(*frames[2], 2.1) == (dm.PGN_DM1, ECU, payload) and rx.done == 1


# ---- the stand-in's DM server, tick by tick -------------------------------------------
class Ecu:
    """The DTC memory and DM server as the controller drives them: a tick every 10 ms
    (k in 1 ms bench periods), the frames sent with their tick."""

    def __init__(self):
        self.mem = DtcMemory(DESC, 1e-3, every=10)
        self.sent = []
        self.k = 0
        self.srv = DmServer(self.mem, ECU, 1e-3, lambda fid, data: self.sent.append((self.k, fid, data)))
        self.bad = set()

    def run(self, ms):
        for _ in range(ms // 10):
            res = {}
            for d in DESC.dtcs.values():
                if d.fault == "signal_error":
                    res[(d.channel, "signal_error")] = d.channel in self.bad
                    res[(d.channel, "stale")] = False
            self.mem.evaluate(self.k, res, lambda ch: [])
            self.srv.tick(self.k)
            self.k += 10

    def dms(self, pgn=dm.PGN_DM1):
        """The DMs sent, put back together: [(k of its last frame, DmMessage)]."""
        rx, out = dm.BamReceiver(), []
        for k, fid, data in self.sent:
            p = dm.pgn_of(fid)
            if p == pgn:
                out.append((k, dm.decode_dm(pgn, fid & 0xFF, data)))
            elif p in (dm.PGN_TP_CM, dm.PGN_TP_DT):
                done = rx.feed(fid, data, k * 1e-3)
                if done and done[0] == pgn:
                    out.append((k, dm.decode_dm(pgn, ECU, done[2], "bam")))
        return out


def _pairs(m):
    return sorted((d.spn, d.fmi) for d in m.dtcs)


def test_dm1_goes_once_a_second_and_at_once_on_a_change():
    e = Ecu()
    e.run(2500)
    assert [k for k, _ in e.dms()] == [0, 1000, 2000]             # healthy: once a second
    assert all(m.dtcs == () for _, m in e.dms())
    e.bad.add("p1")
    e.run(100)
    k, m = e.dms()[-1]
    # failed at the second bad result (the 20 ms debounce): k 2510 (bad from 2500 on)
    assert k == 2510 and _pairs(m) == [(520192, 19)] and m.dtcs[0].oc == 1
    assert m.lamps["amber"] == 1 and m.lamps["red"] == 0
    e.run(1000)
    assert [k for k, _ in e.dms()][-2:] == [2510, 3510]           # the second from the change


def test_two_active_dtcs_go_as_a_bam_50_ms_a_packet_and_a_change_waits_for_it():
    e = Ecu()
    e.run(100)
    e.bad.update({"p1", "dl"})
    e.sent.clear()
    e.run(300)
    tp = [(k, fid) for k, fid, _ in e.sent if dm.pgn_of(fid) in (dm.PGN_TP_CM, dm.PGN_TP_DT)]
    # 10 bytes: TP.CM then two TP.DT, each 50 ms after the one before
    assert [k for k, _ in tp] == [110, 160, 210]
    k, m = e.dms()[-1]
    assert _pairs(m) == [(520192, 19), (520196, 19)] and m.transport == "bam"
    assert m.lamps["red"] == 1 and m.lamps["amber"] == 1          # dl's DTC lights the red lamp
    # a change while a BAM is under way goes once it has ended (one BAM at a time)
    e = Ecu()
    e.run(100)
    e.bad.update({"p1", "dl"})
    e.run(20)                       # active at k 110: its TP.CM goes
    e.bad.add("p3")                 # bad from k 120, active at 130: the BAM is under way
    e.run(400)
    tp = [(k, dm.pgn_of(fid)) for k, fid, _ in e.sent if dm.pgn_of(fid) == dm.PGN_TP_CM]
    assert [k for k, _ in tp][:2] == [110, 220]     # the next TP.CM the tick after 210's TP.DT
    (k1, m1), (k2, m2) = e.dms()[-2:]
    assert (k1, _pairs(m1)) == (210, [(520192, 19), (520196, 19)])
    assert (k2, _pairs(m2)) == (320, [(520192, 19), (520194, 19), (520196, 19)])


def test_dm2_answers_a_request_and_dm3_dm11_clear_with_an_ack():
    e = Ecu()
    e.bad.add("p1")
    e.run(100)
    e.bad.clear()
    e.run(100)
    assert e.dms()[-1][1].dtcs == ()                               # passive again
    req = dm.request_frame(dm.PGN_DM2, 0x80, ECU)
    assert e.srv.on_request(*req)
    e.sent.clear()
    e.run(10)
    (k, m), = e.dms(dm.PGN_DM2)
    assert _pairs(m) == [(520192, 19)] and m.dtcs[0].oc == 1
    # DM3 to this ECU: previously active cleared, acknowledged (PGN 59392, control 0)
    e.sent.clear()
    assert e.srv.on_request(*dm.request_frame(dm.PGN_DM3, 0x80, ECU))
    e.run(10)
    ack = [d for _, fid, d in e.sent if dm.pgn_of(fid) == 0xE800]
    assert ack == [bytes([0, 0xFF, 0xFF, 0xFF, 0x80, 0xCC, 0xFE, 0x00])]
    e.srv.on_request(*dm.request_frame(dm.PGN_DM2, 0x80, 0xFF))   # global: answered, no ack
    e.sent.clear()
    e.run(10)
    assert e.dms(dm.PGN_DM2)[-1][1].dtcs == ()
    # DM11 clears the active ones too (set again after the debounce while still failed)
    e.bad.add("p1")
    e.run(100)
    assert e.mem.status_of("P1_SIGNAL_ERROR") & 1
    e.srv.on_request(*dm.request_frame(dm.PGN_DM11, 0x80, 0xFF))
    e.bad.clear()
    e.run(10)
    assert e.mem.status_of("P1_SIGNAL_ERROR") == 0x50          # cleared, not yet tested again
    assert e.dms()[-1][1].dtcs == ()                              # and DM1 says so at once
    # a PGN it does not serve, asked of it alone: NACK; asked of all: silence
    e.sent.clear()
    assert e.srv.on_request(*dm.request_frame(0xFEE5, 0x80, ECU))
    assert not e.srv.on_request(*dm.request_frame(0xFEE5, 0x80, 0xFF))
    assert not e.srv.on_request(*dm.request_frame(dm.PGN_DM2, 0x80, 0x30))   # another ECU's
    nack = [d for _, fid, d in e.sent if dm.pgn_of(fid) == 0xE800]
    assert nack == [bytes([1, 0xFF, 0xFF, 0xFF, 0x80, 0xE5, 0xFE, 0x00])] and e.srv.nacks == 1


# ---- the description ------------------------------------------------------------------
@pytest.mark.parametrize("entry, place, problem", [
    ("{number: 0x1B1086, channel: p1, fault: signal_error, spn: 520192}",
     "dtcs.A.fmi", "None must be an integer 0x0..0x1F"),
    ("{number: 0x1B1086, channel: p1, fault: signal_error, spn: 600000, fmi: 19}",
     "dtcs.A.spn", "600000 must be an integer 0x1..0x7FFFF"),
    ("{number: 0x1B1086, channel: p1, fault: signal_error, spn: 520192, fmi: 19, lamp: blue}",
     "dtcs.A.lamp", "'blue' must be one of amber, red, protect, mil"),
    ("{number: 0x1B1086, channel: p1, fault: signal_eror, spn: 520192, fmi: 19}",
     "dtcs.A.fault", "'signal_eror' must be one of open_wire, short, out_of_range, stale, "
                     "signal_error"),
])
def test_a_dtcs_spn_fmi_and_lamp_are_checked_at_load(tmp_path, entry, place, problem):
    p = tmp_path / "d.yaml"
    p.write_text(f"software_version: x\ndtcs:\n  A: {entry}\n")
    with pytest.raises(DescriptionError) as e:
        load_description(p)
    assert str(e.value) == f"{p}: {place}: {problem}"


def test_two_dtcs_with_one_spn_and_fmi_are_refused(tmp_path):
    p = tmp_path / "d.yaml"
    p.write_text("software_version: x\ndtcs:\n"
                 "  A: {number: 1, channel: p1, fault: stale, spn: 520192, fmi: 9}\n"
                 "  B: {number: 2, channel: p2, fault: stale, spn: 520192, fmi: 9}\n")
    with pytest.raises(DescriptionError, match=r"dtcs\.B\.fmi: SPN 520192 FMI 9 is also DTC A$"):
        load_description(p)


# ---- the bench's reading of the traffic -----------------------------------------------
def test_uds_messages_are_put_back_together_and_decoded():
    sec = load_profile("forklift").diagnostics
    desc = load_description(PROFILE_DIR / "forklift_diag.yaml")
    tr = DiagTrace(uds=sec, description=desc)
    # a request in one frame, a 29-byte answer in a first frame and 4 consecutive frames
    assert tr.take(0x7E0, False, bytes([3, 0x22, 0xF1, 0x95]) + b"\xcc" * 4, 1.0) == (
        [(TOPIC_UDS, decode_uds(bytes([0x22, 0xF1, 0x95]), "request", 0x7E0, desc))], True)
    ans = bytes([0x62, 0xF1, 0x95]) + b"HIL-REF-CTL forklift 0.1.0"
    frames = [bytes([0x10, len(ans)]) + ans[:6]]
    for i in range(1, 5):
        frames.append(bytes([0x20 | i]) + ans[6 + 7 * (i - 1): 6 + 7 * i])
    got = [tr.take(0x7E8, False, f, 1.0) for f in frames]
    assert [g[0] for g in got[:-1]] == [[]] * 4
    (topic, rec), = got[-1][0]
    assert topic == TOPIC_UDS and rec["service"] == "ReadDataByIdentifier" and rec["positive"]
    assert rec["dids"] == ["0xF195"] and rec["values"] == {"software_version": "HIL-REF-CTL forklift 0.1.0"}
    # the tester's flow control is passed over; a negative response names its code
    assert tr.take(0x7E0, False, bytes([0x30, 0, 0]), 1.0) == ([], True)
    (_, neg), = tr.take(0x7E8, False, bytes([3, 0x7F, 0x22, 0x31]), 1.0)[0]
    assert (neg["sid"], neg["positive"], neg["nrc"], neg["nrc_name"]) == (
        0x22, False, 0x31, "RequestOutOfRange")
    (_, dtcs), = tr.take(0x7E8, False, bytes([7, 0x59, 0x02, 0x7F, 0x1A, 0x20, 0x13, 0x2F]), 1.0)[0]
    assert dtcs["subfunction"] == 2 and dtcs["dtcs"] == ["0x1A2013:2F"]
    # a jump in the consecutive frames' sequence drops the message
    tr.take(0x7E8, False, frames[0], 2.0)
    assert tr.take(0x7E8, False, frames[2], 2.0) == ([], True)
    assert tr.report()["isotp_broken"] == 1
    assert tr.take(0x123, False, b"\x00", 2.0) is None             # not diagnostic


def test_dm_traffic_of_any_ecu_is_decoded_and_a_request_goes_on():
    tr = DiagTrace(j1939=True)
    one = dm.dm_frames(dm.PGN_DM1, 0x33, dm.encode_dm([(1234, 5, 2)], {"amber": 1}))
    (topic, rec), = tr.take(*one[0][:1], True, one[0][1], 0.5)[0]
    assert topic == TOPIC_DM and rec["dm"] == "DM1" and rec["source_address"] == 0x33
    assert rec["dtcs"] == [{"spn": 1234, "fmi": 5, "oc": 2}] and rec["changed"]
    assert not tr.take(one[0][0], True, one[0][1], 1.5)[0][0][1]["changed"]   # the same again
    recs, consumed = tr.take(*dm.request_frame(dm.PGN_DM2, 0x80, 0x33)[:1], True,
                             dm.request_frame(dm.PGN_DM2, 0x80, 0x33)[1], 2.0)
    assert consumed is False and recs[0][1]["dm"] == "request" and recs[0][1]["pgn"] == "DM2"
    assert recs[0][1]["destination"] == 0x33
    fid, data = dm.request_frame(0xFEE5, 0x80, 0x33)
    assert tr.take(fid, True, data, 2.0) is None                   # not a DM: not ours


# ---- the scenario step ----------------------------------------------------------------
def _scenario(tmp_path, step):
    from hil.testing.scenario import load_scenario
    p = tmp_path / "s.hil.yaml"
    p.write_text(textwrap.dedent(f"""\
        profile: wheel_loader_j1939
        duration: 2.0
        steps:
          - {step}
        """))
    return p, load_scenario


@pytest.mark.parametrize("step, where, problem", [
    ("expect: {dm1: {spn: 520199, fmi: 19}, within: 1.0}", "steps[0].expect.dm1",
     "SPN 520199 FMI 19: not a DTC of profile wheel_loader_j1939 (SPN/FMI: 520192/9 (P1_STALE)"),
    ("expect: {dm1: {spn: 520192, fmi: 32}, within: 1.0}", "steps[0].expect.dm1.fmi",
     "32 must be an integer 0..31"),
    ("expect: {dm1: {spn: 520192, fm: 19}, within: 1.0}", "steps[0].expect.dm1.fm",
     "unknown key (known: spn, fmi, source_address)"),
    ("expect: {dm1: {spn: 520192, fmi: 19}, after: 1.5, within: 1.0}", "steps[0].expect.within",
     "after + within: 2.5 s is after the end"),
])
def test_a_scenario_dm1_step_is_checked_at_collection(tmp_path, step, where, problem):
    from hil.testing.scenario import ScenarioError
    p, load = _scenario(tmp_path, step)
    with pytest.raises(ScenarioError) as e:
        load(p)
    assert str(e.value).startswith(f"{p}: {where}: {problem}"), str(e.value)
    ok, _ = _scenario(tmp_path, "expect: {dm1: {spn: 520192, fmi: 19}, within: 1.0}")
    assert load(ok).expects[0]["kind"] == "dm1"


# ---- a lockstep bench: the MCAP topics on the plant's clock -----------------------------
def test_the_bench_logs_uds_and_dm_messages_decoded_on_the_plants_clock(tmp_path):
    """One lockstep bench on the wheel loader's J1939 contract (about 10 s, most of it the
    two processes' start): a UDS read and an open wire; the run's MCAP holds every UDS
    request and response and every DM1 on their topics, at the bench time they passed."""
    from hil.io.mcap_read import read_mcap
    from hil.testing.bench import BenchSpec, HilBench
    with HilBench(BenchSpec(profile="wheel_loader_j1939"), tmp_path / "hil") as b:
        b.run_for(0.5)
        assert b.uds.read_data_by_identifier(0xF195).service_data.values[0xF195] \
            == "HIL-REF-CTL wheel loader 0.1.0"
        with pytest.raises(NegativeResponseException):
            b.uds.change_session(0x02)      # programming: not served, NRC 0x12
        b.run_for(0.1)              # the bridge reads the held frames at t = 0.5 s
        b.fault("p1", "open_wire")
        b.run_for(0.4)
    log = read_mcap(tmp_path / "hil" / "run.mcap", topics=[TOPIC_UDS, TOPIC_DM])
    uds = [r for _, r in log.messages[TOPIC_UDS]]
    assert [(r["direction"], r["service"], r["positive"], r["nrc"]) for r in uds] == [
        ("request", "ReadDataByIdentifier", True, 0),
        ("response", "ReadDataByIdentifier", True, 0),
        ("request", "DiagnosticSessionControl", True, 0),
        ("response", "DiagnosticSessionControl", False, 0x12)]
    assert uds[0]["dids"] == ["0xF195"] and uds[2]["subfunction"] == 2
    assert uds[1]["values"] == {"software_version": "HIL-REF-CTL wheel loader 0.1.0"}
    assert uds[3]["nrc_name"] == "SubFunctionNotSupported"
    # on the plant's clock: the log time is the record's t, the bench held at 0.5 s
    for (t_ns, r) in log.messages[TOPIC_UDS]:
        assert t_ns == round(r["t"] * 1e9) and 0.5 <= r["t"] <= 0.502
    dms = [(t_ns * 1e-9, r) for t_ns, r in log.messages[TOPIC_DM] if r["dm"] == "DM1"]
    assert dms[0][1]["dtcs"] == [] and dms[0][0] < 0.01            # at start, none
    hit = [(t, r) for t, r in dms if r["dtcs"]]
    assert hit and hit[0][1]["dtcs"] == [{"spn": 520192, "fmi": 19, "oc": 1}]
    assert hit[0][1]["source_address"] == 0x27 and 0.6 < hit[0][0] < 0.65


def test_the_debounce_counts_results_of_a_10_ms_tick_frame_and_confirms_in_time():
    """On the J1939 contract the tick frame comes every 10 ms: the 20 ms fail debounce is two
    results, the 100 ms confirmation 100 ms of bench time (not 20 or 100 results)."""
    mem = DtcMemory(DESC, 1e-3, every=10)
    name = "P1_SIGNAL_ERROR"
    for i, k in enumerate(range(1000, 1200, 10)):
        mem.evaluate(k, {("p1", "signal_error"): True}, lambda ch: [])
        st = mem.status_of(name)
        if k == 1000:
            assert not st & 1                        # one bad result: not yet failed
        if k == 1010:
            assert st & 1 and not st & 8             # the second: failed, not confirmed
        if k == 1100:
            assert not st & 8                        # 90 ms after it failed
        if k == 1110:
            assert st & 8                            # 100 ms: confirmed
