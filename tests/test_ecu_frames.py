"""Every frame of the ECU's DBC read (issue 24): the frames the mapping does not bind and the
unmapped signals of command frames decoded in the DBC's units, read and kept through the
control socket (``ecu.FRAME.SIGNAL``), logged on ``/ecu/FRAME``; each ECU frame timed against
its GenMsgCycleTime (``assert_cycle_time``); the watchdog per command frame as a time; the
ECU team's DBC attached to the MCAP as given; ``hil contract check``'s warnings."""

from __future__ import annotations

import dataclasses

import json
import subprocess
import threading
import time
import uuid
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from hil.procs import hil_command
from hil.profiles import PROFILE_DIR, load_profile
from hil.contract import e2e
from hil.contract.dbc import contract_for
from hil.errors import HilError
from hil.runtime.bridge import STATE_ACTIVE, STATE_SAFE, Bridge
from hil.runtime.spec import RunSpec
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.ecu_frames import INTERVALS_KEPT, EcuFrameReader
from hil.runtime.busio import BusIO
from hil.runtime.ecu_frames import EcuFrames
from hil.testing.bench import BenchSpec, HilAssertion, HilBench

import bridge_tiny

ROOT = Path(__file__).resolve().parent.parent
DBC = PROFILE_DIR / "forklift_ecu.dbc"
DTC_P_PUMP_OVER_RANGE = 0x56301C       # forklift_ecu.dbc's VAL_ table: p_pump_over_range
PHASE_FAULT, MODE_AUTO, MODE_ERROR = 7, 2, 15


def _ecu_profile(tmp_path, edit=None) -> Path:
    """forklift_ecu with the DBC beside the shipped one, ``edit`` applied to the mapping.
    The bench tests leave HIL_PUMP_DIAG out of the mapping: it carries p_pump and p_cyl in a
    second form, which the control path's history could not record when this was written
    (issue 24's first item, fixed on its own); it is the bench's frame, so it is not read."""
    raw = yaml.safe_load((PROFILE_DIR / "forklift_ecu.yaml").read_text())
    raw["contract"]["file"] = str(DBC)
    if edit:
        edit(raw)
    p = tmp_path / "fe.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


def _no_pump_diag(raw):
    del raw["contract"]["frames"]["HIL_PUMP_DIAG"]


# ---- the contract: which frames are the ECU's ------------------------------------------------
def test_the_ecu_frames_of_forklift_ecu_are_its_command_and_its_diagnosis():
    c = contract_for(load_profile("forklift_ecu"), warn=None)
    db = cantools.database.load_file(str(DBC))
    got = {e.name: e for e in c.ecu_frames}
    # every message the VCU sends, none the bench sends
    assert set(got) == {m.name for m in db.messages if "VCU" in m.senders}
    assert got["LIFT_CTRL_REQ"].command is c.frame("LIFT_CTRL_REQ")
    diag = got["VCU_LIFT_DIAG"]
    assert diag.command is None and diag.cycle_ms == 100.0 and diag.dlc == 4
    # decoded with the DBC's own message: rpm, not the bench's rad/s
    assert got["LIFT_CTRL_REQ"].message.get_signal_by_name("PumpMotSpdReq").unit == "rpm"
    assert [e.name for e in c.ecu_own] == ["VCU_LIFT_DIAG"]


# ---- the reader: decode, history, timing -----------------------------------------------------
def _diag_msg(c, phase, dtc):
    m = next(e for e in c.ecu_own).message
    return can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                       data=m.encode({"VcuLiftPhase": phase, "VcuActiveDtc": dtc}))


def test_timing_against_the_cycle_time_jitter_missed_and_bursts():
    """Arrivals (lockstep stamps) at 0, 100, 200, 400 (one missed), 401 (a burst), 500 ms
    and 612 ms: the intervals 100, 100, 200, 1, 99, 112 ms against the DBC's 100 ms."""
    c = contract_for(load_profile("forklift_ecu"), warn=None)
    ef = EcuFrames(c, 1e-3, mode="fast")
    for k in (0, 100, 200, 400, 401, 500, 612):
        msg = _diag_msg(c, 3, 0)
        ef.take(msg, k * 1_000_000)
        ef.apply(msg, k, k * 1_000_000)
    t = ef.timing()["VCU_LIFT_DIAG"]
    jit = np.abs(np.array([100, 100, 200, 1, 99, 112]) - 100.0)
    assert t["frames"] == 7 and t["accepted"] == 7 and t["cycle_ms"] == 100.0
    assert t["missed"] == 1 and t["bursts"] == 1
    assert t["jitter_max_ms"] == 100.0 and t["jitter_p50_ms"] == pytest.approx(np.percentile(jit, 50))
    assert t["jitter_p99_ms"] == pytest.approx(np.percentile(jit, 99))
    assert t["interval_mean_ms"] == pytest.approx(612 / 6) and t["interval_min_ms"] == 1.0
    assert ef.timing()["LIFT_CTRL_REQ"]["frames"] == 0


def test_history_holds_each_frame_from_the_cycle_that_took_it():
    c = contract_for(load_profile("forklift_ecu"), warn=None)
    ef = EcuFrames(c, 1e-3, mode="fast", history_s=10.0)
    for k, dtc in ((5, 0), (105, DTC_P_PUMP_OVER_RANGE)):
        msg = _diag_msg(c, 3, dtc)
        got = ef.apply(msg, k, k * 1_000_000)          # taken in the cycle (no thread)
        assert got is not None and got[1]["VcuActiveDtc"] == dtc
    h = ef.history("ecu.VCU_LIFT_DIAG.VcuActiveDtc", [0, 4, 5, 104, 105, 300])
    assert np.isnan(h[0]) and np.isnan(h[1])
    assert h[2:] == [0.0, 0.0, float(DTC_P_PUMP_OVER_RANGE), float(DTC_P_PUMP_OVER_RANGE)]
    assert ef.current()["ecu.VCU_LIFT_DIAG.VcuActiveDtc"] == DTC_P_PUMP_OVER_RANGE
    # a frame of the wrong length is not read (counted), its values do not change
    bad = can.Message(arbitration_id=0xC2, data=bytes(3), is_extended_id=False)
    assert ef.apply(bad, 200, 200_000_000) is None
    assert ef.timing()["VCU_LIFT_DIAG"]["unreadable"] == {"dlc": 1}
    assert ef.current()["ecu.VCU_LIFT_DIAG.VcuActiveDtc"] == DTC_P_PUMP_OVER_RANGE


def test_the_receive_thread_decodes_the_ecu_frames():
    """With the bus I/O threads the ECU's frames are decoded in the receive thread, before
    the cycle takes them: the cycle only applies the values."""
    c = contract_for(load_profile("forklift_ecu"), warn=None)
    chan = f"t-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    peer = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    ef = EcuFrames(c, 1e-3)
    where = []
    reader = ef.readers[0xC2]
    orig = reader.decode
    reader.decode = lambda m: (where.append(threading.current_thread().name), orig(m))[1]
    io = BusIO(bus, ecu=ef)
    io.start()
    try:
        peer.send(_diag_msg(c, 4, DTC_P_PUMP_OVER_RANGE))
        end = time.monotonic() + 5
        while not io.rx and time.monotonic() < end:
            time.sleep(0.005)
        assert where == ["hil-rx"] and len(ef.pending) == 1
        msg = io.rx.popleft()
        got = ef.apply(msg, 1, 1_000_000)
        assert where == ["hil-rx"]                       # not decoded again in the cycle
        assert got[1] == {"VcuLiftPhase": 4.0, "VcuActiveDtc": float(DTC_P_PUMP_OVER_RANGE)}
        assert reader.arrivals == 1 and not ef.pending
    finally:
        io.stop()
        peer.shutdown()
        bus.close()


# ---- the watchdog: per command frame, a time -----------------------------------------------
def _tiny_bridge(frames_edit=None):
    spec = json.loads(json.dumps(bridge_tiny.BRIDGE))
    if frames_edit:
        frames_edit(spec["frames"])
    from hil.contract.dbc import build_contract
    c = build_contract("tiny", spec, inputs=bridge_tiny.MODEL.inputs,
                       outputs=bridge_tiny.MODEL.outputs, channels=None)
    chan = f"t-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(RunSpec.from_section(spec, "tiny"), mode="fast", realtime_setup=False), bus)
    ecu = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    return br, ecu, bus, c.frame("T_Cmd")


def _cmd(ecu, f, sender, speed=100.0):
    data = bytearray(f.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 1,
                                       "speed_ref": speed}, scaling=True, strict=False))
    sender.protect(data)
    ecu.send(can.Message(arbitration_id=f.frame_id, data=data, is_extended_id=False))


@pytest.mark.parametrize("watchdog_ms, cycles", [(None, 20), (7, 7), (7.5, 8)])
def test_the_watchdog_is_a_time_per_command_frame(watchdog_ms, cycles):
    """bridge.frames.T_Cmd.watchdog_ms: the frame's own watchdog time (rounded up to whole
    bench cycles); without it the profile's watchdog_cycles of the frame's cycles (20)."""
    def edit(frames):
        if watchdog_ms is not None:
            frames["T_Cmd"]["watchdog_ms"] = watchdog_ms
    br, ecu, bus, f = _tiny_bridge(edit)
    try:
        sender = e2e.Sender(f.frame_id)
        for _ in range(5):
            _cmd(ecu, f, sender)
            br.step_cycle()
        assert br.state == STATE_ACTIVE
        k_last = br.pacer.k - 1
        for _ in range(cycles - 1):
            br.step_cycle()
            assert br.state == STATE_ACTIVE
        br.step_cycle()
        assert br.state == STATE_SAFE
        ev = br.events[-1]
        assert ev["kind"] == "watchdog" and ev["k"] == k_last + cycles
        assert ev["frame"] == "T_Cmd" and ev["watchdog_s"] == pytest.approx(cycles * 1e-3)
        assert br.summary()["watchdog_s"] == {"T_Cmd": pytest.approx(cycles * 1e-3)}
        # the command frame is an ECU frame: every signal read, in the DBC's units
        assert br.ecu.current()["ecu.T_Cmd.speed_ref"] == pytest.approx(100.0)
        assert br.summary()["ecu_frames"]["T_Cmd"]["frames"] == 5
    finally:
        ecu.shutdown()
        bus.close()


def test_a_watchdog_on_a_sensor_frame_is_refused(tmp_path):
    def edit(raw):
        raw["contract"]["frames"]["HIL_LIFT_SENS"]["watchdog"] = {"value": 50, "unit": "ms"}
    p = _ecu_profile(tmp_path, edit)
    with pytest.raises(HilError, match=r"contract.frames.HIL_LIFT_SENS.watchdog: only a "
                                       r"command frame has a watchdog"):
        load_profile(str(p))


def test_an_external_command_frame_takes_its_watchdog_time(tmp_path):
    def edit(raw):
        raw["contract"]["frames"]["LIFT_CTRL_REQ"]["watchdog"] = {"value": 35, "unit": "ms"}
    c = contract_for(load_profile(str(_ecu_profile(tmp_path, edit))), warn=None)
    assert c.frame("LIFT_CTRL_REQ").watchdog_s == pytest.approx(0.035)


# ---- through the bench: read, history, assert_cycle_time, the MCAP ---------------------------
def test_the_ecu_s_diagnosis_state_and_timing_through_the_bench(tmp_path):
    """The reference controller on forklift_ecu sends its phase and active DTC in
    VCU_LIFT_DIAG (a frame the mapping does not bind) and its mode in the unmapped VcuMode of
    its command; a short on the pump pressure transmitter (12 V: over range) latches its
    fault. Read, history and the frame timing through the control socket; the MCAP has
    the frames on their topics in the DBC's units and the ECU's DBC as given."""
    p = _ecu_profile(tmp_path, _no_pump_diag)
    out = tmp_path / "bench"
    with HilBench(BenchSpec(profile=str(p)), out) as b:
        b.run_for(1.0)
        v = b.read("ecu.VCU_LIFT_DIAG.VcuLiftPhase", "ecu.VCU_LIFT_DIAG.VcuActiveDtc",
                   "ecu.LIFT_CTRL_REQ.VcuMode", "ecu.LIFT_CTRL_REQ.PumpMotSpdReq",
                   "cmd.speed_ref")
        assert v["ecu.VCU_LIFT_DIAG.VcuLiftPhase"] == 1          # lift
        assert v["ecu.VCU_LIFT_DIAG.VcuActiveDtc"] == 0
        assert v["ecu.LIFT_CTRL_REQ.VcuMode"] == MODE_AUTO
        # the DBC's unit, rpm (0.25 rpm a bit), where the bench's command is rad/s
        rpm = v["cmd.speed_ref"] * 60 / (2 * np.pi)
        assert v["ecu.LIFT_CTRL_REQ.PumpMotSpdReq"] == pytest.approx(rpm, abs=0.125 + 1e-9)
        assert v["ecu.LIFT_CTRL_REQ.PumpMotSpdReq"] > 1000
        b.fault("p_pump", "short")
        b.run_for(0.5)
        v = b.read("ecu.VCU_LIFT_DIAG.VcuLiftPhase", "ecu.VCU_LIFT_DIAG.VcuActiveDtc",
                   "ecu.LIFT_CTRL_REQ.VcuMode")
        assert v == {"ecu.VCU_LIFT_DIAG.VcuLiftPhase": PHASE_FAULT,
                     "ecu.VCU_LIFT_DIAG.VcuActiveDtc": DTC_P_PUMP_OVER_RANGE,
                     "ecu.LIFT_CTRL_REQ.VcuMode": MODE_ERROR}
        h = b.history("ecu.VCU_LIFT_DIAG.VcuActiveDtc")
        assert len(h) == 1500 and np.isnan(h.v[0])
        first = float(h.t[np.flatnonzero(h.v == DTC_P_PUMP_OVER_RANGE)[0]])
        # the stand-in latches after 5 ms and says so in its next 100 ms diagnosis frame;
        # the frame of tick 1100 (t = 1.1 s) is taken one cycle later
        assert first == pytest.approx(1.101, abs=1e-9)
        assert (h.window(0.001, first - 0.001).v == 0).all()
        m = b.history("ecu.LIFT_CTRL_REQ.VcuMode")
        assert set(m.window(0.02, 1.0).v) == {MODE_AUTO}
        # each ECU frame at its DBC cycle time; lockstep: exactly
        tm = b.assert_cycle_time("LIFT_CTRL_REQ", 0.010, jitter=0.0005)
        assert tm["frames"] == 150 and tm["missed"] == 0 and tm["jitter_max_ms"] == 0.0
        assert b.assert_cycle_time("VCU_LIFT_DIAG", 0.100, jitter=0.0005)["frames"] == 15
        with pytest.raises(HilAssertion, match=r"LIFT_CTRL_REQ: cycle 20 ms \+- 2 ms: the DBC "
                                               r"gives it 10 ms"):
            b.assert_cycle_time("LIFT_CTRL_REQ", 0.020, jitter=0.002)
        with pytest.raises(HilError, match="HIL_LIFT_SENS: not a frame the ECU sends .the "
                                           "ECU sends LIFT_CTRL_REQ, VCU_LIFT_DIAG."):
            b.assert_cycle_time("HIL_LIFT_SENS", 0.010, jitter=0.001)
    summary = json.loads((out / "bridge.json").read_text())
    assert summary["ecu_frames"]["VCU_LIFT_DIAG"]["mapped"] is False
    assert summary["frames"]["unknown_ids"] == 0          # the diagnosis frame is known
    with open(out / "run.mcap", "rb") as fh:
        r = make_reader(fh)
        att = {a.name: a for a in r.iter_attachments()}
        assert att["ecu/forklift_ecu.dbc"].data == DBC.read_bytes()
        assert att["ecu/forklift_ecu.dbc"].media_type == "text/x-dbc"
        assert "VCU_LIFT_DIAG" not in att["forklift_ecu.dbc"].data.decode()     # the SI form: mapped only
        diag, timing, cmd = [], [], []
        for _s, ch, msg in r.iter_messages(topics=["/ecu/VCU_LIFT_DIAG", "/ecu/timing",
                                                   "/ecu/LIFT_CTRL_REQ"]):
            {"/ecu/VCU_LIFT_DIAG": diag, "/ecu/timing": timing,
             "/ecu/LIFT_CTRL_REQ": cmd}[ch.topic].append((msg.log_time, json.loads(msg.data)))
    assert len(diag) == 15 and diag[-1][1]["VcuActiveDtc"] == DTC_P_PUMP_OVER_RANGE
    assert diag[-1][1]["VcuLiftPhase"] == PHASE_FAULT
    assert max(c[1]["PumpMotSpdReq"] for c in cmd) > 1000          # rpm, the DBC's unit
    assert timing[-1][1]["frames"]["LIFT_CTRL_REQ"]["missed"] == 0


def test_a_scenario_expects_on_the_ecu_s_diagnosis(tmp_path):
    """A YAML scenario's expectations read ``ecu.FRAME.SIGNAL`` as any other signal."""
    p = _ecu_profile(tmp_path, _no_pump_diag)
    sc = tmp_path / "dtc.hil.yaml"
    sc.write_text(f"""
name: a short on the pump transmitter sets its DTC
profile: {p}
duration: 1.3
steps:
  - {{at: 1.0, fault: {{channel: p_pump, kind: short}}}}
  - expect: {{signal: ecu.VCU_LIFT_DIAG.VcuActiveDtc, equals: {DTC_P_PUMP_OVER_RANGE}, after: 1.0, within: 0.15}}
  - expect: {{signal: ecu.LIFT_CTRL_REQ.VcuMode, band: [2, 2], from: 0.02, to: 1.0}}
""")
    r = subprocess.run(hil_command("test", str(sc)), cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    # and red when the DTC is not the one expected
    sc.write_text(sc.read_text().replace(str(DTC_P_PUMP_OVER_RANGE), "5648403"))
    r = subprocess.run(hil_command("test", str(sc)), cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode != 0 and "ecu.VCU_LIFT_DIAG.VcuActiveDtc" in r.stdout


# ---- hil contract check ------------------------------------------------------------------
def _check(p) -> subprocess.CompletedProcess:
    return subprocess.run(hil_command("contract", "check", "--profile", str(p)), cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_contract_check_lists_the_ecu_s_frames_data_ids_and_warns(tmp_path):
    r = _check("forklift_ecu")
    assert r.returncode == 0, r.stderr
    out = r.stdout.splitlines()
    head = next(ln for ln in out if ln.startswith("LIFT_CTRL_REQ "))
    assert "e2e ours, data id 0x00C1 (the frame id)" in head
    # the ECU's frames with their share of the bus at 1 Mbit/s: 135 bits x 100/s, 95 x 10/s
    cmd = next(ln for ln in out if ln.strip().startswith("LIFT_CTRL_REQ") and "kbit/s" in ln
               and "mapped" in ln)
    diag = next(ln for ln in out if ln.strip().startswith("VCU_LIFT_DIAG"))
    assert "13.50 kbit/s, 1.35 % of the bus" in cmd
    assert "the ECU's own, not mapped" in diag and "0.95 kbit/s, 0.10 % of the bus" in diag
    assert "signals VcuLiftPhase, VcuActiveDtc" in diag
    # an unsigned mV signal cannot carry the open wire's -1 V: sent as 0 V, a good 0 bar
    warn = [ln for ln in out if ln.startswith("hil: warning:")]
    assert len(warn) == 1 and "HIL_LIFT_SENS.PumpPress_mV: its range 0..10 V cannot carry an " \
                              "open wire of channel p_pump (-1 V): it is sent as 0 V" in warn[0]
    assert "the fault is hidden" in warn[0]

    def edit(raw):
        f = raw["contract"]["frames"]
        del f["LIFT_CTRL_REQ"]["signals"]["LiftValveReq"]
        del f["HIL_LIFT_SENS"]["signals"]["HilTick"]
    r = _check(_ecu_profile(tmp_path, edit))
    warn = [ln for ln in r.stdout.splitlines() if ln.startswith("hil: warning:")]
    assert any("plant input valve_open: no command frame maps it; it stays at its safe "
               "value 0 all run" in w for w in warn), r.stdout
    assert any("no sensor frame carries the bench tick" in w for w in warn), r.stdout


@pytest.mark.parametrize("profile, text", [
    ("forklift_fd", "LIFT_CTRL_FD       0x0C1 FD     ECU -> bench  12 B      10 ms  e2e profile5, "
                    "data id 0x{:04X}"),
    ("wheel_loader_j1939", "e2e profile2, data id"),
    ("forklift", "e2e ours, data id 0x0100 (the frame id)")])
def test_contract_check_prints_each_frame_s_e2e_data_id(profile, text):
    prof = load_profile(profile)
    if profile == "forklift_fd":
        text = text.format(prof.contract.frames["LIFT_CTRL_FD"].data_ids[0])
    r = _check(profile)
    assert r.returncode == 0 and text in r.stdout, r.stdout


def test_the_hil_bench_fixture_asserts_the_diagnosis_and_an_ecu_without_detection_fails(
        pytester, tmp_path):
    """Through the plugin's hil_bench fixture: the DTC and the frame timing asserted; the
    same test against an ECU whose input fault detection is off fails on the DTC."""
    p = _ecu_profile(tmp_path, _no_pump_diag)
    pytester.makepyfile(test_dtc=f"""
        import pytest

        def _dtc(hil_bench):
            hil_bench.at(1.0, "fault", "p_pump", "short")
            hil_bench.run_for(1.3)
            hil_bench.assert_within("ecu.VCU_LIFT_DIAG.VcuActiveDtc",
                                    lambda w: w == {DTC_P_PUMP_OVER_RANGE}, after=1.0,
                                    within=0.15, what="DTC p_pump_over_range")
            hil_bench.assert_cycle_time("LIFT_CTRL_REQ", 0.010, jitter=0.0005)

        @pytest.mark.hil(profile={str(p)!r})
        def test_dtc(hil_bench):
            _dtc(hil_bench)

        @pytest.mark.hil(profile={str(p)!r}, ecu_args=["--no-fault-detection"])
        def test_dtc_without_detection(hil_bench):
            _dtc(hil_bench)
    """)
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    r.assert_outcomes(passed=1, failed=1)
    r.stdout.fnmatch_lines(["*FAILED test_dtc.py::test_dtc_without_detection*"])
    r.stdout.fnmatch_lines(["*ecu.VCU_LIFT_DIAG.VcuActiveDtc: DTC p_pump_over_range did not "
                            "hold within 150 ms*"])


def test_the_stand_in_writes_only_unmapped_signals_of_frames_the_ecu_sends():
    from hil.ecu.controller import status_plan
    c = contract_for(load_profile("forklift_ecu"), warn=None)
    own, cmd = status_plan(c, {"VCU_LIFT_DIAG.VcuActiveDtc": "dtc",
                               "LIFT_CTRL_REQ.VcuMode": "mode"}, 1e-3, "p.yaml")
    assert [(o[0].name, o[1]) for o in own] == [("VCU_LIFT_DIAG", 100)]   # every 100 ticks
    assert [s[0] for s in own[0][3]] == ["VcuActiveDtc"]
    assert [s[0] for s in cmd[0xC1]] == ["VcuMode"] and cmd[0xC1][0][2]["Error"] == 15
    assert status_plan(c, {}, 1e-3, "p.yaml") == ([], {})       # named by nobody: not sent
    with pytest.raises(HilError, match=r"^p.yaml: contract.controller.LIFT_CTRL_REQ."
                                       r"PumpMotSpdReq: PumpMotSpdReq is mapped"):
        status_plan(c, {"LIFT_CTRL_REQ.PumpMotSpdReq": "mode"}, 1e-3, "p.yaml")
    with pytest.raises(HilError, match=r"HIL_LIFT_SENS is not a frame the ECU sends"):
        status_plan(c, {"HIL_LIFT_SENS.ForkPos": "phase"}, 1e-3, "p.yaml")


def test_a_frame_s_timing_runs_over_the_whole_run_in_bounded_memory():
    """A long run keeps a ring of the last INTERVALS_KEPT intervals for the jitter
    percentiles, and counts, mean, min, max, missed cycles and bursts over every one: a
    missed cycle and a burst early in the run stay counted after the ring has moved on."""
    c = contract_for(load_profile("forklift_ecu"), warn=None)
    ef = next(e for e in c.ecu_frames if e.cycle_ms)
    r = EcuFrameReader(ef, 10)
    T = int(round(ef.cycle_ms * 1e6))
    t = 0
    r.stamp(t)
    for d in [3 * T, T // 4] + [T] * (INTERVALS_KEPT + 100):   # two cycles missed, a burst
        t += d
        r.stamp(t)
    tm = r.timing()
    assert len(r.intervals) == INTERVALS_KEPT
    assert tm["frames"] == INTERVALS_KEPT + 103
    assert tm["missed"] == 2 and tm["bursts"] == 1
    assert tm["interval_max_ms"] == round(3 * T / 1e6, 4)
    assert tm["interval_min_ms"] == round(T / 4 / 1e6, 4)
    assert tm["jitter_max_ms"] == round(2 * T / 1e6, 4) and tm["jitter_p99_ms"] == 0.0
    assert tm["interval_mean_ms"] == round(t / (INTERVALS_KEPT + 102) / 1e6, 4)
