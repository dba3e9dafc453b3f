"""Benchmarks of logging and replay (issue 7).

- ``mcap_msgs_per_s``: messages written per second by McapLogger while a 1 kHz paced loop
  (hil.runtime.loop.Pacer) offers 250 messages a cycle (raw frames, decoded signals, records);
  ``mcap_dropped`` says how many it had to drop (goal: >= 200k/s, none dropped).
- ``mcap_lateness_p99_ratio``: p99 lateness of a 1 kHz paced loop stepping the forklift
  plant (16 sub-steps a cycle) and logging a demo-like load, divided by the same loop with
  logging off (goal <= 1.10). ``loop_lateness_p99_log_on_us`` / ``_off_us`` beside it.
- ``mcap_log_cpu_us_per_cycle``: CPU time the logging adds to one demo cycle of the loop
  thread (building the records + queueing + pickling), measured with thread_time.
- ``replay_rtf``: replay of a 20 s, 1 kHz forklift session to the plant, as a multiple of
  real time (goal >= 100).
- ``mcap_bytes_per_hour``: MCAP size per hour of demo-like logging at 1 kHz: per cycle the
  ECU command frame and two sensor frames (raw + decoded), the plant state and the energy
  ledger at the profile's state rate, loop timing at 10 Hz (the forklift plant runs a
  lift-hold-lower cycle so the data compress as real data would).
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def _forklift():
    try:
        from hil.profiles import load_profile
        return load_profile("forklift")
    except Exception as e:      # plant not in this build
        print(f"  (forklift profile not loadable: {e})")
        return None


def _commands(t):
    speed = np.clip((t % 6.0 - 0.5) * 300.0, 0.0, 250.0) * ((t % 6.0) < 2.5) - 40.0 * ((t % 6.0) > 3.5)
    valve = (((t % 6.0) > 0.4) & ((t % 6.0) < 2.6) | ((t % 6.0) > 3.4)).astype(float)
    return speed, valve


class _DemoLoad:
    """What the bridge logs per cycle in the demo: frames raw + decoded, plant state."""

    def __init__(self, prof):
        self.prof = prof
        self.model = prof.model
        self.plant = prof.make_plant()
        self.n_sub = int(round(1e-3 / prof.dt))
        self.ch_idx = [self.model.output_index(c) for c in self.model.channels]
        self.e_names = [n for n in self.model.outputs if n.startswith("E_")]
        self.e_idx = [self.model.output_index(n) for n in self.e_names]
        self.st_names = list(self.model.states)
        self.u = np.zeros(len(self.model.inputs))

    def cycle(self, k, t_ns, lg):
        t = k * 1e-3
        s, v = _commands(np.array([t]))
        self.u[0], self.u[1] = s[0], v[0]
        y = self.plant.advance(self.u, self.n_sub)
        if lg is None:
            return y
        ch = self.model.channels
        lg.log_frame(t_ns, 0x100, False, 4, bytes([k & 0xFF, k & 0x0F, int(s[0] * 50) & 0xFF, int(v[0])]),
                     "rx", name="FL_Cmd", signals={"speed_ref": float(s[0]), "valve_open": float(v[0]),
                                                   "AliveCounter": k & 15, "CRC": k & 0xFF})
        sp, tq, pel = float(y[self.ch_idx[0]]), float(y[self.ch_idx[1]]), float(y[self.ch_idx[5]])
        lg.log_frame(t_ns + 200_000, 0x201, False, 8, int(sp * 20).to_bytes(2, "little", signed=True) +
                     int(tq * 100).to_bytes(2, "little", signed=True) + b"\0\0\0\0", "tx", name="FL_Drive",
                     signals={"speed": sp, "torque": tq, "p_el": pel, "bench_state": 0})
        pp, pc, xf = float(y[self.ch_idx[2]]), float(y[self.ch_idx[3]]), float(y[self.ch_idx[4]])
        lg.log_frame(t_ns + 300_000, 0x200, False, 8, int(pp / 1e3).to_bytes(2, "little") +
                     int(pc / 1e3).to_bytes(2, "little") + int(xf * 1e4).to_bytes(2, "little") +
                     (k & 0xFFFF).to_bytes(2, "little"), "tx", name="FL_Sensors",
                     signals={"p_pump": int(pp / 1e3), "p_cyl": int(pc / 1e3), "x_fork": int(xf * 1e4), "tick": k & 0xFFFF})
        if lg.plant_due(t_ns):
            lg.log_plant(t_ns, {"speed_ref": float(s[0]), "valve_open": float(v[0])},
                         {c: float(y[i]) for c, i in zip(ch, self.ch_idx)},
                         states={n: float(x) for n, x in zip(self.st_names, self.plant.x)},
                         energy={n: float(y[i]) for n, i in zip(self.e_names, self.e_idx)})
        if k % 100 == 0:
            lg.log("/loop/timing", t_ns, {"lateness_p99_us": 20.0, "tet_p99_us": 300.0, "overruns": 0,
                                          "frames_in": k, "frames_out": 2 * k})
        return y


def bench_throughput(tmp: Path, seconds: float = 3.0, per_cycle: int = 250) -> dict:
    from hil.io.mcap_log import McapLogger
    from hil.runtime.loop import Pacer
    path = tmp / "flood.mcap"
    lg = McapLogger(path, chunk_seconds=1.0, fsync=False).start()
    time.sleep(0.3)                                  # writer process up
    pacer = Pacer(1_000_000, mode="realtime")
    n_cycles = int(seconds * 1000)
    data = bytes(range(8))
    rec = {"a": 1.0, "b": 2.0, "c": 3}
    t0 = time.perf_counter()
    pacer.start()
    for k in range(n_cycles):
        pacer.wait()
        t_ns = time.monotonic_ns()
        for j in range(per_cycle // 5):
            lg.log_frame(t_ns, 0x200 + j, False, 8, data, "tx", name="S", signals={"x": float(j), "k": k})
            lg.log_frame(t_ns, 0x100, False, 8, data, "rx")
            lg.log("/loop/x", t_ns, rec)
            lg.log("/loop/y", t_ns, rec)
    st = lg.close()
    wall = time.perf_counter() - t0
    return {"mcap_msgs_per_s": round(st["written"] / wall), "mcap_dropped": st["dropped"],
            "mcap_offered_msgs_per_s": round(per_cycle * 1000),
            "mcap_writer_msgs_per_cpu_s": round(st["written"] / st["writer_cpu_s"]) if st.get("writer_cpu_s") else None,
            "mcap_cores_busy_load1": round(os.getloadavg()[0], 2)}


def bench_lateness(prof, tmp: Path, seconds: float = 3.0, rounds: int = 3) -> dict:
    """Alternate logging off / on (``rounds`` times each, ``seconds`` each) in the same
    process, with the bridge's real-time set-up (SCHED_FIFO, affinity, mlockall where
    permitted); the figure is the median p99 with logging on over the median with it off."""
    from hil.io.mcap_log import McapLogger
    from hil.runtime.loop import GcGuard, LoopStats, Pacer, realtime_setup, realtime_undo
    runs = {"off": [], "on": []}
    tets = {"off": [], "on": []}
    dropped = 0
    rep = realtime_setup()
    try:
        for r in range(rounds):
            for mode in ("off", "on"):
                demo = _DemoLoad(prof)
                lg = McapLogger(tmp / f"lat_{mode}{r}.mcap", profile=prof).start() if mode == "on" else None
                time.sleep(0.3)
                pacer = Pacer(1_000_000, mode="realtime")
                n = int(seconds * 1000)
                stats = LoopStats(n, 1_000_000)
                with GcGuard() as gcg:
                    pacer.start()
                    for k in range(n):
                        late = pacer.wait()
                        t_start = time.monotonic_ns()
                        demo.cycle(k, t_start, lg)
                        t_end = time.monotonic_ns()
                        nxt = pacer.deadline(pacer.k)
                        stats.record(t_end - t_start, late, t_end > nxt)
                        gcg.maybe_collect(k, nxt - t_end)
                s = stats.summary()
                if lg is not None:
                    dropped += lg.close()["dropped"]
                runs[mode].append(s["lateness_p99_us"])
                tets[mode].append(s["tet_p99_us"])
    finally:
        realtime_undo(rep)
    off, on = float(np.median(runs["off"])), float(np.median(runs["on"]))
    return {"mcap_lateness_p99_ratio": round(on / off, 3) if off > 0 else math.nan,
            "loop_lateness_p99_log_on_us": round(on, 1), "loop_lateness_p99_log_off_us": round(off, 1),
            "loop_lateness_p99_runs_on_us": runs["on"], "loop_lateness_p99_runs_off_us": runs["off"],
            "loop_tet_p99_log_on_us": round(float(np.median(tets["on"])), 1),
            "loop_tet_p99_log_off_us": round(float(np.median(tets["off"])), 1),
            "mcap_dropped_demo": dropped,
            "loop_realtime": ",".join(k for k, v in rep.items() if isinstance(v, dict) and v.get("applied"))}


def bench_cpu_cost(prof, tmp: Path, n: int = 5000) -> dict:
    """CPU time of the loop thread per demo cycle with logging on minus off (thread_time, so
    other processes on the machine do not count)."""
    from hil.io.mcap_log import McapLogger
    out = {}
    for mode in ("off", "on", "off2", "on2"):
        demo = _DemoLoad(prof)
        lg = McapLogger(tmp / f"cpu_{mode}.mcap", profile=prof, fsync=False).start() if mode.startswith("on") else None
        for k in range(200):                      # warm
            demo.cycle(k, k * 1_000_000, None)
        c0 = time.thread_time()
        for k in range(200, 200 + n):
            demo.cycle(k, k * 1_000_000, lg)
        out[mode] = (time.thread_time() - c0) / n * 1e6
        if lg is not None:
            lg.close()
    off, on = min(out["off"], out["off2"]), min(out["on"], out["on2"])
    return {"mcap_log_cpu_us_per_cycle": round(on - off, 1), "loop_cpu_us_per_cycle_log_off": round(off, 1)}


def bench_replay(prof, seconds: float = 20.0) -> dict:
    from hil.analysis.replay import simulate_session
    from hil.io.session import Session
    T = 1e-3
    t = np.arange(int(seconds / T)) * T
    s, v = _commands(t)
    sess = Session("bench", t, {"speed_ref": s, "valve_open": v}, {c: np.zeros_like(t) for c in prof.model.channels},
                   profile="forklift")
    simulate_session(sess, prof)                 # warm (compiled code loaded)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        simulate_session(sess, prof)
        best = min(best, time.perf_counter() - t0)
    return {"replay_rtf": round(seconds / best, 1)}


def bench_size(prof, tmp: Path, seconds: float = 60.0) -> dict:
    from hil.io.mcap_log import McapLogger
    path = tmp / "demo_like.mcap"
    lg = McapLogger(path, profile=prof, dbc_text="VERSION \"\"\n", fsync=False).start()
    demo = _DemoLoad(prof)
    n = int(seconds * 1000)
    for k in range(n):
        demo.cycle(k, k * 1_000_000, lg)
    st = lg.close()
    size = path.stat().st_size
    return {"mcap_bytes_per_hour": int(size / seconds * 3600), "mcap_demo_msgs_per_cycle": round(st["written"] / n, 2),
            "mcap_demo_bytes_per_msg": round(size / st["written"], 1)}


def run() -> dict:
    res = {}
    with tempfile.TemporaryDirectory(prefix="bench_io_") as d:
        tmp = Path(d)
        res.update(bench_throughput(tmp))
        prof = _forklift()
        if prof is not None:
            res.update(bench_cpu_cost(prof, tmp))
            res.update(bench_lateness(prof, tmp))
            res.update(bench_replay(prof))
            res.update(bench_size(prof, tmp))
    return res


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k} = {v}")
