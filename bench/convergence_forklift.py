"""Choose the forklift's plant step: the convergence test at the candidate steps T_mod/n.

    python bench/convergence_forklift.py

prints, for each candidate, the worst relative deviation of the Table I lift results and the
channel traces against a run at a tenth of the step (hil.analysis.convergence), and the
largest step that passes (0.1 %). Not a benchmark: a one-off used to set solver.dt.
"""

from __future__ import annotations

import json
import sys


def main() -> int:
    from hil.analysis.convergence import forklift_convergence
    from hil.profiles import load_profile
    pr = load_profile(sys.argv[1] if len(sys.argv) > 1 else "forklift")
    t_mod = pr.values["conv.T_mod"]
    chosen = None
    rows = []
    for n in (1, 2, 4, 8):
        r = forklift_convergence(pr, dt=t_mod / n)
        rows.append(r)
        d = r["deviations"]
        print(f"dt = {r['dt'] * 1e6:8.3f} us: worst {r['worst']} {100 * r['worst_value']:.4f} %  "
              + " ".join(f"{k}={100 * v:.4f}%" for k, v in d.items())
              + ("  PASS" if r["passed"] else "  fail"), flush=True)
        if r["passed"] and chosen is None:
            chosen = r["dt"]
    print(f"largest passing step: {chosen * 1e6 if chosen else None} us")
    print(json.dumps({"chosen_dt_s": chosen}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
