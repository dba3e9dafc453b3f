"""``hil calibrate SESSION --profile P --out DIR``: residual -> missing effect -> fit -> error
before and after (hil.analysis.calibrate). Prints the verdict, the verdict per channel, the
fitted parameters and what remains unexplained; the progress goes to stderr, the files to DIR.

``hil calibrate S1 S2 FOLDER ... --profile P --out DIR [--scheduler ADDR] [--workers N]``:
many sessions on Dask (hil.analysis.fleet): DIR/<session>/ each, DIR/summary.{md,csv}.

A profile whose plant is an FMU: its open parameters fitted (hil.analysis.calibrate_fmu;
one session, no --adopt: the rigs' effects and laws do not apply, docs/fmu.md)."""

from __future__ import annotations

import sys
from pathlib import Path

from hil.analysis.calibrate import calibrate, fmt_num
from hil.analysis.calibrate_fmu import calibrate_fmu, is_fmu
from hil.analysis.fleet import calibrate_many
from hil.profiles import load_profile
from hil.errors import HilError


def cmd_calibrate(args) -> int:
    prof = load_profile(args.profile)
    sessions = list(args.session) if isinstance(args.session, (list, tuple)) else [args.session]
    if is_fmu(prof):
        return _calibrate_fmu(args, prof, sessions)
    if len(sessions) > 1 or Path(sessions[0]).is_dir():
        rows = calibrate_many(sessions, args.profile, args.out, scheduler=args.scheduler,
                              workers=args.workers, plots=not args.no_plots,
                              progress=lambda m: print(f"calibrate: {m}", file=sys.stderr, flush=True))
        for r in rows:
            print(f"{r['session']}: {r['verdict']}" + (f": {', '.join(r['effects'])}" if r["effects"] else ""))
        return 0
    rep = calibrate(sessions[0], args.profile, args.out, plots=not args.no_plots,
                    adopt=getattr(args, "adopt", False))
    print(f"{rep['verdict']}" + (f": {', '.join(rep['selected'])}" if rep["selected"] else ""))
    for k, v in rep["params"].items():
        ci = v["ci95"]
        if v.get("identifiable", True):
            print(f"  {k} = {v['value']:.4g} {v['unit']}  (ci95 {fmt_num(ci[0])} .. {fmt_num(ci[1])})")
        elif v.get("supported") is False:
            print(f"  {k}: {v['not_identifiable']}")
        else:
            print(f"  {k}: not identifiable ({v['not_identifiable']})")
    for c, d in rep["channels"].items():
        print(f"  {c}: {d['verdict']}" + (f" ({', '.join(d['effects'])})" if d["effects"] else ""))
    for c, d in rep["unexplained"].items():
        print(f"  unexplained: {d['signature']}")
    for c, d in rep["imperfections"].items():
        print(f"  plain imperfection: {d['signature']}")
    for law in (rep.get("proposed") or {}).get("laws", []):
        print(f"  proposed ({law['status']}): {law['formula']}")
        for c, d in law["held_out_systematic_rms"].items():
            if d["before"] > d["tolerance"]:
                print(f"    {c}: held-out {d['before']:.4g} -> {d['after']:.4g} {d['unit']} rms "
                      f"(tolerance {d['tolerance']:.4g})")
    return 0


def _calibrate_fmu(args, prof, sessions) -> int:
    """An FMU plant: its open parameters fitted (hil.analysis.calibrate_fmu); the rigs'
    effect catalogue, the fleet and --adopt's laws do not apply."""
    if len(sessions) > 1 or Path(sessions[0]).is_dir():
        raise HilError(f"{prof.path}: plant: an FMU plant ({prof.model.fmu.path.name}) is "
                       f"calibrated on one session at a time")
    if getattr(args, "adopt", False):
        raise HilError(f"{prof.path}: plant: --adopt writes the rigs' proposed laws; an FMU "
                       f"plant ({prof.model.fmu.path.name}) has none (docs/fmu.md)")
    rep = calibrate_fmu(sessions[0], args.profile, args.out, plots=not args.no_plots)
    print(rep["verdict"])
    for k, v in rep["params"].items():
        if v["identifiable"]:
            ci = v["ci95"]
            print(f"  {k} = {v['value']:.4g} {v['unit']} calibrated (profile {v['profile_value']:.4g}; "
                  f"ci95 {fmt_num(ci[0])} .. {fmt_num(ci[1])})")
        else:
            print(f"  {k}: not identifiable ({v['not_identifiable']}): profile value kept")
    for c, d in rep["channels"].items():
        print(f"  {c}: {d['verdict']}, residual {d['residual_rms_before']:.4g} -> "
              f"{d['residual_rms']:.4g} {d['unit']} rms (tolerance {d['tolerance']:.4g})")
    print(f"  effects: {rep['effects']}")
    return 0
