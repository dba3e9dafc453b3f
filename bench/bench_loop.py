"""Benchmark of the paced loop and the CAN path (issue 5): the forklift bridge at 1 kHz over
the host-only udp_multicast bus, against an ECU process, for 60 s; then the receive rate.

Figures (as ``hil bench`` names them):
- loop_lateness_p50_us / p99 / p999 / max, loop_overruns, loop_tet_p99_frac: from the
  bridge's own stats (``hil run --summary``) over a 60 s real-time run;
- loop_output_latency_p50_us / p99: from a cycle's start until its last sensor frame was
  handed to the bus (by the transmit thread, hil.runtime.busio); ``loop_bus_io`` says where the
  bus I/O ran (``thread`` / ``cycle``; ``HIL_BENCH_BUS_IO`` overrides the profile) and
  ``loop_io_rx_cpu_us_per_cycle`` / ``loop_io_tx_cpu_us_per_cycle`` give the I/O threads'
  own CPU time per cycle, which TET does not contain; ``loop_cpu_us_per_cycle`` is the
  bridge's whole CPU per cycle (mean TET + the I/O threads);
- roundtrip_p50_periods / roundtrip_p99_periods: a command frame sent by the ECU process
  until its effect shows in a sensor frame, measured on the ECU's clock. The ECU lifts the
  fork to 0.3 m, then every 40 ms reverses the speed reference (+-60 rad/s, valve open);
  the effect is the converter's torque in a ``FL_Drive`` frame having gone a tenth
  (``SHOWS``) of the way from its old level to its new one (the levels are measured just
  before each reversal; ``roundtrip_swing_nm`` gives their mean distance). ``roundtrip_mid_p50_periods`` /
  ``_p99`` are the same until it has gone half way, the figure reported before: the speed
  loop reverses the torque within the cycle that applies the command, but the torque
  channel's 1 ms filter delays the half-way point (in lockstep, with no transport delay,
  58 % of the flips cross it in the first sensor frame and 41 % in the second, so that
  figure is ~1 or ~2 periods by the plant alone). When the wobble has let the fork sink
  below 0.2 m the ECU lifts it back to 0.3 m first (no samples meanwhile). In periods of 1 ms.
- rx_frames_per_s: the most command frames per second the bridge received, E2E-checked and
  decoded with at most 0.1 % loss, while a sender process offered paced bursts (5000 to
  30000 frames/s, 3 s each); beside it ``rx_offered_per_s``, ``rx_lost`` and each step's
  ``rx_at_<rate>_received_per_s`` / ``rx_at_<rate>_lost`` (the loss is the kernel's drop count).

Run: ``hil bench --only loop`` (or ``python bench/bench_loop.py``). Never a test.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from hil.contract import e2e
from hil.runtime.loop import realtime_setup

sys.path.insert(0, str(Path(__file__).resolve().parent))   # bench/: its shared peer module
from peer import forklift_ecu, free_udp_port, start_bridge, start_peer, stop_bridge  # noqa: E402

DURATION_S = float(os.environ.get("HIL_BENCH_LOOP_S", "60"))
BUS_IO = os.environ.get("HIL_BENCH_BUS_IO")      # "thread" / "cycle": override the profile


# ---------------------------------------------------------------- the ECU peer (subprocess)
SHOWS = 0.1    # the effect shows when the torque has gone a tenth of the way to its new level


def ecu_roundtrip(port: int, duration: float, out: str) -> None:
    ch, c, bus = forklift_ecu(port)
    realtime_setup(priority=40, cpu=0, mlock=False)
    cmd, drive, sens = c.frame("FL_Cmd"), c.frame("FL_Drive"), c.frame("FL_Sensors")
    sender = e2e.Sender(cmd.frame_id)
    torque = ch["torque"]
    xch = ch["x_fork"]
    W = 60.0
    phase = "lift"
    w = 150.0
    t_change = None            # send time of the command that reversed the speed
    level_hi = level_lo = None
    sign = +1
    rts = []                   # until the effect shows (SHOWS of the way)
    rts_mid = []               # until the torque has gone half way
    first = None
    swings = []
    n_cycles = 0
    t_end = time.monotonic() + duration
    last_flip = 0
    tq = 0.0
    while time.monotonic() < t_end:
        m = bus.recv(0.5)
        if m is None:
            continue
        now = time.monotonic_ns()
        if m.arbitration_id == drive.frame_id:
            d = drive.message.decode(m.data, decode_choices=False)
            tq = torque.from_counts(int(d["torque"]))
            if t_change is not None and level_hi is not None and level_hi != level_lo:
                # how far the torque has gone from the old level towards the new one
                prog = ((tq - level_lo) if sign > 0 else (level_hi - tq)) / (level_hi - level_lo)
                if first is None and prog >= SHOWS:
                    first = now - t_change
                if prog >= 0.5:
                    rts.append(first if first is not None else now - t_change)
                    rts_mid.append(now - t_change)
                    t_change = None
            continue
        if m.arbitration_id != sens.frame_id:
            continue
        d = sens.message.decode(m.data, decode_choices=False)
        x = xch.from_counts(int(d["x_fork"]))
        n_cycles += 1
        flip = False
        if phase == "lift":
            if x >= 0.3:
                phase, w, last_flip = "wobble", W, n_cycles
        elif x < 0.2:
            # the +-W wobble sinks the fork (~6 mm/s net: lowering at -W moves more than
            # lifting at +W); in ~50 s it would reach the end stop, and as it sinks the
            # torque levels move, so the crossing test below measured the plant, not the
            # bridge (one direction's round trip grew to 24 periods). Lift it back to
            # mid-stroke; no sample meanwhile.
            phase, w, sign = "lift", 150.0, +1
            level_hi = level_lo = t_change = None
        else:
            # levels of the torque in each half period, just before the flip
            if n_cycles - last_flip >= 40:
                if sign > 0:
                    level_hi = tq
                else:
                    level_lo = tq
                if level_hi is not None and level_lo is not None:
                    swings.append(level_hi - level_lo)
                sign = -sign
                w = sign * W
                last_flip = n_cycles
                flip = True
        data = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 1,
                                             "speed_ref": w}, strict=False))
        bus.send(can.Message(arbitration_id=cmd.frame_id, data=sender.protect(data),
                             is_extended_id=False))
        if phase == "wobble" and flip and level_hi is not None and level_lo is not None:
            t_change = time.monotonic_ns()
            first = None
    bus.close()
    Path(out).write_text(json.dumps({"roundtrip_ns": rts, "roundtrip_mid_ns": rts_mid,
                                     "swing_nm": float(sum(swings) / len(swings)) if swings else None,
                                     "cycles": n_cycles}))


def blaster(port: int, rate: float, seconds: float, out: str) -> None:
    """Offer valid command frames at ``rate`` per second (paced in 1 ms batches)."""
    _ch, c, bus = forklift_ecu(port)
    cmd = c.frame("FL_Cmd")
    s = e2e.Sender(cmd.frame_id)
    msg = can.Message(arbitration_id=cmd.frame_id, data=bytes(4), is_extended_id=False)
    base = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 0,
                                         "speed_ref": 0.0}, strict=False))
    sent = 0
    t0 = time.monotonic()
    while True:
        el = time.monotonic() - t0
        if el >= seconds:
            break
        due = int(el * rate)
        while sent < due:
            msg.data = s.protect(bytearray(base))
            if bus.send(msg):
                sent += 1
            else:
                break
        time.sleep(0.0005)
    bus.close()
    Path(out).write_text(json.dumps({"sent": sent, "seconds": seconds}))


# ---------------------------------------------------------------- run()
def run() -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="bench_loop_"))
    fig: dict = {}
    # 1) 60 s real time with the round-trip ECU
    port = free_udp_port()
    summ, ready = tmp / "b1.json", tmp / "r1"
    br = start_bridge(port, summ, ready, extra=("--bus-io", BUS_IO) if BUS_IO else ())
    ecu = start_peer("ecu peer", __file__, "--ecu", port, DURATION_S, tmp / "ecu.json")
    try:
        ecu.wait(DURATION_S + 180)
    finally:
        ecu.stop()
        stop_bridge(br)
    s = json.loads(summ.read_text())
    t = s["timing"]
    fig.update({"loop_lateness_p50_us": t["lateness_p50_us"], "loop_lateness_p99_us": t["lateness_p99_us"],
                "loop_lateness_p999_us": t["lateness_p999_us"], "loop_lateness_max_us": t["lateness_max_us"],
                "loop_overruns": t["overruns"], "loop_cycles": t["cycles"],
                "loop_tet_p50_us": t["tet_p50_us"], "loop_tet_p99_frac": t["tet_p99_frac"],
                "loop_output_latency_p50_us": t.get("output_latency_p50_us"),
                "loop_output_latency_p99_us": t.get("output_latency_p99_us"),
                "loop_bus_io": s["bus_io"]["mode"],
                "loop_io_rx_cpu_us_per_cycle": s["bus_io"].get("rx_thread_cpu_us_per_cycle"),
                "loop_io_tx_cpu_us_per_cycle": s["bus_io"].get("tx_thread_cpu_us_per_cycle"),
                # the bridge's whole CPU per cycle: the loop thread's mean TET plus the I/O
                # threads (in the cycle mode, TET alone holds the I/O)
                "loop_cpu_us_per_cycle": round(t["tet_mean_us"]
                                               + (s["bus_io"].get("rx_thread_cpu_us_per_cycle") or 0.0)
                                               + (s["bus_io"].get("tx_thread_cpu_us_per_cycle") or 0.0), 1),
                "loop_rejected": s["frames"]["rejected_total"],
                "loop_sched_fifo": bool(s["realtime"]["sched_fifo"]["applied"]),
                "loop_mlockall": bool(s["realtime"]["mlockall"]["applied"]),
                # the periodic interruptions of the loop's CPU found at start: rate, cost,
                # where they fell after a deadline at the start (hil.runtime.bridge)
                "loop_interruptions": [f"{x['hz']} Hz {x['cost_us']} us at {x['after_deadline_us']} us"
                                       for x in s["interruptions"].get("sources", [])]})
    r = json.loads((tmp / "ecu.json").read_text())
    rt = np.array(r["roundtrip_ns"], dtype=float) / 1e6     # ms = periods at 1 kHz
    if len(rt):
        fig["roundtrip_p50_periods"] = round(float(np.percentile(rt, 50)), 3)
        fig["roundtrip_p99_periods"] = round(float(np.percentile(rt, 99)), 3)
        fig["roundtrip_samples"] = int(len(rt))
    rm = np.array(r.get("roundtrip_mid_ns", []), dtype=float) / 1e6
    if len(rm):
        fig["roundtrip_mid_p50_periods"] = round(float(np.percentile(rm, 50)), 3)
        fig["roundtrip_mid_p99_periods"] = round(float(np.percentile(rm, 99)), 3)
    if r.get("swing_nm") is not None:
        fig["roundtrip_swing_nm"] = round(r["swing_nm"], 2)
    # 2) receive rate: paced bursts of valid command frames
    best = None
    for rate in (5000, 10000, 15000, 20000, 30000):
        port = free_udp_port()
        summ, ready = tmp / f"b_{rate}.json", tmp / f"r_{rate}"
        br = start_bridge(port, summ, ready, extra=("--watchdog-cycles", "100000"))
        blast = start_peer("blaster", __file__, "--blast", port, rate, "3", tmp / f"bl_{rate}.json")
        try:
            blast.wait(120.0)
            time.sleep(0.3)
        finally:
            blast.stop()
            stop_bridge(br)
        s = json.loads(summ.read_text())
        sent = json.loads((tmp / f"bl_{rate}.json").read_text())["sent"]
        got = s["frames"]["commands_in"]
        valid = s["frames"]["commands_valid"]
        lost = sent - got
        step = {"offered_per_s": sent / 3.0, "received_per_s": got / 3.0, "valid": valid,
                "lost": lost, "kernel_drops": s["bus"]["kernel_drops"],
                "rejected": s["frames"]["rejected_total"]}
        fig[f"rx_at_{rate}_received_per_s"] = round(step["received_per_s"])
        fig[f"rx_at_{rate}_lost"] = lost
        if lost <= 0.001 * sent and (best is None or step["received_per_s"] > best["received_per_s"]):
            best = step
        if lost > 0.01 * sent:
            break
    if best is not None:
        fig["rx_frames_per_s"] = round(best["received_per_s"])
        fig["rx_offered_per_s"] = round(best["offered_per_s"])
        fig["rx_lost"] = best["lost"]
    return fig


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--ecu":
        ecu_roundtrip(int(sys.argv[2]), float(sys.argv[3]), sys.argv[4])
    elif len(sys.argv) > 1 and sys.argv[1] == "--blast":
        blaster(int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), sys.argv[5])
    else:
        print(json.dumps(run(), indent=2))
