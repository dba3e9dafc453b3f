"""Step-size convergence test for a rig: results at ``dt`` against a run at ``dt/10``.

For the forklift, "results" are (1) the Table I quantities of a full lift (height, potential,
hydraulic, shaft and electric energy) and (2) every measured channel over the lift, as the
largest deviation anywhere in the trace relative to the trace's peak magnitude. The step
passes when all of them are within ``tol`` (0.1 %). ``solver.dt`` in profiles/forklift.yaml
is the largest step of the form T_mod/n (the modulation period must be a multiple of the
step) that passes: see bench/convergence_forklift.py for the table that chose it.
"""

from __future__ import annotations

import numpy as np

from hil.analysis.cycles import forklift_lift_cycle
from hil.analysis.tables_forklift import energies, simulate_cycle
from plant.rigs import forklift as F

TABLE_KEYS = ("height", "E_pot", "E_hyd", "E_shaft", "E_el")


def forklift_convergence(profile, dt: float | None = None, tol: float = 1e-3,
                         t_const: float = 6.56) -> dict:
    """Run the Table I lift at ``dt`` and ``dt/10``; return the relative deviations."""
    dt = dt or profile.dt
    t, U = forklift_lift_cycle(t_const=t_const, t_post=0.05)
    p = profile.param_vector()
    y0 = F.initial_outputs(p)
    Ya, O, _, _ = simulate_cycle(profile, t, U, dt=dt)
    Yb, _, _, _ = simulate_cycle(profile, t, U, dt=dt / 10)
    ea, eb = energies(Ya, O, y0), energies(Yb, O, y0)
    dev = {k: abs(ea[k] - eb[k]) / abs(eb[k]) for k in TABLE_KEYS}
    for ch in F.CHANNELS:
        i = O[ch]
        peak = float(np.max(np.abs(Yb[:, i])))
        dev[f"trace:{ch}"] = float(np.max(np.abs(Ya[:, i] - Yb[:, i]))) / peak if peak > 0 else 0.0
    worst = max(dev, key=dev.get)
    return {"dt": dt, "dt_ref": dt / 10, "deviations": dev, "worst": worst,
            "worst_value": dev[worst], "tol": tol, "passed": dev[worst] <= tol}
