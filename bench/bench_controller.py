"""Benchmark of the reference controller's own cost: its CPU per bench tick answered, with
nothing diagnostic asked (no UDS request, no XCP master: the servers idle, as on a bench
that only runs the cycle).

Figures (as ``hil bench`` names them):
- controller_cpu_us_per_tick: ``hil controller``'s process CPU time over the ticks it
  answered (its summary's ``cpu_per_tick_us``), the best of HIL_BENCH_CONTROLLER_RUNS
  (default 5) lockstep runs of the forklift's lift_hold_lower to 0.5 m, 3 simulated s each
  (lockstep: the bridge waits for each answer, so no tick is lost to the machine's load;
  the best of several because the machine is shared);
- controller_cpu_us_per_tick_median: the median of the same runs;
- controller_ticks: the ticks of one run.

Run: ``hil bench --only controller`` (or ``python bench/bench_controller.py``). Never a test.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hil.testing.bench import BenchSpec, HilBench  # noqa: E402  (after the path set-up)

RUNS = int(os.environ.get("HIL_BENCH_CONTROLLER_RUNS", "5"))
SIM_S = 3.0


def one_run(out: Path) -> dict:
    spec = BenchSpec(profile="forklift", ecu_args=["--target", "0.5", "--hold", "1.0"])
    with HilBench(spec, out) as b:
        b.run_for(SIM_S)
    return json.loads((out / "ecu.json").read_text())


def run() -> dict:
    per_tick, ticks = [], 0
    with tempfile.TemporaryDirectory(prefix="hil-bench-ctl-") as d:
        for i in range(RUNS):
            s = one_run(Path(d) / f"run{i}")
            per_tick.append(float(s["cpu_per_tick_us"]))
            ticks = s["last_k"] - s["first_k"] + 1
    return {"controller_cpu_us_per_tick": min(per_tick),
            "controller_cpu_us_per_tick_median": round(statistics.median(per_tick), 1),
            "controller_ticks": ticks}


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
