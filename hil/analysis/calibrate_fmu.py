"""``hil calibrate SESSION --profile P`` where P's plant is an FMU (docs/fmu.md): the FMU's
parameters that the profile opens to fitting, fitted by least squares on the replay's
residual (hil.analysis.replay), with the error before and after on data the fit did not see.

The rigs' calibration (hil.analysis.calibrate) looks for a missing effect in the rigs'
catalogue (plant.effects), re-fits the effects a profile has, and the per-channel sensor
effects; none of that applies to an FMU: its equations are inside the binary, no effect of
the catalogue can be switched on in it. What applies is the fit of its parameters:

- which: the parameters in ``bridge.tunable`` (the FMU declares them tunable) and the
  ``params:`` leaves marked ``tunable: true`` (any parameter the FMU takes, fixed or
  tunable: a fit sets it when the FMU is instantiated), each in its ``bounds:`` (default
  +-30 % of the profile's value) within the FMU's own min and max;
- how: the session's commands drive the FMU through :func:`simulate_session` (the replay's
  core, the session's conditions applied), the residual of each measured channel is divided
  by its tolerance (hil.analysis.fit.channel_specs: max(accuracy / 2, 3 noise sigma)), and
  scipy's ``least_squares`` (trf, soft_l1) fits the parameters on the first
  ``fit.TRAIN_FRAC`` of the session; samples inside a fault of the session are left out;
- verdict: ``within_tolerance`` when every channel's systematic residual (rms, noise
  removed: fit.sys_rms) on the held-out part is within its tolerance before (nothing is
  fitted: nothing can be invented); else ``fitted`` when every channel is within it after,
  ``residual_remains`` when one is not (the FMU's parameters do not explain the session:
  its model is not the machine's, which no parameter fit can tell more about);
- a parameter the session does not identify (at a bound of its range, no finite or too wide
  a 95 % interval: calibrate.not_identifiable) keeps the profile's value and is reported so.

Output as the rigs': DIR/report.json, DIR/report.md, DIR/fit.png and DIR/residual.png
(calibrate.write_plots), DIR/profile.yaml (the input profile, complete, with each fitted
value labelled ``calibrated: hil calibrate on SESSION, ...`` and its interval).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import yaml
from scipy.optimize import least_squares

from hil.analysis import calibrate as cal
from hil.analysis import fit as ft
from hil.analysis.replay import fault_mask, simulate_session
from hil.profiles import load_profile
from hil.errors import HilError
from hil.io.checks import check_session
from hil.io.session import Session
from hil.io.sessions import load_session

MAX_NFEV = 30           # FMU runs of the training part the fit may take (a few per parameter)
DIFF_STEP = 1e-4        # relative step of the finite-difference Jacobian
DEFAULT_SPAN = 0.3      # a parameter without bounds: +-30 % of the profile's value

EFFECTS_NOTE = ("the rigs' effect catalogue (plant.effects), the re-fit of a profile's "
                "effects, the sensor effects and the proposed laws do not apply to an FMU "
                "plant: its equations are inside the FMU; only its parameters are fitted")
VERDICT_RULE = ("within_tolerance: every channel's held-out systematic residual within its "
                "tolerance before, nothing fitted; fitted: every channel within it after the "
                "fit; residual_remains: a channel beyond it after the fit")


def is_fmu(profile) -> bool:
    return getattr(profile.model, "fmu", None) is not None


def fit_params(profile) -> list[ft.FitParam]:
    """The parameters to fit: ``params:`` leaves marked ``tunable: true`` (their bounds, as
    the rigs', calibrate.tunables) and the ``bridge.tunable`` names (+-30 %), each clipped
    to the FMU's min and max."""
    out = cal.tunables(profile)
    have = {fp.name for fp in out}
    for name in profile.bridge.tunable:
        if name in have:
            continue
        v = float(profile.values.get(name, profile.model.params.get(name).default))
        decl = profile.model.params.get(name)
        lo, hi = sorted(((1 - DEFAULT_SPAN) * v, (1 + DEFAULT_SPAN) * v))
        if lo == hi:
            lo, hi = -1.0, 1.0
        lo = max(lo, decl.min) if math.isfinite(decl.min) else lo
        hi = min(hi, decl.max) if math.isfinite(decl.max) else hi
        out.append(ft.FitParam(name, lo, hi, False, v, decl.unit))
        have.add(name)
    return out


def _part(session: Session, n: int) -> Session:
    """The session's first ``n`` samples (the training part: only it is simulated per fit
    evaluation)."""
    return dataclasses.replace(session, t=np.asarray(session.t)[:n],
                               commands={k: np.asarray(v)[:n] for k, v in session.commands.items()},
                               measurements={k: np.asarray(v)[:n] for k, v in session.measurements.items()},
                               faults=[])


def run_fmu_calibration(session: Session, profile, progress=cal.print_progress) -> dict:
    """Fit the FMU plant's open parameters to ``session``; the report (report.json's
    content, plus ``_internal`` for the plots and the written profile)."""
    t_start = time.perf_counter()
    src = session.source or session.name
    if not is_fmu(profile):
        raise HilError(f"{profile.path}: plant: not an FMU plant (hil.analysis.calibrate "
                       f"calibrates a rig)")
    model = profile.model
    channels = [c for c in model.channels if c in session.measurements]
    if not channels:
        raise HilError(f"{src}: columns: no measured channel to calibrate against")
    t = np.asarray(session.t, dtype=float)
    n = t.size
    if n < 10:
        raise HilError(f"{src}: rows: {n} samples, too short to split into train and "
                       f"held-out parts")
    n_train = int(ft.TRAIN_FRAC * n)
    meas = np.column_stack([np.asarray(session.measurements[c], dtype=float) for c in channels])
    for j, c in enumerate(channels):
        meas[fault_mask(session, c), j] = np.nan
    specs = ft.channel_specs(profile, channels, meas)
    tol = np.array([s.tol for s in specs])
    fps = fit_params(profile)
    if not fps:
        raise HilError(f"{profile.path}: bridge.tunable: no parameter to fit (name FMU "
                       f"parameters in bridge.tunable, or mark params leaves tunable: true)")
    train = _part(session, n_train)
    stats = {"runs": 0, "wall": 0.0}

    def simulate(values: dict, part: Session = session) -> np.ndarray:
        t0 = time.perf_counter()
        out = simulate_session(part, profile, values, outputs=channels)
        stats["runs"] += 1
        stats["wall"] += time.perf_counter() - t0
        return np.column_stack([out[c] for c in channels])

    val = np.arange(n_train, n)
    profile_vals = {fp.name: float(profile.values.get(fp.name, fp.probe)) for fp in fps}

    def sys_rms(Y, rows):
        R = meas[rows] - Y[rows]
        return np.array([ft.sys_rms(R[:, j], specs[j].noise) for j in range(len(channels))])

    progress(f"{src}: {n} samples, {t[-1] - t[0]:.3f} s; FMU {model.fmu.path.name}; channels "
             f"{', '.join(channels)}; fitting {', '.join(fp.name for fp in fps)}")
    Y0 = simulate({})
    sys0 = sys_rms(Y0, val)
    for j, c in enumerate(channels):
        progress(f"  {c}: held-out systematic residual {sys0[j]:.4g} {specs[j].unit} rms "
                 f"(tolerance {tol[j]:.4g})")
    values = dict(profile_vals)
    params, warnings = {}, []
    if np.all(sys0 <= tol):
        verdict = "within_tolerance"
        Y1 = Y0
        progress("every channel within its tolerance before: nothing fitted")
    else:
        scale = np.array([abs(v) if v != 0.0 else (fp.hi - fp.lo) for fp, v in
                          zip(fps, profile_vals.values())])
        lo = np.array([fp.lo for fp in fps]) / scale
        hi = np.array([fp.hi for fp in fps]) / scale
        x0 = np.clip(np.array(list(profile_vals.values())) / scale, lo + 1e-9 * (hi - lo),
                     hi - 1e-9 * (hi - lo))

        def fun(x):
            Y = simulate({fp.name: float(xi * s) for fp, xi, s in zip(fps, x, scale)}, train)
            z = (meas[:n_train] - Y) / tol
            return np.where(np.isfinite(z), z, 0.0).ravel()

        res = least_squares(fun, x0, bounds=(lo, hi), loss="soft_l1", f_scale=1.0,
                            method="trf", max_nfev=MAX_NFEV, diff_step=DIFF_STEP)
        # the 95 % intervals from the Jacobian, inflated for the residual's autocorrelation
        r, J = res.fun, res.jac
        s2 = float(np.dot(r, r)) / max(r.size - len(fps), 1)
        R = r.reshape(-1, len(channels))
        infl = ft.n_eff_factor(R[:, int(np.argmax(np.std(R, axis=0)))])
        cov = np.linalg.pinv(J.T @ J) * s2 * infl
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0)) * scale
        for i, fp in enumerate(fps):
            v = float(res.x[i] * scale[i])
            dead = not np.any(J[:, i] != 0.0)
            ci = (math.nan, math.nan) if dead else (v - 1.96 * sd[i], v + 1.96 * sd[i])
            why = cal.not_identifiable(fp, v, *ci)
            old = profile_vals[fp.name]
            params[fp.name] = {
                "value": v if why is None else old, "unit": fp.unit,
                "ci95": [ci[0], ci[1]] if why is None else [None, None],
                "identifiable": why is None, **({"not_identifiable": why} if why else {}),
                "profile_value": old, "fit_range": [fp.lo, fp.hi],
                "change": ((v / old - 1.0) if old != 0.0 else None) if why is None else 0.0}
            if why is None:
                values[fp.name] = v
            else:
                warnings.append(f"{fp.name}: not identifiable from this session ({why}): "
                                f"the profile's value {old:.4g} {fp.unit} kept")
        Y1 = simulate(values)
        sys1 = sys_rms(Y1, val)
        verdict = "fitted" if np.all(sys1 <= tol) else "residual_remains"
        for k, d in params.items():
            progress(f"  {k} = {d['value']:.5g} {d['unit']} (profile {d['profile_value']:.5g})"
                     + ("" if d["identifiable"] else f": not identifiable ({d['not_identifiable']})"))
    sys1 = sys_rms(Y1, val)
    before, after, chans = {}, {}, {}
    for j, c in enumerate(channels):
        s = specs[j]
        before[c] = cal.indicator(meas[val, j], Y0[val, j], s)
        after[c] = cal.indicator(meas[val, j], Y1[val, j], s)
        chans[c] = {"verdict": "within_tolerance" if sys1[j] <= tol[j] else "beyond_tolerance",
                    "effects": [], "unit": s.unit,
                    "residual_rms_before": float(sys0[j]), "residual_rms": float(sys1[j]),
                    "share_removed": cal.share_removed(sys0[j], sys1[j]),
                    "tolerance": float(tol[j])}
    progress(f"verdict: {verdict}")
    report = {
        "session": session.name, "profile": profile.name, "plant": f"fmu {model.fmu.path.name}",
        "verdict": verdict, "selected": [],
        "effects": f"not applicable: {EFFECTS_NOTE}",
        "params": params, "fitted": [fp.name for fp in fps],
        "before": before, "after": after, "channels": chans,
        "unexplained": {}, "imperfections": {}, "warnings": warnings,
        "method": {
            "split": f"train: first {ft.TRAIN_FRAC:.0%} (t < {t[n_train]:.3f} s), held out: "
                     f"last {1 - ft.TRAIN_FRAC:.0%}; before/after on the held-out part",
            "loss": "soft_l1, residuals in tolerance units (scipy least_squares, trf)",
            "parameters": "bridge.tunable and params leaves marked tunable: true, in their "
                          f"bounds (default +-{DEFAULT_SPAN:.0%}) within the FMU's min/max",
            "verdict_rule": VERDICT_RULE,
            "tolerance": {c: {"value": specs[j].tol, "unit": specs[j].unit,
                              "accuracy": specs[j].accuracy,
                              "accuracy_source": specs[j].accuracy_source,
                              "noise_sigma": specs[j].noise,
                              "set_by": cal.tolerance_rule(specs[j])}
                          for j, c in enumerate(channels)},
            "simulations": stats["runs"], "sim_wall_s": stats["wall"],
            "wall_s": time.perf_counter() - t_start,
        },
    }
    prob = SimpleNamespace(channels=channels, specs=specs, t=t, n_train=n_train, meas=meas)
    report["_internal"] = {"prob": prob, "Y0": Y0, "Y1": Y1, "values": values}
    return report


def write_markdown(report: dict, out: Path) -> Path:
    D, fmt = cal.DISPLAY, cal.fmt_num
    lines = [f"# Calibration of {report['profile']} ({report['plant']}) on {report['session']}", "",
             f"**Verdict: {report['verdict']}**", "", report["method"]["split"] + ".", "",
             f"Effects: {report['effects']}.", "", *cal.error_table(report)]
    lines += ["", "## Fitted parameters (calibrated)", ""]
    if report["params"]:
        lines += ["| parameter | value | unit | profile value | change | ci95 |",
                  "|---|---|---|---|---|---|"]
        for k, v in report["params"].items():
            ci = v["ci95"]
            ci_txt = (f"{fmt(ci[0])} .. {fmt(ci[1])}" if v["identifiable"]
                      else f"not identifiable: {v['not_identifiable']} (profile value kept)")
            ch = v.get("change")
            lines.append(f"| {k} | {fmt(v['value'])} | {v['unit']} | {fmt(v['profile_value'])} | "
                         f"{'-' if ch is None else f'{ch:+.2%}'} | {ci_txt} |")
    else:
        lines.append(f"none (parameters open to the fit: {', '.join(report['fitted'])})")
    lines += ["", "## Residual per channel (held-out part)", "",
              "| channel | verdict | systematic residual before | after | removed | tolerance |",
              "|---|---|---|---|---|---|"]
    for c, d in report["channels"].items():
        u, f = D.get(d["unit"], (d["unit"], 1.0))
        sh = d.get("share_removed")
        lines.append(f"| {c} | {d['verdict']} | {d['residual_rms_before'] * f:.3g} {u} | "
                     f"{d['residual_rms'] * f:.3g} {u} | {'-' if sh is None else f'{sh:.0%}'} | "
                     f"{d['tolerance'] * f:.3g} {u} |")
    lines += ["", report["method"]["verdict_rule"] + "."]
    if report["warnings"]:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in report["warnings"]]
    lines += ["", *cal.tolerance_table(report)]
    lines += ["", f"{report['method']['simulations']} FMU runs, "
              f"{report['method']['wall_s']:.1f} s wall.", "",
              "![fit](fit.png)", "", "![residual](residual.png)", ""]
    p = out / "report.md"
    p.write_text("\n".join(lines))
    return p


def write_profile(profile_path, report: dict, out: Path) -> Path:
    """The input profile, complete (calibrate.complete_raw; ``plant.fmu`` made absolute as
    the loader resolved it), with each identified fitted parameter set and labelled
    calibrated."""
    raw = cal.complete_raw(Path(profile_path))
    prof = load_profile(profile_path)
    plant = raw.get("plant")
    if isinstance(plant, dict) and isinstance(plant.get("fmu"), str):
        f = Path(plant["fmu"])
        if not f.is_absolute():
            plant["fmu"] = str((Path(prof.path).parent / f).resolve())
    src = (f"calibrated: hil calibrate on {report['session']}, soft_l1 least squares on the "
           f"first {ft.TRAIN_FRAC:.0%}")
    for name, d in report["params"].items():
        if d["identifiable"]:
            ci = d["ci95"]
            cal.set_leaf(raw, name, float(d["value"]),
                          f"{src}, ci95 [{ci[0]:.4g}, {ci[1]:.4g}] {d['unit']} (the profile "
                          f"had {d['profile_value']:.4g})", d["unit"])
    path = out / "profile.yaml"
    head = (f"# {raw.get('name', '')}: calibrated by hil calibrate on {report['session']} "
            f"(verdict {report['verdict']}); see report.md\n")
    path.write_text(head + yaml.safe_dump(copy.deepcopy(raw), sort_keys=False, allow_unicode=True))
    return path


def calibrate_fmu(session_path, profile_name, out_dir, progress=cal.print_progress,
                  plots: bool = True) -> dict:
    """Load, calibrate, write DIR's files; the public report (report.json's content)."""
    profile = load_profile(profile_name)
    session = load_session(session_path, profile)
    check_session(session, profile)
    report = run_fmu_calibration(session, profile, progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    public = {k: v for k, v in report.items() if k != "_internal"}
    (out / "report.json").write_text(json.dumps(cal.clean_json(public), indent=2))
    write_markdown(public, out)
    if plots:
        cal.write_plots(report, out)
    write_profile(profile.path, report, out)
    progress(f"wrote {out / 'report.json'}, report.md, "
             + ("fit.png, residual.png, " if plots else "") + "profile.yaml")
    return public
