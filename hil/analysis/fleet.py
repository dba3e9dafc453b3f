"""Calibration of many sessions on Dask (``dask.distributed``): one task per session, one
report folder per session, one summary table for the lot.

``hil calibrate S1 S2 DIR/ ... --profile P --out OUT`` with more than one session (or a
folder) runs :func:`calibrate_many`: each session goes to a worker as a task
(:func:`calibrate_one`, the same code path as a single ``hil calibrate``), the results come
back as they finish (progress: one line each), and OUT gets

- ``OUT/<session>/``: that session's report.json, report.md, plots and profile.yaml;
- ``OUT/summary.csv`` and ``OUT/summary.md``: one row per session (verdict, verdict per
  channel, effects with their parameters and 95 % intervals, held-out fit % before and
  after per channel).

Engine: a ``distributed.LocalCluster`` (processes, one thread each, one worker per core
by default) or an existing scheduler (``--scheduler ADDR``); ``scheduler="serial"`` runs
the tasks in this process, one after the other, for comparison and for debugging.

Compiled plant steps: the rigs' numba functions are compiled with ``cache=True`` into the
package's ``__pycache__``; :func:`warm_cache` compiles them once in this process before
the cluster starts, so that local workers load the cached machine code instead of each
compiling it (a worker on another host needs the same installed package and its own warm
cache, or ``NUMBA_CACHE_DIR`` on a shared file system).

Inside a task the calibration's own process pool is switched off (a Dask worker is a
daemon process: it may not fork children) and BLAS runs one thread (threadpoolctl); the
parallelism is across sessions. Each task is then deterministic and independent of where
it runs, so the summary and every report equal the serial run's bit for bit
(tests/test_fleet.py).
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from hil.analysis import calibrate as cal
from hil.profiles import load_profile
from hil.errors import HilError

SESSION_SUFFIXES = (".csv", ".mcap", ".asc", ".blf", ".log", ".trc")


def session_files(paths) -> list[Path]:
    """The session files named by ``paths``: files as given, folders by their session
    files (sorted; a ``.yaml`` sidecar is not a session)."""
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in SESSION_SUFFIXES)
            if not found:
                raise HilError(f"{p}: no session files ({', '.join(SESSION_SUFFIXES)}) in this folder")
            out += found
        elif p.exists():
            out.append(p)
        else:
            raise HilError(f"{p}: no such session file or folder")
    names = [f.stem for f in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise HilError(f"{out[names.index(dup[0])]}: session name '{dup[0]}' appears twice "
                       f"(each session's report goes to OUT/<name>/)")
    return out


def warm_cache(profile_name) -> None:
    """Compile (or load) the profile's rig step once in this process, so that it is in
    numba's disk cache before workers start."""
    prof = load_profile(profile_name)
    m = prof.model
    p = prof.param_vector()
    Y = np.zeros((1, len(m.outputs)))
    m.simulate(m.init(p), np.zeros((1, len(m.inputs))) + np.array(m.safe_inputs), p, prof.dt, 1, Y)


def calibrate_one(session_path: str, profile_name: str, out_dir: str, plots: bool = True) -> dict:
    """One session, as ``hil calibrate`` does it, serial inside and with one BLAS thread
    (a multi-threaded BLAS sums in another order: the last bits of a fit would depend on
    the worker's thread count); returns its summary row."""
    # threadpoolctl: part of the fleet extra, like dask.distributed (imported when used)
    from threadpoolctl import threadpool_limits
    cal.PARALLEL = False
    t0 = time.perf_counter()
    with threadpool_limits(limits=1):
        rep = cal.calibrate(session_path, profile_name, out_dir, progress=lambda m: None,
                            plots=plots)
    return summary_row(rep, session_path, time.perf_counter() - t0)


def summary_row(rep: dict, session_path, wall_s: float) -> dict:
    """The summary of one report: verdicts, effects, parameters with ci95, fit % per channel."""
    params = {k: {"value": v["value"], "unit": v["unit"], "ci95": v["ci95"],
                  "identifiable": v.get("identifiable", True),
                  **({"supported": False} if v.get("supported") is False else {})}
              for k, v in rep["params"].items()}
    return {
        "session": rep["session"], "file": str(session_path), "verdict": rep["verdict"],
        "channels": {c: d["verdict"] + (f" ({', '.join(d['effects'])})" if d["effects"] else "")
                     for c, d in rep["channels"].items()},
        "effects": list(rep["selected"]), "params": params,
        "fit_before": {c: v["fit_pct"] for c, v in rep["before"].items()},
        "fit_after": {c: v["fit_pct"] for c, v in rep["after"].items()},
        "warnings": list(rep["warnings"]), "simulations": rep["method"]["simulations"],
        "wall_s": wall_s,
    }


def _distributed():
    """dask.distributed, an optional dependency (the ``fleet`` extra): imported here, when a
    fleet run needs it, so that a single ``hil calibrate`` does not."""
    try:
        import distributed
    except ImportError:
        raise HilError("hil calibrate: several sessions run on dask.distributed, which is not "
                       "installed (pip install 'hil-bench-bridge[fleet]'), or use --scheduler serial")
    return distributed


def _client(scheduler, workers):
    distributed = _distributed()
    Client, LocalCluster = distributed.Client, distributed.LocalCluster
    if scheduler:
        return Client(scheduler), None
    n = workers or max(1, os.cpu_count() or 1)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    return Client(cluster), cluster


def dask_map(fn, args_list, *, scheduler: str | None = None, workers: int | None = None,
             on_result=None) -> list:
    """``[fn(*a) for a in args_list]`` on Dask (a LocalCluster of ``workers`` processes, or
    the scheduler at ``scheduler``), results in the order of ``args_list``;
    ``on_result(i, result)`` is called as each finishes (progress)."""
    as_completed = _distributed().as_completed
    client, cluster = _client(None if scheduler in (None, "local") else scheduler, workers)
    try:
        futs = {client.submit(fn, *a, pure=False): i for i, a in enumerate(args_list)}
        out = [None] * len(args_list)
        for fut in as_completed(futs):
            i = futs[fut]
            out[i] = fut.result()
            if on_result is not None:
                on_result(i, out[i])
        return out
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def calibrate_many(paths, profile_name, out_dir, *, scheduler: str | None = None,
                   workers: int | None = None, progress=print, plots: bool = True) -> list[dict]:
    """Calibrate every session of ``paths`` (files or folders) against ``profile_name``;
    write OUT/<session>/ and OUT/summary.{csv,md}; return the summary rows in the order of
    the sessions. ``scheduler``: None (a LocalCluster of ``workers`` processes), an address
    (``tcp://host:8786``) or ``"serial"``."""
    files = session_files(paths)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    warm_cache(profile_name)
    jobs = [(str(f), str(profile_name), str(out / f.stem), plots) for f in files]
    t0 = time.perf_counter()
    rows: dict[str, dict] = {}
    if scheduler == "serial":
        for i, a in enumerate(jobs):
            r = calibrate_one(*a)
            rows[a[0]] = r
            progress(f"[{i + 1}/{len(jobs)}] {r['session']}: {r['verdict']} ({r['wall_s']:.1f} s)")
    else:
        progress(f"{len(jobs)} sessions on {scheduler or f'a local cluster of {workers or os.cpu_count()} workers'}")

        def done(i, r):
            rows[jobs[i][0]] = r
            progress(f"[{len(rows)}/{len(jobs)}] {r['session']}: {r['verdict']} ({r['wall_s']:.1f} s)")
        dask_map(calibrate_one, jobs, scheduler=scheduler, workers=workers, on_result=done)
    ordered = [rows[a[0]] for a in jobs]
    wall = time.perf_counter() - t0
    write_summary(ordered, out, wall)
    progress(f"wrote {out / 'summary.md'}, {out / 'summary.csv'} and {len(ordered)} report "
             f"folders ({wall:.1f} s, {60.0 * len(ordered) / wall:.2f} sessions per minute)")
    return ordered


def _fmt(v):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.4g}"


def _params_text(row) -> str:
    parts = []
    for k, v in row["params"].items():
        if v["identifiable"]:
            parts.append(f"{k} = {_fmt(v['value'])} {v['unit']} [{_fmt(v['ci95'][0])}, {_fmt(v['ci95'][1])}]")
        elif v.get("supported") is False:
            parts.append(f"{k}: part not supported")
        else:
            parts.append(f"{k}: not identifiable")
    return "; ".join(parts) or "-"


def write_summary(rows: list[dict], out: Path, wall_s: float | None = None) -> None:
    """OUT/summary.csv (one row per session, flat) and OUT/summary.md (the same, readable)."""
    chans = []
    for r in rows:
        chans += [c for c in r["channels"] if c not in chans]
    with open(out / "summary.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["session", "verdict"] + [f"{c} verdict" for c in chans] + ["effects", "parameters"]
                   + [f"{c} fit % before" for c in chans] + [f"{c} fit % after" for c in chans]
                   + ["warnings", "plant runs", "wall s"])
        for r in rows:
            w.writerow([r["session"], r["verdict"]] + [r["channels"].get(c, "") for c in chans]
                       + [" ".join(r["effects"]), _params_text(r)]
                       + [_fmt(r["fit_before"].get(c)) for c in chans]
                       + [_fmt(r["fit_after"].get(c)) for c in chans]
                       + [" | ".join(r["warnings"]), r["simulations"], f"{r['wall_s']:.1f}"])
    lines = [f"# Calibration of {len(rows)} sessions", ""]
    if wall_s:
        lines += [f"{wall_s:.1f} s wall, {60.0 * len(rows) / wall_s:.2f} sessions per minute.", ""]
    lines += ["| session | verdict | " + " | ".join(chans) + " | effects and parameters (ci95) | "
              "held-out fit % before -> after |",
              "|---|---|" + "---|" * len(chans) + "---|---|"]
    for r in rows:
        fit = ", ".join(f"{c} {_fmt(r['fit_before'].get(c))} -> {_fmt(r['fit_after'].get(c))}" for c in chans)
        lines.append(f"| [{r['session']}]({r['session']}/report.md) | {r['verdict']} | "
                     + " | ".join(r["channels"].get(c, "") for c in chans)
                     + f" | {_params_text(r)} | {fit} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    (out / "summary.json").write_text(json.dumps(rows, indent=1))
