"""Replay to the bus, received by a second process over python-can's udp_multicast: the
recorded sensor frames only, in order, byte for byte, with the recorded timing (or scaled).

Stated tolerance: the arrival of a frame, relative to the first, is compared with its
recorded relative time divided by --speed. The median error is below 5 ms and the last
frame arrives within 250 ms of its scheduled time (the schedule is absolute, so a sender
preempted for a while catches up and does not drift; 250 ms leaves room for a loaded CI
machine, where a last-frame error of 63 ms was seen at load 8 on 2 cores). An idle machine gives a median of
about 0.3 ms; a machine loaded by other jobs (load 4 on 2 cores) showed single stalls of
up to 55 ms, which is why no per-frame bound is asserted.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import can
import numpy as np
import pytest

from hil.runtime.player import play, recorded_frames
from tests.io_testrig import BRIDGE, make_profile

ROOT = Path(__file__).resolve().parent.parent
GROUP = "239.74.163.91"

RECEIVER = textwrap.dedent("""
    import json, sys, time, can
    group, port, n, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    bus = can.Bus(interface="udp_multicast", channel=group, port=port)
    print("ready", flush=True)
    got = []
    deadline = time.monotonic() + 60
    while len(got) < n and time.monotonic() < deadline:
        m = bus.recv(timeout=0.5)
        if m is None:
            if got and time.monotonic() - got[-1][0] > 3.0:
                break
            continue
        got.append((time.perf_counter(), m.arbitration_id, m.data.hex()))
    bus.shutdown()
    json.dump(got, open(out, "w"))
""")


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _port(k: int) -> int:
    return 45000 + (os.getpid() * 7 + k) % 5000


def _trace(tmp_path, prof, n=400, period=0.002):
    from hil.contract.dbc import build_contract
    c = build_contract("io_testrig", BRIDGE, inputs=prof.model.inputs, outputs=prof.model.outputs,
                       channels=None, source="test")
    cmd, sen = c.frame("T_Cmd").message, c.frame("T_Sens").message
    path = tmp_path / "rec.log"
    w = can.CanutilsLogWriter(str(path))
    rng = np.random.default_rng(1)
    t = 1000.0
    for k in range(n):
        t += period * (1.0 + 0.5 * rng.random())         # irregular gaps, 2..3 ms
        w.on_message_received(can.Message(timestamp=t, arbitration_id=0x100, is_extended_id=False, channel="can0",
                                          data=cmd.encode({"CRC": 0, "AliveCounter": k % 16, "speed_ref": 1.0,
                                                           "valve_open": 1}, strict=False)))
        w.on_message_received(can.Message(timestamp=t + 3e-4, arbitration_id=0x200, is_extended_id=False, channel="can0",
                                          data=sen.encode({"speed": k * 0.05, "p_cyl": 1e5 + 1000 * k,
                                                           "x_fork": 0.001 * k, "tick": k}, strict=False)))
    w.stop()
    return path


def _receive_while_playing(tmp_path, frames, speed, k):
    port = _port(k)
    out = tmp_path / f"rx{k}.json"
    script = tmp_path / "rx.py"
    script.write_text(RECEIVER)
    rx = subprocess.Popen([sys.executable, str(script), GROUP, str(port), str(len(frames)), str(out)],
                          stdout=subprocess.PIPE, text=True, env=_env())
    try:
        assert rx.stdout.readline().strip() == "ready"
        bus = can.Bus(interface="udp_multicast", channel=GROUP, port=port)
        try:
            st = play(frames, bus, speed=speed)
        finally:
            bus.shutdown()
        rx.wait(timeout=90)
    finally:
        if rx.poll() is None:
            rx.kill()
    return st, json.loads(out.read_text())


def _check(frames, got, speed):
    assert len(got) == len(frames), f"received {len(got)} of {len(frames)}"
    assert [g[1] for g in got] == [m.arbitration_id for m in frames]
    assert [g[2] for g in got] == [bytes(m.data).hex() for m in frames]     # order and bytes
    rec = np.array([m.timestamp for m in frames]) - frames[0].timestamp
    arr = np.array([g[0] for g in got]) - got[0][0]
    err = np.abs(arr - rec / speed)
    assert np.median(err) < 5e-3, np.percentile(err, [50, 95, 100])
    assert err[-1] < 250e-3, err[-1]
    return err


@pytest.mark.parametrize("speed", [1.0, 4.0])
def test_trace_replay_to_bus_keeps_order_and_timing(tmp_path, speed):
    prof = make_profile(tmp_path)
    path = _trace(tmp_path, prof)
    frames = recorded_frames(path, prof)
    assert len(frames) == 400 and {m.arbitration_id for m in frames} == {0x200}   # no commands
    st, got = _receive_while_playing(tmp_path, frames, speed, int(speed))
    assert st["sent"] == 400 and st["send_errors"] == 0
    dur = (frames[-1].timestamp - frames[0].timestamp) / speed
    assert st["wall_s"] == pytest.approx(dur, abs=0.25)
    _check(frames, got, speed)


def test_mcap_replay_to_bus(tmp_path):
    from hil.io.mcap_log import McapLogger
    path = tmp_path / "run.mcap"
    lg = McapLogger(path).start()
    sent = []
    for k in range(300):
        t = 7_000_000_000 + k * 2_000_000
        data = bytes([k & 0xFF, (k >> 8) & 0xFF, 1, 2])
        lg.log_frame(t, 0x100, False, 4, b"\x00\x01\x02\x03", "rx")       # ECU command: not replayed
        lg.log_frame(t + 100_000, 0x18FF0201, True, 4, data, "tx")
        sent.append(data)
    lg.close()
    frames = recorded_frames(path)
    assert [bytes(m.data) for m in frames] == sent and all(m.is_extended_id for m in frames)
    st, got = _receive_while_playing(tmp_path, frames, 2.0, 9)
    _check(frames, got, 2.0)


def test_session_csv_cannot_go_to_the_bus(tmp_path):
    from hil.errors import HilError
    p = tmp_path / "s.csv"
    p.write_text("t[s],speed_ref[rpm],valve_open[-]\n0,0,0\n")
    with pytest.raises(HilError, match=r"s\.csv: line 1: a session CSV holds no CAN frames"):
        recorded_frames(p, make_profile(tmp_path))


def test_cli_to_bus_from_an_mcap_log(tmp_path):
    """`hil replay LOG.mcap --to-bus` runs end to end (a virtual bus: nobody listens, so no
    other test on this machine can see the frames) and reports what it sent."""
    from hil.profiles import load_profile
    load_profile("forklift")
    from hil.io.mcap_log import McapLogger
    path = tmp_path / "run.mcap"
    lg = McapLogger(path).start()
    for k in range(200):
        lg.log_frame(k * 1_000_000, 0x200, False, 8, bytes(8), "tx")
    lg.close()
    r = subprocess.run([sys.executable, "-m", "hil.cli", "replay", str(path), "--profile", "forklift",
                        "--to-bus", "--bus", "virtual", "--channel", "io7_cli", "--speed", "4"],
                       capture_output=True, text=True, env=_env(), timeout=120)
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout.strip().splitlines()[-1])
    assert st["sent"] == 200 and st["send_errors"] == 0
    assert st["duration_s"] == pytest.approx(0.199 / 4, abs=1e-6)


def test_mcap_replay_of_can_fd_frames_sends_them_as_fd(tmp_path):
    """The log records each frame's FD flag; replayed to the bus, an FD frame goes out as
    FD (with the bit-rate switch the bench sends it with), a classic one as classic.
    Received on a second python-can virtual bus in this process."""
    from hil.io.mcap_log import McapLogger
    path = tmp_path / "fd.mcap"
    lg = McapLogger(path).start()
    want = []
    for k in range(40):
        t = 1_000_000_000 + k * 1_000_000
        fd = k % 2 == 0
        data = bytes([k]) * (64 if fd else 8)
        lg.log_frame(t, 0x3B0 if fd else 0x200, False, len(data), data, "tx", fd=fd)
        want.append((fd, data))
    lg.close()
    frames = recorded_frames(path)
    assert [(m.is_fd, bytes(m.data)) for m in frames] == want
    tx = can.Bus(interface="virtual", channel="fd-replay", receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel="fd-replay")
    try:
        st = play(frames, tx, speed=100.0)
        got = []
        while (m := rx.recv(timeout=0.5)) is not None:
            got.append(m)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert st["sent"] == 40
    assert [(m.is_fd, m.bitrate_switch, bytes(m.data)) for m in got] == \
        [(fd, fd, data) for fd, data in want]
