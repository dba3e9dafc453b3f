"""Beyond the catalogue: the law a residual follows, proposed, fitted and tested on data it
was not found on (sparse identification, Brunton, Proctor and Kutz 2016, PNAS 113(15)).

For each channel the catalogue leaves unexplained, the candidate terms of the channel's
kinds (``candidates.yaml``: an electric power's currents squared and speed powers, a
torque's speed and pressure terms, a volume's missing flow, the piston's missing force, a
transducer's nonlinearity) are each put where such a law acts, in a learned-term slot of the
compiled plant (plant.learned_spec), and the replay's response to each is one column of the
library: the model's own states give the term, the plant integrates it through the balance
it enters (a flow into a chamber moves the piston and the pressures, a force the pressure).
The residual on the training part (the calibration's first 60 %), in tolerance units over all
channels, is regressed on those columns by sequentially thresholded least squares (STLSQ,
:func:`stlsq`), the threshold chosen by cross-validation over contiguous time blocks of the
training part; each channel's gain and offset within the regression are free columns (the
sensors' own error, which the calibration's nuisance holds within accuracy). The drifts (each
kept term times t and times 1 - exp(-t/tau)) are tried on the terms the static regression
keeps. The site whose law cross-validates best is fitted once more through the plant (its
coefficients, bounded soft-L1 least squares with the calibration's nuisance and its 95 %
intervals, :func:`fit_law`), and the whole session is replayed with it: before and after on the last third,
which neither the regression nor the fit saw. A law that leaves a channel beyond its
tolerance there is the best candidate, marked as not generalising.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import least_squares

from hil.analysis import fit as ft
from plant.learned_spec import DRIFTS, FIELDS, FORMS, N_SLOTS

LIBRARY_FILE = Path(__file__).with_name("candidates.yaml")
N_BLOCKS = 5                 # contiguous cross-validation blocks of the training part
LAMBDAS = np.logspace(-2.0, 3.0, 26)   # thresholds, tolerance units per unit-rms column
MIN_GAIN = 0.2               # a law must cut the cross-validated error by 20 % to be proposed
DRIFT_GAIN = 0.1             # a drift variant must cut it by a further 10 % to be kept
HELD_OUT_FRAC = 1.0 / 3.0    # before / after on the last third
MAX_ROWS = 3000              # regression rows per channel (decimated evenly)
SITE_UNITS = {"electric_power": "W", "torque": "N*m", "flow": "m^3/s", "force": "N"}
SIGNAL_UNITS = {"speed": "rad/s", "torque": "N*m", "p_pump": "Pa", "p_cyl": "Pa", "x": "m",
                "v": "m/s", "i2": "A^2", "one": "-", "p1": "Pa", "p2": "Pa", "p3": "Pa",
                "p4": "Pa", "dl": "m", "p_acc": "Pa"}
# a typical size of each site's quantity: the probe's scale (the column is linear in it)
SITE_SCALE = {"electric_power": 100.0, "torque": 1.0, "flow": 2e-6, "force": 500.0}


def library() -> dict:
    return yaml.safe_load(LIBRARY_FILE.read_text())


@dataclass(frozen=True)
class Term:
    kind: str            # electric_power, torque, flow, force, sensor
    site: str            # the rig's site name
    s: str               # signal
    form: str = "s"
    n: float = 1.0
    eps: float = 1e-3
    b: str | None = None
    drift: str = "none"
    tau: float = 1.0
    reading: str = ""

    def name(self) -> str:
        f = {"s": self.s, "s^2": f"{self.s}^2", "|s|^n": f"|{self.s}|^{self.n:g}",
             "sign(s)": f"sign({self.s})", "s|s|": f"{self.s}*|{self.s}|",
             "sqrt(|s|)sign(s)": f"sqrt(|{self.s}|)*sign({self.s})"}[self.form]
        if self.s == "one":
            f = "1"
        if self.b:
            f = f"{f}*{self.b}"
        if self.drift == "t":
            f = f"{f}*t"
        elif self.drift == "1-exp(-t/tau)":
            f = f"{f}*(1-exp(-t/{self.tau:.3g} s))"
        return f

    def unit(self) -> str:
        u = SIGNAL_UNITS.get(self.s, "SI")
        parts = []
        if self.s != "one" and self.form != "sign(s)":
            e = {"s": 1.0, "s^2": 2.0, "|s|^n": self.n, "s|s|": 2.0, "sqrt(|s|)sign(s)": 0.5}[self.form]
            if e != 0:
                parts.append(u if e == 1 else f"{u}^{e:g}")
        if self.b:
            parts.append(SIGNAL_UNITS.get(self.b, "SI"))
        if self.drift == "t":
            parts.append("s")
        return "*".join(parts) or "-"

    def slot(self, model, j: int, c: float) -> dict:
        """The slot ``learned.j`` fields (SI) of this term with coefficient c."""
        sig = model.learned_signals
        return {f"learned.{j}.on": 1.0, f"learned.{j}.site": float(model.learned_sites.index(self.site)),
                f"learned.{j}.a": float(sig.index(self.s)), f"learned.{j}.form": float(FORMS.index(self.form)),
                f"learned.{j}.n": float(self.n), f"learned.{j}.eps": float(self.eps),
                f"learned.{j}.b": float(sig.index(self.b)) if self.b else -1.0,
                f"learned.{j}.drift": float(DRIFTS.index(self.drift)), f"learned.{j}.tau": float(self.tau),
                f"learned.{j}.c": float(c)}


def site_unit(term: Term, channel_units: dict) -> str:
    if term.kind == "sensor":
        return channel_units.get(term.site.removeprefix("sensor."), "SI")
    return SITE_UNITS[term.kind]


def coef_unit(term: Term, channel_units: dict) -> str:
    su, tu = site_unit(term, channel_units), term.unit()
    if tu == "-":
        return su
    return f"{su}/({tu})" if "*" in tu else f"{su}/{tu}"


def site_terms(model, channels: list[str], lib: dict | None = None) -> dict[str, list[Term]]:
    """{site: [Term]} for the unexplained ``channels``: each channel's kinds (by its unit),
    each kind's sites on this rig, each site's terms from the library."""
    lib = lib or library()
    rig = lib["rigs"].get(model.name)
    if rig is None or not model.learned_sites:
        return {}
    out: dict[str, list[Term]] = {}
    units = model.channel_units
    for c in channels:
        for kind in rig["by_unit"].get(units.get(c, ""), []):
            if kind == "sensor":
                if c not in rig["sensor"] or f"sensor.{c}" not in model.learned_sites:
                    continue
                sites = [(f"sensor.{c}", rig["sensor"][c])]
            else:
                sites = [(s, rig["pressure"].get(s)) for s in rig["sites"].get(kind, [])]
            for site, var in sites:
                if site in out or site not in model.learned_sites:
                    continue
                terms = []
                for t in lib["kinds"][kind]["terms"]:
                    s = t["s"]
                    if s in ("PRESSURE", "SELF"):
                        if var is None:
                            continue
                        s = var
                    b = t.get("b")
                    if s not in model.learned_signals or (b and b not in model.learned_signals):
                        continue
                    terms.append(Term(kind, site, s, t.get("form", "s"), float(t.get("n", 1.0)),
                                      float(t.get("eps", 1e-3)), b, reading=t.get("reading", "")))
                out[site] = terms
    return out


# --------------------------------------------------------------------------------------------
# sparse regression

def stlsq(G: np.ndarray, g: np.ndarray, lam: float, n_law: int, iters: int = 10) -> np.ndarray:
    """Sequentially thresholded least squares (Brunton et al. 2016) on the normal equations
    (G = Theta^T Theta, g = Theta^T y): least squares, then repeatedly zero the law
    coefficients below ``lam`` and re-fit on the others. Columns 0..n_law-1 are the law's
    (unit rms, so ``lam`` is a size in the target's unit); the rest are free (never
    thresholded)."""
    big = np.ones(g.size, bool)
    xi = np.zeros(g.size)
    for _ in range(iters + 1):
        xi = np.zeros(g.size)
        if big.any():
            xi[big] = np.linalg.lstsq(G[np.ix_(big, big)], g[big], rcond=None)[0]
        small = np.abs(xi) < lam
        small[n_law:] = False
        new = big & ~small
        if np.array_equal(new, big):
            break
        big = new
    return xi


def cv_stlsq(Theta, y, n_law, blocks, floor: float = 0.0):
    """Threshold by cross-validation over contiguous time blocks: for each lambda, fit on
    all blocks but one, score the squared error on the one left out; the largest lambda
    whose mean error is within one standard error, or 10 % of the systematic part (above
    the noise ``floor``), of the best: the sparsest law the data do not tell from the
    best. Returns (xi fitted on all rows, lambda, cv error, cv error
    without a law)."""
    Gb = [Theta[r].T @ Theta[r] for r in blocks]
    gb = [Theta[r].T @ y[r] for r in blocks]
    G, g = sum(Gb), sum(gb)
    errs = np.zeros((len(LAMBDAS), len(blocks)))
    e0 = []
    free = np.arange(n_law, Theta.shape[1])
    for bi, rows in enumerate(blocks):
        Gt, gt = G - Gb[bi], g - gb[bi]
        for li, lam in enumerate(LAMBDAS):
            xi = stlsq(Gt, gt, lam, n_law)
            r = y[rows] - Theta[rows] @ xi
            errs[li, bi] = float(np.mean(r * r))
        xi0 = np.zeros(g.size)
        if free.size:
            xi0[free] = np.linalg.lstsq(Gt[np.ix_(free, free)], gt[free], rcond=None)[0]
        r = y[rows] - Theta[rows] @ xi0
        e0.append(float(np.mean(r * r)))
    mean = errs.mean(axis=1)
    se = errs.std(axis=1, ddof=1) / math.sqrt(len(blocks))
    best = int(np.argmin(mean))
    margin = max(se[best], 0.1 * max(mean[best] - floor, 0.0))
    li = int(np.flatnonzero(mean <= mean[best] + margin).max())
    xi = stlsq(G, g, LAMBDAS[li], n_law)
    cv = float(mean[li])
    # STLSQ drops the smallest coefficients first, which among nearly collinear columns
    # (a transducer's s, s^2, s^3 over a narrow range) need not leave the true one: a law
    # of one or two terms whose cross-validated error is as good (within the same margin)
    # is the sparser answer and is preferred
    k = int(np.count_nonzero(xi[:n_law]))
    if k > 1:
        for size in range(1, min(k, 3)):
            scored = []
            for sub in combinations(range(n_law), size):
                cols_ = np.concatenate([np.array(sub, int), free])
                e = []
                for bi, rows in enumerate(blocks):
                    Gt, gt = G - Gb[bi], g - gb[bi]
                    x = np.linalg.lstsq(Gt[np.ix_(cols_, cols_)], gt[cols_], rcond=None)[0]
                    r = y[rows] - Theta[rows][:, cols_] @ x
                    e.append(float(np.mean(r * r)))
                scored.append((float(np.mean(e)), cols_))
            e_best, cols_ = min(scored, key=lambda t: t[0])
            if e_best <= mean[best] + margin:
                xi = np.zeros(g.size)
                xi[cols_] = np.linalg.lstsq(G[np.ix_(cols_, cols_)], g[cols_], rcond=None)[0]
                cv = e_best
                break
    return xi, float(LAMBDAS[li]), cv, float(np.mean(e0))


# --------------------------------------------------------------------------------------------
# the library's columns: the replay's response to each term

class _Columns:
    def __init__(self, prob, current, Ycur, progress):
        self.prob, self.current, self.Ycur, self.progress = prob, dict(current), Ycur, progress
        n_tr = prob.n_fit
        step = max(1, int(math.ceil((n_tr - prob.i0) / MAX_ROWS)))
        self.rows = np.arange(prob.i0, n_tr, step)
        self.n_rows = n_tr
        # the raw residual: the nuisance's gain and offset, fitted on the model without the
        # law, would take a share of it (at their accuracy bounds); each channel's offset is
        # a free column of the regression instead
        z = prob.residual(Ycur, self.rows, nuisance=False)
        self.ok = np.isfinite(z)
        self.z = np.where(self.ok, z, 0.0)
        self.cache: dict[Term, np.ndarray] = {}
        self.scale: dict[Term, float] = {}
        self.free_slot = _free_slot(prob.model, current)

    def column(self, term: Term) -> np.ndarray | None:
        """The response (tolerance units, rows x channels) to the term at coefficient 1 SI,
        from the replay with the term on at a probe value; None without a response."""
        if term in self.cache:
            return self.cache[term]
        prob = self.prob
        c0 = self._probe(term)
        ov = dict(self.current)
        ov.update(term.slot(prob.model, self.free_slot, c0))
        Y = prob.simulate(ov, rows=self.n_rows)
        d = (Y[self.rows] - self.Ycur[self.rows]) / prob.tol / c0
        d = np.where(self.ok & np.isfinite(d), d, 0.0)
        col = d if np.any(d != 0) else None
        self.cache[term] = col
        return col

    def _probe(self, term: Term) -> float:
        """A coefficient that gives the site a typical size: the site's scale (a sensor's
        tolerance) over the term's rms on the replay."""
        prob = self.prob
        if term.kind == "sensor":
            target = 3.0 * prob.tol[prob.channels.index(term.site.removeprefix("sensor."))]
        else:
            target = SITE_SCALE[term.kind]
        v = _term_series(prob, term, self.Ycur)
        rms = float(np.sqrt(np.nanmean(v * v))) if v is not None else 1.0
        return target / max(rms, 1e-30)


def _term_series(prob, term: Term, Y) -> np.ndarray | None:
    """The term's value on the replay's channels (for its scale only; the plant evaluates
    it on its own states; None for a signal the channels do not carry, i2: its probe is then
    the site's scale per unit)."""
    sig = {}
    for c in prob.channels:
        sig[c] = Y[:, prob.channels.index(c)]
    alias = {"x": "x_fork"}

    def get(name):
        if name == "one":
            return np.ones(Y.shape[0])
        if name in sig:
            return sig[name]
        if alias.get(name) in sig:
            return sig[alias[name]]
        if name == "v" and "x_fork" in sig:
            return np.gradient(sig["x_fork"], prob.dt_s)
        return None
    s = get(term.s)
    if s is None:
        return None
    f = {"s": s, "s^2": s * s, "|s|^n": np.abs(s) ** term.n, "sign(s)": np.tanh(s / term.eps),
         "s|s|": s * np.abs(s), "sqrt(|s|)sign(s)": np.sqrt(np.abs(s)) * np.sign(s)}[term.form]
    if term.b:
        b = get(term.b)
        if b is None:
            return None
        f = f * b
    t = prob.t - prob.t[0]
    if term.drift == "t":
        f = f * t
    elif term.drift == "1-exp(-t/tau)":
        f = f * (1 - np.exp(-t / term.tau))
    return f


def _free_slot(model, current) -> int:
    """The first slot the laws so far leave free (N_SLOTS: none)."""
    for j in range(N_SLOTS):
        if current.get(f"learned.{j}.on", 0.0) < 0.5:
            return j
    return N_SLOTS


def _design(cols: _Columns, terms: list[Term]):
    """Stacked design matrix: the law columns (unit rms) and each channel's free gain and
    offset; returns (Theta, y, kept terms, their scales)."""
    prob = cols.prob
    kept, mats, scales = [], [], []
    for t in terms:
        d = cols.column(t)
        if d is None:
            continue
        v = d.ravel()
        s = float(np.sqrt(np.mean(v * v)))
        if s <= 0 or not math.isfinite(s):
            continue
        kept.append(t)
        mats.append(v / s)
        scales.append(s)
    m = len(prob.channels)
    nr = cols.rows.size
    free = []
    for j in range(m):          # each channel's offset (the transducer's bias)
        one = np.zeros((nr, m))
        one[:, j] = 1.0
        f = (one * cols.ok).ravel()
        if np.any(f != 0):
            free.append(f / max(float(np.sqrt(np.mean(f * f))), 1e-300))
    Theta = np.column_stack(mats + free) if mats or free else np.zeros((nr * m, 0))
    return Theta, cols.z.ravel(), kept, np.array(scales)


def _blocks(nr: int, m: int) -> list[np.ndarray]:
    """Contiguous time blocks of the stacked rows (row-major: row i, channel j at i*m + j)."""
    edges = np.linspace(0, nr, N_BLOCKS + 1).astype(int)
    return [np.concatenate([np.arange(a * m, b * m)]) for a, b in zip(edges[:-1], edges[1:])]


def regress(cols: _Columns, terms: list[Term]) -> dict | None:
    Theta, y, kept, scales = _design(cols, terms)
    if not kept:
        return None
    m = len(cols.prob.channels)
    # the noise (each channel's sigma in tolerance units) is a floor no law removes
    prob = cols.prob
    floor = float(np.mean([(s.noise / s.tol) ** 2 for s in prob.specs]))
    xi, lam, cv, cv0 = cv_stlsq(Theta, y, len(kept), _blocks(cols.rows.size, m), floor)
    law = [(t, float(xi[i] / scales[i])) for i, t in enumerate(kept) if xi[i] != 0.0]
    den = cv0 - floor
    return {"terms": law, "lambda": lam, "cv": cv, "cv0": cv0,
            "cv_gain": (cv0 - cv) / den if den > 0 else 0.0}


def drift_families(cols: _Columns, terms: list[Term]) -> list[list[Term]]:
    """The site's terms times one drift each: times t, times 1 - exp(-t/tau) for tau a
    sixth, a third and two thirds of the session (the fit then frees tau)."""
    T = float(cols.prob.t[-1] - cols.prob.t[0])
    fams = [[Term(**{**t.__dict__, "drift": "t"}) for t in terms]]
    for tau in (T / 6.0, T / 3.0, 2.0 * T / 3.0):
        fams.append([Term(**{**t.__dict__, "drift": "1-exp(-t/tau)", "tau": tau}) for t in terms])
    return fams


# --------------------------------------------------------------------------------------------
# propose

def _law_overrides(model, law, base_slot: int) -> dict:
    ov = {}
    for k, (t, c) in enumerate(law):
        ov.update(t.slot(model, base_slot + k, c))
    return ov


def _held_rows(prob) -> np.ndarray:
    return np.arange(int((1.0 - HELD_OUT_FRAC) * prob.n), prob.n)


def _sys(prob, Y, rows) -> np.ndarray:
    R = prob.raw_residual(Y, rows)
    return np.array([ft.sys_rms(R[:, j], prob.specs[j].noise) for j in range(len(prob.channels))])


@dataclass
class LawFit:
    values: dict          # the slots' fields, SI
    ci95: dict            # learned.J.c / .tau -> (lo, hi)
    train_cost: float
    val_cost: float
    Y: np.ndarray


def fit_law(prob, current, cur_val, law, progress=None):
    """The law's coefficients (and a drift's time constant) fitted once more through the
    plant: bounded soft-L1 least squares on the training rows (the calibration's, in
    tolerance units, each channel's gain and offset the nuisance within accuracy), each
    coefficient as a multiple of its regression value; 95 % intervals from the Jacobian,
    s^2 (J^T J)^-1 inflated for the residual's autocorrelation (hil.analysis.fit)."""
    model = prob.model
    j0 = _free_slot(model, current)
    base = dict(current)
    base.update(_law_overrides(model, law, j0))
    T = float(prob.t[-1] - prob.t[0])
    names, x0, lo, hi, scale, logs = [], [], [], [], [], []
    for k, (t, c) in enumerate(law):
        names.append(f"learned.{j0 + k}.c"); scale.append(c); logs.append(False)
        x0.append(1.0); lo.append(-10.0); hi.append(10.0)
        if t.drift == "1-exp(-t/tau)":
            names.append(f"learned.{j0 + k}.tau"); scale.append(1.0); logs.append(True)
            x0.append(math.log10(t.tau)); lo.append(math.log10(T / 30.0)); hi.append(math.log10(10 * T))

    def ov(x):
        d = dict(base)
        for nm, xi, sc, lg in zip(names, x, scale, logs):
            d[nm] = 10.0 ** xi if lg else xi * sc
        return d

    rows = prob.fit_rows

    def fun(x):
        z = prob.residual(prob.simulate(ov(x), rows=prob.n_fit), rows)
        return np.where(np.isfinite(z), z, 0.0).ravel()

    res = least_squares(fun, np.array(x0), bounds=(np.array(lo), np.array(hi)), loss="soft_l1",
                        f_scale=1.0, method="trf", max_nfev=10, diff_step=1e-3)
    x = res.x
    r = res.fun
    dof = max(r.size - x.size, 1)
    s2 = float(np.dot(r, r)) / dof
    m = len(prob.channels)
    R = r.reshape(-1, m)
    infl = ft.n_eff_factor(R[:, int(np.argmax(np.std(R, axis=0)))])
    try:
        cov = np.linalg.pinv(res.jac.T @ res.jac) * s2 * infl * (prob.train_rows.size / max(rows.size, 1))
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sd = np.full(x.size, np.inf)
    ci = {}
    for i, (nm, sc, lg) in enumerate(zip(names, scale, logs)):
        a, b = x[i] - 1.96 * sd[i], x[i] + 1.96 * sd[i]
        ci[nm] = (10.0 ** a, 10.0 ** b) if lg else tuple(sorted((a * sc, b * sc)))
    values = ov(x)
    Y = prob.simulate(values)
    val = ft.robust_cost(prob.residual(Y, prob.val_rows))
    return LawFit(values, ci, ft.robust_cost(r), val, Y), j0


def _text(r) -> str:
    return (" + ".join(f"{c:.3g}*{t.name()}" for t, c in r["terms"])
            + f", cross-validated error -{r['cv_gain']:.0%}")


def _fitted_term(t: Term, values: dict, j: int) -> Term:
    if t.drift == "1-exp(-t/tau)":
        return Term(**{**t.__dict__, "tau": float(values[f"learned.{j}.tau"])})
    return t


def propose(prob, current: dict, Ycur: np.ndarray, channels: list[str], cur_val: float,
            progress=None, rounds: int = 2) -> dict:
    """``proposed`` for the report: per unexplained channel, the law traced to it (formula,
    units, reading, coefficients with 95 % intervals, cross-validation, held-out before and
    after on the last third, whether it generalises), and ``_adopt``: the slots' values."""
    progress = progress or (lambda m: None)
    model = prob.model
    out: dict = {"method": METHOD, "held_out": f"last third (t >= {prob.t[_held_rows(prob)[0]]:.3f} s)",
                 "laws": [], "channels": {}}
    if not channels or not model.learned_sites:
        return out
    cur, Yc, val = dict(current), Ycur, cur_val
    H = _held_rows(prob)
    sys_before0 = _sys(prob, Ycur, H)
    todo = list(channels)
    adopt: dict = {}
    for rnd in range(rounds):
        sites = site_terms(model, todo)
        if not sites:
            break
        cols = _Columns(prob, cur, Yc, progress)
        found = []
        for site, terms in sites.items():
            progress(f"  laws: {site}: {len(terms)} candidate terms")
            r = regress(cols, terms)
            if r is None:
                continue
            r["site"], r["base"] = site, terms
            progress(f"    {site}: {_text(r)}")
            found.append(r)
        found.sort(key=lambda r: r["cv"])
        # drifts: on the two best sites, the static terms with one drift family beside them
        for r in found[:2]:
            fams = [regress(cols, r["base"] + fam) for fam in drift_families(cols, r["base"])]
            fams = [f for f in fams if f is not None and f["terms"]]
            rd = min(fams, key=lambda f: f["cv"], default=None)
            if rd is not None and rd["cv"] < (1.0 - DRIFT_GAIN) * r["cv"]:
                rd["site"], rd["base"] = r["site"], r["base"]
                progress(f"    {r['site']} with a drift: {_text(rd)}")
                r.update(rd)
        found = [r for r in found if r["terms"]]
        best = min(found, key=lambda r: r["cv"]) if found else None
        if best is None or best["cv_gain"] < MIN_GAIN:
            progress("  laws: no candidate law cuts the cross-validated error by "
                     f"{MIN_GAIN:.0%}")
            break
        j_free = _free_slot(model, cur)
        if j_free + len(best["terms"]) > N_SLOTS:
            progress(f"  laws: {best['site']}: a law of {len(best['terms'])} terms, "
                     f"{N_SLOTS - j_free} learned-term slots left: not proposed")
            break
        res, j0 = fit_law(prob, cur, val, best["terms"])
        law = [(_fitted_term(t, res.values, j0 + k), float(res.values[f"learned.{j0 + k}.c"]))
               for k, (t, _c) in enumerate(best["terms"])]
        ov = _law_overrides(model, law, j0)
        sys_b = _sys(prob, Yc, H)
        sys_a = _sys(prob, res.Y, H)
        tol = prob.tol
        beyond = [c for j, c in enumerate(prob.channels) if sys_b[j] > tol[j]]
        after_beyond = [c for j, c in enumerate(prob.channels) if sys_a[j] > tol[j]]
        generalises = not after_beyond
        entry = _law_json(prob, law, j0, res, best, sys_b, sys_a, generalises, rnd)
        out["laws"].append(entry)
        for c in beyond:
            j = prob.channels.index(c)
            if sys_a[j] < sys_b[j]:
                out["channels"].setdefault(c, len(out["laws"]) - 1)
        progress(f"  laws: proposed at {best['site']}: {entry['formula']} "
                 f"({'generalises' if generalises else 'best candidate, not generalising'})")
        adopt.update(ov)
        cur.update(ov)
        Yc, val = res.Y, res.val_cost
        # another round while a channel is left beyond tolerance on the training part
        sys_tr = _sys(prob, Yc, prob.train_rows)
        todo = [c for j, c in enumerate(prob.channels) if sys_tr[j] > tol[j]]
        if not todo or len(adopt) // len(FIELDS) >= N_SLOTS:
            break
    out["before_all"] = {c: float(sys_before0[j]) for j, c in enumerate(prob.channels)}
    out["_adopt"] = adopt
    out["_Y"] = Yc
    return out


METHOD = ("candidate terms per channel kind (hil/analysis/candidates.yaml), each put where "
          "the law acts (a learned-term slot of the compiled plant: the power or torque "
          "equation, a volume's flow balance, the piston's force balance, a sensor's "
          "reading); the replay's response to each is a column; sequentially thresholded "
          f"least squares (Brunton, Proctor and Kutz 2016), the threshold by {N_BLOCKS}-block "
          "contiguous cross-validation on the training part (one-standard-error rule); drifts "
          "(x t, x (1 - exp(-t/tau))) tried on the kept terms; the coefficients re-fitted "
          "through the plant (soft-L1, 95 % intervals from the Jacobian); before and after on "
          "the last third")


def _law_json(prob, law, j0, res, best, sys_b, sys_a, generalises, rnd) -> dict:
    units = prob.model.channel_units
    terms = []
    for k, (t, c) in enumerate(law):
        lo, hi = res.ci95.get(f"learned.{j0 + k}.c", (math.nan, math.nan))
        terms.append({"term": t.name(), "term_unit": t.unit(), "coefficient": c,
                      "unit": coef_unit(t, units), "ci95": [lo, hi],
                      "reading": t.reading + (" (with the sign: " + ("adds" if c > 0 else "takes")
                                              + f" {site_unit(t, units)})"),
                      "slot": j0 + k})
    site = law[0][0].site
    su = site_unit(law[0][0], units)
    formula = f"{site} [{su}] += " + " + ".join(f"{c:.4g} {coef_unit(t, units)} * {t.name()}"
                                                 for t, c in law)
    chans = {}
    for j, c in enumerate(prob.channels):
        chans[c] = {"before": float(sys_b[j]), "after": float(sys_a[j]), "tolerance": float(prob.tol[j]),
                    "unit": prob.specs[j].unit, "within_after": bool(sys_a[j] <= prob.tol[j])}
    return {"round": rnd + 1, "site": site, "site_unit": su, "formula": formula, "terms": terms,
            "reading": "; ".join(x["reading"] for x in terms),
            "status": "generalises" if generalises else "best candidate, not generalising",
            "generalises": generalises,
            "cross_validation": {"lambda": best["lambda"], "error": best["cv"],
                                 "error_without": best["cv0"], "gain": best["cv_gain"]},
            "held_out_systematic_rms": chans}


# --------------------------------------------------------------------------------------------
# adopt

def adopt_into(raw: dict, proposed: dict, model, session_name: str) -> list[str]:
    """Write the proposed laws' slots into a profile's ``params:`` (``learned.J.*``), each
    with its source; returns the slot names written."""
    slots = proposed.get("_adopt") or {}
    if not slots:
        return []
    params = raw.setdefault("params", {})
    laws = {t["slot"]: (law, t) for law in proposed["laws"] for t in law["terms"]}
    for name, v in slots.items():
        j = int(name.split(".")[1])
        law, t = laws.get(j, (None, None))
        decl = model.params.get(name)
        src = (f"learned: hil calibrate --adopt on {session_name}, {t['term']} at {law['site']}"
               f" ({law['status']})" if law else "learned: hil calibrate --adopt")
        if name.endswith(".c") and t is not None:
            src += f", ci95 [{t['ci95'][0]:.4g}, {t['ci95'][1]:.4g}] {t['unit']}"
        if decl.unit == "SI":
            # the slot's coefficient is declared 'SI' (its unit is the law's); the profile's
            # unit reader knows the plant's dimensions, not a law's quotient: the value is
            # written in SI and its unit said in the source
            unit = "-"
            src += f" (SI: {_si_unit_for(name, t, law)})"
        else:
            unit = decl.unit
        params[name] = {"value": float(v), "unit": unit, "source": src}
    return sorted(slots)


def _si_unit_for(name, t, law) -> str:
    # the 'SI' leaves: the coefficient is in the law's unit, eps in the signal's
    if name.endswith(".c") and t is not None:
        return t["unit"]
    if name.endswith(".eps") and t is not None:
        return t["term_unit"].split("^")[0].split("*")[0] if t["term_unit"] != "-" else "-"
    return "-"


def markdown(proposed: dict) -> list[str]:
    """report.md's section."""
    if not proposed or not proposed.get("laws"):
        return []
    out = ["", "## Proposed laws (beyond the catalogue)", "",
           f"Held out: {proposed['held_out']}. The verdict stays `unexplained_residual`: no "
           "catalogue effect explains these channels.", ""]
    for i, law in enumerate(proposed["laws"]):
        out.append(f"**Law {i + 1}** ({law['status']}): `{law['formula']}`")
        out.append("")
        out.append("| term | coefficient | unit | ci95 | reading |")
        out.append("|---|---|---|---|---|")
        for t in law["terms"]:
            out.append(f"| {t['term']} | {t['coefficient']:.4g} | {t['unit']} | "
                       f"{t['ci95'][0]:.4g} .. {t['ci95'][1]:.4g} | {t['reading']} |")
        out.append("")
        out.append("| channel | held-out rms before | after | tolerance |")
        out.append("|---|---|---|---|")
        for c, d in law["held_out_systematic_rms"].items():
            out.append(f"| {c} | {d['before']:.4g} {d['unit']} | {d['after']:.4g} | {d['tolerance']:.4g} |")
        out.append("")
    return out
