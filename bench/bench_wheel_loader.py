"""Wheel-loader benchmarks: real-time factor of the plant with ERS at the profile's step,
wall time of ``hil sweep accumulator`` (2 processes), and the step-size convergence figure
behind ``solver.dt`` in profiles/wheel_loader.yaml.

    wheel_loader_rtf           simulated s / wall s, Figure 11 cycle (1400 kg, 2 L, 60 bar),
                               one simulate() call per 1 ms row (as the bridge calls it)
    sweep_wall_s               the whole 25-case sweep including start-up (subprocess)
    wheel_loader_dt_conv_rel   largest relative difference of the convergence metrics between
                               the profile's dt and dt/10
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _cycle_run(p, U, dt, per_row=False):
    from plant.rigs import wheel_loader as wl
    n_sub = max(1, int(round(1e-3 / dt)))
    x = wl.init(p)
    Y = np.zeros((len(U), wl.N_OUT))
    t0 = time.perf_counter()
    if per_row:
        for k in range(len(U)):
            wl.simulate(x, U[k:k + 1], p, 1e-3 / n_sub, n_sub, Y[k:k + 1])
    else:
        wl.simulate(x, U, p, 1e-3 / n_sub, n_sub, Y)
    return Y, time.perf_counter() - t0


def convergence(dt: float | None = None) -> dict:
    """Metrics at dt and dt/10: the Figure 11 cycle (phase-end dl, p_acc, E_pump, max p3)
    and the Table 5 step lowering (T, zeta of p3)."""
    from hil.analysis.cycles_wheel_loader import figure_11_cycle
    from hil.analysis.sweep import sweep_vector
    from hil.analysis.tables_wheel_loader import extract_oscillation, step_lowering
    from hil.profiles import load_profile
    from plant.rigs import wheel_loader as wl
    prof = load_profile("wheel_loader")
    dt = dt or prof.dt
    p = sweep_vector(prof)
    U, ph = figure_11_cycle(34 / 64, 1000.0)
    o = {n: i for i, n in enumerate(wl.OUTPUTS)}
    idx = [np.where(ph == k)[0][-1] for k in range(5)]
    res = {}
    Ya, _ = _cycle_run(p, U, dt)
    Yb, _ = _cycle_run(p, U, dt / 10)
    for k in ("dl", "p_acc", "E_pump"):
        a, b = Ya[idx, o[k]], Yb[idx, o[k]]
        res[k] = float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-12)))
    res["p3_max"] = float(abs(Ya[:, o["p3"]].max() / Yb[:, o["p3"]].max() - 1))
    q = prof.param_vector({"load.m": 400.0, "effects.fluid_compliance.on": 1.0,
                           "effects.fluid_compliance.E_extra": 3e8})
    ta, Ya = step_lowering(q, dt)
    tb, Yb = step_lowering(q, dt / 10)
    oa = extract_oscillation(ta, Ya[:, 2], 0.82)
    ob = extract_oscillation(tb, Yb[:, 2], 0.82)
    for k in ("T", "zeta"):
        res["step_" + k] = float(abs(oa[k] / ob[k] - 1))
    return {"dt_s": dt, "rel": res, "max_rel": max(res.values())}


def run() -> dict:
    from hil.analysis.cycles_wheel_loader import figure_11_cycle
    from hil.analysis.sweep import sweep_vector
    from hil.profiles import load_profile
    prof = load_profile("wheel_loader")
    p = sweep_vector(prof)
    U, _ = figure_11_cycle(34 / 64, 1000.0)
    _cycle_run(p, U[:10], prof.dt)                 # compile / load the cache
    _, wall = _cycle_run(p, U, prof.dt, per_row=True)
    rtf = len(U) * 1e-3 / wall
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "hil.cli", "sweep", "accumulator", "--profile",
                        "wheel_loader", "--out", d, "--jobs", "2"],
                       check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        sweep_wall = time.perf_counter() - t0
    conv = convergence(prof.dt)
    return {"wheel_loader_rtf": round(rtf, 1), "wheel_loader_dt_s": prof.dt,
            "sweep_wall_s": round(sweep_wall, 2),
            "wheel_loader_dt_conv_rel": conv["max_rel"]}


if __name__ == "__main__":
    print(run())
