"""``hil sweep accumulator [--profile P] [--out DIR] [--jobs N] [--scheduler local|ADDR]``: the accumulator study
(hil.analysis.sweep); prints one line per case and the audit, writes DIR/sweep.json and
DIR/sweep.png."""

from __future__ import annotations

import time
from pathlib import Path

from hil.analysis.sweep import accumulator_study, write_study
from hil.profiles import load_profile


def cmd_sweep(args) -> int:
    t0 = time.perf_counter()
    prof = load_profile(args.profile)
    out = Path(args.out)
    doc = accumulator_study(prof, args.jobs, scheduler=getattr(args, "scheduler", None))
    write_study(doc, out)
    print(f"{'p0 bar':>7} {'V0 L':>5} {'E_rec kJ':>9} {'model kJ':>9} {'eta':>6} {'SOC':>5} {'i_UOE':>6} "
          f"{'E8h MJ':>7} {'saving':>7} {'bound kJ':>9} {'PE kJ':>7}")
    for c in doc["cases"]:
        print(f"{c['precharge_bar']:7.0f} {c['volume_L']:5.2g} {c['E_rec_kJ']:9.3f} {c['E_rec_model_kJ']:9.3f} "
              f"{c['eta_uoe']:6.3f} {c['soc_mean']:5.2f} {c['i_uoe']:6.3f} {c['E_8h_MJ']:7.2f} "
              f"{c['saving']:7.3f} {c['bound_kJ']:9.2f} {c['released_pe_kJ']:7.2f}")
    audit = doc["audit"]
    n_flag = sum(1 for f in audit["paper_figures"] if f.get("breaks_storage_bound") or f.get("breaks_pe_bound"))
    print(f"audit: {n_flag} paper figures break a bound; ours within the storage bound: "
          f"{audit['ours']['all_within_storage_bound']}, within the released PE: "
          f"{audit['ours']['all_within_released_pe']}")
    print(f"wrote {out / 'sweep.json'} and {out / 'sweep.png'} ({time.perf_counter() - t0:.1f} s)")
    return 0
