"""``hil tables --calibrate``: the calibration machinery on the papers' measured tables.

The papers publish tables, not time series, so the "session" here is the table itself and
the plant runs the experiment each row describes (through the table providers'
experiment functions: hil.analysis.tables_wheel_loader for Rudzki 2025 Tables 4 and 5,
hil.analysis.tables_forklift for Minav 2011 Table I). The steps are those of
``hil calibrate``: residual of the nominal model, its signature (here: what it correlates
with across the rows), candidate catalogue effects fitted on a training part, scored on
rows the fit did not see (cross-validation), the selection by held-out gain, and what
remains.

- Table 4 (steady lift, 12 cases G1..G3 x S1..S4): the nominal model is the wheel-loader
  table's own 18-parameter fit (openings, pump settings, valve lands, hoses, piston, loads).
  Question: do its dp1 / dp2 residuals depend on the load? (correlation with the fitted load
  mass within each opening). Candidates: the catalogue effects that act in steady state
  (cylinder_leakage, pump_leakage, valve_deadband, cylinder_friction, pressure_friction),
  each added with its
  parameter and the 18 re-fitted. Error: leave-one-case-out (12 folds, warm-started from
  the all-case fit) before and after.
- Table 5 (step lowering, G1..G3): is the oscillation period explained by the hydraulics
  alone? Nominal: the paper's oil compressibility only (no extra compliance, no tyres), the
  cylinder damping fitted. Candidates: fluid_compliance (hoses: hydraulic), base_compliance
  (tyres and ground: not hydraulic), both. Error: leave-one-load-out (fit on two loads' T
  and zeta, predict the third).
- Table I (one lift of 920 kg): the profile is calibrated on it (four tunables, one per
  energy row), so its residual is nil by construction. What remains is asked the other way
  round: with the stated masses and the paper's own loss values, which catalogue effects
  explain the energy rows, and what is left that none can?
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from hil.analysis import tables_forklift as tf
from hil.analysis import tables_wheel_loader as tw
from hil.profiles import load_profile
from plant.rigs import wheel_loader as wl


def _p(msg):
    print(f"tables --calibrate: {msg}", flush=True)


# ------------------------------------------------------------------------------ Table 4
T4_CANDIDATES = {
    # effect: (param, lo, hi, log, start)
    "cylinder_leakage": ("K", 1e-15, 1e-10, True, 1e-12),
    "pump_leakage": ("K", 1e-15, 1e-10, True, 1e-12),
    "valve_deadband": ("d", 0.0, 0.5, False, 0.05),
    "cylinder_friction": ("Fc", 1.0, 1e5, True, 1000.0),
    "pressure_friction": ("f_c", 1e-4, 0.3, True, 0.02),
}


def _t4_fit(p0, cases, meas, th0, extra=None, max_nfev=60):
    """Re-fit the wheel-loader table's 18 parameters (+ one effect parameter) on ``cases``."""
    lo = np.array([f[2] for f in tw.FIT])
    hi = np.array([f[3] for f in tw.FIT])
    x0 = np.clip(np.array(th0, dtype=float), lo, hi)
    if extra is not None:
        eff, (pn, elo, ehi, elog, est) = extra
        p0 = p0.copy()
        p0[wl.SPEC.index(f"effects.{eff}.on")] = 1.0
        iv = wl.SPEC.index(f"effects.{eff}.{pn}")
        tr = (lambda z: 10.0 ** z) if elog else (lambda z: z)
        lo = np.append(lo, math.log10(elo) if elog else elo)
        hi = np.append(hi, math.log10(ehi) if elog else ehi)
        x0 = np.append(x0, math.log10(est) if elog else est)

    def fun(x):
        p = p0
        if extra is not None:
            p = p0.copy()
            p[iv] = tr(x[-1])
        return tw._resid(x[:tw.N_FIT], p, cases, meas)

    sol = least_squares(fun, x0, bounds=(lo, hi), x_scale=np.maximum(np.abs(x0), 1e-3 * (hi - lo)),
                        diff_step=1e-3, max_nfev=max_nfev)

    def predict(cs):
        p = p0
        if extra is not None:
            p = p0.copy()
            p[iv] = tr(sol.x[-1])
        return tw.predict_t4(p, sol.x[:tw.N_FIT], cs)
    value = (tr(sol.x[-1]) if extra is not None else None)
    return sol, predict, value


def table_4(profile, progress=_p):
    p0 = tw.base_vector(profile)
    meas = np.array([tw.T4[c] for c in tw.CASES])
    progress("table_4: nominal fit on all 12 cases (the wheel-loader table's 18 parameters) ...")
    th_all = tw.fit_t4(p0)
    loads = {g: float(th_all[tw.FIT_NAMES.index(g)]) for g in ("G1", "G2", "G3")}
    models = {"nominal": None}
    models.update({e: (e, spec) for e, spec in T4_CANDIDATES.items()})
    # sensitivity of the steady-state predictions to each candidate (start value x 10 / +0.1)
    sens = {}
    pred0 = tw.predict_t4(p0, th_all)
    for e, (pn, lo, hi, lg, st) in T4_CANDIDATES.items():
        p = p0.copy()
        p[wl.SPEC.index(f"effects.{e}.on")] = 1.0
        p[wl.SPEC.index(f"effects.{e}.{pn}")] = st * 10 if lg else st + 0.1
        sens[e] = float(np.max(np.abs(tw.predict_t4(p, th_all) - pred0)))
    cv = {}
    values = {}
    for name, extra in models.items():
        if name != "nominal" and sens[name] < 1e-9:
            progress(f"table_4: {name}: the steady-state solution does not respond to it; skipped")
            continue
        progress(f"table_4: {name}: leave-one-case-out ...")
        pred = np.zeros_like(meas)
        vals = []
        _, _, v_all = _t4_fit(p0, tw.CASES, meas, th_all, extra, max_nfev=100)
        for i, c in enumerate(tw.CASES):
            train = tuple(x for x in tw.CASES if x != c)
            mtrain = np.array([tw.T4[x] for x in train])
            _, predict, v = _t4_fit(p0, train, mtrain, th_all, extra)
            pred[i] = predict((c,))[0]
            vals.append(v)
        cv[name] = pred
        values[name] = (v_all, vals)
    # load dependence of the nominal CV residual of dp1, dp2 (within each opening)
    dep = {}
    m_load = np.array([loads["G" + c[0]] for c in tw.CASES])
    for k, col in enumerate(("dp1", "dp2")):
        r = meas[:, k] - cv["nominal"][:, k]
        rc = r.copy()
        mc = m_load.copy()
        for j in "ABCD":
            sel = np.array([c[1] == j for c in tw.CASES])
            rc[sel] -= rc[sel].mean()
            mc[sel] -= mc[sel].mean()
        corr = float(np.dot(rc, mc) / math.sqrt(np.dot(rc, rc) * np.dot(mc, mc))) if np.dot(mc, mc) > 0 else math.nan
        slope = float(np.dot(rc, mc) / np.dot(mc, mc)) * 100.0 if np.dot(mc, mc) > 0 else math.nan
        mono = sum(1 for j in "ABCD" if np.all(np.diff([r[tw.CASES.index(f"{g}{j}")] for g in "123"]) > 0))
        dep[col] = {"corr_with_load_within_opening": corr, "slope_bar_per_100kg": slope,
                    "openings_rising_with_load": mono}

    def mae(pred, k):
        return float(np.mean(np.abs(meas[:, k] - pred[:, k])))
    models = {n: v for n, v in models.items() if n in cv}
    gains = {}
    for name in models:
        e_dp = mae(cv[name], 0) + mae(cv[name], 1)
        gains[name] = e_dp
    base = gains["nominal"]
    best = min((n for n in models if n != "nominal"), key=lambda n: gains[n])
    gain = 1.0 - gains[best] / base
    selected = best if gain >= 0.1 else None
    rows = []
    for i, c in enumerate(tw.CASES):
        for k, col in enumerate(("dp1", "dp2")):
            rows.append({"name": f"{c}.{col}", "unit": "bar", "measured": float(meas[i, k]),
                         "paper": None, "ours": float(cv[selected or "nominal"][i, k]),
                         "nominal_cv": float(cv["nominal"][i, k]),
                         **{f"cv_{n}": float(cv[n][i, k]) for n in models if n != "nominal"}})
    summary = {
        "question": "do the dp residuals of the nominal model depend on the load?",
        "cv": "leave-one-case-out, 12 folds, each a re-fit of the 18 table parameters "
              "(+ the effect's parameter) warm-started from the all-case fit",
        "loads_kg": loads,
        "load_dependence_nominal": dep,
        "cv_mae_dp1_plus_dp2_bar": gains,
        "cv_mae": {n: {"dp1": mae(cv[n], 0), "dp2": mae(cv[n], 1)} for n in models},
        "sensitivity_max_abs": sens,
        "not_assessable": [n for n in T4_CANDIDATES if n not in cv],
        "effect_values_all_cases": {n: values[n][0] for n in models if n != "nominal"},
        "effect_values_per_fold": {n: values[n][1] for n in models if n != "nominal"},
        "selected": selected, "validation_gain": gain,
        "verdict": "effect_found" if selected else "unexplained_residual",
    }
    return rows, summary, th_all


# ------------------------------------------------------------------------------ Table 5
def table_5(profile, th_all, progress=_p):
    I = wl.SPEC.index
    p0 = tw._apply(tw.base_vector(profile), th_all)
    dt = profile.dt
    loads = {g: float(th_all[tw.FIT_NAMES.index(g)]) for g in ("G1", "G2", "G3")}
    meas = {g: (tw.T5[g][0], tw.T5[g][3]) for g in loads}
    # (name, fitted params [(key, lo, hi)] in log10)
    models = {
        "hydraulics_only (oil Ec, damping)": [("b", 2.0, 6.0)],
        "fluid_compliance (hoses)": [("E", 7.0, 10.5), ("b", 2.0, 6.0)],
        "base_compliance (tyres, ground)": [("k", 4.0, 8.0), ("c", 2.0, 6.0), ("b", 2.0, 6.0)],
        "fluid_compliance + base_compliance": [("E", 7.0, 10.5), ("k", 4.0, 8.0), ("c", 2.0, 6.0),
                                               ("b", 2.0, 6.0)],
    }
    start = {"E": 8.0, "b": 3.5, "k": 5.6, "c": 4.0}

    def vec(g, th):
        p = p0.copy()
        p[I("load.m")] = loads[g]
        p[I("effects.fluid_compliance.on")] = 1.0 if "E" in th else 0.0
        if "E" in th:
            p[I("effects.fluid_compliance.E_extra")] = 10 ** th["E"]
        p[I("effects.cylinder_friction.on")] = 1.0
        p[I("effects.cylinder_friction.b")] = 10 ** th["b"]
        p[I("effects.base_compliance.on")] = 1.0 if "k" in th else 0.0
        if "k" in th:
            p[I("effects.base_compliance.k")] = 10 ** th["k"]
            p[I("effects.base_compliance.c")] = 10 ** th.get("c", 4.0)
        return p

    def predict(g, th):
        o = tw._osc(vec(g, th), dt)
        return (o["T"], o["zeta"]) if o else (math.nan, math.nan)

    def fit(names, gs):
        keys = [k for k, _, _ in names]

        def fun(x):
            th = dict(zip(keys, x))
            r = []
            for g in gs:
                T, z = predict(g, th)
                if not math.isfinite(T):
                    r += [10.0, 10.0]
                else:
                    r += [(T - meas[g][0]) / meas[g][0] / 0.05, (z - meas[g][1]) / meas[g][1] / 0.1]
            return np.array(r)
        x0 = np.array([start[k] for k in keys])
        lo = np.array([a for _, a, _ in names])
        hi = np.array([b for _, _, b in names])
        sol = least_squares(fun, x0, bounds=(lo, hi), diff_step=1e-2, max_nfev=25)
        return dict(zip(keys, sol.x))

    res = {}
    for name, names in models.items():
        progress(f"table_5: {name}: leave-one-load-out ...")
        pred = {}
        fitted = {}
        for g in loads:
            th = fit(names, [x for x in loads if x != g])
            pred[g] = predict(g, th)
            fitted[g] = {k: 10 ** v for k, v in th.items()}
        eT = float(np.mean([abs(pred[g][0] - meas[g][0]) for g in loads]))
        eTr = float(np.mean([abs(pred[g][0] - meas[g][0]) / meas[g][0] for g in loads]))
        ez = float(np.mean([abs(pred[g][1] - meas[g][1]) for g in loads]))
        res[name] = {"pred": pred, "fitted_per_fold": fitted, "cv_mae_T_s": eT,
                     "cv_mean_rel_T": eTr, "cv_mae_zeta": ez}
    base = "hydraulics_only (oil Ec, damping)"
    score = {n: r["cv_mean_rel_T"] + r["cv_mae_zeta"] / 0.13 for n, r in res.items()}
    best = min(res, key=lambda n: score[n])
    gain = 1.0 - score[best] / score[base] if score[base] > 0 else 0.0
    rows = []
    for g in loads:
        for k, col in enumerate(("T", "zeta")):
            rows.append({"name": f"{g}.{col}", "unit": "s" if col == "T" else "-",
                         "measured": meas[g][k], "paper": None,
                         "ours": float(res[best]["pred"][g][k]),
                         **{f"cv[{n}]": float(r["pred"][g][k]) for n, r in res.items()}})
    summary = {"question": "is the oscillation period explained by the hydraulics alone?",
               "cv": "leave-one-load-out: fit on two loads' T and zeta, predict the third",
               "loads_kg": loads,
               "models": {n: {k: v for k, v in r.items() if k != "pred"} for n, r in res.items()},
               "score (cv mean_rel T + cv mae zeta / 0.13)": score,
               "selected": best, "validation_gain_vs_hydraulics_only": gain,
               "best_for_T": min(res, key=lambda n: res[n]["cv_mean_rel_T"]),
               "best_for_zeta": min(res, key=lambda n: res[n]["cv_mae_zeta"]),
               "T_trend_G3_over_G1": {n: r["pred"]["G3"][0] / r["pred"]["G1"][0]
                                      for n, r in res.items()},
               "T_trend_G3_over_G1_measured": meas["G3"][0] / meas["G1"][0]}
    return rows, summary


# ------------------------------------------------------------------------------ Table I
def table_i(profile, progress=_p):
    meas = {"E_pot": 50800.0, "E_hyd": 53800.0, "E_shaft": 68900.0, "E_el": 80300.0}
    stated = {"load.extra": 0.0, "conv.U_loss": 0.0, "pump.Tv": 0.018}
    progress("table_I: profile as calibrated, and the stated model ...")
    e_cal = tf.lift(profile)
    e_st = tf.lift(profile, stated)

    def fit_effect(effect, param, lo, hi, start, rows):
        def fun(x):
            ov = dict(stated)
            ov[f"effects.{effect}.on"] = 1.0
            ov[f"effects.{effect}.{param}"] = 10 ** x[0]
            e = tf.lift(profile, ov, iterations=2)
            return np.array([(e[r] - meas[r]) / meas[r] for r in rows])
        sol = least_squares(fun, [math.log10(start)], bounds=([math.log10(lo)], [math.log10(hi)]),
                            diff_step=1e-2, max_nfev=15)
        ov = dict(stated)
        ov[f"effects.{effect}.on"] = 1.0
        ov[f"effects.{effect}.{param}"] = 10 ** sol.x[0]
        return 10 ** sol.x[0], tf.lift(profile, ov)
    cands = {}
    # each effect fitted on the row it acts on, judged on the others (the energies downstream)
    progress("table_I: cylinder_friction on the hydraulic energy ...")
    cands["cylinder_friction"] = fit_effect("cylinder_friction", "Fc", 1.0, 2e4, 500.0, ["E_hyd"])
    progress("table_I: pump_leakage on the shaft energy ...")
    cands["pump_leakage"] = fit_effect("pump_leakage", "K", 1e-15, 1e-10, 1e-12, ["E_shaft"])
    rows = []
    for key, name in (("E_pot", "potential energy"), ("E_hyd", "hydraulic energy"),
                      ("E_shaft", "shaft energy"), ("E_el", "motor (electric) energy")):
        r = {"name": name, "unit": "J", "measured": meas[key], "paper": None,
             "ours": e_cal[key], "stated_model": e_st[key]}
        for c, (v, e) in cands.items():
            r[f"stated+{c}"] = e[key]
        rows.append(r)

    def rel(e):
        return {k: (e[k] - meas[k]) / meas[k] for k in meas}
    summary = {
        "question": "what remains after calibration, and what does it point to?",
        "calibrated_profile_rel_error": rel(e_cal),
        "stated_model": stated, "stated_model_rel_error": rel(e_st),
        "candidates": {c: {"value": v, "rel_error": rel(e)} for c, (v, e) in cands.items()},
        "calibrated_values": {k: profile.values[k] for k in ("load.extra", "conv.U_loss",
                                                             "pump.Tv", "valve.dp_nom")},
    }
    return rows, summary


def build() -> dict:
    """The three calibration tables (and their summaries) with the repository's profiles."""
    out = {}
    wlp = load_profile("wheel_loader")
    rows4, s4, th_all = table_4(wlp)
    out["calibrate_table_4"], out["_calibrate_table_4"] = rows4, s4
    rows5, s5 = table_5(wlp, th_all)
    out["calibrate_table_5"], out["_calibrate_table_5"] = rows5, s5
    fk = load_profile("forklift")
    rowsI, sI = table_i(fk)
    out["calibrate_table_I"], out["_calibrate_table_I"] = rowsI, sI
    return out
