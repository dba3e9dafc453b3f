#!/usr/bin/env python3
"""Fill the vcan guest's numba cache on the host, before the guest boots.

    NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR=DIR python tests/vcan/warm_numba.py [RIG ...]

Why: the guest runs under qemu TCG, whose CPU is not the host's. Numba keys its on-disk cache
on the CPU name and features, and code compiled for this host (AVX-512 here) would not run
under TCG anyway, so the in-tree caches that earlier tests wrote are of no use in the guest.
Compiling in the guest takes many times longer under TCG than on the host, and loading a
cache it can use about half of that (docs/benchmarks.md). So run_guest.sh runs this script on the
host with the guest's settings (NUMBA_CPU_NAME=generic: portable x86-64 code, and a cache
folder on the writable share), and the guest, with the same settings, loads what it finds.

It compiles every rig's functions through the same calls the bridge makes
(plant.rig.Plant: init, simulate via advance, and step), with float64 arrays, so the
signatures match. Whatever the guest still has to compile it compiles itself (correct, only
slower); run_guest.sh counts those (``guest_numba_compiled`` in its VCAN_GUEST_RUN line).
"""

from __future__ import annotations

import importlib
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))


def params_vector(table) -> "np.ndarray":
    """A parameter vector of the right length: each declared default, else a value inside the
    declared range (only the types matter for compiling; the values need only be harmless)."""
    import math
    import numpy as np
    p = np.ones(len(table))
    for i, prm in enumerate(table):
        d = getattr(prm, "default", None)
        lo, hi = getattr(prm, "min", -math.inf), getattr(prm, "max", math.inf)
        if isinstance(d, (int, float)):
            p[i] = float(d)
        elif math.isfinite(lo) and math.isfinite(hi):
            p[i] = 0.5 * (lo + hi)
        elif math.isfinite(lo):
            p[i] = lo + 1.0
        elif math.isfinite(hi):
            p[i] = hi - 1.0
    return p


def main(argv: list[str]) -> int:
    """argv: rig names to warm (default: $VCAN_WARM_RIGS, else every rig in plant.rigs.RIGS)."""
    if os.environ.get("NUMBA_CPU_NAME") != "generic" or not os.environ.get("NUMBA_CACHE_DIR"):
        print("warm_numba: set NUMBA_CPU_NAME=generic and NUMBA_CACHE_DIR (the guest's settings)",
              file=sys.stderr)
        return 2
    import numpy as np
    t0 = time.monotonic()
    done, problems = [], []
    try:
        from plant.rig import Plant
        from plant.rigs import RIGS
    except Exception as e:  # no plant yet: nothing to warm
        print(f"VCAN_NUMBA_WARM {json.dumps({'rigs': [], 'note': f'no plant: {e}'})}")
        return 0
    wanted = argv or os.environ.get("VCAN_WARM_RIGS", "").split() or list(RIGS)
    for name in wanted:
        module = RIGS.get(name)
        if module is None:
            problems.append(f"{name}: not a rig of plant.rigs.RIGS")
            continue
        try:
            model = importlib.import_module(module).MODEL
        except Exception as e:
            problems.append(f"{name}: import: {type(e).__name__}: {e}")
            continue
        p = params_vector(model.params)
        for what, call in (
            ("init+simulate", lambda: Plant(model, p, 1e-4).advance(np.zeros(len(model.inputs)), 2)),
            ("step", lambda: model.step(model.init(p), np.zeros(len(model.inputs)), p, 1e-4,
                                        np.zeros(len(model.outputs)))),
        ):
            try:
                call()
            except Exception as e:
                # numba compiles (and caches) before it runs: a run-time error on these made-up
                # parameters still leaves the compiled code in the cache
                problems.append(f"{name}.{what}: {type(e).__name__}: {e}")
        done.append(name)
    rep = {"rigs": done, "seconds": round(time.monotonic() - t0, 1), "notes": problems}
    print(f"VCAN_NUMBA_WARM {json.dumps(rep)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
