"""Confusion table on the independent forklift generator (tests/calib_gen_ivp.py):
``python -m tests.calib_confusion_ivp [CASE ...] > table.md`` (all eleven cases by default).

Columns as tests/calib_confusion.py's (the table on our own generator), plus the channels
left unexplained, so the two tables read side by side; an effect the session does not tell
from the selected one (report.json's ``indistinguishable``) is named beside it, with its
parameter error when it is the true effect."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from tests import calib_cases_ivp as ci


def main(ids):
    print("| generator | case | true effect | verdict | found | parameter error | unexplained channels | "
          "best channel fit % before -> after | plant runs | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for cid, eff, secret, truth in ci.IVP_CASES:
        if ids and cid not in ids:
            continue
        with tempfile.TemporaryDirectory() as d:
            t0 = time.time()
            rep, _ = ci.run_ivp_case(Path(d), cid, eff, secret)
            wall = time.time() - t0
        # rivals the session does not tell from a selected effect (report "indistinguishable")
        rivals = {r["effect"]: r for rs in rep.get("indistinguishable", {}).values() for r in rs}
        errs = []
        for k, v in truth.items():
            key = f"{eff}.{k}"
            if key in rep["params"]:
                errs.append(f"{k} {100 * (rep['params'][key]['value'] / v - 1):+.1f} %")
            elif eff in rivals and key in rivals[eff]["params"]:
                errs.append(f"{k} {100 * (rivals[eff]['params'][key] / v - 1):+.1f} % (as the rival)")
            else:
                errs.append(f"{k} -")
        found = ", ".join(rep["selected"]) or "-"
        for sel, rs in rep.get("indistinguishable", {}).items():
            found += f" (not told from {', '.join(r['effect'] for r in rs)})"
        best = max(rep["before"], key=lambda c: (rep["after"][c]["fit_pct"] or 0)
                   - (rep["before"][c]["fit_pct"] or 0))
        fb, fa = rep["before"][best]["fit_pct"], rep["after"][best]["fit_pct"]
        print(f"| ivp | {cid} | {eff or 'none'} | {rep['verdict']} | "
              f"{found} | {'; '.join(errs) or '-'} | "
              f"{', '.join(rep['unexplained']) or '-'} | {best}: {fb:.1f} -> {fa:.1f} | "
              f"{rep['method']['simulations']} | {wall:.0f} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
