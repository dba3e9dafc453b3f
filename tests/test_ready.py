"""A bench is ready when it says it is, also on a cold start: the instant the ready file
exists, or the plugin's bench has started (its control socket's first answer), a peer sends
1,000 command frames at once, and the bridge counts every one as received (valid or
rejected) and logs it.

Both tests start the bridge with numba's cache pointed at an empty folder
(``NUMBA_CACHE_DIR``), so each pays the compile of the plant's step (10-60 s on a shared
machine): that compile is what a cold start is, and what "ready" has to wait for."""

from __future__ import annotations

import json
import subprocess
import sys

import can

from hil.profiles import load_profile
from hil.contract import e2e
from hil.contract.dbc import contract_for, profile_channels
from hil.io.mcap_read import read_mcap
from hil.procs import Child, free_udp_port
from hil.runtime.bus import ManagedBus, bus_config
from hil.testing.bench import BenchSpec, HilBench

N = 1000


def _ecu_side(port: int):
    """The forklift ECU's end of the bus on ``port``: (open bus, command frame)."""
    prof = load_profile("forklift")
    c = contract_for(prof, channels=profile_channels(prof), warn=None)
    bus = ManagedBus(bus_config(prof.bridge, options=[f"port={port}"]))
    bus.open()
    return bus, c.frame("FL_Cmd")


def _burst(bus, cmd) -> int:
    """N valid command frames, back to back; how many the bus took."""
    s = e2e.Sender(cmd.frame_id)
    base = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 0,
                                         "speed_ref": 0.0}, strict=False))
    sent = 0
    for _ in range(N):
        if bus.send(can.Message(arbitration_id=cmd.frame_id, data=s.protect(bytearray(base)),
                                is_extended_id=False)):
            sent += 1
    return sent


def _check(summary: dict, log, cmd) -> None:
    fr = summary["frames"]
    key = f"0x{cmd.frame_id:X}"
    assert summary["bus"]["kernel_drops"] == 0, summary["bus"]
    # every frame received: valid, or rejected and counted (the first resynchronises the
    # counter, so at most one is neither)
    assert fr["in_by_id"].get(key) == N, fr
    assert fr["commands_valid"] + fr["rejected_total"] >= N - 1, fr
    rx = [r for r in read_mcap(log).messages["/can/rx"] if r[1]["id"] == cmd.frame_id]
    assert len(rx) == N


def test_the_ready_file_comes_after_the_compile_and_the_first_read(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    port = free_udp_port()
    ready, summary, log = tmp_path / "ready", tmp_path / "s.json", tmp_path / "run.mcap"
    bus, cmd = _ecu_side(port)
    br = Child("hil run", [sys.executable, "-m", "hil.cli", "run", "--profile", "forklift",
                           "--bus", "udp_multicast", "--bus-opt", f"port={port}",
                           "--watchdog-cycles", "100000", "--ready-file", str(ready),
                           "--summary", str(summary), "--log", str(log)],
               log=tmp_path / "run.stderr")
    try:
        br.start()
        br.wait_until(ready.exists, 300.0, "no ready file", poll_s=0.001)
        assert _burst(bus, cmd) == N
        # the file appears whole, with the bridge's pid
        assert json.loads(ready.read_text()) == {"pid": br.pid}
        try:
            br.wait(1.0)
        except Exception:
            pass
    finally:
        br.stop(grace_s=120.0)
        bus.close()
    assert br.returncode == 0, br.why()
    assert list((tmp_path / "numba").rglob("*.nbi"))          # it did compile, cold
    _check(json.loads(summary.read_text()), log, cmd)


def test_the_plugins_bench_is_started_after_the_compile(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    port = free_udp_port()
    bench = HilBench(BenchSpec(ecu="none", bus_opts=[f"port={port}"],
                               run_args=["--watchdog-cycles", "100000"]), tmp_path / "hil")
    bus, cmd = _ecu_side(port)
    try:
        bench.start()
        assert _burst(bus, cmd) == N
        bench.run_for(0.5)
    finally:
        bench.close()
        bus.close()
    assert list((tmp_path / "numba").rglob("*.nbi"))
    _check(json.loads(bench.summary_path.read_text()), bench.log_path, cmd)


def test_the_live_view_in_lockstep_says_it_shows_simulated_time(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--profile", "forklift",
                        "--bus", "udp_multicast", "--bus-opt", f"port={free_udp_port()}",
                        "--fast", "--duration", "0.2", "--live", "127.0.0.1:0"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = [ln for ln in r.stderr.splitlines() if "simulated time" in ln]
    assert lines == ["hil run: live view: the view shows simulated time (the loop's cycles), "
                     "not real time: in lockstep or with --no-rt a second of it is not a second "
                     "of the clock"]
