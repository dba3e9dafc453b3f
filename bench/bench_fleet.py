"""``hil calibrate`` on a fleet: 20 forklift sessions of 60 s at 500 Hz (a third with pump
leakage, a third with cylinder friction, a third with nothing to find), on the local Dask
cluster (one worker per core) against the serial run.

The sessions are made by hil.analysis.synthetic outside the timed part. Timed: the command
line itself, ``python -m hil.cli calibrate DIR --profile forklift --out OUT`` (local
cluster) and the same with ``--scheduler serial``, each in a fresh process (start-up,
cluster start, the calibrations, reports, summary). Figures: ``fleet_sessions``,
``fleet_serial_wall_s``, ``fleet_dask_wall_s``, ``fleet_dask_sessions_per_min``,
``fleet_serial_sessions_per_min``, ``fleet_speedup``. Set ``HIL_FLEET_SESSIONS`` to run fewer.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hil.analysis.synthetic import forklift_commands, generate
from hil.profiles import load_profile

ROOT = Path(__file__).resolve().parent.parent
SECRETS = [
    {"effects.pump_leakage.on": 1.0, "effects.pump_leakage.K": 5e-13},
    {"effects.cylinder_friction.on": 1.0, "effects.cylinder_friction.Fc": 2000.0,
     "effects.cylinder_friction.b": 3000.0},
    {},
]


def _sessions(folder: Path, n: int) -> None:
    prof = load_profile("forklift")
    one = forklift_commands(row_dt=2e-3)
    rows = 30000
    reps = int(np.ceil(rows / len(one["speed_ref"])))
    cmds = {k: np.tile(v, reps)[:rows] for k, v in one.items()}
    for i in range(n):
        generate(prof, cmds, 500.0, folder / f"s{i:02d}.csv", overrides=SECRETS[i % 3], seed=100 + i)


def _timed(args) -> float:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "hil.cli", "calibrate", *args], cwd=ROOT,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        print(r.stderr[-2000:])
        raise RuntimeError(f"hil calibrate {' '.join(args)} failed ({r.returncode})")
    return wall


def run() -> dict:
    n = int(os.environ.get("HIL_FLEET_SESSIONS", "20"))
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d) / "sessions"
        _sessions(folder, n)
        w_dask = _timed([str(folder), "--profile", "forklift", "--out", str(Path(d) / "dask")])
        w_serial = _timed([str(folder), "--profile", "forklift", "--out", str(Path(d) / "serial"),
                           "--scheduler", "serial"])
        rows = [[{k: v for k, v in r.items() if k != "wall_s"}
                 for r in json.loads((Path(d) / w / "summary.json").read_text())]
                for w in ("dask", "serial")]
        same = rows[0] == rows[1]
    print(f"fleet: {n} sessions of 60 s: local cluster {w_dask:.1f} s ({60 * n / w_dask:.2f}/min), "
          f"serial {w_serial:.1f} s ({60 * n / w_serial:.2f}/min), results equal: {same}")
    return {"fleet_sessions": n, "fleet_dask_wall_s": w_dask, "fleet_serial_wall_s": w_serial,
            "fleet_dask_sessions_per_min": 60 * n / w_dask,
            "fleet_serial_sessions_per_min": 60 * n / w_serial,
            "fleet_speedup": w_serial / w_dask}


if __name__ == "__main__":
    print(run())
