"""Confusion table over the generated calibration cases (the same cases as the tests):
``python -m tests.calib_confusion [forklift|wheel_loader ...] > table.md``, or from the rows
a test run recorded (``HIL_CALIB_RECORD=F.jsonl python -m pytest tests/test_calibrate_*.py``,
then ``python -m tests.calib_confusion --from F.jsonl``: both generators, every case the
tests calibrated, in the order they ran).

For each case: the true effect (or none / outside), the verdict and the selected effects,
the relative error of each checked parameter, the held-out fit % before/after on the
channel that improved most, and the number of plant runs."""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from tests import calib_cases as cc
from tests import calib_cases_ivp as ci


GROWN = "grown: cylinder_friction"    # the profile's own effect grown (calibrated as a re-fit)


def _effect(eff):
    """The catalogue effect whose parameters a case's truth names."""
    return eff.removeprefix("grown: ") if eff else eff


def cases(rig):
    if rig == "forklift":
        for c in cc.FORKLIFT_CASES:
            yield c[0], c[1], c[2], c[3], None
        yield "ctrl3", None, {}, {}, None
        yield "ctrl29", None, {}, {}, None
        yield "periodic", "outside: periodic p_cyl 7 Hz", {}, {}, cc.periodic_pressure(7.0, 4e5, "p_cyl")
        yield "stickslip", "outside: stick-slip", {}, {}, cc.stick_slip_forklift()
    else:
        for c in cc.WHEEL_LOADER_CASES:
            yield c[0], c[1], c[2], c[3], None
        for cid, ov, truth in cc.GROWN_FRICTION_CASES:
            yield cid, GROWN, ov, truth, None
        yield "ctrl", None, {}, {}, None
        yield "periodic", "outside: periodic p3 9 Hz", {}, {}, cc.periodic_pressure(9.0, 4e5, "p3")


def truths() -> dict:
    """(rig, case) -> the true parameter values the cases check."""
    out = {}
    for rig, cs in (("forklift", cc.FORKLIFT_CASES), ("wheel_loader", cc.WHEEL_LOADER_CASES)):
        for c in cs:
            out[(rig, c[0])] = c[3]
    for cid, _ov, truth in cc.GROWN_FRICTION_CASES:
        out[("wheel_loader", cid)] = truth
    for c in ci.IVP_CASES:
        out[("ivp", c[0])] = c[3]
    return out


def from_record(path) -> None:
    """The table from HIL_CALIB_RECORD's rows; a case calibrated twice (by two tests) once."""
    tr = truths()
    seen = set()
    print("| generator | case | true effect | verdict | found | parameter error | unexplained channels | "
          "best channel fit % before -> after | plant runs | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for line in Path(path).read_text().splitlines():
        r = json.loads(line)
        key = (r["rig"], r["case"])
        if key in seen:
            continue
        seen.add(key)
        eff = r["effect"] or ("cylinder_friction" if r["case"].startswith("grown_") else None)
        errs = [f"{k} {100 * (r['params'][f'{eff}.{k}'] / v - 1):+.1f} %"
                if f"{eff}.{k}" in r["params"] else f"{k} -" for k, v in tr.get(key, {}).items()]
        best = max(r["before"], key=lambda c: (r["after"][c] or 0) - (r["before"][c] or 0))
        fb, fa = r["before"][best], r["after"][best]
        print(f"| {r['rig']} | {r['case']} | {eff or 'none'} | {r['verdict']} | "
              f"{', '.join(r['selected']) or '-'} | {'; '.join(errs) or '-'} | "
              f"{', '.join(r['unexplained']) or '-'} | {best}: {fb:.1f} -> {fa:.1f} | "
              f"{r['simulations']} | {r['wall_s']:.0f} |")


def main(rigs):
    print("| rig | case | true effect | verdict | found | parameter error | best channel fit % before -> after | plant runs | wall s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for rig in rigs:
        for cid, eff, ov, truth, dist in cases(rig):
            with tempfile.TemporaryDirectory() as d:
                t0 = time.time()
                seed = int(cid[4:]) if cid.startswith("ctrl") and cid[4:].isdigit() else (5 if cid == "ctrl" else 11)
                real = eff if eff and not eff.startswith(("outside", "grown")) else None
                rep, _ = cc.run_case(rig, Path(d), cid, real, ov, disturb=dist, seed=seed)
                wall = time.time() - t0
            errs = []
            for k, v in truth.items():
                key = f"{_effect(eff)}.{k}"
                if key in rep["params"]:
                    errs.append(f"{k} {100 * (rep['params'][key]['value'] / v - 1):+.1f} %")
                else:
                    errs.append(f"{k} -")
            best = max(rep["before"], key=lambda c: (rep["after"][c]["fit_pct"] or 0) - (rep["before"][c]["fit_pct"] or 0))
            fb, fa = rep["before"][best]["fit_pct"], rep["after"][best]["fit_pct"]
            print(f"| {rig} | {cid} | {eff or 'none'} | {rep['verdict']} | {', '.join(rep['selected']) or '-'} | "
                  f"{'; '.join(errs) or '-'} | {best}: {fb:.1f} -> {fa:.1f} | {rep['method']['simulations']} | {wall:.0f} |",
                  flush=True)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--from"]:
        from_record(sys.argv[2])
    else:
        main(sys.argv[1:] or ["forklift", "wheel_loader"])
