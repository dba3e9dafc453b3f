"""``hil bench``: run the benchmarks in ``bench/`` and write one flat JSON object of figures.

Each ``bench/bench_<name>.py`` has ``run() -> dict`` of figures named with their unit
(``forklift_rtf``, ``loop_lateness_p99_us``, ...). A figure a build cannot
measure is absent, never made up. Benchmarks print; they never fail on a timing.

``bench/`` is part of the source checkout, not of the installed package: it is looked for
beside the ``hil`` package (an editable install, or a run from the checkout), then in the
current directory (a clone with ``hil`` installed from it).
"""

from __future__ import annotations

import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

import numba

from hil.errors import HilError

CHECKOUT_BENCH = Path(__file__).resolve().parents[2] / "bench"


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"machine_cores": os.cpu_count(), "machine_cpu": cpu,
            "python_version": platform.python_version(), "numba_version": numba.__version__,
            "date_utc": time.strftime("%Y-%m-%d", time.gmtime())}


def bench_dir() -> Path:
    """The checkout's ``bench/`` (see the module text); a one-line error without one."""
    for d in (CHECKOUT_BENCH, Path.cwd() / "bench"):
        if any(d.glob("bench_*.py")):
            return d
    raise HilError(f"{Path.cwd() / 'bench'}: -: no benchmarks here nor beside the installed hil "
                   f"package; they are in the source checkout's bench/: run hil bench in a clone")


def available() -> dict[str, Path]:
    return {p.stem.removeprefix("bench_"): p for p in sorted(bench_dir().glob("bench_*.py"))}


def cmd_bench(args) -> int:
    benches = available()
    names = list(benches) if not args.only else [n.strip() for n in args.only.split(",")]
    for n in names:
        if n not in benches:
            raise HilError(f"--only: {n}: unknown benchmark (known: {', '.join(benches)})")
    figures: dict = machine()
    for n in names:
        spec = importlib.util.spec_from_file_location(f"bench_{n}", benches[n])
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
        if getattr(mod, "BY_HAND", False) and not args.only:
            print(f"bench {n}: by hand only (hil bench --only {n})", flush=True)
            continue
        t0 = time.perf_counter()
        print(f"bench {n} ...", flush=True)
        res = mod.run()
        for k, v in res.items():
            print(f"  {k} = {v}")
        figures.update(res)
        print(f"  ({time.perf_counter() - t0:.1f} s)", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(figures, indent=2))
    print(f"wrote {out}")
    if getattr(args, "report", None):
        spec = importlib.util.spec_from_file_location("bench_report", bench_dir() / "report.py")
        rep = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(rep)
        print(f"wrote {rep.write_report(out, args.report)}")
    return 0
