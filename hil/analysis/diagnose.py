"""Residual diagnosis: what the disagreement looks like, and which effect it points to.

Two views of each channel's residual r = measured - model:

1. Named signatures, computed from the session itself (no model): sign of velocity,
   velocity, position (channels in m and their derivative), each pressure channel, the
   pressure differences between consecutive pressure channels, the rate of pressure change,
   time, each command. The Pearson correlation of r with each tells what the residual
   follows; they describe an unexplained residual and decide when to stop looking.
2. Candidate signatures, computed by the plant: for each candidate effect, the change of the
   model's outputs when the effect is switched on at a probe value, d_e = y(probe) - y(base).
   The share of the residual this direction explains (R^2 of the least-squares projection of
   r on d_e, all channels together in tolerance units) ranks the candidates, and the
   projection coefficient scales the probe into a starting value for the fit.

Plus the spectrum (Welch) of each residual: a peak that stands clear of its neighbourhood is
reported with its frequency and its share of the residual's variance.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import savgol_filter, welch

from hil.analysis.fit import SCAN_WINDOW_S, robust_cost

R_SIGNIFICANT = 0.3       # |correlation| at which a residual "follows" a signature
PEAK_PROMINENCE = 8.0     # peak PSD / median PSD of its neighbourhood (f/2 .. 2f)
PEAK_SHARE = 0.2          # share of the residual variance within +-2 bins of the peak


def _smooth_derivative(y: np.ndarray, dt: float, window_s: float = 0.05) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y)
    if ok.sum() < 7:
        return np.zeros_like(y)
    yf = np.interp(np.arange(y.size), np.flatnonzero(ok), y[ok])
    w = max(7, int(window_s / dt) | 1)
    w = min(w, (y.size // 2) * 2 - 1)
    if w < 5:
        return np.gradient(yf, dt)
    return savgol_filter(yf, w, 2, deriv=1, delta=dt)


def named_signatures(prob) -> dict[str, np.ndarray]:
    """Signature series over the problem's rows, from the session's own data."""
    sig: dict[str, np.ndarray] = {}
    units = prob.model.channel_units
    dt = prob.dt_s
    pressures = [c for c in prob.channels if units.get(c) == "Pa"]
    positions = [c for c in prob.channels if units.get(c) == "m"]
    for c in positions:
        y = prob.meas[:, prob.channels.index(c)]
        v = _smooth_derivative(y, dt)
        vs = max(0.05 * float(np.nanmax(np.abs(v))), 1e-9)
        sig[f"position {c}"] = y
        sig[f"velocity d{c}/dt"] = v
        sig[f"sign of velocity d{c}/dt"] = np.tanh(v / vs)
    for c in prob.channels:
        if units.get(c) == "rad/s":
            y = prob.meas[:, prob.channels.index(c)]
            sig[f"speed {c}"] = y
    for c in pressures:
        y = prob.meas[:, prob.channels.index(c)]
        sig[f"pressure {c}"] = y
        sig[f"rate of pressure change d{c}/dt"] = _smooth_derivative(y, dt, 0.02)
    for a, b in zip(pressures, pressures[1:]):
        ya = prob.meas[:, prob.channels.index(a)]
        yb = prob.meas[:, prob.channels.index(b)]
        sig[f"pressure difference {a}-{b}"] = ya - yb
    sig["time"] = prob.t - prob.t[0]
    for j, u in enumerate(prob.model.inputs):
        sig[f"command {u}"] = prob.U[:, j]
    return {k: v for k, v in sig.items() if np.nanstd(v) > 0}


def correlations(r: np.ndarray, sig: dict[str, np.ndarray], rows: np.ndarray) -> list[tuple[str, float]]:
    """Pearson correlation of residual r (full length) with each signature on ``rows``,
    sorted by |r|."""
    out = []
    rr = r[rows]
    for name, s in sig.items():
        ss = s[rows]
        ok = np.isfinite(rr) & np.isfinite(ss)
        if ok.sum() < 10:
            continue
        a, b = rr[ok] - rr[ok].mean(), ss[ok] - ss[ok].mean()
        den = math.sqrt(float(np.dot(a, a)) * float(np.dot(b, b)))
        if den > 0:
            out.append((name, float(np.dot(a, b) / den)))
    out.sort(key=lambda kv: -abs(kv[1]))
    return out


def spectral_peak(r: np.ndarray, dt: float) -> dict | None:
    """The clearest spectral peak of a residual, or None."""
    r = np.asarray(r, dtype=float)
    r = r[np.isfinite(r)]
    if r.size < 256:
        return None
    r = r - r.mean()
    nper = min(r.size // 4, max(256, int(8.0 / dt)))
    f, P = welch(r, fs=1.0 / dt, nperseg=nper)
    if P.sum() <= 0:
        return None
    best = None
    for i in range(3, len(f) - 2):
        if P[i] < P[i - 1] or P[i] < P[i + 1]:
            continue
        lo, hi = np.searchsorted(f, f[i] / 2), np.searchsorted(f, min(2 * f[i], f[-1]))
        neigh = np.median(P[lo:hi + 1]) if hi > lo else P[i]
        prom = P[i] / max(neigh, 1e-300)
        share = float(P[max(0, i - 2): i + 3].sum() / P.sum())
        if prom >= PEAK_PROMINENCE and share >= PEAK_SHARE:
            if best is None or share > best["share"]:
                best = {"f_hz": float(f[i]), "prominence": float(prom), "share": share}
    return best


def describe(prob, R: np.ndarray, rows: np.ndarray, sig=None) -> dict:
    """Per-channel description of a raw residual R (rows x channels)."""
    sig = sig if sig is not None else named_signatures(prob)
    out = {}
    for j, c in enumerate(prob.channels):
        r = R[:, j]
        corr = correlations(r, sig, rows)
        peak = spectral_peak(r[rows], prob.dt_s)
        out[c] = {"corr": corr[:6], "peak": peak}
    return out


def signature_text(channel: str, d: dict, unit: str, rms: float, tol: float) -> str:
    parts = [f"{channel}: systematic residual {rms:.3g} {unit} rms (tolerance {tol:.3g} {unit})"]
    strong = [(n, r) for n, r in d["corr"] if abs(r) >= R_SIGNIFICANT]
    if strong:
        parts.append("correlates with " + ", ".join(f"{n} (r={r:+.2f})" for n, r in strong[:3]))
    else:
        best = d["corr"][:2]
        parts.append("no significant correlation with the inputs or signatures"
                     + (" (strongest: " + ", ".join(f"{n} r={r:+.2f}" for n, r in best) + ")"
                        if best else ""))
    if d["peak"]:
        p = d["peak"]
        parts.append(f"spectral peak at {p['f_hz']:.3g} Hz ({p['share']:.0%} of the residual "
                     f"variance, {p['prominence']:.0f}x its neighbourhood)")
    return "; ".join(parts)


def is_structured(d: dict) -> bool:
    """A residual that follows a signature or has a clear spectral peak."""
    return (any(abs(r) >= R_SIGNIFICANT for _, r in d["corr"]) or d["peak"] is not None)


def sensitivity_rank(prob, cands, base: dict, Y_base_train: np.ndarray, progress=None,
                     pmap=None):
    """Rank candidates by what they can explain of the training residual.

    For each candidate: (a) its plant-computed signature at the probe value, d_e, and the
    share R^2 of the residual that direction explains (projection, tolerance units);
    (b) a scan of its first parameter (log grid, ``cand.grid_step`` decades, or 8 points of
    a linear range) scored by the robust training cost, because effects that shift a
    resonance (fluid_compliance, base_compliance) are far from linear and a gradient fit
    started on the wrong side of an oscillation's phase stalls. The scan runs on a window of
    the training part (its first 5 s, at least half the fit window).
    Returns [(cand, r2, x0, scan_gain)], best scan gain first; x0 = starting values.
    ``pmap(fn, args_list)``: a parallel map (default: serial)."""
    n_scan = min(prob.n_fit, max(prob.n_fit // 2, int(SCAN_WINDOW_S / prob.dt_s)))
    jobs = [(prob, cand, base, Y_base_train[:n_scan], n_scan) for cand in cands]
    res = (pmap or (lambda f, a: [f(*x) for x in a]))(_scan_one, jobs)
    out = []
    for cand, (r2, x0, scan_gain, best_v, nsim, tsim) in zip(cands, res):
        prob.n_sims += nsim
        prob.sim_time += tsim
        if progress:
            progress(f"  signature of {cand.effect}: explains {max(r2, 0):.0%} of the residual; "
                     f"scan of {cand.params[0].name.split('.')[-1]}: best {best_v:.3g}, "
                     f"training gain {scan_gain:+.0%}")
        out.append((cand, r2, x0, scan_gain))
    out.sort(key=lambda t: -t[3])
    return out


def _scan_one(prob, cand, base, Y_base_train, n_scan):
    n0, t0 = prob.n_sims, prob.sim_time
    rows = prob.fit_rows[prob.fit_rows < n_scan]
    z0 = prob.residual(Y_base_train, rows)
    base_cost = robust_cost(z0)
    z0 = np.where(np.isfinite(z0), z0, 0.0)
    zz = float(np.sum(z0 * z0))
    ov = dict(base)
    ov[f"effects.{cand.effect}.on"] = 1.0
    ov.update(cand.fixed)
    for fp in cand.params:
        ov[fp.name] = fp.probe
    Yp = prob.simulate(ov, rows=n_scan)
    d = (Yp[rows] - Y_base_train[rows]) / prob.tol
    d = np.where(np.isfinite(d), d, 0.0)
    d = d - d.mean(axis=0)
    zc = z0 - z0.mean(axis=0)
    dd = float(np.sum(d * d))
    r2, alpha = 0.0, 0.0
    if dd > 0 and zz > 0:
        alpha = float(np.sum(zc * d) / dd)
        r2 = float(np.sum(zc * d) ** 2 / (dd * max(float(np.sum(zc * zc)), 1e-300)))
        if alpha < 0:
            r2 = -r2
    fp = cand.params[0]
    trial = [fp.probe]
    if alpha > 0 and cand.strength_exp is not None:
        scale = min(max(alpha, 1e-3), 1e3) ** (1.0 / cand.strength_exp)
        trial.append(min(max(fp.probe * scale, fp.lo), fp.hi))
    if fp.log:
        a, b = math.log10(fp.lo), math.log10(fp.hi)
        coarse = 3.0 * cand.grid_step if cand.grid_step < 0.2 else cand.grid_step
        npts = min(60, int((b - a) / coarse) + 1)
        trial += list(10.0 ** np.linspace(a, b, npts))
    else:
        trial += list(np.linspace(fp.lo, fp.hi, 10)[1:-1])
    scored = []

    def score(v):
        ov[fp.name] = v
        Yt = Yp if v == fp.probe else prob.simulate(ov, rows=n_scan)
        c = robust_cost(prob.residual(Yt, rows))
        scored.append((c, v))
        return c
    for v in trial:
        score(v)
    if fp.log and cand.grid_step < 0.2:
        # fine pass around the two best coarse points (resonance: narrow basins)
        for c0, v0 in sorted(scored)[:2]:
            l0 = math.log10(v0)
            for l in np.arange(l0 - coarse, l0 + coarse + 1e-9, cand.grid_step):
                if abs(l - l0) > 1e-9 and math.log10(fp.lo) <= l <= math.log10(fp.hi):
                    score(10.0 ** l)
    best_c, best_v = min(scored)
    scan_gain = 1.0 - best_c / base_cost if base_cost > 0 else 0.0
    n, t = prob.n_sims - n0, prob.sim_time - t0
    prob.n_sims, prob.sim_time = n0, t0      # the caller adds them, here or from a child
    return r2, {fp.name: best_v}, scan_gain, best_v, n, t
