"""Real buses and real processes: the kernel's drop counter, bus failure and reopening,
``hil dbc`` from the command line, and the wheel loader's ERS cycle between two processes."""

from __future__ import annotations

import dataclasses

import json
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import cantools
import pytest

from hil.profiles import load_profile
from hil.contract import e2e
from hil.contract.dbc import contract_for, profile_channels
from hil.runtime.bridge import STATE_ACTIVE, STATE_SAFE, Bridge
from hil.runtime.spec import RunSpec
from hil.runtime.bus import (BusConfig, ManagedBus, bus_config, kernel_drops, open_bus,
                             underlying_socket, with_fd)
from hil.procs import free_udp_port

import bridge_tiny

ROOT = Path(__file__).resolve().parent.parent
GROUP6 = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"


def test_udp_receive_buffer_and_kernel_drop_counter():
    """A receiver that does not read overflows; the kernel's count (SO_MEMINFO) is exact."""
    port = free_udp_port()
    opts = {"port": port, "hop_limit": 0}
    rx, rep = open_bus(BusConfig("udp_multicast", GROUP6, dict(opts), 4 << 20))
    assert rep["rcvbuf_applied"] and rep["rcvbuf_bytes"] >= 4 << 20, rep
    assert rep["drop_counter"] is True
    small, rep2 = open_bus(BusConfig("udp_multicast", GROUP6, dict(opts), 0))
    sk = underlying_socket(small)
    sk.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)     # tiny on purpose
    tx = can.Bus(interface="udp_multicast", channel=GROUP6, **opts)
    n = 3000
    for i in range(n):
        tx.send(can.Message(arbitration_id=0x300, data=i.to_bytes(2, "little"), is_extended_id=False))
    time.sleep(0.2)

    def drain(bus):
        c = 0
        while bus.recv(0.05) is not None:
            c += 1
        return c
    got_big, got_small = drain(rx), drain(small)
    drops_big, drops_small = kernel_drops(underlying_socket(rx)), kernel_drops(sk)
    for b in (rx, small, tx):
        b.shutdown()
    assert got_big == n and drops_big == 0
    assert drops_small > 0
    assert got_small + drops_small == n            # every frame is either read or counted


def test_bus_failure_is_reopened_with_backoff_and_the_plant_keeps_state():
    chan = f"re-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="fast", realtime_setup=False), bus)
    ecu = can.Bus(interface="virtual", channel=chan)
    snd = e2e.Sender(0x100)
    f = c.frame("T_Cmd")

    def cmd(w):
        d = bytearray(f.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 1, "speed_ref": w}, strict=False))
        ecu.send(can.Message(arbitration_id=0x100, data=snd.protect(d), is_extended_id=False))
    for _ in range(200):
        cmd(100.0)
        br.step_cycle()
    assert br.state == STATE_ACTIVE
    x_before = float(br.plant.y[1])
    t_before = br.plant.t
    bus.bus.shutdown()                       # the interface goes away under the bridge
    t_fail = time.monotonic()
    while not (bus.up and bus.reopens):
        br.step_cycle()                      # the loop keeps running meanwhile
        time.sleep(0.001)
        assert time.monotonic() - t_fail < 5.0
    # the bus's events are the bridge's (it names itself to the bus it is given)
    events = [e["kind"] for e in br.events if e["kind"].startswith("bus_")]
    assert events[0] == "bus_failed" and "bus_reopened" in events
    assert time.monotonic() - t_fail >= ManagedBus.BACKOFF_MIN * 0.9   # waited the backoff
    assert br.state == STATE_SAFE            # no commands meanwhile: the watchdog fired
    assert br.tx_failed > 0 and sum(br.stats.rejected.values()) == 0   # lost sends, not rejections
    assert br.plant.t > t_before             # the plant kept running ...
    assert float(br.plant.y[1]) >= x_before  # ... from its state (not reset to 0)
    for _ in range(5):
        cmd(100.0)
        br.step_cycle()
    assert br.state == STATE_ACTIVE          # the ECU is heard again on the new bus
    ecu.shutdown()
    bus.close()


def test_hil_dbc_command_line(tmp_path):
    out = tmp_path / "fl.dbc"
    p = subprocess.run([sys.executable, "-m", "hil.cli", "dbc", "--profile", "forklift", "-o", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "bus load 36.5 % of 1000 kbit/s" in p.stderr
    db = cantools.database.load_file(str(out))
    names = {m.name: m for m in db.messages}
    assert set(names) == {"FL_Cmd", "FL_Drive", "FL_Sensors"}
    assert names["FL_Cmd"].frame_id == 0x100 and names["FL_Cmd"].length == 4
    assert [s.name for s in names["FL_Cmd"].signals if s.name in ("CRC", "AliveCounter")] != []
    assert names["FL_Sensors"].get_signal_by_name("x_fork").unit == "counts"
    bad = subprocess.run([sys.executable, "-m", "hil.cli", "dbc", "--profile", "nonexistent"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "no such profile" in bad.stderr


def test_wheel_loader_ers_cycle_between_two_processes(tmp_path):
    """hil run + hil controller --cycle ers (Figure 11) over udp_multicast, in lockstep."""
    port = free_udp_port()
    bus = ["--bus-opt", f"port={port}"]
    summ, ready, rec = tmp_path / "b.json", tmp_path / "ready", tmp_path / "c.json"
    br = subprocess.Popen([sys.executable, "-m", "hil.cli", "run", "--profile", "wheel_loader", *bus,
                           "--fast", "--summary", str(summ), "--ready-file", str(ready)],
                          cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 120
        while not ready.exists():
            assert br.poll() is None, br.stderr.read()
            assert time.monotonic() < end
            time.sleep(0.05)
        c = subprocess.run([sys.executable, "-m", "hil.cli", "controller", "--profile", "wheel_loader",
                            *bus, "--cycle", "ers", "--hold", "0.5", "--record", str(rec)],
                           cwd=ROOT, capture_output=True, text=True, timeout=180)
        assert c.returncode == 0, c.stderr
    finally:
        br.send_signal(signal.SIGINT)
        br.communicate(timeout=60)
    s, r = json.loads(summ.read_text()), json.loads(rec.read_text())
    assert [p["phase"] for p in r["phases"]] == ["lift", "hold", "A_charge", "A_drop", "B_storage",
                                                  "C_discharge", "lift_main", "done"]
    got = r["reached"]
    assert got["top"] == pytest.approx(r["target"], abs=0.01)
    # A: lowering into the accumulator stops above the bottom (the accumulator is full)
    assert r["bottom"] + 0.05 < got["charged_at"] < got["top"] - 0.05
    # C: the stored energy alone lifts the boom some way, then the pump to the top
    assert got["ers_lift"] > got["bottom"] + 0.02
    assert got["top2"] == pytest.approx(r["target"], abs=0.01)
    fr = s["frames"]
    assert fr["rejected_total"] == 0 and r["tick_gaps"] == 0
    assert fr["commands_in"] == r["commands_sent"]


def test_hil_run_scaled_mode_and_stats_on_request(tmp_path):
    """hil run --scale 2 without an ECU: stays in the safe state, sends every sensor frame,
    prints its stats on SIGUSR1 and writes them at the end."""
    summ, ready = tmp_path / "s.json", tmp_path / "ready"
    p = subprocess.Popen([sys.executable, "-m", "hil.cli", "run", "--profile", "forklift",
                          "--bus-opt", f"port={free_udp_port()}", "--scale", "2", "--duration", "3",
                          "--no-rt", "--summary", str(summ), "--ready-file", str(ready)],
                         cwd=ROOT, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 120
    while not ready.exists():
        assert p.poll() is None and time.monotonic() < end
        time.sleep(0.05)
    time.sleep(0.5)
    p.send_signal(signal.SIGUSR1)
    _o, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert err.count("bridge forklift scaled") == 2          # on request, and at the end
    s = json.loads(summ.read_text())
    assert s["mode"] == "scaled" and s["scale"] == 2.0
    assert s["sim_time_s"] == pytest.approx(3.0) and s["timing"]["cycles"] == 3000
    assert s["frames"]["out_by_id"] == {"0x200": 3000, "0x201": 3000}
    assert s["state"] == "safe" and s["events"] == []
    assert s["realtime"]["sched_fifo"]["applied"] is False


def test_bus_config_from_profile_and_command_line():
    from hil.runtime.bus import bus_config
    from hil.errors import HilError
    prof = {"bus": {"interface": "udp_multicast", "channel": GROUP6, "port": 43113, "hop_limit": 0},
            "receive_buffer": 1 << 20}
    c = bus_config(prof)
    assert (c.interface, c.channel, c.options, c.receive_buffer) == \
        ("udp_multicast", GROUP6, {"port": 43113, "hop_limit": 0}, 1 << 20)
    c = bus_config(prof, options=["port=5000", "fd=false"])
    assert c.options == {"port": 5000, "hop_limit": 0, "fd": False}
    # another interface: the profile's channel and options do not carry over
    c = bus_config(prof, "socketcan", "vcan0", ["bitrate=500000"])
    assert (c.interface, c.channel, c.options) == ("socketcan", "vcan0", {"bitrate": 500000})
    with pytest.raises(HilError, match="--bus-opt: port: expected KEY=VALUE"):
        bus_config(prof, options=["port"])
    with pytest.raises(HilError, match="cannot open"):
        open_bus(bus_config(prof, "nosuchinterface", "x"))


def test_a_contract_with_fd_frames_opens_its_bus_in_fd_mode():
    """socketcan opens a classic socket unless fd=True, and the kernel then refuses every FD
    frame: a contract with FD frames asks for FD, unless the profile or the command line said
    fd (kept), or the interface is known to have no such option (virtual)."""
    sc = bus_config(None, "socketcan", "vcan0")
    assert with_fd(sc, True).options == {"fd": True}
    assert with_fd(sc, False).options == {}
    told = bus_config(None, "socketcan", "vcan0", ["fd=false"])
    assert with_fd(told, True).options == {"fd": False}
    assert with_fd(bus_config(None, "udp_multicast", None, ["port=5000"]), True).options == \
        {"port": 5000, "fd": True}
    assert with_fd(bus_config(None, "virtual", "x"), True).options == {}
    # forklift_fd's contract has FD frames, the forklift's none
    for name, fd in (("forklift_fd", True), ("forklift", False)):
        prof = load_profile(name)
        assert contract_for(prof, channels=profile_channels(prof), warn=None).has_fd is fd
