"""Forklift plant benchmark: real-time factor at the converged step, start-up, torque loop.

Figures (``hil bench --only forklift``):

- ``forklift_rtf``: simulated seconds per wall second, one core, the Table I lift (9.3 s
  simulated) at the profile's ``solver.dt`` with 1 ms output rows; best of 5 runs after a
  warm-up (the compiled step is taken from numba's disk cache).
- ``forklift_rtf_median``: the median of the same 5 runs (this machine is shared).
- ``forklift_rtf_cpu``: the same per CPU second of the process (best run): what the step
  costs when the core is not taken by other processes.
- ``forklift_step_ns``: wall time per plant step (best run).
- ``forklift_import_s``: a fresh Python process importing the rig and running its first step
  with a warm disk cache (what a second start of any ``hil`` command pays for the plant).
- ``forklift_torque_rise_ms``: 10-90 % rise time of the electromagnetic torque after a torque
  reference step 0 -> T_max (speed-reference step that saturates the speed PID).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _one_core() -> None:
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass


def _import_time() -> float:
    code = ("import time; t0 = time.perf_counter(); import numpy as np; "
            "from plant.rigs import forklift as F; from hil.profiles import load_profile; "
            "pr = load_profile('forklift'); p = pr.param_vector(); x = F.init(p); "
            "U = np.zeros((1, 2)); Y = np.zeros((1, F.N_OUT)); F.simulate(x, U, p, pr.dt, 32, Y); "
            "print(time.perf_counter() - t0)")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for _ in range(2):                              # first run may still fill the cache
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           cwd=ROOT, env=env, timeout=300)
    if r.returncode != 0:
        raise RuntimeError(r.stderr.strip().splitlines()[-1])
    return float(r.stdout.strip().splitlines()[-1])


def run() -> dict:
    from hil.analysis.cycles import forklift_lift_cycle
    from hil.profiles import load_profile
    from plant.rigs import forklift as F

    aff = None
    try:
        aff = os.sched_getaffinity(0)
    except AttributeError:
        pass
    _one_core()
    try:
        pr = load_profile("forklift")
        p = pr.param_vector()
        dt = pr.dt
        n_sub = int(round(1e-3 / dt))
        t, U = forklift_lift_cycle(t_const=6.56, t_post=0.05)
        Y = np.zeros((len(t), F.N_OUT))
        x = F.init(p)
        F.simulate(x, U, p, dt, n_sub, Y)           # warm-up (loads the cache / compiles)
        walls = []
        cpus = []
        for _ in range(5):
            x = F.init(p)
            c0 = time.process_time()
            t0 = time.perf_counter()
            F.simulate(x, U, p, dt, n_sub, Y)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        sim_s = len(t) * n_sub * dt
        best = min(walls)
        # torque loop
        n = int(round(5e-3 / dt))
        Ut = np.zeros((n, 2))
        Ut[:, 0] = 100.0
        Yt = np.zeros((n, F.N_OUT))
        F.simulate(F.init(p), Ut, p, dt, 1, Yt)
        te = Yt[:, F.OUTPUTS.index("Te")]
        tmax = pr.values["conv.T_max"]
        tt = (np.arange(n) + 1) * dt
        rise = tt[np.argmax(te >= 0.9 * tmax)] - tt[np.argmax(te >= 0.1 * tmax)]
    finally:
        if aff:
            try:
                os.sched_setaffinity(0, aff)
            except OSError:
                pass
    out = {
        "forklift_rtf": round(sim_s / best, 1),
        "forklift_rtf_median": round(sim_s / float(np.median(walls)), 1),
        "forklift_rtf_cpu": round(sim_s / min(cpus), 1),
        "forklift_step_ns": round(best / (len(t) * n_sub) * 1e9, 1),
        "forklift_dt_us": dt * 1e6,
        "forklift_torque_rise_ms": round(rise * 1e3, 3),
    }
    try:
        out["forklift_import_s"] = round(_import_time(), 3)
    except (RuntimeError, subprocess.TimeoutExpired, ValueError):
        pass                                          # absent, never made up
    return out


if __name__ == "__main__":
    import json
    print(json.dumps(run(), indent=2))
