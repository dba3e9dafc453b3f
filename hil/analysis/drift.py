"""Time-varying effects in calibration: fit in windows across the session, test for a trend,
and name a drifting effect with its rate instead of a static one.

A drifting effect has a *static form*, the same effect with its drifting quantity held
constant: ``viscosity_drift`` (the oil warming) at a constant ratio r to nu0;
``accumulator_heat``'s warming wall at a constant dT above T0, the gas following it with the
plain fit's tau. :func:`window_trend` fits that constant in ``N_WINDOWS`` equal windows from
the end of the warm-up to the session's end (the held-out part included: the test is a
diagnosis of the whole record; the selection still scores on the held-out part alone),
window after window: each window is run from the state the earlier windows' fitted values
left (a piecewise-constant quantity), so that its value is its own and not a compromise with
the history a constant from the start would carry (a position integrates a leakage since
the last stop). Within a window the channels are compared with their means removed
(``DriftSpec.demean``: a level the sensors or the earlier windows left is not the window's)
or, for the accumulator, as they are on p_acc alone. A window's value comes from a grid of
the static form's parameter (one run per value over the window), refined by a parabola and a
bounded scalar search between the best point's neighbours; a window whose cost is flat over
the grid (a standstill) or best at its edge is left out. The values (their log for a ratio)
are regressed on time, each window weighted by its cost's curvature; the trend is
significant when the slope's t statistic exceeds the two-sided 99 % quantile of Student's t
with (informative windows - 2) degrees of freedom.

:func:`review` applies the rule to a round's fitted candidates (hil.analysis.calibrate):

- ``viscosity_drift`` is itself the drift: it is selectable only with a trend and a fitted
  change of at least ``MIN_CHANGE`` over the session (else a static session could get a
  drift verdict: a drift with a short time constant is a static effect in disguise);
- ``accumulator_heat``'s plain candidate (tau, the wall at T0) is static and stays one; its
  drift (kind ``drift``: tau and the wall's warming rate together) is fitted only with a
  trend, and named from ``DriftSpec.min_change`` over the session;
- a drift fitted here competes with the static candidates on the held-out part, which is a
  forecast: a static effect fitted to a growing one is its average over the training part
  and falls behind it later, so the drift wins where it is one.

The windows' values are a diagnosis; the size and the rate of a drift are its own fit's
(``RATES``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from hil.analysis import fit as ft
from plant import sensor_effects as se
from plant import sensor_kernels as sk

N_WINDOWS = 6
MIN_INFORMATIVE = 4         # windows with information needed for a trend test
T_QUANTILE = 0.995          # two-sided 99 %
MIN_CHANGE = 0.2            # relative change over the session for a drift to be named
FLAT = 0.05                 # a window whose cost varies less than this over the grid is uninformative


@dataclass(frozen=True)
class DriftSpec:
    """How a drifting effect is tested, fitted and reported.

    ``plain_is_drift``: the catalogue candidate itself is the drift (viscosity_drift); else
    the plain candidate is static (accumulator_heat's tau) and the drift is that candidate
    with ``drift_params`` freed beside its own."""
    effect: str
    param: str                  # the drifting quantity's parameter of the static form
    fixed: dict                 # the static form's other parameters (SI)
    grid: tuple                 # (lo, hi, n) of ``param``: log-spaced if ``log``, else linear
    log: bool                   # regress log(value) (a ratio) or the value (a difference)
    quantity: str               # what the windows estimate
    rate_unit: str
    plain_is_drift: bool = True
    inherit: tuple = ()         # static-form parameters taken from the round's plain fit
    drift_params: tuple = ()    # (name, lo, hi, log) freed for the drift fit
    min_change: float | None = MIN_CHANGE     # on the fitted change over the session
    demean: bool = True         # compare each window with each channel's mean removed
    channels: tuple = ()        # the channels the windows compare (all when empty)

    def static_overrides(self, value: float, inherited: dict | None = None) -> dict:
        d = {f"effects.{self.effect}.on": 1.0, f"effects.{self.effect}.{self.param}": value}
        d.update({f"effects.{self.effect}.{k}": v for k, v in self.fixed.items()})
        d.update(inherited or {})
        return d

    def grid_values(self) -> np.ndarray:
        lo, hi, n = self.grid
        return np.geomspace(lo, hi, n) if self.log else np.linspace(lo, hi, n)


def _viscosity_rate(values: dict, t_end: float) -> dict:
    """nu(t)/nu0 = 1 + (r - 1)*(1 - exp(-t/tau)): its change over the session, the mean
    rate (well determined where r and tau trade off) and the initial rate (r - 1)/tau."""
    r = values["effects.viscosity_drift.r"]
    tau = values["effects.viscosity_drift.tau"]
    ratio_end = 1.0 + (r - 1.0) * (1.0 - math.exp(-t_end / tau))
    return {"rate": float((ratio_end - 1.0) / t_end), "initial_rate": float((r - 1.0) / tau),
            "ratio_end": float(ratio_end), "change": float(ratio_end - 1.0)}


def _wall_rate(values: dict, t_end: float) -> dict:
    """The accumulator's wall at T0 + dT + warm*t: the rate is ``warm``, the change over
    the session warm*t_end (K)."""
    w = values["effects.accumulator_heat.warm"]
    return {"rate": float(w), "change": float(w * t_end)}


DRIFTS = {
    # static form: tau 1 ms, so the viscosity sits at r*nu0 from the start
    "viscosity_drift": DriftSpec("viscosity_drift", "r", {"tau": 1e-3}, (0.05, 2.0, 19), True,
                                 "viscosity ratio nu/nu0", "1/s"),
    # static form: the wall warmer by a constant dT, the gas following it with the plain
    # fit's time constant; the drift frees the warming rate beside tau. Named from 5 K over
    # the session: a held charge's pressure then changes by 1.6 % (1.6 bar at 100 bar, half
    # the Kobold SEN-8600's stated 3 bar); the level is compared as it is (no mean removed:
    # a warmer gas is a higher pressure at rest)
    "accumulator_heat": DriftSpec("accumulator_heat", "dT", {"warm": 0.0}, (-30.0, 60.0, 19),
                                  False, "wall temperature above acc.T0 [K]", "K/s",
                                  plain_is_drift=False, inherit=("tau",),
                                  drift_params=(("warm", -10.0, 10.0, False),),
                                  min_change=5.0, demean=False, channels=("p_acc",)),
}
RATES = {"viscosity_drift": _viscosity_rate, "accumulator_heat": _wall_rate}
RATE_TEXT = {"viscosity_drift": "mean change of nu/nu0 per second over the session, "
                                "(nu(t_end)/nu0 - 1)/t_end",
             "accumulator_heat": "warming rate of the accumulator's wall (K/s)"}


def windows(prob) -> list[np.ndarray]:
    """The rows of ``N_WINDOWS`` equal windows from the warm-up's end to the session's end."""
    edges = np.linspace(prob.i0, prob.n, N_WINDOWS + 1).astype(int)
    return [np.arange(a, b) for a, b in zip(edges[:-1], edges[1:])]


def _vector(prob, overrides):
    vals = prob.values(overrides)
    return vals, prob.model.params.vector({k: v for k, v in vals.items() if k in prob.model.params})


def _channels(prob, Yraw, vals):
    """The measured channels of a raw output run, as Problem.simulate makes them: the
    transducers' declared lag, then the profile's sensor effects."""
    Yc = np.ascontiguousarray(Yraw[:, prob.out_idx])
    for j, sp in enumerate(prob.specs):
        if sp.tau > 0.0:
            col = np.empty(Yc.shape[0])
            sk.first_order_lag(Yc[:, j].copy(), prob.dt_s, sp.tau, col)
            Yc[:, j] = col
    if not prob.rig_sensor:
        sv = se.sensor_vector(vals, tuple(prob.channels))
        if sv[0] > 0.5 or sv[1] > 0.5:
            Yc = sk.apply_sensor_effects(Yc, prob.dt_s, sv)
    return Yc


def _grid_job(prob, spec, base, v, Y, x0, rows, inherited):
    """The window's cost with the static form at ``v``: the window run from state ``x0``
    (the end of the previous window's fitted run), the rows before it as fitted, after it
    as the current model."""
    ov = dict(base)
    ov.update(spec.static_overrides(v, inherited))
    vals, p = _vector(prob, ov)
    a, b = int(rows[0]), int(rows[-1]) + 1
    Y = Y.copy()
    prob.model.simulate(x0.copy(), prob.U[a:b], p, prob.dt_step, prob.n_sub, Y[a:b])
    z = prob.residual(_channels(prob, Y, vals), rows, nuisance=not spec.demean)
    if spec.channels:
        z = z[:, [j for j, c in enumerate(prob.channels) if c in spec.channels]]
    if spec.demean:
        with np.errstate(invalid="ignore"):
            z = z - np.nanmean(z, axis=0)
    return ft.robust_cost(z)


def _refine(xs, costs):
    """The grid's best point refined by a parabola through it and its neighbours (in the
    grid's coordinate: log value or value), the parabola's curvature (the window's weight),
    and whether it is informative (inside the grid, the cost not flat over it)."""
    n = xs.size
    k = int(np.argmin(costs))
    cmin, cmax = float(costs[k]), float(np.max(costs))
    informative = (cmax - cmin) > FLAT * max(cmin, 1e-12) and 0 < k < n - 1
    x, curv = xs[k], 0.0
    if 0 < k < n - 1:
        c0, c1, c2 = costs[k - 1], costs[k], costs[k + 1]
        den = c0 - 2.0 * c1 + c2
        h = xs[k + 1] - xs[k]
        if den > 0:
            x = xs[k] + 0.5 * h * (c0 - c2) / den
            curv = den / (h * h)
    informative = informative and curv > 0.0
    return float(x), float(curv), bool(informative)


def _polish(prob, spec, base, Y, x, rows, xs, costs, x1, inherited):
    """The window's value by a bounded scalar search between the grid neighbours of the
    best grid point (a 200th of the grid's step), from the parabola's estimate."""
    k = int(np.argmin(costs))
    to_v = math.exp if spec.log else float
    f = lambda u: _grid_job(prob, spec, base, to_v(u), Y, x, rows, inherited)  # noqa: E731
    r = optimize.minimize_scalar(f, bounds=(xs[k - 1], xs[k + 1]), method="bounded",
                                 options={"xatol": 0.005 * (xs[1] - xs[0]), "maxiter": 12})
    return float(r.x) if r.fun <= f(x1) else x1


def window_trend(prob, spec: DriftSpec, base: dict, pmap=None, inherited=None) -> dict:
    """Fit the static form's parameter window after window; regress it (its log for a
    ratio) on time.

    The windows are fitted in order, each run from the state the previous windows' fitted
    values left (a piecewise-constant drifting quantity), so that a window's value is its
    own and not a compromise with the history a constant from the start would carry.
    ``inherited``: static-form parameters from the round's plain fit (accumulator_heat's
    tau). Returns ``windows`` [{t_s, value, curvature, informative}], ``slope_per_s`` (of
    the log of the value for a ratio), its ``t_stat`` and ``t_crit``, the windows'
    ``windows_change`` over the session, and ``trend`` (the t test passed)."""
    grid = spec.grid_values()
    xs = np.log(grid) if spec.log else grid
    wins = windows(prob)
    model = prob.model
    t0 = time.perf_counter()
    _, pb = _vector(prob, base)
    x = model.init(pb)
    Y = np.zeros((prob.n, len(model.outputs)))
    model.simulate(x.copy(), prob.U, pb, prob.dt_step, prob.n_sub, Y)     # the current model
    a0 = int(wins[0][0])
    if a0 > 0:
        model.simulate(x, prob.U[:a0], pb, prob.dt_step, prob.n_sub, Y[:a0])
    out = []
    for rows in wins:
        jobs = [(prob, spec, base, float(v), Y, x, rows, inherited) for v in grid]
        costs = np.array((pmap or (lambda f, a: [f(*j) for j in a]))(_grid_job, jobs))
        t_mid = float(np.mean(prob.t[rows]))
        if not np.all(np.isfinite(costs)):
            x1, curv, informative = (0.0 if spec.log else float(np.median(grid))), 0.0, False
        else:
            x1, curv, informative = _refine(xs, costs)
            if informative:
                x1 = _polish(prob, spec, base, Y, x, rows, xs, costs, x1, inherited)
        value = math.exp(x1) if spec.log else x1
        out.append({"t_s": t_mid, "value": value, "curvature": curv, "informative": informative})
        # continue from this window's fitted run (the current model where it told nothing)
        ov = {**base, **spec.static_overrides(value, inherited)} if informative else base
        _, pw = _vector(prob, ov)
        a, b = int(rows[0]), int(rows[-1]) + 1
        model.simulate(x, prob.U[a:b], pw, prob.dt_step, prob.n_sub, Y[a:b])
    prob.n_sims += grid.size + 2        # the grid's window runs add up to a session each
    prob.sim_time += time.perf_counter() - t0
    info = [w for w in out if w["informative"]]
    T = float(prob.t[-1] - prob.t[0])
    d = {"quantity": spec.quantity, "windows": out, "slope_per_s": None, "t_stat": None,
         "windows_change": None, "trend": False, "significant": False}
    if len(info) < MIN_INFORMATIVE:
        d["why"] = f"{len(info)} of {N_WINDOWS} windows carry information on {spec.effect}"
        return d
    # weighted least squares, each window weighted by its cost's curvature (a window whose
    # cost hardly changes over the grid says little), weights normalised to a mean of 1;
    # the scale from the weighted scatter about the line (n - 2 degrees of freedom), at
    # least a tenth of the grid's step (the refinement's resolution)
    tt = np.array([w["t_s"] for w in info])
    yy = np.array([w["value"] for w in info])
    if spec.log:
        yy = np.log(yy)
    ww = np.array([w["curvature"] for w in info])
    ww = ww / ww.mean()
    tm = float(np.sum(ww * tt) / np.sum(ww))
    sxx = float(np.sum(ww * (tt - tm) ** 2))
    slope = float(np.sum(ww * (tt - tm) * yy) / sxx)
    icpt = float(np.sum(ww * yy) / np.sum(ww))
    dof = len(info) - 2
    ssr = float(np.sum(ww * (yy - icpt - slope * (tt - tm)) ** 2))
    s_ = max(math.sqrt(ssr / dof), 0.1 * (xs[1] - xs[0]))
    se_ = s_ / math.sqrt(sxx)
    tstat = slope / se_
    tcrit = float(stats.t.ppf(T_QUANTILE, dof))
    change = math.exp(slope * T) - 1.0 if spec.log else slope * T
    d.update(slope_per_s=slope, t_stat=float(tstat), t_crit=tcrit,
             windows_change=float(change), trend=bool(abs(tstat) >= tcrit))
    if not d["trend"]:
        d["why"] = f"no trend in the windows: |t| = {abs(tstat):.2f} against {tcrit:.2f}"
    return d


def _drift_candidate(c, spec, x0):
    """The drift of an effect whose plain candidate is static: its parameters and the
    drifting ones (``spec.drift_params``), kind ``drift``."""
    params = list(c.params)
    for name, lo, hi, log in spec.drift_params:
        full = f"effects.{c.effect}.{name}"
        params.append(ft.FitParam(full, lo, hi, log, x0.get(full, 0.0), ""))
    return ft.Candidate(c.effect, params, fixed=dict(c.fixed), strength_exp=None,
                        kind="drift")


LEAKAGES = ("pump_leakage", "cylinder_leakage")   # the rigs' laminar gap flows, Q = K*dp
TAU_STARTS = (1 / 6, 1 / 3, 2 / 3)   # a carried drift's tau held first (of the session)
CARRIED_CONTINUE = 2        # continuations of the full fit while its training cost falls
CARRIED_GAIN = 0.2          # held-out gain a carried drift needs over the plain one


def leakage_carriers(prob, results: list, base: dict) -> list[tuple[str, dict]]:
    """The laminar leakage a viscosity drift is to scale when the current model has none.

    viscosity_drift scales the leakages the model has by nu0/nu(t) (gap flow, Hagen-
    Poiseuille: Q = K*dp with K proportional to 1/mu). A model without a laminar leakage
    switched on has only the forklift pump's volumetric loss, given as an efficiency on the
    flow, (1 - eta_vol)*|Q_th|: it follows the speed, not the pressure, so it cannot set the
    pump's pressure while the valve is closed, and a drift of it explains a position lost to
    a growing leak but none of the pressure that leak sets (nor the torque, power and speed
    that follow the pressure). So the drift carries a plain leakage fit of the round
    (``pump_leakage`` and ``cylinder_leakage``: with the valve closed only the pump's sets
    the pump's pressure, so the two are each tried), its K freed beside r and tau. Returns
    [(leakage effect, its overrides at the plain fit)], best plain fit first; none when the
    model has a leakage on, the rig has none, or the round fitted none."""
    vals = prob.values(base)
    if any(vals.get(f"effects.{e}.on", 0.0) > 0.5 for e in LEAKAGES):
        return []
    out = []
    for r in sorted(results, key=lambda r: -r.validation_gain):
        e = r.candidate.effect
        if (e in LEAKAGES and r.candidate.kind == "plant" and f"effects.{e}.K" in r.values
                and e not in [o[0] for o in out]):
            out.append((e, {f"effects.{e}.on": 1.0, f"effects.{e}.K": float(r.values[f"effects.{e}.K"])}))
    return out


def _carried_candidate(c, leak: str, x0: dict, lo_hi: tuple) -> ft.Candidate:
    """viscosity_drift with a laminar leakage it scales: r and tau as the catalogue
    candidate's, the leakage's K (log10, the fit table's range) beside them; kind ``drift``."""
    full = f"effects.{leak}.K"
    params = list(c.params) + [ft.FitParam(full, lo_hi[0], lo_hi[1], True,
                                           min(max(x0[full], lo_hi[0]), lo_hi[1]), "m^3/(s*Pa)")]
    return ft.Candidate(c.effect, params, fixed={**c.fixed, f"effects.{leak}.on": 1.0},
                        strength_exp=None, kind="drift")


def _leak_growth(values: dict, t_end: float) -> float:
    """How much a laminar leakage the drift scales has grown over the session: K(t_end)/K(0)
    = nu0/nu(t_end)."""
    return 1.0 / _viscosity_rate(values, t_end)["ratio_end"]


def review(prob, results: list, cands: list, base: dict, base_val: float, fit_fn,
           progress, pmap=None) -> dict:
    """The drift rule on one round's fitted candidates (see the module docstring).

    ``results``: the round's FitResults (appended to when a drift is fitted here);
    ``cands``: the round's plant candidates; ``fit_fn(cand, x0) -> FitResult``. Sets
    ``blocked`` (a reason) on drift results that may not be selected. Returns
    {effect: trend}."""
    report = {}
    T = prob.n * prob.dt_s          # the plant's time at the last row (it starts at 0)
    for c in cands:
        spec = DRIFTS.get(c.effect)
        if spec is None or c.kind != "plant":
            continue
        plain = [r for r in results if r.candidate.effect == c.effect and r.candidate.kind == "plant"]
        inherited = {}
        for name in spec.inherit:
            full = f"effects.{c.effect}.{name}"
            src = max(plain, key=lambda r: r.validation_gain).values if plain else prob.values(base)
            inherited[full] = float(src.get(full, next(fp.probe for fp in c.params if fp.name == full)))
        tr = window_trend(prob, spec, base, pmap, inherited)
        report[c.effect] = tr
        progress(f"  drift test of {c.effect}: {spec.quantity} in {N_WINDOWS} windows, "
                 + (f"slope {tr['slope_per_s']:+.3g}/s, t = {tr['t_stat']:+.2f} "
                    f"(critical {tr['t_crit']:.2f})" if tr["t_stat"] is not None
                    else tr.get("why", "")))
        mine = plain if spec.plain_is_drift else []
        if not tr["trend"]:
            for r in mine:
                r.blocked = f"not a drift: {tr.get('why', '')}"
            if c.effect == "viscosity_drift":
                _review_carried(prob, results, c, spec, base, fit_fn, progress, pmap, report, T)
            continue
        if not mine:
            info = [w for w in tr["windows"] if w["informative"]]
            if spec.plain_is_drift:
                # started at the windows' end value and a third of the session
                x0 = {f"effects.{c.effect}.{spec.param}": info[-1]["value"]}
                x0.update({fp.name: T / 3.0 for fp in c.params if fp.name.endswith(".tau")})
                cand = c
            else:
                # started at the plain fit's parameters and the windows' slope
                x0 = dict(inherited)
                x0.update({f"effects.{c.effect}.{n}": tr["slope_per_s"]
                           for n, *_ in spec.drift_params})
                cand = _drift_candidate(c, spec, x0)
            r = fit_fn(cand, x0)
            r.signature_r2 = None
            progress(f"    {c.effect} (drift): held-out gain {r.validation_gain:+.1%}")
            results.append(r)
            mine = [r]
        best = max(mine, key=lambda r: r.validation_gain)
        tr["fitted"] = {k.removeprefix("effects."): float(v) for k, v in best.values.items()
                        if not k.endswith(".on")}
        tr.update(RATES[c.effect](best.values, T))
        tr["rate_unit"] = spec.rate_unit
        tr["rate_definition"] = RATE_TEXT[c.effect]
        tr["significant"] = bool(spec.min_change is None or abs(tr["change"]) >= spec.min_change)
        if not tr["significant"]:
            fmt = (lambda v: f"{v:+.0%}") if spec.log else (lambda v: f"{v:+.3g}")  # noqa: E731
            tr["why"] = (f"the fitted drift changes the {spec.quantity} by {fmt(tr['change'])} "
                         f"over the session (at least {fmt(spec.min_change)} needed)")
            for r in mine:
                r.blocked = f"not a drift: {tr['why']}"
        if c.effect == "viscosity_drift":
            _review_carried(prob, results, c, spec, base, fit_fn, progress, pmap, report, T)
    return report


def _review_carried(prob, results, c, spec, base, fit_fn, progress, pmap, report, T):
    """viscosity_drift carrying a laminar leakage (:func:`leakage_carriers`): its own window
    test (the leakage at its plain fit in every window), and with a trend its fit (r, tau and
    the leakage's K), which then competes with the plain drift and the static effects on the
    held-out part. The report's entry is the carried drift's when it predicts the held-out
    part better than the plain one, with ``carrier`` (the leakage) and ``leakage_growth``
    (K(t_end)/K(0))."""
    for leak, inherited in leakage_carriers(prob, results, base):
        _carried_one(prob, results, c, spec, base, fit_fn, progress, pmap, report, T, leak,
                     inherited)


def _carried_one(prob, results, c, spec, base, fit_fn, progress, pmap, report, T, leak, inherited):
    tr = window_trend(prob, spec, base, pmap, inherited)
    progress(f"  drift test of {c.effect} carrying {leak}: {spec.quantity} in {N_WINDOWS} "
             "windows, " + (f"slope {tr['slope_per_s']:+.3g}/s, t = {tr['t_stat']:+.2f} "
                            f"(critical {tr['t_crit']:.2f})" if tr["t_stat"] is not None
                            else tr.get("why", "")))
    if not tr["trend"]:
        return
    # started from the windows (the leak at the first window's level: the plain fit's K over
    # its viscosity ratio there; r the last window's ratio to the first's). r, tau and K
    # trade off and the cost has local minima in tau (a leak integrates into the position
    # since the last stop), so tau is first held at a third of the session and at half and
    # twice that, r and K fitted, then all three from the best (on the training cost: the
    # held-out part stays unseen)
    info = [w for w in tr["windows"] if w["informative"]]
    full = f"effects.{leak}.K"
    x0 = {f"effects.{c.effect}.{spec.param}": info[-1]["value"] / info[0]["value"],
          f"effects.{leak}.on": 1.0, full: inherited[full] / info[0]["value"]}
    lo, hi = ft.PLANT_SPECS[leak]["params"][0][1:3]
    cand = _carried_candidate(c, leak, x0, (lo, hi))
    tau = next(fp for fp in cand.params if fp.name.endswith(".tau"))
    stage = []
    for k in TAU_STARTS:
        t0 = min(max(k * T, tau.lo), tau.hi)
        held = ft.Candidate(c.effect, [fp for fp in cand.params if fp is not tau],
                            fixed={**cand.fixed, tau.name: t0}, strength_exp=None, kind="drift")
        stage.append(fit_fn(held, x0))
    start = min(stage, key=lambda q: q.train_cost)
    r = fit_fn(cand, start.values)
    for _ in range(CARRIED_CONTINUE):         # a fit that still gains goes on from its end
        r2 = fit_fn(cand, r.values)
        if not r2.train_cost < (1.0 - 1e-3) * r.train_cost:
            break
        r = r2
    if start.train_cost < r.train_cost:       # the full fit wandered off: tau as held
        r = ft.FitResult(cand, start.values, start.ci95, start.train_cost, start.val_cost,
                             start.base_val_cost, start.validation_gain, start.nfev,
                         start.wall_s, start.warnings, start.corr, start.Y)
    plain = [q for q in results if q.candidate.effect == c.effect and q.candidate.kind == "plant"]
    if plain and 1.0 - r.val_cost / min(q.val_cost for q in plain) < CARRIED_GAIN:
        r.blocked = (f"not more than the plain drift: carrying {leak} lowers its held-out cost "
                     f"by {1.0 - r.val_cost / min(q.val_cost for q in plain):+.0%} (at least "
                     f"{CARRIED_GAIN:.0%} needed)")
    r.signature_r2 = None
    progress(f"    {c.effect} carrying {leak} (drift): held-out gain {r.validation_gain:+.1%}")
    results.append(r)
    tr["carrier"] = leak
    tr["fitted"] = {k.removeprefix("effects."): float(v) for k, v in r.values.items()
                    if not k.endswith(".on")}
    tr.update(RATES[c.effect](r.values, T))
    tr["leakage_growth"] = _leak_growth(r.values, T)
    tr["rate_unit"] = spec.rate_unit
    tr["rate_definition"] = RATE_TEXT[c.effect]
    tr["significant"] = bool(abs(tr["change"]) >= spec.min_change)
    if not tr["significant"]:
        tr["why"] = (f"the fitted drift changes the {spec.quantity} by {tr['change']:+.0%} "
                     f"over the session (at least {spec.min_change:+.0%} needed)")
        r.blocked = f"not a drift: {tr['why']}"
    others = [q for q in results if q is not r and q.candidate.effect == c.effect
              and not getattr(q, "blocked", None)]
    prev = report.get(c.effect)
    if (not prev or not prev.get("significant") or not others
            or r.validation_gain > max(q.validation_gain for q in others)):
        report[c.effect] = tr
