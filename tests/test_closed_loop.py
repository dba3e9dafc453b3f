"""The closed loop between two processes over a real python-can bus: ``hil run`` (the
bridge, the forklift plant) and ``hil controller`` (the ECU stand-in), no mocks.

Parametrized on the transport:
- ``udp_multicast``: here and in CI, in real time (1 ms cycle, paced);
- ``socketcan``: vcan0, in lockstep (``--fast``) so that the slow qemu guest
  (tests/test_vcan_guest.py) gives the same result; skipped where vcan0 does not exist,
  unless HIL_REQUIRE_VCAN=1, which turns the skip into a failure.

The run: controller 1 lifts the fork to the target height, holds it and lowers it, then
exits; the bridge's watchdog must fire and put the plant in the safe state; controller 2
(a second process, started beside the first with ``--join-after-watchdog`` so that its
slow start-up under emulation does not count: it stays silent until the bench falls from
running into its safe state) takes over with a fresh alive counter, the bridge leaves the
safe state and the plant, which kept its state, does the whole cycle again. Checked: heights reached, the controller's
decoded position against the plant's, no frame lost or rejected (commands sent = commands
received, no missed bench tick, kernel drop counters 0), the watchdog timing.

Environment: HIL_TEST_TIMEOUT_SCALE multiplies every timeout (the guest runs under TCG);
HIL_CLOSED_LOOP_MODE=realtime|fast overrides the mode of either transport.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from hil.procs import free_udp_port, hil_command

ROOT = Path(__file__).resolve().parent.parent
SCALE = float(os.environ.get("HIL_TEST_TIMEOUT_SCALE", "1") or 1)
TARGET = 0.30            # m (the socketcan variant, run under emulation: 0.10)
HOLD = 0.5               # s (socketcan: 0.2)
# the profile's 50 ms is an ECU's deadline; a shared CI machine can stall a process longer,
# so this test runs the bridge with a longer watchdog (the exact timing of the profile's
# value is tests/test_bridge_safety.py's job). In lockstep a stalled ECU stalls the bridge
# too (it waits up to 0.2 s a cycle), so 100 cycles are enough there.
WATCHDOG_RT = int(250 * SCALE)   # cycles, real time
WATCHDOG_FAST = 100              # cycles, lockstep
SKIP_REASON = ("no vcan0 on this kernel (CONFIG_CAN unset); the socketcan variant runs in "
               "the qemu guest, tests/test_vcan_guest.py")



def _wait_file(path: Path, proc, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"{what} exited early (rc {proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() > end:
            raise AssertionError(f"{what} not ready after {timeout:.0f} s")
        time.sleep(0.05)


def _start_controller(bus_args, record: Path, target: float, hold: float, *extra):
    return subprocess.Popen(hil_command("controller", "--profile", "forklift", *bus_args,
                                 "--target", str(target), "--hold", str(hold), "--linger", "0.1",
                                 "--wait", str(60 * SCALE), "--record", str(record), *extra),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish_controller(p, record: Path, timeout: float) -> dict:
    try:
        _out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        _out, err = p.communicate()
        raise AssertionError(f"controller did not finish in {timeout:.0f} s:\n{err}")
    assert p.returncode == 0, f"controller failed (rc {p.returncode}):\n{err}"
    return json.loads(record.read_text())


def _position_tolerance(d: dict) -> float:
    """What the decoded fork position may differ from the plant by: the draw-wire channel's
    accuracy (bias + noise bound), 4 sigma of its ADC's noise and one count (``d``: the
    channel's describe(), as the controller recorded it)."""
    si_per_volt = (d["eng_max"] - d["eng_min"]) / (d["out_max"] - d["out_min"])
    return d["accuracy"] + 4 * d.get("adc_noise", 0.0) * si_per_volt + d["resolution"]


@pytest.mark.parametrize("transport", ["udp_multicast", "socketcan"])
def test_closed_loop_lift_hold_lower_watchdog(transport, tmp_path, capsys):
    if transport == "socketcan":
        if not Path("/sys/class/net/vcan0").exists():
            if os.environ.get("HIL_REQUIRE_VCAN") == "1":
                pytest.fail("HIL_REQUIRE_VCAN=1 but /sys/class/net/vcan0 does not exist")
            pytest.skip(SKIP_REASON)
        bus_args = ["--bus", "socketcan", "--channel", "vcan0"]
        mode = os.environ.get("HIL_CLOSED_LOOP_MODE", "fast")
        target, hold = 0.10, 0.2       # short: the guest runs ~9 ms a lockstep cycle
    else:
        bus_args = ["--bus", "udp_multicast", "--bus-opt", f"port={free_udp_port()}"]
        mode = os.environ.get("HIL_CLOSED_LOOP_MODE", "realtime")
        target, hold = TARGET, HOLD
    t_start = time.monotonic()
    WATCHDOG = WATCHDOG_FAST if mode == "fast" else WATCHDOG_RT
    summary, ready, evf = tmp_path / "bridge.json", tmp_path / "ready", tmp_path / "events.jsonl"
    run_args = ["run", "--profile", "forklift", *bus_args, "--summary", str(summary),
                "--trace-every", "10", "--ready-file", str(ready),
                "--watchdog-cycles", str(WATCHDOG), "--events-file", str(evf)]
    if mode == "fast":
        run_args.append("--fast")
    bridge = subprocess.Popen(hil_command(*run_args), cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    p1 = p2 = None
    try:
        # controller 1 starts with the bridge (it waits for the first sensor frame)
        p1 = _start_controller(bus_args, tmp_path / "c1.json", target, hold)
        p2 = _start_controller(bus_args, tmp_path / "c2.json", target, hold, "--join-after-watchdog")
        _wait_file(ready, bridge, 120 * SCALE, "hil run")
        c1 = _finish_controller(p1, tmp_path / "c1.json", 120 * SCALE)
        # controller 1 is gone: the watchdog fires, controller 2 takes over
        c2 = _finish_controller(p2, tmp_path / "c2.json", 120 * SCALE)
        assert "watchdog" in [json.loads(ln)["kind"] for ln in evf.read_text().splitlines()]
        time.sleep(0.3 * SCALE)
    finally:
        for p in (p1, p2):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
        bridge.send_signal(signal.SIGINT)
        try:
            _out, err = bridge.communicate(timeout=60 * SCALE)
        except subprocess.TimeoutExpired:
            bridge.kill()
            _out, err = bridge.communicate()
    assert bridge.returncode == 0, err
    s = json.loads(summary.read_text())
    fr = s["frames"]
    events = s["events"]
    kinds = [e["kind"] for e in events]

    # --- the counts, for the vcan harness and for people
    drops = [d for d in (s["bus"]["kernel_drops"], c1["kernel_drops"], c2["kernel_drops"])
             if d is not None]
    result = {
        "transport": transport, "mode": mode,
        # frames each side put on the bus while the other listened, and what arrived:
        # commands (controllers -> bridge) + sensor frames of the ticks after each
        # controller's first one (bridge -> controller)
        "frames_sent": c1["commands_sent"] + c2["commands_sent"]
        + c1["sensor_frames_expected"] + c2["sensor_frames_expected"],
        "frames_received": fr["commands_in"]
        + c1["sensor_frames_counted"] + c2["sensor_frames_counted"],
        "kernel_drops": sum(drops) if drops else None,
        "bridge_frames_sent": fr["out"], "bridge_frames_received": fr["in"],
        "commands_sent": c1["commands_sent"] + c2["commands_sent"],
        "commands_received": fr["commands_in"], "commands_valid": fr["commands_valid"],
        "rejected": fr["rejected_total"], "resync": fr["resync"],
        "sensor_frames_received_by_controllers": c1["sensor_frames"] + c2["sensor_frames"],
        "missed_ticks": c1["tick_gaps"] + c2["tick_gaps"],
        "kernel_drops_bridge": s["bus"]["kernel_drops"],
        "kernel_drops_controllers": [c1["kernel_drops"], c2["kernel_drops"]],
        "rcvbuf_applied": s["bus"].get("rcvbuf_applied"),
        "watchdog_events": kinds.count("watchdog"), "resume_events": kinds.count("resume"),
        "top": [c1["reached"].get("top"), c2["reached"].get("top")],
        "final_position_error_m": None,
        "overruns": s["timing"]["overruns"], "sim_s": s["sim_time_s"],
        "wall_s": round(time.monotonic() - t_start, 1),
    }

    # --- the decoded position matches the plant, sample by sample (bench tick k)
    cols = s["trace"]["columns"]
    ix = cols.index("x_fork")
    plant_x = {row[0]: row[ix] for row in s["trace"]["rows"]}
    errs = []
    for c in (c1, c2):
        pcol = c["record"]["columns"].index("position")
        for row in c["record"]["rows"]:
            if row[0] in plant_x:
                errs.append(abs(row[pcol] - plant_x[row[0]]))
    result["final_position_error_m"] = errs[-1] if errs else None
    result["max_position_error_m"] = max(errs) if errs else None
    tol = _position_tolerance(c1["position_channel"])   # 0.64 mm: the profile's draw wire + ADC
    result["position_tolerance_m"] = tol
    if transport == "socketcan":
        with capsys.disabled():
            print("CLOSED_LOOP_RESULT " + json.dumps(result), flush=True)

    assert len(errs) > 200, "too few common samples"
    assert max(errs) < tol, f"decoded position differs from the plant by {max(errs) * 1e3:.3f} mm"

    # --- lift, hold, lower reached their targets, twice (the second after the watchdog)
    for c in (c1, c2):
        assert c["done"], c["phases"]
        assert c["reached"]["top"] == pytest.approx(target, abs=0.008)
        assert c["reached"]["hold_end"] == pytest.approx(c["reached"]["top"], abs=0.002)  # held
        assert c["reached"]["bottom"] == pytest.approx(c["bottom"], abs=0.008)
        assert [p["phase"] for p in c["phases"]] == ["lift", "stop_top", "hold", "lower",
                                                      "stop_bottom", "done"]
    # --- no frame lost or rejected
    assert fr["rejected_total"] == 0, fr["rejected"]
    assert fr["commands_in"] == result["commands_sent"], "command frames lost"
    assert result["missed_ticks"] == 0, "sensor frames lost"
    assert result["frames_sent"] == result["frames_received"]
    assert fr["unknown_ids"] == 0 and fr["error_frames"] == 0 and fr["tx_failed"] == 0
    for d in [s["bus"]["kernel_drops"], c1["kernel_drops"], c2["kernel_drops"]]:
        assert d in (0, None)
    # --- the watchdog fired when controller 1 stopped, and the plant recovered
    assert kinds[:3] == ["ecu_connected", "watchdog", "resume"], kinds
    wd = events[1]
    # the last command answers tick last_k and arrives for cycle last_k + 1; 50 cycles later
    assert wd["k"] - wd["last_valid_k"] == WATCHDOG, wd
    # never before N cycles after the controller's last command; in lockstep its last command
    # is also the bridge's last valid one (+1 cycle of transport). In real time how late that
    # last frame arrives is a timing (a host stall delays it), measured in bench/, not tested.
    assert wd["k"] - c1["last_k"] >= WATCHDOG, (wd, c1["last_k"])
    if mode == "fast":
        assert wd["k"] - c1["last_k"] <= WATCHDOG + 2, (wd, c1["last_k"])
    assert events[2]["k"] > wd["k"] and events[2]["k"] >= c2["first_k"]
    assert wd["safe_inputs"] == [0.0, 0.0]
    state_col = cols.index("state")
    safe_rows = [r for r in s["trace"]["rows"] if wd["k"] <= r[0] < events[2]["k"]]
    assert all(r[state_col] == 1 for r in safe_rows)
    assert all(r[cols.index("u.speed_ref")] == 0.0 and r[cols.index("u.valve_open")] == 0.0
               for r in safe_rows)
    # controller 2 saw the safe state in the frames (bench_state) before the bridge resumed
    assert c2["safe_cycles_seen"] >= 1 and c2["first_k"] >= wd["k"]
    # the plant kept its state: controller 2 starts from where controller 1 left the fork
    assert c2["phases"][0]["x"] == pytest.approx(c1["reached"]["bottom"], abs=0.003)
    after = [r[ix] for r in s["trace"]["rows"] if r[0] > events[2]["k"]]
    assert max(after) == pytest.approx(target, abs=0.01)
