"""``hil run`` when something around it fails, run as the user runs it (real processes, the
forklift plant, python-can's udp_multicast on this host, no ECU needed: the bridge stays in
its safe state and sends its sensor frames):

- a second bench on the bus: a bridge that finds another one sending its sensor frames
  refuses to start (one ``hil:`` line, exit 2, nothing sent), the one that was there first
  runs on;
- a log that cannot be written to its end (a file-size limit stands in for a full disk: the
  same failed write(2) at a byte count of our choosing): a loud line when it happens, the
  event, exit 2, and the file reads back up to the failure;
- SIGHUP: like SIGTERM, the summary and a finished log, exit 0, no traceback;
- a ``hil:`` error after the bus was opened: that one line and nothing after it.

In-process, on python-can's virtual bus set to echo each frame to its sender as well (what
udp_multicast does): a bench appearing mid-run stops a bridge running in real time (the
receive thread's path), and two bridges stepped in turn (the cycle's path).
"""

from __future__ import annotations

import dataclasses

import json
import resource
import signal
import subprocess
import threading
import time
import uuid
from pathlib import Path

import can
import pytest
from mcap.reader import make_reader

from hil.procs import free_udp_port, hil_command
from hil.io.mcap_read import read_mcap
from hil.runtime.bridge import FOREIGN_LIMIT, Bridge
from hil.runtime.spec import RunSpec
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.busio import OwnFrames

import bridge_tiny

ROOT = Path(__file__).resolve().parent.parent


def _run(tmp_path, name, port, *extra, preexec=None):
    summary = tmp_path / f"{name}.json"
    ready = tmp_path / f"{name}.ready"
    args = ["run", "--profile", "forklift", "--bus", "udp_multicast", "--bus-opt", f"port={port}",
            "--no-rt", "--summary", str(summary), "--ready-file", str(ready), *extra]
    p = subprocess.Popen(hil_command(*args), cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, preexec_fn=preexec)
    return p, summary, ready


def _wait(path: Path, proc, timeout=180.0):
    end = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"exited early (rc {proc.returncode}): {proc.stderr.read()}")
        assert time.monotonic() < end, "not ready"
        time.sleep(0.05)


def _hil_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("hil: ")]


def test_a_second_bench_on_the_bus_refuses_to_start(tmp_path):
    port = free_udp_port()
    a, sa, ra = _run(tmp_path, "a", port)
    try:
        _wait(ra, a)                       # bridge a is in its loop, sending
        b, sb, rb = _run(tmp_path, "b", port, "--duration", "60")
        try:
            out_b, err_b = b.communicate(timeout=180)
        finally:
            if b.poll() is None:
                b.kill()
        time.sleep(0.2)
        assert a.poll() is None            # the bench that was there first runs on
        a.send_signal(signal.SIGTERM)
        out_a, err_a = a.communicate(timeout=60)
    finally:
        if a.poll() is None:
            a.kill()
    assert b.returncode == 2, err_b
    assert "Traceback" not in err_b and not sb.exists() and not rb.exists()
    lines = _hil_lines(err_b)
    assert len(lines) == 1 and lines[0].startswith("hil: bus udp_multicast")
    assert lines[0].endswith("before the start); not starting")
    assert "another bench is already sending this bridge's sensor frames (0x" in lines[0]
    assert a.returncode == 0, err_a
    s = json.loads(sa.read_text())
    fr = s["frames"]
    # b sent nothing: all a received was its own echo
    assert fr["foreign"] == 0 and fr["echo"] == fr["in"] > 0
    assert not [e for e in s["events"] if e["kind"] == "second_bench"]


def test_a_second_bench_appearing_mid_run_stops_the_bridge(caplog):
    """The receive thread's path (real time, bus I/O in threads): a bench that appears while
    the bridge runs (one that did not listen first) stops it within FOREIGN_LIMIT frames."""
    chan = f"t-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": True}, 0))
    bus.open()
    other = can.Bus(interface="virtual", channel=chan)
    f = c.frame("T_Sens")

    def intrude():
        # once the loop has run 200 cycles (its own frames are then echoes, whatever the
        # machine's load made of its start-up), a second bench starts sending
        end = time.monotonic() + 30.0
        while br.pacer.k < 200 and time.monotonic() < end:
            time.sleep(0.001)
        for tick in range(3 * FOREIGN_LIMIT):
            other.send(can.Message(arbitration_id=f.frame_id, is_extended_id=False,
                                   data=f.codec.encode({"speed": 0.0, "x_fork": 1.0,
                                                        "bench_state": 1, "tick": tick})))
            time.sleep(0.001)
    try:
        br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="realtime", realtime_setup=False), bus)
        assert br.spec.bus_io == "thread"
        timer = threading.Timer(0.0, intrude)
        timer.start()
        s = br.run(5.0)
        timer.join()
    finally:
        other.shutdown()
        bus.close()
    assert br.second_bench is not None and br.second_bench["frames"] == FOREIGN_LIMIT
    # stopped at once (the loop starts some 0.1 to 0.3 s after run(): set-up, listening)
    assert s["sim_time_s"] < 1.5 and s["sim_time_s"] - br.second_bench["t"] < 0.01
    fr = s["frames"]
    assert fr["foreign_by_id"] == {"0x200": fr["foreign"]} and fr["foreign"] >= FOREIGN_LIMIT
    assert fr["echo"] > 100 and s["bus_io"]["mode"] == "thread"
    # said through the bridge's logger (the command line puts it on stderr as it is)
    assert "another bench is sending this bridge's sensor frames (0x200" in caplog.text


def _limit_file_size(n_bytes):
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, n_bytes))
    return pre


def test_a_log_that_fills_its_disk_fails_the_run_and_stays_readable(tmp_path):
    log = tmp_path / "run.mcap"
    limit = 400 * 1024         # the log grows some 150 kB a second: it fails in its third second
    p, summary, _ready = _run(tmp_path, "full", free_udp_port(), "--duration", "6",
                              "--log", str(log), preexec=_limit_file_size(limit))
    out, err = p.communicate(timeout=300)
    assert p.returncode == 2, err
    assert "Traceback" not in err and "file descriptor" not in err
    lines = _hil_lines(err)
    assert lines[0].startswith(f"hil: error: log {log}: writing failed: File too large at t=")
    assert lines[-1].startswith(f"hil: {log}: -: the log failed (writing failed: File too large)")
    s = json.loads(summary.read_text())
    assert s["sim_time_s"] == pytest.approx(6.0)      # the run itself went on
    assert [e["kind"] for e in s["events"]].count("log_failed") == 1
    lg = s["log"]
    assert "File too large" in lg["error"] and lg["dropped"] > 0
    assert 0 < lg["written"] and 0.0 < lg["end_s"] < 6.0
    # what was written reads back: every message the writer reports, nothing beyond the limit
    assert log.stat().st_size <= limit
    back = read_mcap(log)
    n = sum(len(v) for v in back.messages.values())
    assert n == lg["written"]
    t_last = max(t for v in back.messages.values() for t, _ in v)
    assert t_last * 1e-9 == pytest.approx(lg["end_s"], abs=1e-6)
    # cut back to its last complete chunk; when the summary fitted in what that freed (it
    # depends on where the limit fell in the chunk), the library's seeking reader agrees
    if back.complete:
        with open(log, "rb") as fh:
            stats = make_reader(fh).get_summary().statistics
        assert stats.message_count == n == sum(stats.channel_message_counts.values())
    else:
        assert log.stat().st_size == lg["bytes"]        # it ends after a whole record


def test_a_log_on_dev_full_is_refused_at_start():
    r = subprocess.run(hil_command("run", "--profile", "forklift", "--bus", "udp_multicast",
                                   "--bus-opt", f"port={free_udp_port()}", "--no-rt",
                                   "--duration", "1", "--log", "/dev/full"),
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "hil: /dev/full: -: cannot write the MCAP log (No space left on device)"]


def test_sighup_ends_the_run_like_sigterm(tmp_path):
    log = tmp_path / "hup.mcap"
    p, summary, ready = _run(tmp_path, "hup", free_udp_port(), "--log", str(log))
    try:
        _wait(ready, p)
        time.sleep(1.0)
        p.send_signal(signal.SIGHUP)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err
    assert "bridge forklift realtime:" in err            # the summary was printed
    s = json.loads(summary.read_text())
    assert s["sim_time_s"] > 0.5 and "error" not in s["log"]
    back = read_mcap(log)
    assert back.complete and sum(len(v) for v in back.messages.values()) == s["log"]["written"]
    assert back.messages["/events"][-1][1]["kind"] == "stop"


def test_a_hil_error_after_the_bus_opened_is_one_line():
    r = subprocess.run(hil_command("run", "--profile", "forklift", "--bus", "udp_multicast",
                                   "--bus-opt", f"port={free_udp_port()}", "--fast",
                                   "--period", "0.37", "--duration", "0.1"),
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "hil: bridge.period: 0.00037 s is not a whole number of plant steps of 3.125e-05 s"]


def test_two_bridges_in_cycle_mode_tell_echo_from_the_other_bench(caplog):
    chan = f"t-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    buses, brs = [], []
    for _ in range(2):
        bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": True}, 0))
        bus.open()
        buses.append(bus)
        brs.append(Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="fast", realtime_setup=False), bus))
    a, b = brs
    try:
        # bridge a runs alone for longer than it keeps its own payloads (two generations):
        # b's frames at a tick are then not among a's own (same plant, same state, same
        # tick: the same bytes)
        n_alone = 2 * OwnFrames.GENERATION_CYCLES + 50
        for _ in range(n_alone):
            a.step_cycle()
        assert a.echo_frames >= n_alone and a.foreign_frames == 0 and a.second_bench is None
        n = 0
        while a.second_bench is None and n < 100:
            b.step_cycle()
            a.step_cycle()
            n += 1
        assert a.second_bench is not None and a.second_bench["kind"] == "second_bench"
        assert a.stop_requested and a.foreign_frames == FOREIGN_LIMIT
        assert a.second_bench["ids"][0] == "0x200"
        assert n <= FOREIGN_LIMIT                      # one foreign 1 ms frame or more a cycle
        assert "another bench is sending this bridge's sensor frames" in caplog.text
        # b, started later, saw a at once (a's ticks are ahead of its own)
        assert b.second_bench is not None and b.second_bench["k"] < a.second_bench["k"] - n_alone
    finally:
        for bus in buses:
            bus.close()


def _hil_main_in_process(argv):
    """``hil.cli.main`` in this process (python-can's virtual bus lives inside one process),
    its stop signals given back afterwards."""
    from hil.cli import main
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP,
                                             signal.SIGUSR1)}
    try:
        return main(argv)
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


def test_a_run_whose_every_command_is_rejected_fails_with_the_frame_the_reason_and_the_cause(
        tmp_path, capsys):
    """An ECU on forklift_fd (AUTOSAR E2E profile 5, data id 0x0C1 in the mapping) whose
    software protects its commands with another data id (0x0A51): every one of its 250
    frames fails its CRC. The run used to exit 0 with ``rejected {'crc': 250}`` in its
    summary; it ends with one line naming the frame, the reason and the likely cause, and
    exit 3. Real time for 1.5 s on the virtual bus, in this process."""
    from hil.profiles import load_profile
    from hil.contract import e2e
    from hil.contract.dbc import contract_for, profile_channels
    from hil.contract.endpoint import Endpoint
    from hil.runtime.run import EXIT_ALL_REJECTED
    prof = load_profile("forklift_fd")
    c = contract_for(prof, channels=profile_channels(prof), warn=None)
    f = c.frame("LIFT_CTRL_FD")
    ep = Endpoint(f)
    ep._sender = e2e.SchemeSender(e2e.Profile5(0x0A51))      # the ECU's own data id
    chan = f"t-{uuid.uuid4().hex[:8]}"
    ecu = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    sent = []

    def the_ecu():
        # from the bench's first sensor frame on, one command every 2 ms
        end = time.monotonic() + 60.0
        while ecu.recv(0.1) is None and time.monotonic() < end:
            pass
        for _ in range(250):
            ecu.send(can.Message(arbitration_id=f.frame_id, is_extended_id=f.extended,
                                 is_fd=True, bitrate_switch=True,
                                 data=ep.send({"PumpMotSpdReq": 0.0, "LiftValveReq": 0.0})))
            sent.append(1)
            time.sleep(0.002)
    t = threading.Thread(target=the_ecu, daemon=True)
    summary = tmp_path / "s.json"
    try:
        t.start()
        rc = _hil_main_in_process(["run", "--profile", "forklift_fd", "--bus", "virtual",
                                   "--channel", chan, "--duration", "1.5", "--no-rt",
                                   "--bus-io", "cycle", "--summary", str(summary)])
        t.join(30)
    finally:
        ecu.shutdown()
    err = capsys.readouterr().err
    assert len(sent) == 250
    fr = json.loads(summary.read_text())["frames"]
    assert fr["rejected"] == {"crc": 250} and fr["commands_valid"] == 0
    assert rc == EXIT_ALL_REJECTED == 3, err
    lines = _hil_lines(err)
    assert lines == ["hil: error: every LIFT_CTRL_FD rejected: crc (250 frames); profile5 data "
                     "id 0x00C1 in the mapping"], err
    assert "heard no ECU frame" not in err


def test_a_run_on_the_virtual_bus_that_heard_no_ecu_says_so(tmp_path, capsys):
    """`hil run --bus virtual` beside an ECU process hears nothing (python-can's virtual bus
    lives inside one process): the run says so in one line and points to udp_multicast;
    a run that hears its ECU on it does not."""
    chan = f"t-{uuid.uuid4().hex[:8]}"
    rc = _hil_main_in_process(["run", "--profile", "forklift", "--bus", "virtual", "--channel",
                               chan, "--duration", "0.2", "--fast", "--no-rt"])
    err = capsys.readouterr().err
    said = [ln for ln in err.splitlines() if "heard no ECU frame" in ln]
    assert rc == 0
    assert said == [f"hil run: heard no ECU frame on the virtual bus {chan}: python-can's "
                    f"virtual bus lives inside one process, an ECU in another process is never "
                    f"heard; use --bus udp_multicast (the profile's default loopback bus)"], err
