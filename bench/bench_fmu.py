"""Benchmark of the FMI plants (hil.fmu) beside the numba rig: what a bench cycle of 1 ms
costs with each plant, and the loop's TET with it.

Plants:
- ``rig``: the forklift rig, numba (32 steps of 31.25 us a cycle), through plant.rig.Plant;
- ``lift``: the lab's C lift FMU (tests/fmu_lift/lift.c, compiled here with cc -O2): one
  1 ms doStep = 500 explicit steps of 2 us of a pump, line, poppet, cylinder and mass,
  a few dozen flops each, plus FMPy's ctypes calls (set inputs, doStep, get outputs);
- ``forklift_fmu``: the forklift rig exported by ``hil fmu export`` (pythonfmu): the same
  numba step behind pythonfmu's C library, which calls back into Python for every call;
- ``crane``: crane-fmu's MobileCrane.fmu (a Python model with numpy and pint, PythonFMU).

Figures, for each plant P:
- ``fmu_P_cycle_p50_us`` / ``_p99_us``: one cycle's plant calls (set, doStep(s), get) over
  ``CYCLES`` cycles at safe inputs, in microseconds;
- ``fmu_P_rtf``: simulated over wall time of those cycles (> 1: faster than real time);
- ``fmu_P_loop_tet_p99_us``: the bridge's TET p99 with it, paced for ``LOOP_S`` simulated
  seconds on python-can's virtual bus without an ECU (sensor frames sent every cycle, the
  commands' watchdog holding the safe state); the crane at a twentieth of real time
  (``--scale 0.05``: its doStep does not fit 1 ms), its TET still the cycle's work.

Run: ``hil bench --only fmu`` (or ``python bench/bench_fmu.py``). Never a test.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.fmu.export import export_rig
from hil.runtime.bridge import Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.spec import RunSpec

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))      # the lab's lift FMU and its builder
from fmu_helpers import build_lift  # noqa: E402

CYCLES = int(os.environ.get("HIL_BENCH_FMU_CYCLES", "2000"))
LOOP_S = float(os.environ.get("HIL_BENCH_FMU_LOOP_S", "5"))

EXPORT_PROFILE = """name: forklift_fmu
base: forklift
plant:
  fmu: forklift.fmu
  step: {value: 1, unit: ms, source: "the bench's cycle"}
  inputs: {speed_ref: speed_ref, valve_open: valve_open}
  outputs: {speed: speed, torque: torque, p_pump: p_pump, p_cyl: p_cyl, x_fork: x_fork, p_el: p_el}
"""


def cycle_cost(prof, cycles: int) -> dict:
    plant = prof.make_plant()
    n_sub = max(1, int(round(prof.bridge.period_s / plant.dt)))
    u = np.asarray(prof.model.safe_inputs, dtype=np.float64)
    plant.advance(u, n_sub)                      # first call (numba dispatch) not counted
    ts = np.empty(cycles)
    t0 = time.perf_counter()
    for k in range(cycles):
        a = time.perf_counter_ns()
        plant.advance(u, n_sub)
        ts[k] = time.perf_counter_ns() - a
    wall = time.perf_counter() - t0
    if hasattr(plant, "close"):
        plant.close()
    return {"p50": float(np.percentile(ts, 50)) / 1e3, "p99": float(np.percentile(ts, 99)) / 1e3,
            "rtf": cycles * prof.bridge.period_s / wall}


def loop_tet(prof, seconds: float, mode: str, scale: float) -> float:
    chans = profile_channels(prof)
    c = contract_for(prof, channels=chans, warn=lambda m: None)
    bus = ManagedBus(BusConfig("virtual", f"b-{uuid.uuid4().hex[:8]}",
                               {"receive_own_messages": False}, 0))
    bus.open()
    plant = prof.make_plant()
    try:
        br = Bridge(c, plant, RunSpec.from_profile(prof, mode=mode, scale=scale,
                                                   realtime_setup=False), bus, channels=chans)
        s = br.run(seconds)
    finally:
        bus.close()
        if hasattr(plant, "close"):
            plant.close()
    return float(s["timing"]["tet_p99_us"])


def run() -> dict:
    fig: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench_fmu_") as td:
        td = Path(td)
        lift = build_lift(td / "lift")
        export_rig(load_profile("forklift"), td / "fk" / "forklift.fmu")
        (td / "fk" / "forklift_fmu.yaml").write_text(EXPORT_PROFILE)
        plants = [("rig", load_profile("forklift"), "realtime", 1.0),
                  ("lift", load_profile(lift.parent / "lift.yaml"), "realtime", 1.0),
                  ("forklift_fmu", load_profile(td / "fk" / "forklift_fmu.yaml"), "realtime", 1.0),
                  ("crane", load_profile("crane"), "scaled", 0.05)]
        for name, prof, mode, scale in plants:
            cycles = CYCLES if name != "crane" else max(200, CYCLES // 10)
            c = cycle_cost(prof, cycles)
            fig[f"fmu_{name}_cycle_p50_us"] = round(c["p50"], 1)
            fig[f"fmu_{name}_cycle_p99_us"] = round(c["p99"], 1)
            fig[f"fmu_{name}_rtf"] = round(c["rtf"], 2)
            fig[f"fmu_{name}_loop_tet_p99_us"] = round(
                loop_tet(prof, LOOP_S if name != "crane" else min(LOOP_S, 0.5), mode, scale), 1)
    return fig


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k} = {v}")
