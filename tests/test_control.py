"""Control of a running bridge (hil.runtime.control): requests applied at a cycle boundary,
acknowledged with that cycle, booked as events; the socket, ``hil run --control --hold`` and
``hil ctl`` against the forklift and the reference controller."""

from __future__ import annotations

import dataclasses

import json
import math
import subprocess
import threading
import time
import uuid
from pathlib import Path

import pytest

from hil.profiles import load_profile
from hil.contract.dbc import profile_channels
from hil.procs import free_udp_port, hil_command
from hil.io.mcap_read import read_mcap
from hil.runtime.bridge import STATE_SAFE, Bridge
from hil.runtime.spec import RunSpec
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.control import MAX_PER_CYCLE, Control, ControlClient, ControlServer
from hil.runtime.run import open_bench

import bridge_tiny
from test_bridge_safety import Ecu

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def rig():
    chan = f"t-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(
        cfg, mode="fast", realtime_setup=False, tunable=("tau",), control_history_s=1.0), bus)
    ctl = Control(br.port, history_s=1.0)
    ecu = Ecu(c, chan)
    yield br, ctl, ecu
    ecu.bus.shutdown()
    bus.close()


def test_requests_apply_at_the_next_cycle_boundary_and_ack_with_it(rig):
    br, ctl, ecu = rig
    for _ in range(5):
        br.step_cycle(ctl)
    r = ctl.submit({"op": "force", "input": "speed_ref", "value": 50.0, "id": 7})
    assert r.ack is None                       # nothing happens between cycles
    br.step_cycle(ctl)                            # cycle 5 applies it
    ack = r.wait(0)
    assert ack["ok"] and ack["id"] == 7 and ack["k"] == 5 and ack["t"] == pytest.approx(5e-3)
    # forced over the safe state (no ECU has spoken: the bench is safe)
    assert br.state == STATE_SAFE and br.u[0] == 50.0
    ev = br.events[-1]
    assert ev["kind"] == "control" and ev["op"] == "force" and ev["k"] == 5
    r = ctl.submit({"op": "release"})
    br.step_cycle(ctl)
    assert r.wait(0)["inputs"] == ["speed_ref"] and br.u[0] == 0.0


def test_at_most_max_per_cycle_requests_per_cycle(rig):
    br, ctl, _ecu = rig
    reqs = [ctl.submit({"op": "read", "names": ["k"]}) for _ in range(MAX_PER_CYCLE + 3)]
    br.step_cycle(ctl)
    assert [r.ack["k"] for r in reqs[:MAX_PER_CYCLE]] == [0] * MAX_PER_CYCLE
    assert all(r.ack is None for r in reqs[MAX_PER_CYCLE:])
    br.step_cycle(ctl)
    assert [r.ack["k"] for r in reqs[MAX_PER_CYCLE:]] == [1] * 3


def test_set_changes_a_tunable_parameter_and_refuses_others(rig):
    br, ctl, _ecu = rig
    br.step_cycle(ctl)
    ok = ctl.submit({"op": "set", "name": "tau", "value": "20 ms"})
    bad = ctl.submit({"op": "set", "name": "g", "value": 1.0})
    neg = ctl.submit({"op": "set", "name": "tau", "value": -1})
    br.step_cycle(ctl)
    assert ok.ack["ok"] and ok.ack["value"] == pytest.approx(0.02) and ok.ack["old"] == 0.05
    assert br.plant.p[bridge_tiny.I_TAU] == pytest.approx(0.02)
    assert not bad.ack["ok"] and "g: not tunable" in bad.ack["error"]
    assert not neg.ack["ok"] and neg.ack["error"] == "set: tau: -1 s out of bounds (> 0 s)"


def test_pause_link_sends_no_sensor_frames_for_its_cycles(rig):
    br, ctl, ecu = rig
    br.step_cycle(ctl)
    ctl.submit({"op": "pause_link", "seconds": 0.01})      # 10 cycles
    while ecu.bus.recv(0) is not None:
        pass
    sent = []
    for _ in range(14):
        k = br.pacer.k
        br.step_cycle(ctl)
        if any(m.arbitration_id == 0x200 for m in iter(lambda: ecu.bus.recv(0), None)):
            sent.append(k)
    assert sent == [11, 12, 13, 14]


def test_history_and_read_give_the_cycles_values(rig):
    br, ctl, ecu = rig
    ctl.submit({"op": "force", "input": "speed_ref", "value": 100.0})
    ctl.submit({"op": "force", "input": "valve_open", "value": 1.0})
    for _ in range(30):
        br.step_cycle(ctl)
    h = ctl.submit({"op": "history", "names": ["k", "t", "speed", "u.speed_ref", "state"],
                    "since": 10})
    rd = ctl.submit({"op": "read", "names": ["speed", "x_fork", "state"]})
    br.step_cycle(ctl)
    cols = h.ack["columns"]
    assert cols["k"] == list(range(10, 30)) and cols["t"][0] == pytest.approx(0.01)
    assert cols["u.speed_ref"] == [100.0] * 20 and set(cols["state"]) == {1.0}
    # first-order response to 100 rad/s, tau 50 ms: after 30 ms 100 (1 - e^-0.6)
    assert cols["speed"][-1] == pytest.approx(100 * (1 - 2.718281828 ** -0.6), rel=1e-3)
    assert rd.ack["values"]["speed"] == cols["speed"][-1]
    assert rd.ack["values"]["x_fork"] > 0
    bad = ctl.submit({"op": "history", "names": ["nope"]})
    br.step_cycle(ctl)
    assert not bad.ack["ok"] and "unknown name 'nope'" in bad.ack["error"]


def test_advance_is_acknowledged_when_reached(rig):
    br, ctl, _ecu = rig
    r = ctl.submit({"op": "advance", "cycles": 3})
    br.step_cycle(ctl)              # applied at 0: target 3
    br.step_cycle(ctl)
    br.step_cycle(ctl)
    assert r.ack is None
    br.step_cycle(ctl)              # the boundary before cycle 3
    assert r.wait(0)["reached_k"] == 3


def test_bad_requests_are_refused_not_raised(rig):
    br, ctl, _ecu = rig
    rs = [ctl.submit(m) for m in ({"op": "fly"}, {"op": "force", "input": "nope", "value": 1},
                                  {"op": "advance", "cycles": "ten"}, {"op": "clear"})]
    br.step_cycle(ctl)
    errs = [r.ack["error"] for r in rs]
    assert "unknown" in errs[0] and "unknown input 'nope'" in errs[1]
    assert "bad arguments" in errs[2] and "missing 'channel'" in errs[3]
    assert all(r.ack["k"] == 0 and not r.ack["ok"] for r in rs)


def test_socket_server_speaks_json_lines_and_refuses_after_the_end(rig, tmp_path):
    br, ctl, _ecu = rig
    srv = ControlServer(ctl, tmp_path / "c.sock").start()
    try:
        out = {}

        def client():
            with ControlClient(tmp_path / "c.sock", timeout=5) as c:
                out["a"] = c.request({"op": "read", "names": ["k", "state"]})
        th = threading.Thread(target=client)
        th.start()
        end = time.monotonic() + 5
        while th.is_alive() and time.monotonic() < end:
            br.step_cycle(ctl)
            time.sleep(0.001)
        th.join(1)
        assert out["a"]["ok"] and out["a"]["values"]["state"] == 1
    finally:
        srv.close()
    assert ctl.request({"op": "read"}, 0)["error"] == "the run has ended"
    assert not (tmp_path / "c.sock").exists()


# ------------------------------------------------------------- hil run --control, hil ctl
def _ctl(sock, *args, check=True):
    p = subprocess.run(hil_command("ctl", "--socket", str(sock), *args), cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    if check:
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)
    return p


def test_hil_run_control_with_hil_ctl_on_the_forklift(tmp_path):
    port = str(free_udp_port())
    sock, log, evf = tmp_path / "c.sock", tmp_path / "run.mcap", tmp_path / "ev.jsonl"
    run = subprocess.Popen(hil_command("run", "--profile", "forklift", "--fast", "--hold",
                                       "--control", str(sock), "--bus-opt", f"port={port}",
                                       "--log", str(log), "--events-file", str(evf)),
                           cwd=ROOT, stderr=subprocess.PIPE, text=True)
    ecu = None
    try:
        end = time.monotonic() + 120
        while not sock.exists():
            assert run.poll() is None, run.stderr.read()
            assert time.monotonic() < end
            time.sleep(0.1)
        assert _ctl(sock, "read", "k")["values"]["k"] == 0          # held before cycle 0
        ecu = subprocess.Popen(hil_command("controller", "--profile", "forklift", "--bus-opt",
                                           f"port={port}", "--no-rt"), cwd=ROOT,
                               stderr=subprocess.PIPE, text=True)
        assert ecu.stderr.readline().startswith("hil controller:")
        a = _ctl(sock, "advance", "0.5")
        assert a["reached_k"] == 500
        f = _ctl(sock, "fault", "p_cyl", "open_wire")
        assert f["k"] == 500 and f["kind"] == "open_wire"
        _ctl(sock, "advance", "0.01")
        r = _ctl(sock, "read", "sensor.p_cyl", "p_cyl")["values"]
        # the open input reads the DAQ's bias, whatever the pressure: the ECU's inverse of
        # those counts is NaN (an open wire), not a number
        ch = profile_channels(load_profile("forklift"))["p_cyl"]
        assert r["p_cyl"] > 1e5 and math.isnan(ch.from_counts(int(r["sensor.p_cyl"])))
        bad = _ctl(sock, "set", "load.tare", "3", check=False)
        assert bad.returncode == 2 and bad.stderr.startswith("hil: ctl: set: load.tare: not tunable")
        assert bad.stderr.count("\n") == 1
        _ctl(sock, "set", "load.payload", "1200kg")
        _ctl(sock, "stop")
        assert run.wait(60) == 0
    finally:
        for p in (run, ecu):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    evs = [json.loads(line) for line in evf.read_text().splitlines()]
    ctl_evs = [e for e in evs if e["kind"] == "control"]
    assert [(e["op"], e["k"]) for e in ctl_evs] == [("fault", 500), ("set", 510), ("stop", 510)]
    logged = [(t, m) for t, m in read_mcap(log, topics=["/events"]).messages["/events"]
              if m["kind"] == "control"]
    assert [(m["op"], t) for t, m in logged] == [("fault", 500_000_000), ("set", 510_000_000),
                                                 ("stop", 510_000_000)]


@pytest.mark.parametrize("tunable, expected", [
    (["load.paylod"], "bridge.tunable[0]: load.paylod: unknown parameter of rig 'forklift' "
                      "(did you mean 'load.payload'?)"),
    ("load.payload", "bridge.tunable: 'load.payload' must be a list of names"),
    (["load.payload", "load.payload"], "bridge.tunable: 'load.payload' is listed twice"),
])
def test_bridge_tunable_is_checked_at_load(tmp_path, tunable, expected):
    import yaml
    from hil.profiles import PROFILE_DIR, ProfileError
    raw = yaml.safe_load((PROFILE_DIR / "forklift.yaml").read_text())
    raw["bridge"]["tunable"] = tunable
    p = tmp_path / "fl.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ProfileError) as e:
        load_profile(p)
    assert str(e.value) == f"{p}: {expected}"


def test_hold_in_real_time_starts_the_loop_at_the_first_advance(tmp_path):
    sock = tmp_path / "c.sock"
    run = subprocess.Popen(hil_command("run", "--profile", "forklift", "--hold", "--no-rt",
                                       "--control", str(sock), "--bus-opt",
                                       f"port={free_udp_port()}", "--control-history", "0"),
                           cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 120
        while not sock.exists():
            assert run.poll() is None, run.stderr.read()
            assert time.monotonic() < end
            time.sleep(0.1)
        time.sleep(0.5)
        assert _ctl(sock, "read", "k")["values"]["k"] == 0      # not started yet
        a = _ctl(sock, "advance", "0.3")
        assert a["k"] == a["reached_k"] >= 300
        hist = _ctl(sock, "read", "k")
        assert hist["held"] is False and hist["k"] >= 300
        bad = subprocess.run(hil_command("ctl", "--socket", str(sock), "history"),
                             capture_output=True, text=True)
        assert bad.returncode == 2 and "invalid choice" in bad.stderr
        _ctl(sock, "stop")
        assert run.wait(60) == 0
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()


def test_the_socket_path_appears_only_once_it_listens(rig, tmp_path, monkeypatch):
    """A client that sees the path is never refused: the socket listens before the path
    exists (bind and listen are two calls; bound at the final path, a loaded machine that
    stops the process between them made HilBench's connect fail with ECONNREFUSED)."""
    import hil.runtime.control as control
    _br, ctl, _ecu = rig
    path = tmp_path / "control.sock"
    seen = {}
    activate = control._Server.server_activate

    def server_activate(self):
        seen["path_existed_before_listen"] = path.exists()
        activate(self)
    monkeypatch.setattr(control._Server, "server_activate", server_activate)
    srv = ControlServer(ctl, path).start()
    try:
        assert seen == {"path_existed_before_listen": False}
        assert path.is_socket() and sorted(p.name for p in tmp_path.iterdir()) == ["control.sock"]
    finally:
        srv.close()


@pytest.mark.parametrize("history_s", [1.0, 0.0])
def test_a_channel_carried_in_two_forms_is_recorded_and_read_under_its_own_names(history_s):
    """forklift_ecu carries p_pump as volts and as counts (and p_cyl twice as a value): the
    cycle's channel list has a slot per form, one more than there are channels. The record
    of the control path used to crash at cycle 1 (shape (7,) into (6,)), and ``read``
    without a history labelled the slots by channel (``sensor.x_fork`` gave another
    channel's value). Every name is checked against the frames on the bus, decoded by the
    ECU's DBC (cantools), with the fork's transducer offset by 0.3 m and the cylinder's by
    20 bar, so that no other channel can stand in for them."""
    import can
    chan = f"t-{uuid.uuid4().hex[:8]}"
    ecu = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    spec = RunSpec.from_profile("forklift_ecu", bus="virtual", channel=chan, mode="fast",
                                control_history_s=history_s)
    with open_bench(spec) as run, ecu:
        br, ctl, c = run.bridge, run.control, run.contract
        ctl.submit({"op": "fault", "channel": "x_fork", "kind": "offset", "value": "0.3 m"})
        ctl.submit({"op": "fault", "channel": "p_cyl", "kind": "offset", "value": "20 bar"})
        for _ in range(101):                # cycles 0..100: every frame is sent in cycle 100
            br.step_cycle(ctl)
        rd = ctl.submit({"op": "read"})
        names = ["sensor.x_fork", "sensor.p_pump.volts", "sensor.p_pump.counts", "sensor.p_cyl"]
        hist = ctl.submit({"op": "history", "since": 100, "names": ["k", *names]})
        br.step_cycle(ctl)
        vals = rd.wait(0)["values"]
        last = {}
        while (m := ecu.recv(0)) is not None:
            last[m.arbitration_id] = m
        db = c.frame("HIL_LIFT_SENS").source_message, c.frame("HIL_PUMP_DIAG").source_message
        sens = db[0].decode(last[db[0].frame_id].data, decode_choices=False)
        diag = db[1].decode(last[db[1].frame_id].data, decode_choices=False)
        assert vals["sensor.x_fork"] == vals["sensor.x_fork.value"] == \
            pytest.approx(sens["ForkPos"] / 1e3, abs=1e-4)          # DBC mm, read in m
        assert vals["sensor.x_fork"] == pytest.approx(0.3, abs=2e-3)
        assert vals["sensor.p_pump.volts"] == pytest.approx(sens["PumpPress_mV"] / 1e3, abs=1e-3)
        assert vals["sensor.p_pump.counts"] == diag["PumpPress_cnt"]
        assert vals["sensor.p_pump"] == vals["sensor.p_pump.counts"]   # counts first
        assert vals["sensor.p_cyl"] == pytest.approx(sens["CylPress"] * 1e5, abs=1e4)  # 0.1 bar
        ack = hist.wait(0)
        if history_s:
            cols = ack["columns"]
            assert cols["k"] == [100]
            for n in names:
                assert cols[n] == [vals[n]], n
        else:
            assert not ack["ok"] and "keeps none" in ack["error"]
