"""Wall time of ``hil calibrate`` on a 60 s forklift session at 1 kHz with one effect to
find (pump leakage, K = 5e-13 m^3/(s*Pa), not declared by the profile).

The session is made by hil.analysis.synthetic (the plant at half the profile's step, the
transducer drivers' bias, noise and quantisation), outside the timed part. The timed part is
the command line itself, ``python -m hil.cli calibrate SESSION --profile forklift --out DIR``,
in a fresh process: start-up, loading, replay, diagnosis, fits, report and plots. Figure:
``calibrate_wall_s``; the verdict and the found parameter are printed, not returned (figures
only). Goal: <= 60 s on the 2-core machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hil.analysis.synthetic import forklift_commands, generate
from hil.profiles import load_profile

ROOT = Path(__file__).resolve().parent.parent


def _session(path: Path) -> None:
    prof = load_profile("forklift")
    one = forklift_commands(row_dt=1e-3)
    n = 60000
    reps = int(np.ceil(n / len(one["speed_ref"])))
    cmds = {k: np.tile(v, reps)[:n] for k, v in one.items()}
    generate(prof, cmds, 1000.0, path,
             overrides={"effects.pump_leakage.on": 1.0, "effects.pump_leakage.K": 5e-13}, seed=7)


def run() -> dict:
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        sess = d / "bench60.csv"
        _session(sess)
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "hil.cli", "calibrate", str(sess), "--profile",
                            "forklift", "--out", str(d / "out")], cwd=ROOT, capture_output=True,
                           text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            print(r.stderr[-2000:])
            return {}
        rep = json.loads((d / "out" / "report.json").read_text())
        print(f"  verdict {rep['verdict']} {rep['selected']} "
              f"{ {k: v['value'] for k, v in rep['params'].items()} } "
              f"({rep['method']['simulations']} plant runs)")
    return {"calibrate_wall_s": round(wall, 2)}


if __name__ == "__main__":
    print(run())
