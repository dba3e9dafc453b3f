"""The loop against this machine's own floor, in one run: cyclictest (Debian's ``rt-tests``)
at 1 kHz under SCHED_FIFO, then the bridge's real-time loop against an ECU process, then
cyclictest again; the bridge's lateness p99 / p99.9 / max as ratios to cyclictest's.

cyclictest measures what the kernel and the machine give a thread that sleeps until an
absolute deadline (``clock_nanosleep``) and is woken: the lateness of its wake-up. The
bridge's lateness is the same quantity for its own loop (``hil.runtime.loop.Pacer``: the
wake-up after its deadline, sleep then spin). Both run on the loop's CPU (the last one) at
the loop's priority (50). The ratio is taken against the worse of the two cyclictest runs
(before and after), and both are reported, so that a machine that got busier during the run
shows as a spread between them. Goal: ratio <= 1.5 at p99.9 (the bridge's tail is the
machine's tail, so that a lost deadline is never the code's).

Run: ``hil bench --only floor`` (``HIL_BENCH_FLOOR_S``, default 60 s per part). Needs
cyclictest: ``bench/setup-host.sh`` installs it (Debian ``rt-tests``). Never a test.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))   # bench/: its shared peer module
from peer import ROOT, free_udp_port, start_bridge, start_peer  # noqa: E402
DURATION_S = float(os.environ.get("HIL_BENCH_FLOOR_S", "60"))
PRIORITY = 50            # hil.runtime.loop.realtime_setup's default: the loop's priority
HIST_US = 20000          # cyclictest's histogram range (1 us buckets)
BY_HAND = True           # hil bench runs it only when named in --only (it needs cyclictest)


def cyclictest(seconds: float, cpu: int) -> dict:
    """cyclictest at 1 kHz for ``seconds``: p50 / p99 / p99.9 / max wake-up latency in us."""
    r = subprocess.run(["cyclictest", "-m", "-q", "-p", str(PRIORITY), "-a", str(cpu),
                        "-i", "1000", "-D", f"{int(seconds)}s", "-h", str(HIST_US)],
                       capture_output=True, text=True, timeout=seconds + 60)
    if r.returncode != 0:
        raise RuntimeError(f"cyclictest failed: {r.stderr.strip()[:300]}")
    counts = np.zeros(HIST_US, dtype=np.int64)
    over = 0
    mx = None
    for line in r.stdout.splitlines():
        if line.startswith("# Max Latencies:"):
            mx = float(line.split(":")[1].split()[0])
        elif line.startswith("# Histogram Overflows:"):
            over = int(line.split(":")[1].split()[0])
        elif line and line[0].isdigit():
            us, n = line.split()[:2]
            counts[int(us)] = int(n)
    tot = counts.sum() + over
    c = np.cumsum(counts)

    def pct(q: float) -> float:
        i = int(np.searchsorted(c, q * tot))
        return float(i) if i < HIST_US else float(mx)

    return {"samples": int(tot), "p50_us": pct(0.5), "p99_us": pct(0.99),
            "p999_us": pct(0.999), "max_us": mx}


def _bridge(seconds: float) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="bench_floor_"))
    port = free_udp_port()
    summ, ready = tmp / "s.json", tmp / "ready"
    br = start_bridge(port, summ, ready, extra=("--duration", repr(seconds)))
    peer = start_peer("ecu peer", ROOT / "bench" / "bench_soak.py", "--ecu", port, repr(seconds),
                      tmp / "ecu.json")
    try:
        br.wait(seconds + 180)
        peer.wait(60.0)
    finally:
        peer.stop()
        br.stop()
    s = json.loads(summ.read_text())
    t = s["timing"]
    return {"p50_us": t["lateness_p50_us"], "p99_us": t["lateness_p99_us"],
            "p999_us": t["lateness_p999_us"], "max_us": t["lateness_max_us"],
            "cycles": t["cycles"], "sched_fifo": bool(s["realtime"]["sched_fifo"]["applied"]),
            "cpu": s["realtime"].get("affinity", {}).get("cpu")}


def run() -> dict:
    if shutil.which("cyclictest") is None:
        print("  floor: cyclictest not found: install Debian's rt-tests (bench/setup-host.sh)")
        return {}
    cpu = sorted(os.sched_getaffinity(0))[-1]          # the loop's CPU (realtime_setup cpu=-1)
    before = cyclictest(DURATION_S, cpu)
    br = _bridge(DURATION_S)
    after = cyclictest(DURATION_S, cpu)
    fig = {"floor_seconds_each": DURATION_S, "floor_cpu": cpu, "floor_bridge_sched_fifo": br["sched_fifo"]}
    for name, d in (("cyclictest_before", before), ("bridge", br), ("cyclictest_after", after)):
        for k in ("p50_us", "p99_us", "p999_us", "max_us"):
            fig[f"floor_{name}_{k}"] = d[k]
    for k in ("p99_us", "p999_us", "max_us"):
        ref = max(before[k], after[k])
        fig[f"floor_ratio_{k.removesuffix('_us')}"] = round(br[k] / ref, 3) if ref else None
    return fig


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
