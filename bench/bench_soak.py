"""Soak: the forklift bridge at 1 kHz in real time for an hour against an ECU process, with
the MCAP log on. Run by hand (``hil bench --only soak``; ``HIL_BENCH_SOAK_S`` shortens it),
never in CI and never in a plain ``hil bench``.

What it shows:
- memory flat: the bridge's resident set (``VmRSS``) sampled every 10 s; the figure is its
  growth from the end of the first minute (after start-up, numba and the first log chunks)
  to the loop's last 10 s (``soak_rss_growth_mb``), beside ``soak_rss_mb_start`` / ``_end``,
  the straight line's slope and the curve by minute; the last sample, taken while the summary
  is built, apart (``soak_rss_mb_after_loop``);
- no drift of lateness: the bridge's lateness per 60 s window (``timing.lateness_windows``
  in its summary; the ring holds the whole run when ``--duration`` is given), the first and
  last windows' p99 and the slope of a straight line through every window's p99
  (``soak_lateness_p99_slope_us_per_h``), and the worst window's p99.9;
- zero lost frames: commands the ECU sent before the bridge's last read of the bus
  (``frames.last_read_monotonic_ns`` in its summary; CLOCK_MONOTONIC is the machine's, so
  the ECU's send times compare with it) against commands the bridge received; the ECU's
  answers to the last sensor frames, sent after that read, are counted apart
  (``soak_commands_after_stop``: missed by a bridge that had ended, not lost); sensor
  frames missing at the ECU from its first one on (the gaps of the tick counter),
  rejections and kernel drops;
- the log complete: the MCAP read back, its ``/can/rx`` and ``/can/tx`` messages against
  the bridge's frame counts, and the logger's dropped count.

The ECU process (off the bridge's CPU, SCHED_FIFO 40: an ECU has its own CPU) answers
every ``FL_Sensors`` frame with one ``FL_Cmd``: lift the fork to
0.75 m, then hold it there with a slow +-20 rad/s sine on the speed reference (period 4 s),
so that the pump, the converter and the valves keep working for the whole hour.
"""

from __future__ import annotations

import collections
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from hil.contract import e2e
from hil.ecu.controller import off_the_bridge_cpu
from hil.runtime.loop import realtime_setup
from hil.io.mcap_read import read_mcap

sys.path.insert(0, str(Path(__file__).resolve().parent))   # bench/: its shared peer module
from peer import forklift_ecu, free_udp_port, start_bridge, start_peer  # noqa: E402
DURATION_S = float(os.environ.get("HIL_BENCH_SOAK_S", "3600"))
BY_HAND = True          # hil bench runs it only when named in --only


def ecu(port: int, duration: float, out: str) -> None:
    """The ECU peer: one command per sensor frame; counts what it sent and received."""
    ch, c, bus = forklift_ecu(port)
    cmd, sens = c.frame("FL_Cmd"), c.frame("FL_Sensors")
    tick_max = int(sens.message.get_signal_by_name("tick").maximum) + 1
    sender = e2e.Sender(cmd.frame_id)
    xch = ch["x_fork"]
    sent = received = gaps = missed = 0
    recent = collections.deque(maxlen=60000)     # the last 60 s of send times [ns]
    last_tick = None
    lifting = True
    t_end = time.monotonic() + duration + 5.0
    while time.monotonic() < t_end:
        m = bus.recv(0.5)
        if m is None:
            if received and not lifting:
                break          # the bridge has ended its run
            continue
        if m.arbitration_id != sens.frame_id:
            continue
        d = sens.message.decode(m.data, decode_choices=False)
        received += 1
        tick = int(d["tick"])
        if last_tick is not None and tick != (last_tick + 1) % tick_max:
            gaps += 1
            missed += (tick - last_tick - 1) % tick_max
        last_tick = tick
        x = xch.from_counts(int(d["x_fork"]))
        if lifting and x >= 0.75:
            lifting = False
        w = 150.0 if lifting else 20.0 * math.sin(2 * math.pi * received / 4000.0)
        data = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 1,
                                             "speed_ref": w}, strict=False))
        t_send = time.monotonic_ns()          # before the send: a frame in flight counts as sent
        if bus.send(can.Message(arbitration_id=cmd.frame_id, data=sender.protect(data),
                                is_extended_id=False)):
            sent += 1
            recent.append(t_send)
    bus.close()
    Path(out).write_text(json.dumps({"sent": sent, "received": received, "tick_gaps": gaps,
                                     "ticks_missed": missed, "recent_send_ns": list(recent)}))


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run() -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    port = free_udp_port()
    summ, ready, log = tmp / "s.json", tmp / "ready", tmp / "soak.mcap"
    br = start_bridge(port, summ, ready, extra=("--duration", repr(DURATION_S), "--log", str(log)))
    peer = start_peer("ecu peer", __file__, "--ecu", port, repr(DURATION_S), tmp / "ecu.json")
    rss: list[tuple[float, float]] = []
    t0 = time.monotonic()
    try:
        while br.poll() is None:
            r = _rss_mb(br.pid)
            if r is not None:
                rss.append((time.monotonic() - t0, r))
            time.sleep(10.0)
        err = br.stderr_text()
        peer.wait(60.0)
    finally:
        peer.stop()
        br.stop()
    if br.returncode != 0:
        print(err[-2000:])
        return {"soak_exit_code": br.returncode}
    s = json.loads(summ.read_text())
    e = json.loads((tmp / "ecu.json").read_text())
    t, fr = s["timing"], s["frames"]
    wins = t.get("lateness_windows", [])
    p99 = np.array([w["lateness_p99_us"] for w in wins if w["cycles"] >= 1000])
    fig = {"soak_duration_s": DURATION_S, "soak_cycles": t["cycles"], "soak_overruns": t["overruns"],
           "soak_lateness_p99_us": t.get("lateness_p99_us"),
           "soak_lateness_p999_us": t.get("lateness_p999_us"),
           "soak_lateness_max_us": t.get("lateness_max_us"),
           "soak_windows": len(wins)}
    if len(p99):
        hours = np.arange(len(p99)) * 60.0 / 3600.0
        slope = float(np.polyfit(hours, p99, 1)[0]) if len(p99) > 2 else 0.0
        fig.update({"soak_lateness_p99_first_window_us": round(float(p99[0]), 2),
                    "soak_lateness_p99_last_window_us": round(float(p99[-1]), 2),
                    "soak_lateness_p99_slope_us_per_h": round(slope, 2),
                    "soak_lateness_p999_worst_window_us": max(w["lateness_p999_us"] for w in wins)})
    # the loop's own samples: from the end of the first minute to 10 s before its end (the
    # bridge is ready, so its loop runs, when start_bridge returns). The samples after that
    # are the summary being built: the percentiles of the whole run's ring (3 x 8 bytes a
    # cycle) sort copies of it, tens of MB an hour held by a process under mlockall until it
    # exits; that peak is reported apart, not as growth.
    in_loop = [(tt, r) for (tt, r) in rss if 60.0 <= tt <= DURATION_S - 10.0] or rss
    if in_loop:
        fig.update({"soak_rss_mb_start": round(in_loop[0][1], 1),
                    "soak_rss_mb_end": round(in_loop[-1][1], 1),
                    "soak_rss_growth_mb": round(in_loop[-1][1] - in_loop[0][1], 1),
                    "soak_rss_mb_after_loop": round(rss[-1][1], 1),
                    # one sample a minute: growth that levels off is the allocator settling,
                    # a straight line a leak (its slope, per hour)
                    "soak_rss_mb_by_minute": [round(r, 1) for (_tt, r) in rss[::6]]})
        if len(in_loop) > 2:
            fig["soak_rss_slope_mb_per_h"] = round(float(np.polyfit(
                [tt / 3600.0 for tt, _ in in_loop], [r for _, r in in_loop], 1)[0]), 1)
    stop_ns = fr.get("last_read_monotonic_ns")
    after = sum(1 for t_s in e["recent_send_ns"] if stop_ns is None or t_s > stop_ns)
    fig.update({"soak_commands_sent": e["sent"], "soak_commands_received": fr["commands_in"],
                "soak_commands_after_stop": after,
                "soak_commands_lost": e["sent"] - after - fr["commands_in"],
                # sensor frames lost after the ECU's first one: the gaps of the tick counter
                "soak_sensor_frames_lost": e["ticks_missed"], "soak_ecu_tick_gaps": e["tick_gaps"],
                "soak_rejected": fr["rejected_total"],
                "soak_kernel_drops": s["bus"]["kernel_drops"],
                # the ECU peer (a normal-priority process) silent for the watchdog time: on a
                # busy machine it is the peer, not the bridge, that misses its answers
                "soak_watchdog_events": sum(ev["kind"] == "watchdog" for ev in s["events"])})
    counts = {"/can/rx": 0, "/can/tx": 0}

    def count(topic, _t, _payload):
        if topic in counts:
            counts[topic] += 1

    read_mcap(log, topics=set(counts), decode=False, on_message=count)
    fig.update({"soak_log_can_rx": counts["/can/rx"], "soak_log_can_tx": counts["/can/tx"],
                # /can/rx holds the commands (the bus's echo of our own frames is not logged)
                "soak_log_missing_rx": fr["commands_in"] - counts["/can/rx"],
                "soak_log_missing_tx": fr["out"] - counts["/can/tx"],
                "soak_log_dropped": s.get("log", {}).get("dropped"),
                "soak_log_mb": round(log.stat().st_size / 1e6, 1)})
    return fig


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--ecu":
        # an ECU has its own CPU: the peer runs off the bridge's CPU under SCHED_FIFO 40
        # (below the bridge's 50), as `hil controller` in real time does, so that a normal
        # process's load on the machine is not counted as frames the bench lost
        off_the_bridge_cpu()
        realtime_setup(priority=40, cpu=None, mlock=False)
        ecu(int(sys.argv[2]), float(sys.argv[3]), sys.argv[4])
    else:
        print(json.dumps(run(), indent=2))
