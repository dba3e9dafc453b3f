"""The ECU team's own contract (hil.contract.external): the forklift behind
profiles/forklift_ecu.dbc, a DBC written with other names, Motorola signals, other
scalings (rpm, 0.1 bar, mV, kW, 0.1 mm), a float, a choice, a multiplexed status frame,
10 ms and 100 ms frames and a 29-bit id.

Checked: the mapping's problems, one line each; the bytes on the wire are cantools' encoding
of the ECU's own message (the bench's SI view changes only the units); the AUTOSAR E2E
profiles against cantools' functions; each command frame's watchdog from its cycle time;
``hil contract check``; and the lift-hold-lower cycle closed through it, lockstep, over
udp_multicast between two processes, and for the CAN FD and J1939 contracts the same over
SocketCAN's vcan0 (MTU 72: FD frames), which exists only where the kernel has CAN: on this
project's machines in the qemu guest, by hand (tests/vcan/guest_job_contracts.sh; not in
CI's guest run). Without vcan0 those skip; HIL_REQUIRE_VCAN=1 makes that a failure."""

from __future__ import annotations

import dataclasses

import json
import math
import os
import random
import shutil
import signal
import subprocess
import time
import uuid
from pathlib import Path

import can
import numpy as np
import cantools
import pytest
import yaml
from cantools.autosar import end_to_end as ae2e

from hil.procs import free_udp_port, hil_command
from hil.profiles import PROFILE_DIR, load_profile
from hil.config.units import UNITS
from hil.contract import e2e
from hil.contract.busload import bus_load, frame_bits
from hil.contract.dbc import contract_for, profile_channels
from hil.contract.endpoint import Endpoint
from hil.contract.model import SignalKind
from hil.errors import HilError

ROOT = Path(__file__).resolve().parent.parent
DBC = PROFILE_DIR / "forklift_ecu.dbc"
SCALE = float(os.environ.get("HIL_TEST_TIMEOUT_SCALE", "1") or 1)


def _profile(tmp_path, edit=None, dbc_edit=None):
    """A copy of forklift_ecu (YAML and DBC) in tmp_path, edited."""
    raw = yaml.safe_load((PROFILE_DIR / "forklift_ecu.yaml").read_text())
    text = DBC.read_text()
    if dbc_edit:
        old, new = dbc_edit
        assert old in text
        text = text.replace(old, new)
    (tmp_path / "ecu.dbc").write_text(text)
    raw["contract"]["file"] = "ecu.dbc"
    if edit:
        edit(raw)
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def _problem(tmp_path, **kw) -> str:
    p = _profile(tmp_path, **kw)
    with pytest.raises(HilError) as e:
        contract_for(load_profile(p), warn=None)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


BAD = [
    # (edit of the mapping, edit of the DBC, start of the expected problem after the file)
    (lambda r: r["contract"]["frames"]["HIL_LIFT_SENS"]["signals"].update(
        {"ForkPosition": {"channel": "x_fork", "as": "value"}}), None,
     "contract.frames.HIL_LIFT_SENS.signals.ForkPosition: no such signal in frame HIL_LIFT_SENS"),
    (lambda r: r["contract"]["frames"]["HIL_LIFT_SENS"]["signals"].update(
        {"CylPress": {"input": "speed_ref"}}), None,
     "contract.frames.HIL_LIFT_SENS.signals.CylPress: a plant input belongs in a command frame"),
    (lambda r: r["contract"]["frames"]["LIFT_CTRL_REQ"]["signals"].update(
        {"VcuMode": {"channel": "x_fork"}}), None,
     "contract.frames.LIFT_CTRL_REQ.signals.VcuMode: a channel signal belongs in a sensor frame"),
    (None, ('ForkPos : 7|16@0+ (0.1,0) [0|3000] "mm"', 'ForkPos : 7|16@0+ (0.1,0) [0|2000] "mm"'),
     "contract.frames.HIL_LIFT_SENS.signals.ForkPos: its range 0..2000 mm cannot hold channel "
     "x_fork's span 0..2.9 m"),
    (None, ('PumpPress_cnt : 0|16@1+', 'PumpPress_cnt : 0|12@1+'),
     "contract.frames.HIL_PUMP_DIAG.signals.PumpPress_cnt: its range 0..4095 - cannot hold "
     "channel p_pump's span 0..65535 counts"),
    (None, ('PumpPress_mV : 39|16@0+ (1,0) [0|10000] "mV"', 'PumpPress_mV : 39|16@0+ (1,0) [0|10000] "mA"'),
     "contract.frames.HIL_LIFT_SENS.signals.PumpPress_mV: as volts, but its unit 'mA' is A"),
    (lambda r: r["contract"]["frames"]["HIL_DRIVE_STAT"]["signals"]["MotTrq"].pop("unit"), None,
     "contract.frames.HIL_DRIVE_STAT.signals.MotTrq: unit 'Nm' of ecu.dbc is not one hil knows"),
    (None, ('BA_ "GenMsgCycleTime" BO_ 928 10;', ''),
     "contract.frames.HIL_LIFT_SENS: ecu.dbc gives it no cycle time (GenMsgCycleTime)"),
    (None, ('BA_ "GenMsgCycleTime" BO_ 928 10;', 'BA_ "GenMsgCycleTime" BO_ 928 2000;'),
     "contract.frames.HIL_LIFT_SENS: cycle time 2000 ms is outside 1..1000 ms"),
    (lambda r: r["contract"]["frames"]["HIL_LIFT_SENS"].update({"direction": "command"}), None,
     "contract.frames.HIL_LIFT_SENS.direction: command (ECU -> bench), but ecu.dbc has HIL"),
    (None, ('LiftReq_Ctr : 11|4@0+', 'LiftReq_Ctr : 15|4@0+'),
     "contract.frames.LIFT_CTRL_REQ.signals.LiftReq_Ctr: the ours counter is bits 8..11"),
    (lambda r: r["contract"]["frames"]["LIFT_CTRL_REQ"]["signals"].pop("LiftReq_Chk"), None,
     "contract.frames.LIFT_CTRL_REQ.signals: e2e ours needs the crc signal mapped"),
    (lambda r: r["contract"]["frames"]["HIL_LIFT_SENS"]["signals"].update(
        {"HilTick": {"role": "tick", "unit": "s"}}) or
        r["contract"]["frames"]["HIL_LIFT_SENS"]["signals"].update(
        {"CylPress": {"channel": "p_cyl", "as": "value", "unit": "m"}}), None,
     "contract.frames.HIL_LIFT_SENS.signals.CylPress: unit 'm' is m, but channel p_cyl measures Pa"),
]


@pytest.mark.parametrize("edit, dbc_edit, expected", BAD, ids=[b[2].split(":")[0][-24:] + str(i)
                                                              for i, b in enumerate(BAD)])
def test_a_mapping_problem_is_one_line_naming_the_place(tmp_path, edit, dbc_edit, expected):
    msg = _problem(tmp_path, edit=edit, dbc_edit=dbc_edit)
    assert msg.startswith(f"{tmp_path / 'p.yaml'}: {expected}"), msg


MISSPELT_KINDS = [
    # a role no signal has, a kind key misspelt, a kind of our own frames given as a role
    ({"role": "tik"}, "contract.frames.HIL_LIFT_SENS.signals.HilTick.role: 'tik' must be "
                      "'tick' or 'state' or 'crc' or 'counter'"),
    ({"rol": "tick"}, "contract.frames.HIL_LIFT_SENS.signals.HilTick.rol: unknown key "
                      "(did you mean 'role'?)"),
    ({"role": "channel"}, "contract.frames.HIL_LIFT_SENS.signals.HilTick.role: 'channel' "
                          "must be 'tick' or 'state' or 'crc' or 'counter'"),
]


@pytest.mark.parametrize("binding, expected", MISSPELT_KINDS, ids=["role", "key", "kind-as-role"])
def test_a_misspelt_signal_kind_is_one_line_naming_file_and_place(tmp_path, binding, expected):
    """A signal kind the bench does not know (hil.contract.model.SignalKind) stops the
    profile at load: one line, the file, the dotted place of the binding, the kinds it may
    be; never a contract built with a signal of no kind."""
    def edit(r):
        r["contract"]["frames"]["HIL_LIFT_SENS"]["signals"]["HilTick"] = binding
    p = _profile(tmp_path, edit=edit)
    with pytest.raises(HilError) as e:
        load_profile(p)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg == f"{p}: {expected}", msg


def test_the_shape_of_the_section_is_checked_when_the_profile_loads(tmp_path):
    def edit(r):
        r["contract"]["frames"]["HIL_LIFT_SENS"]["signals"]["ForkPos"] = {"channel": "x_fork",
                                                                           "as": "amps"}
    with pytest.raises(HilError, match=r"contract\.frames\.HIL_LIFT_SENS\.signals\.ForkPos\.as: "
                                       r"'amps' must be 'counts' or 'volts' or 'value'$"):
        load_profile(_profile(tmp_path, edit=edit))

    def edit2(r):
        r["contract"]["frames"]["LIFT_CTRL_REQ"]["signals"]["PumpMotSpdReq"] = {"input": "speed"}
    with pytest.raises(HilError, match=r"PumpMotSpdReq\.input: 'speed' is not an input of rig "
                                       r"'forklift'"):
        load_profile(_profile(tmp_path, edit=edit2))


def test_contract_check_lists_every_problem_one_line_each(tmp_path):
    def edit(r):
        r["contract"]["frames"]["HIL_LIFT_SENS"]["signals"]["ForkPosition"] = {"channel": "x_fork"}
        r["contract"]["frames"]["HIL_DRIVE_STAT"]["signals"]["MotTrq"].pop("unit")
    p = _profile(tmp_path, edit=edit)
    r = subprocess.run(hil_command("contract", "check", "--profile", str(p)), cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    probs = [ln for ln in r.stdout.splitlines() if ln.startswith("problem: ")]
    assert len(probs) == 2, r.stdout
    assert "ForkPosition: no such signal" in probs[0] and "MotTrq: unit 'Nm'" in probs[1]
    assert r.stderr.strip() == f"hil: {p}: contract: 2 problems (listed above)"
    # the good one: the frame set, the bus load, no problem
    r = subprocess.run(hil_command("contract", "check", "--profile", "forklift_ecu"), cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for name in ("LIFT_CTRL_REQ", "HIL_LIFT_SENS", "HIL_DRIVE_STAT", "HIL_PUMP_DIAG"):
        assert name in out
    assert "0x18FF10F9 ext" in out and "multiplexer, pages [0, 1]" in out
    # worst-case bits: 3 standard 8-byte frames (135) and one extended (160): 10 ms and 100 ms
    load = (135 * 100 + 135 * 100 + 135 * 10 + 160 * 10) / 1e6
    assert f"bus load {100 * load:.1f} % of 1000 kbit/s" in out
    assert out.rstrip().endswith("no problem")


def test_hil_dbc_refuses_an_external_contract():
    r = subprocess.run(hil_command("dbc", "--profile", "forklift_ecu"), cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "hil dbc exports the bench's own contract" in r.stderr


@pytest.fixture(scope="module")
def ecu():
    prof = load_profile("forklift_ecu")
    channels = profile_channels(prof)
    return prof, channels, contract_for(prof, channels=channels, warn=None)


def test_the_frame_set_is_the_dbc_s(ecu):
    _prof, _ch, c = ecu
    db = cantools.database.load_file(str(DBC))
    # every message of the DBC is mapped but the VCU's own diagnosis frame, which the bench
    # reads as the ECU's (tests/test_ecu_frames.py)
    assert {f.name for f in c.frames} == {m.name for m in db.messages} - {"VCU_LIFT_DIAG"}
    assert [e.name for e in c.ecu_own] == ["VCU_LIFT_DIAG"]
    for f in c.frames:
        m = db.get_message_by_name(f.name)
        assert f.identity == (m.frame_id, m.is_extended_frame, m.is_fd)
        assert f.cycle_ms == m.cycle_time and f.dlc == m.length
    assert c.frame("HIL_PUMP_DIAG").extended and c.frame("HIL_DRIVE_STAT").multiplexed
    assert c.frame("LIFT_CTRL_REQ").e2e and not c.frame("HIL_LIFT_SENS").e2e


def _dbc_values(msg, rng, page=None):
    vals = {}
    for s in msg.signals:
        if s.is_multiplexer:
            vals[s.name] = page
            continue
        if s.multiplexer_ids and page not in s.multiplexer_ids:
            continue
        if s.choices:
            vals[s.name] = rng.choice(list(s.choices))
            continue
        lo = s.minimum if s.minimum is not None else 0
        hi = s.maximum if s.maximum is not None else 1
        raw = round((rng.uniform(lo, hi) - s.offset) / s.scale)
        vals[s.name] = raw * s.scale + s.offset if not s.conversion.is_float else rng.uniform(lo, hi)
    return vals


def test_the_bench_s_si_view_puts_the_dbc_s_bytes_on_the_wire(ecu):
    """Values in the DBC's units, encoded by cantools with the ECU's message, against the
    same values in SI encoded with the bench's view: the same bytes; and the view decodes
    the ECU's bytes to the SI values."""
    _p, _c, c = ecu
    db = cantools.database.load_file(str(DBC))
    rng = random.Random(3)
    for f in c.frames:
        m = db.get_message_by_name(f.name)
        unit = {s.name: s.unit for s in f.signals}
        pages = sorted({i for s in m.signals for i in (s.multiplexer_ids or ())}) or [None]
        for _ in range(200):
            page = rng.choice(pages)
            vals = _dbc_values(m, rng, page)
            want = m.encode(vals, scaling=True, strict=False)
            si = {}
            for s in m.signals:
                if s.name not in vals:
                    continue
                u = {"Nm": "N*m"}.get(s.unit, s.unit) if s.name in unit and unit[s.name] not in ("-", "counts") else ""
                fac, off = (UNITS[u][1], UNITS[u][2]) if u in UNITS else (1.0, 0.0)
                si[s.name] = vals[s.name] * fac + off
            got = f.message.encode(si, scaling=True, strict=False)
            assert got == want, (f.name, vals)
            back = f.message.decode(want, decode_choices=False)
            for k, v in si.items():
                assert back[k] == pytest.approx(v, rel=1e-6, abs=1e-9), (f.name, k)


def test_motorola_and_choice_signals_decode_as_the_ecu_means_them(ecu):
    _p, _c, c = ecu
    f = c.frame("LIFT_CTRL_REQ")
    ep = Endpoint(f, ["PumpMotSpdReq", "LiftValveReq"])
    snd = Endpoint(f)
    # 1500 rpm, valve Open, by hand in Motorola order: raw 6000 = 0x1770 in bytes 2..3
    p = bytearray(8)
    p[2], p[3] = 0x17, 0x70
    p[4] = 0x01
    e2e.Ours(f.frame_id).write(p, 0)
    assert ep.receive(bytes(p)) == "resync"
    p = bytearray(p)
    e2e.Ours(f.frame_id).write(p, 1)
    assert ep.receive(bytes(p)) is None
    assert ep.values["PumpMotSpdReq"] == pytest.approx(1500 * 2 * math.pi / 60)
    assert ep.values["LiftValveReq"] == 1.0
    # what the ECU stand-in sends for -1000 rpm: cantools reads -1000 rpm back
    data = snd.send({"PumpMotSpdReq": -1000 * 2 * math.pi / 60, "LiftValveReq": 0.0})
    dec = cantools.database.load_file(str(DBC)).get_message_by_name("LIFT_CTRL_REQ").decode(bytes(data))
    assert dec["PumpMotSpdReq"] == pytest.approx(-1000) and dec["LiftValveReq"] == "Closed"


@pytest.mark.parametrize("name, data_ids, n", [("profile2", list(range(0x30, 0x40)), 8),
                                               ("profile5", 0x1234, 8)])
def test_autosar_e2e_is_cantools_own(name, data_ids, n):
    sch = e2e.scheme(name, 0x123, data_ids)
    snd = e2e.SchemeSender(sch)
    rng = random.Random(5)
    for i in range(40):
        p = bytearray(rng.randrange(256) for _ in range(n))
        snd.protect(p)
        if name == "profile2":
            did = data_ids[p[1] & 0x0F]
            assert p[1] & 0x0F == i % 16
            assert bytes(ae2e.apply_profile2_crc(bytes(p), did)) == bytes(p)
            assert ae2e.check_profile2_crc(bytes(p), did)
        else:
            assert p[2] == i % 256
            assert bytes(ae2e.apply_profile5_crc(bytes(p), data_ids)) == bytes(p)
            assert ae2e.check_profile5_crc(bytes(p), data_ids)
        assert sch.crc_ok(p)
        for bit in range(8 * n):            # every single-bit error is caught
            q = bytearray(p)
            q[bit // 8] ^= 1 << (bit % 8)
            assert not sch.crc_ok(q), (i, bit)


def test_an_autosar_profile5_command_frame_end_to_end(tmp_path):
    """The ECU's command frame under profile 5: CRC-16 bytes 0..1, counter byte 2."""
    dbc = ('BO_ 193 LIFT_CTRL_REQ: 8 VCU\n SG_ LiftReq_Chk : 7|8@0+ (1,0) [0|255] "" HIL\n'
           ' SG_ LiftReq_Ctr : 11|4@0+ (1,0) [0|15] "" HIL\n'
           ' SG_ PumpMotSpdReq : 23|16@0- (0.25,0) [-4500|4500] "rpm" HIL\n'
           ' SG_ LiftValveReq : 32|1@0+')
    new = ('BO_ 193 LIFT_CTRL_REQ: 8 VCU\n SG_ LiftReq_Chk : 0|16@1+ (1,0) [0|65535] "" HIL\n'
           ' SG_ LiftReq_Ctr : 16|8@1+ (1,0) [0|255] "" HIL\n'
           ' SG_ PumpMotSpdReq : 31|16@0- (0.25,0) [-4500|4500] "rpm" HIL\n'
           ' SG_ LiftValveReq : 40|1@0+')

    def edit(r):
        r["contract"]["frames"]["LIFT_CTRL_REQ"].update({"e2e": "profile5", "data_id": 0x0C1})
    text = DBC.read_text()
    assert dbc in text
    p = _profile(tmp_path, edit=edit, dbc_edit=(dbc, new))
    c = contract_for(load_profile(p), warn=None)
    f = c.frame("LIFT_CTRL_REQ")
    rx, tx = Endpoint(f, ["PumpMotSpdReq"]), Endpoint(f)
    for i in range(300):
        data = tx.send({"PumpMotSpdReq": 10.0})
        assert data[2] == i % 256 and ae2e.check_profile5_crc(bytes(data), 0x0C1)
        assert rx.receive(bytes(data)) == ("resync" if i == 0 else None)
    bad = bytearray(tx.send({"PumpMotSpdReq": 10.0}))
    bad[5] ^= 0x10
    assert rx.receive(bytes(bad)) == "crc"
    assert rx.valid == 299 and rx.rejected == {"crc": 1}


def test_fd_frames_count_in_two_phases():
    # classic formulas unchanged
    assert frame_bits(8) == 135 and frame_bits(8, True) == 160
    a = bus_load([("a", 64, False, 1e-3, True)], 500_000)
    b = bus_load([("a", 64, False, 1e-3, True)], 500_000, data_bitrate=2_000_000)
    c = bus_load([("a", 8, False, 1e-3, True)], 500_000)
    # 64 bytes: 512 data bits and a 21-bit CRC at the data rate; BRS at 4x cuts that part 4x
    assert a.rows[0]["bits"] > 8 * 64 + 21 + 29
    assert b.rows[0]["bits"] < a.rows[0]["bits"] / 2.5
    assert c.rows[0]["bits"] > frame_bits(8)      # FD 8 bytes: longer CRC and fixed stuff bits


def test_each_command_frame_s_cycle_time_sets_its_watchdog(ecu):
    """LIFT_CTRL_REQ is a 10 ms frame at a 1 ms bench period: its watchdog is
    watchdog_cycles of 10 ms, and the safe state comes that many bench cycles after the
    last frame, not watchdog_cycles."""
    from hil.runtime.bridge import STATE_ACTIVE, STATE_SAFE, Bridge
    from hil.runtime.spec import RunSpec
    from hil.runtime.bus import BusConfig, ManagedBus
    prof, channels, c = ecu
    chan = f"e-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    peer = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    cfg = RunSpec.from_section(prof.bridge, watchdog_cycles=5)
    try:
        br = Bridge(c, prof.make_plant(), dataclasses.replace(cfg, mode="fast", realtime_setup=False), bus, channels=channels)
        tx = Endpoint(c.frame("LIFT_CTRL_REQ"))
        last = None
        for k in range(200):
            if k % 10 == 0 and k < 100:
                peer.send(can.Message(arbitration_id=0xC1, is_extended_id=False,
                                      data=tx.send({"PumpMotSpdReq": 5.0})))
                last = k
            br.step_cycle()
            if k == 50:
                assert br.state == STATE_ACTIVE and br.u[0] == pytest.approx(5.0, abs=0.25)
        wd = [e for e in br.events if e["kind"] == "watchdog"]
        assert len(wd) == 1 and br.state == STATE_SAFE
        assert wd[0]["k"] == last + 5 * 10, wd
        while peer.recv(0) is not None:
            pass
    finally:
        peer.shutdown()
        bus.close()


def _finish(p, timeout):
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise AssertionError(f"did not finish in {timeout} s:\n{err}")
    return out, err


def _closed_loop(tmp_path, profile, target, hold, bus_args=None):
    """Two processes, lockstep over udp_multicast (or ``bus_args``): ``hil run`` and
    ``hil controller`` on the same external contract; (bridge summary, controller record)."""
    if bus_args is None:
        bus_args = ["--bus", "udp_multicast", "--bus-opt", f"port={free_udp_port()}"]
    summary, ready, rec = tmp_path / "b.json", tmp_path / "ready", tmp_path / "c.json"
    bridge = subprocess.Popen(hil_command("run", "--profile", profile, *bus_args, "--fast",
                                          "--summary", str(summary), "--trace-every", "10",
                                          "--ready-file", str(ready)),
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ctl = None
    try:
        ctl = subprocess.Popen(hil_command("controller", "--profile", profile, *bus_args,
                                           "--target", str(target), "--hold", str(hold),
                                           "--linger", "0.1", "--wait", str(60 * SCALE),
                                           "--record", str(rec)),
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _out, cerr = _finish(ctl, 300 * SCALE)
        assert ctl.returncode == 0, cerr
        time.sleep(0.2)
    finally:
        if ctl is not None and ctl.poll() is None:
            ctl.kill()
            ctl.communicate()
        bridge.send_signal(signal.SIGINT)
        _out, err = _finish(bridge, 60 * SCALE)
    assert bridge.returncode == 0, err
    return json.loads(summary.read_text()), json.loads(rec.read_text())


def _nothing_lost(s, c):
    fr = s["frames"]
    assert fr["rejected_total"] == 0, fr["rejected"]
    assert fr["commands_in"] == c["commands_sent"] and c["tick_gaps"] == 0
    # the controller's endpoints refuse a frame of the wrong id type or FD-ness: none was
    assert c["rejected"] == {} and c["sensor_frames_counted"] == c["sensor_frames_expected"]
    assert c["sensor_frames"] > 300


def _position_follows_the_plant(s, c, position, resolution):
    cols = s["trace"]["columns"]
    ix = cols.index(position)
    plant_x = {row[0]: row[ix] for row in s["trace"]["rows"]}
    pcol = c["record"]["columns"].index("position")
    errs = [abs(row[pcol] - plant_x[row[0]]) for row in c["record"]["rows"] if row[0] in plant_x]
    d = c["position_channel"]
    si_per_volt = (d["eng_max"] - d["eng_min"]) / (d["out_max"] - d["out_min"])
    tol = d["accuracy"] + 4 * d.get("adc_noise", 0.0) * si_per_volt + d["resolution"] + resolution
    assert len(errs) > 100 and max(errs) < tol, max(errs)


@pytest.mark.parametrize("profile, resolution", [("forklift_ecu", 0.5e-4),   # 0.1 mm, rounded
                                                 ("forklift_fd", 1e-6)])     # float32 mm
def test_closed_loop_lift_hold_lower_through_the_ecu_dbc(tmp_path, profile, resolution):
    """forklift_ecu: the controller steps on the 10 ms tick frame and commands every 10 ms;
    the drive status comes every 100 ms on two multiplexed pages, the pump diagnosis on a
    29-bit id. forklift_fd: CAN FD frames (bit-rate switch), 12 and 64 bytes, AUTOSAR E2E
    profile 5 on the command."""
    target, hold = 0.30, 0.5
    s, c = _closed_loop(tmp_path, profile, target, hold)
    _check_lift_hold_lower(s, c, profile, target, resolution)


def _check_lift_hold_lower(s, c, profile, target, resolution):
    assert c["done"], c["phases"]
    assert [p["phase"] for p in c["phases"]] == ["lift", "stop_top", "hold", "lower",
                                                  "stop_bottom", "done"]
    assert c["reached"]["top"] == pytest.approx(target, abs=0.008)
    assert c["reached"]["hold_end"] == pytest.approx(c["reached"]["top"], abs=0.002)
    assert c["reached"]["bottom"] == pytest.approx(c["bottom"], abs=0.008)
    _nothing_lost(s, c)
    # the frames went at their own rates: 10 ms (and 100 ms) sensor frames, 10 ms commands
    out = s["frames"]["out_by_id"]
    sim_cycles = s["sim_time_s"] / s["period_s"]
    n10 = out["0x3A0" if profile == "forklift_ecu" else "0x3B0"]
    assert n10 == pytest.approx(sim_cycles / 10, abs=1)
    if profile == "forklift_ecu":
        assert out["0x3A1"] == pytest.approx(n10 / 10, abs=1) and out["0x18FF10F9"] == out["0x3A1"]
    assert c["commands_sent"] == pytest.approx((c["last_k"] - c["first_k"]) / 10 + 1, abs=1)
    _position_follows_the_plant(s, c, "x_fork", resolution)


def test_closed_loop_wheel_loader_over_j1939(tmp_path):
    """The wheel loader's J1939 contract: 29-bit ids of PGNs 0xFF20/0xFF30/0xFF31, the
    implement controller at 0x27, the bench at 0x80, AUTOSAR profile 2 on the command; the
    S4 cycle lifts, holds and lowers."""
    target, hold = 0.30, 0.3
    s, c = _closed_loop(tmp_path, "wheel_loader_j1939", target, hold)
    _check_s4_cycle_over_j1939(s, c, target)


def _check_s4_cycle_over_j1939(s, c, target):
    assert c["done"], c["phases"]
    assert [p["phase"] for p in c["phases"]] == ["lift", "hold", "lower", "done"]
    tol = 0.005                                   # the profile's controller tolerance
    assert c["reached"]["top"] >= target - tol
    assert c["reached"]["hold_end"] == pytest.approx(c["reached"]["top"], abs=0.003)
    assert c["reached"]["bottom"] <= c["bottom"] + tol
    _nothing_lost(s, c)
    assert s["frames"]["j1939"]["source_address"] == 0x80
    assert s["frames"]["j1939"]["claims_sent"] == 1 and not s["frames"]["j1939"]["address_lost"]
    _position_follows_the_plant(s, c, "dl", 0.5e-4)


@pytest.mark.parametrize("profile", ["forklift_fd", "wheel_loader_j1939"])
def test_closed_loop_over_vcan(tmp_path, profile, capsys):
    """The same closed loops over SocketCAN: forklift_fd's CAN FD frames (12 and 64 bytes,
    bit-rate switch) on vcan0 with its MTU of 72 (python-can's socketcan bus opened with
    ``fd=True``, on both ends, as on a real FD adapter), and wheel_loader_j1939's 29-bit
    J1939 ids. The checks are the udp_multicast tests' above."""
    if not Path("/sys/class/net/vcan0").exists():
        if os.environ.get("HIL_REQUIRE_VCAN") == "1":
            pytest.fail("HIL_REQUIRE_VCAN=1 but /sys/class/net/vcan0 does not exist")
        pytest.skip("no vcan0 on this kernel (CONFIG_CAN unset); not in CI's guest run: by "
                    "hand in the qemu guest, tests/vcan/run_guest.sh tests/vcan/guest_job_contracts.sh")
    bus_args = ["--bus", "socketcan", "--channel", "vcan0"]
    fd = profile == "forklift_fd"
    if fd:
        mtu = int(Path("/sys/class/net/vcan0/mtu").read_text())
        assert mtu == 72, f"vcan0 has MTU {mtu}: CAN FD frames need 72"
        bus_args += ["--bus-opt", "fd=True"]
    target, hold = (0.30, 0.5) if fd else (0.30, 0.3)
    s, c = _closed_loop(tmp_path, profile, target, hold, bus_args)
    fr = s["frames"]
    res = {"profile": profile, "sim_time_s": s["sim_time_s"], "wall_s": s["wall_s"],
           "commands_in": fr["commands_in"], "commands_sent": c["commands_sent"],
           "rejected": fr["rejected"], "out_by_id": fr["out_by_id"],
           "kernel_drops": s["bus"]["kernel_drops"], "done": c["done"]}
    with capsys.disabled():
        print(f"VCAN_CONTRACT_RESULT {json.dumps(res)}", flush=True)
    if fd:
        _check_lift_hold_lower(s, c, profile, target, 1e-6)
    else:
        _check_s4_cycle_over_j1939(s, c, target)
    assert s["bus"]["kernel_drops"] == 0


def test_j1939_address_claim_request_and_nack():
    """The bench at 0x80 on a virtual bus: it claims its address when it starts, answers a
    request for the claim, sends a requested PGN at once, NACKs a request sent to it for a
    PGN it does not have, ignores a global one, and defends its address against a higher
    NAME but gives it up to a lower one."""
    from hil.contract import j1939
    from hil.runtime.run import open_bench
    from hil.runtime.spec import RunSpec
    prof = load_profile("wheel_loader_j1939")
    chan = f"j-{uuid.uuid4().hex[:8]}"
    peer = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    name = prof.contract.j1939[1]

    def drain():
        out = []
        while (m := peer.recv(0)) is not None:
            out.append(m)
        return out

    def request(pgn, da):
        peer.send(can.Message(arbitration_id=j1939.frame_id(j1939.PGN_REQUEST, 0x27, 6, da),
                              data=pgn.to_bytes(3, "little"), is_extended_id=True))
    try:
        # lockstep_idle_s: a tenth of the timeout, 1 ms
        spec = RunSpec.from_profile(prof, bus="virtual", channel=chan, mode="fast",
                                    lockstep_timeout_s=0.01)
        with open_bench(spec) as run:
            br = run.bridge
            br.run(duration_s=0.003)
            first = drain()[0]
            assert first.arbitration_id == 0x18EEFF80 and first.is_extended_id   # prio 6, PGN 0xEE00
            assert int.from_bytes(first.data, "little") == name
            # cantools' own reading of the id
            u = j1939.unpack(first.arbitration_id)
            assert (u.priority, u.pdu_format, u.pdu_specific, u.source_address) == (6, 0xEE, 0xFF, 0x80)
            k0 = br.pacer.k
            while br.pacer.k % 10 != 5:               # between two of the 10 ms frames
                br.step_cycle()
            drain()
            request(j1939.PGN_ADDRESS_CLAIMED, 0xFF)
            request(0xFF31, 0x80)                     # BOOM_POS, asked for out of its cycle
            request(0xFE00, 0x80)                     # not the bench's: NACK
            request(0xFE01, 0xFF)                     # global, not the bench's: ignored
            br.step_cycle()
            got = drain()
            ids = [m.arbitration_id for m in got]
            assert ids.count(0x18EEFF80) == 1
            assert 0x0CFF3180 in ids and 0x0CFF3080 not in ids   # only the asked-for frame
            nack = [m for m in got if j1939.pgn_of(m.arbitration_id) == j1939.PGN_ACK]
            assert len(nack) == 1 and list(nack[0].data) == [1, 0xFF, 0xFF, 0xFF, 0x27, 0x00, 0xFE, 0x00]
            assert br.unknown_ids == 0 and br.j1939_frames == 4
            # contention for 0x80: a higher NAME is answered with a claim, a lower one wins
            claim = j1939.frame_id(j1939.PGN_ADDRESS_CLAIMED, 0x80)
            peer.send(can.Message(arbitration_id=claim, data=(name + 1).to_bytes(8, "little"),
                                  is_extended_id=True))
            br.step_cycle()
            assert 0x18EEFF80 in [m.arbitration_id for m in drain()]
            peer.send(can.Message(arbitration_id=claim, data=(name - 1).to_bytes(8, "little"),
                                  is_extended_id=True))
            br.step_cycle()
            kinds = [e["kind"] for e in br.events]
            assert "j1939_address_defended" in kinds and "j1939_address_lost" in kinds
            assert br.j1939.address_lost and br.pacer.k > k0
    finally:
        peer.shutdown()


def test_a_j1939_contract_checks_source_addresses(tmp_path):
    raw = yaml.safe_load((PROFILE_DIR / "wheel_loader_j1939.yaml").read_text())
    shutil.copy(PROFILE_DIR / "wheel_loader_j1939.dbc", tmp_path / "wl.dbc")
    raw["contract"]["file"] = "wl.dbc"
    raw["contract"]["j1939"]["source_address"] = 0x81
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(HilError, match=r"contract\.frames\.BOOM_PRESS: its source address 0x80 "
                                       r"is not the bench's \(contract\.j1939\.source_address 0x81\)$"):
        contract_for(load_profile(p), warn=None)


def test_a_protected_sensor_frame_goes_out_with_its_e2e(tmp_path):
    """E2E on a bench -> ECU frame: the bridge writes the counter and the CRC, and the
    ECU's endpoint accepts every frame in sequence."""
    from hil.runtime.run import open_bench
    from hil.runtime.spec import RunSpec
    old = (' SG_ PumpPress_cnt : 0|16@1+ (1,0) [0|65535] "" VCU\n')
    new = (' SG_ Diag_Crc : 0|8@1+ (1,0) [0|255] "" VCU\n SG_ Diag_Ctr : 8|4@1+ (1,0) [0|15] "" VCU\n'
           ' SG_ PumpPress_cnt : 16|16@1+ (1,0) [0|65535] "" VCU\n')

    def edit(r):
        fr = r["contract"]["frames"]["HIL_PUMP_DIAG"]
        fr["e2e"] = "ours"
        fr["signals"].update({"Diag_Crc": {"role": "crc"}, "Diag_Ctr": {"role": "counter"}})
    prof = load_profile(_profile(tmp_path, edit=edit, dbc_edit=(old, new)))
    chan = f"p-{uuid.uuid4().hex[:8]}"
    peer = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    with open_bench(RunSpec.from_profile(prof, bus="virtual", channel=chan, mode="fast")) as run, peer:
        f = run.contract.frame("HIL_PUMP_DIAG")
        assert f.e2e and f.e2e_scheme.name == "ours"
        rx = Endpoint(f)
        verdicts = []
        for _k in range(501):
            run.bridge.step_cycle()
            while (m := peer.recv(0)) is not None:
                if m.arbitration_id == f.frame_id:
                    verdicts.append(rx.receive(bytes(m.data), m.is_extended_id, m.is_fd))
        assert verdicts == ["resync"] + [None] * 5          # k = 0, 100, ..., 500
        assert rx.values["PumpPress_cnt"] > 0 and rx.rejected == {}


def test_the_same_contract_from_a_kcd_file(tmp_path, ecu):
    """cantools writes the ECU's DBC as KCD; the same mapping on the KCD gives the same frame
    set and the same bytes for the same values."""
    _p, _c, c_dbc = ecu
    db = cantools.database.load_file(str(DBC))
    (tmp_path / "ecu.kcd").write_text(db.as_kcd_string())
    raw = yaml.safe_load((PROFILE_DIR / "forklift_ecu.yaml").read_text())
    raw["contract"]["file"] = "ecu.kcd"
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    c_kcd = contract_for(load_profile(p), warn=None)
    assert c_kcd.source.endswith("ecu.kcd")
    rng = random.Random(11)
    for f in c_dbc.frames:
        g = c_kcd.frame(f.name)
        assert (g.identity, g.cycle_ms, g.dlc, g.direction) == (f.identity, f.cycle_ms, f.dlc, f.direction)
        assert [(s.name, s.kind, s.ref) for s in g.signals] == [(s.name, s.kind, s.ref) for s in f.signals]
        for _ in range(50):
            vals = {s.name: (rng.choice(s.ref) if s.kind == SignalKind.MUX else
                             rng.randint(int(s.minimum), int(s.maximum))
                             if s.kind in (SignalKind.TICK, SignalKind.STATE, SignalKind.CRC,
                                           SignalKind.COUNTER, SignalKind.CONST)
                             or s.channel_form == "counts" else rng.uniform(s.minimum, s.maximum))
                    for s in f.signals}
            assert g.message.encode(vals, strict=False) == f.message.encode(vals, strict=False)


def test_a_trace_on_the_ecu_dbc_reads_back_in_si(tmp_path, ecu):
    """A candump log of the ECU's frames (Motorola, rpm, 0.1 mm) read as a session: the
    commands and measurements come out in SI through the contract's SI view."""
    from hil.io.cantrace import load_trace_session
    prof, _ch, c = ecu
    cmd, sens = Endpoint(c.frame("LIFT_CTRL_REQ")), Endpoint(c.frame("HIL_LIFT_SENS"))
    log = tmp_path / "run.log"
    w = can.CanutilsLogWriter(str(log), channel="vcan0")
    for k in range(200):
        t = 100.0 + 0.01 * k
        w.on_message_received(can.Message(timestamp=t, arbitration_id=0xC1, is_extended_id=False,
                                          data=cmd.send({"PumpMotSpdReq": 100.0, "LiftValveReq": 1.0}),
                                          channel="vcan0"))
        w.on_message_received(can.Message(
            timestamp=t + 0.005, arbitration_id=0x3A0, is_extended_id=False, channel="vcan0",
            data=sens.encode({"ForkPos": 0.001 * k, "CylPress": 50e5, "PumpPress_mV": 2.5,
                              "HilTick": k})))
    w.stop()
    s = load_trace_session(log, prof)
    assert s.commands["speed_ref"] == pytest.approx(np.full(len(s.t), 100.0), abs=0.25 * 2 * math.pi / 60)
    x = s.measurements["x_fork"]
    ok = ~np.isnan(x)
    assert ok.sum() >= 190 and np.nanmax(x) == pytest.approx(0.199, abs=1e-4)
    assert np.nanmedian(s.measurements["p_cyl"]) == pytest.approx(50e5, rel=1e-6)


def test_two_frames_sharing_an_id_number_are_refused(tmp_path):
    """An 11-bit and a 29-bit frame with the same id number: the bench keys its frames by the
    number and checks the id type on receipt, so one contract may not hold both."""
    msg = _problem(tmp_path, dbc_edit=("2566852857", str(0x80000000 | 929)))
    assert msg.endswith("ecu.dbc: frames HIL_DRIVE_STAT and HIL_PUMP_DIAG share the id 0x3A1 "
                        "(11-bit and 29-bit): one contract needs distinct id numbers"), msg


def _j1939_with_fail(tmp_path, fails: dict, val_line: str = "") -> Path:
    """wheel_loader_j1939 in ``tmp_path`` with ``fail:`` on BOOM_PRESS's signals (and a
    value table line added to its DBC)."""
    import yaml
    src = PROFILE_DIR / "wheel_loader_j1939.yaml"
    raw = yaml.safe_load(src.read_text())
    for sname, fail in fails.items():
        raw["contract"]["frames"]["BOOM_PRESS"]["signals"][sname]["fail"] = fail
    dbc = (PROFILE_DIR / "wheel_loader_j1939.dbc").read_text()
    (tmp_path / "wheel_loader_j1939.dbc").write_text(dbc + val_line)
    p = tmp_path / "wheel_loader_j1939.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def test_a_failed_channel_sends_what_its_mapping_chooses_and_is_logged_by_signal(tmp_path):
    """An open wire on a channel mapped ``as: value`` (the DAQ's value is NaN) used to go
    out as the DBC signal's maximum, counted only in ``sensor_clamped``. Each signal's
    ``fail:`` now chooses: J1939's error indicator (0xFE00) and not-available (0xFFFF), a
    name of the DBC's value table, a fixed raw value, or by default the maximum; the
    failure and its end are events naming the signal, and the clamps are counted per
    signal. The raw values are read back from the wire with cantools, unscaled."""
    import uuid

    import can

    from hil.runtime.run import open_bench
    from hil.runtime.spec import RunSpec
    p = _j1939_with_fail(tmp_path, {"PressA1": "error", "PressB1": "NotAvailable",
                                    "PressA2": {"raw": 0xFB00}},
                         'VAL_ 2365534336 PressB1 65024 "Error" 65535 "NotAvailable" ;\n')
    chan = f"t-{uuid.uuid4().hex[:8]}"
    ecu = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    with open_bench(RunSpec.from_profile(p, bus="virtual", channel=chan, mode="fast")) as run:
        br, ctl = run.bridge, run.control
        msg = run.contract.frame("BOOM_PRESS").source_message

        def press_frames(n):
            for _ in range(n):
                br.step_cycle(ctl)
            out = []
            while (m := ecu.recv(0)) is not None:
                if m.arbitration_id == msg.frame_id:
                    out.append(msg.decode(m.data, scaling=False, decode_choices=False))
            return out
        healthy = press_frames(20)
        for ch in ("p1", "p2", "p3", "p4"):
            ctl.submit({"op": "fault", "channel": ch, "kind": "open_wire"})
        failed = press_frames(30)
        ctl.submit({"op": "clear", "channel": "p1"})
        after = press_frames(20)
    ecu.shutdown()
    assert healthy and all(f["PressA1"] < 0xFB00 for f in healthy)
    assert failed and all(f == {"PressA1": 0xFE00, "PressB1": 0xFFFF, "PressA2": 0xFB00,
                                "PressB2": 64255} for f in failed), failed[:2]
    assert after and all(f["PressA1"] < 0xFB00 and f["PressB1"] == 0xFFFF for f in after)
    ev = [e for e in br.events if e["kind"].startswith("sensor_")]
    started = {e["signal"]: e for e in ev if e["kind"] == "sensor_failed"}
    assert set(started) == {"PressA1", "PressB1", "PressA2", "PressB2"}
    assert started["PressA1"]["sent"] == "error (raw 0xFE00)" and \
        started["PressA1"]["channel"] == "p1" and started["PressA1"]["frame"] == "BOOM_PRESS"
    assert started["PressB1"]["sent"] == "NotAvailable (raw 0xFFFF)"
    assert started["PressB2"]["sent"] == "max" and started["PressB2"]["value"] == \
        pytest.approx(64255e3)                                      # kPa, in SI
    assert [e["signal"] for e in ev if e["kind"] == "sensor_recovered"] == ["PressA1"]
    by = br.summary()["frames"]["sensor_clamped_by_signal"]
    # every failed frame counted under its signal's name (a pressure near 0 bar is also
    # clamped at times: its noise reads below the DBC's 0 kPa)
    assert by["PressA1"] >= len(failed) and by["PressA2"] >= len(failed)
    assert by["PressB2"] >= len(failed) + len(after)


@pytest.mark.parametrize("fail, expected", [
    ({"raw": 70000}, r"PressA1\.fail: raw 70000 does not fit 16 bits \(0\.\.65535\)"),
    ("Broken", r"PressA1\.fail: 'Broken': neither max, min, error, not_available nor a name "
               r"of the DBC's value table \(none\)"),
])
def test_a_fail_value_the_signal_cannot_carry_is_one_line(tmp_path, fail, expected):
    prof = load_profile(_j1939_with_fail(tmp_path, {"PressA1": fail}))
    with pytest.raises(HilError, match=rf"contract\.frames\.BOOM_PRESS\.signals\.{expected}$"):
        contract_for(prof, channels=profile_channels(prof), warn=None)
