"""Benchmark of the external contracts (issue 16): bus load of each mapped frame set with its
mixed cycle times, the per-frame codec cost of the ECU's layouts, and the paced loop on the
ECU's DBC (10 ms and 100 ms frames, Motorola, multiplexed) against the reference controller.

Figures (as ``hil bench`` names them):
- contract_<profile>_load_pct, _frames_per_s, _kbit_per_s: worst-case bus load of the
  profile's frame set at its bit rate (hil.contract.busload; CAN FD with its data phase);
- contract_<profile>_encode_us / _decode_us: one sensor frame through the bench's
  endpoint (the precompiled Intel path where it applies, cantools for Motorola, floats and
  multiplexing), mean of 20000, per frame;
- contract_loop_*: ``hil run`` on forklift_ecu in real time for HIL_BENCH_CONTRACT_S
  (default 20) seconds with ``hil controller`` on the same DBC: lateness p50/p99/p99.9/max
  in us, overruns, TET p99 as a fraction of the period, frames out per second of each id.

Run: ``hil bench --only contract`` (or ``python bench/bench_contract.py``). Never a test.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hil.profiles import load_profile  # noqa: E402
from hil.contract.dbc import contract_for, profile_channels  # noqa: E402
from hil.contract.endpoint import Endpoint  # noqa: E402
from hil.contract.model import E2E_KINDS, SignalKind  # noqa: E402
from hil.procs import Child, free_udp_port, hil_command  # noqa: E402  (after the path set-up)

PROFILES = ("forklift", "forklift_ecu", "forklift_fd", "wheel_loader", "wheel_loader_j1939")
DURATION_S = float(os.environ.get("HIL_BENCH_CONTRACT_S", "20"))
N_CODEC = 20000


def _codec_figures(name: str, c) -> dict:
    out = {}
    enc_total = dec_total = 0.0
    n_frames = 0
    for f in c.sensors:
        ep = Endpoint(f)
        vals = {s.name: (s.minimum + s.maximum) / 2 if s.kind not in ("mux",) else s.ref[0]
                for s in f.signals if s.kind not in E2E_KINDS}
        for s in f.signals:
            if (s.kind in (SignalKind.TICK, SignalKind.STATE, SignalKind.MUX, SignalKind.CONST)
                    or s.channel_form == "counts"):
                vals[s.name] = round(vals[s.name])
        data = bytes(ep.encode(vals))
        t0 = time.perf_counter()
        for _ in range(N_CODEC):
            ep.encode(vals)
        t1 = time.perf_counter()
        for _ in range(N_CODEC):
            ep.receive(data, f.extended, f.is_fd)
        t2 = time.perf_counter()
        enc_total += (t1 - t0) / N_CODEC
        dec_total += (t2 - t1) / N_CODEC
        n_frames += 1
    out[f"contract_{name}_encode_us"] = round(1e6 * enc_total / max(1, n_frames), 2)
    out[f"contract_{name}_decode_us"] = round(1e6 * dec_total / max(1, n_frames), 2)
    return out


def static_figures() -> dict:
    """Bus load and codec cost of every profile's contract (no bus, no plant)."""
    out = {}
    for name in PROFILES:
        prof = load_profile(name)
        c = contract_for(prof, channels=profile_channels(prof), warn=None)
        bl = c.bus_load()
        out[f"contract_{name}_load_pct"] = round(100 * bl.load, 2)
        out[f"contract_{name}_frames_per_s"] = round(bl.frames_per_s, 1)
        out[f"contract_{name}_kbit_per_s"] = round(bl.bits_per_s / 1e3, 2)
        out.update(_codec_figures(name, c))
    return out


def loop_figures() -> dict:
    """The paced loop on forklift_ecu against the reference controller."""
    port = free_udp_port()
    bus = ["--bus", "udp_multicast", "--bus-opt", f"port={port}"]
    with tempfile.TemporaryDirectory() as td:
        summary, ready = Path(td) / "b.json", Path(td) / "ready"
        br = Child("hil run", hil_command("run", "--profile", "forklift_ecu", *bus,
                                          "--summary", str(summary), "--ready-file", str(ready),
                                          "--duration", str(DURATION_S)),
                   log=Path(td) / "b.stderr", stdout=None, cwd=ROOT)
        ctl = Child("hil controller", hil_command("controller", "--profile", "forklift_ecu", *bus,
                                                  "--duration", str(DURATION_S), "--wait", "60"),
                    log=Path(td) / "c.stderr", stdout=None, cwd=ROOT)
        try:
            br.start()
            ctl.start()
            rc = br.wait(DURATION_S + 180)
        finally:
            ctl.stop(grace_s=30.0)
            br.stop()
        if rc != 0:
            raise RuntimeError(f"hil run failed: {br.exited()}")
        s = json.loads(summary.read_text())
    t = s["timing"]
    sim = s["sim_time_s"] or 1.0
    out = {"contract_loop_duration_s": sim}
    for k in ("lateness_p50_us", "lateness_p99_us", "lateness_p999_us", "lateness_max_us",
              "overruns", "tet_p99_frac"):
        if k in t:
            out[f"contract_loop_{k}"] = t[k]
    for fid, n in s["frames"]["out_by_id"].items():
        out[f"contract_loop_out_{fid}_per_s"] = round(n / sim, 1)
    out["contract_loop_commands_per_s"] = round(s["frames"]["commands_in"] / sim, 1)
    out["contract_loop_rejected"] = s["frames"]["rejected_total"]
    return out


def run() -> dict:
    out = static_figures()
    out.update(loop_figures())
    return out


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k} = {v}")
