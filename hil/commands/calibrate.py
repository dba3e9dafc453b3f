"""``hil calibrate SESSION --profile P --out DIR``: residual -> missing effect -> fit -> error
before and after (hil.analysis.calibrate). Prints the verdict, the verdict per channel, the
fitted parameters and what remains unexplained; the progress goes to stderr, the files to DIR.

``hil calibrate S1 S2 FOLDER ... --profile P --out DIR [--scheduler ADDR] [--workers N]``:
many sessions on Dask (hil.analysis.fleet): DIR/<session>/ each, DIR/summary.{md,csv}."""

from __future__ import annotations

import sys
from pathlib import Path

from hil.analysis.calibrate import calibrate, fmt_num
from hil.analysis.fleet import calibrate_many
from hil.profiles import load_profile
from hil.errors import HilError


def cmd_calibrate(args) -> int:
    prof = load_profile(args.profile)
    if getattr(prof.model, "fmu", None) is not None:
        raise HilError(f"{prof.path}: plant: hil calibrate fits the rigs' effects "
                       f"(plant.effects); an FMU plant ({prof.model.fmu.path.name}) has none "
                       f"(docs/fmu.md)")
    sessions = list(args.session) if isinstance(args.session, (list, tuple)) else [args.session]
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
