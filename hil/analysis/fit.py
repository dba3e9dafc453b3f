"""Fitting effects to a recorded session: the problem (session + profile + compiled plant),
the candidate specifications, bounded robust least squares, confidence intervals.

The problem
-----------
:class:`Problem` holds the session's commands and measurements aligned to the plant's output
rows (row k of the plant's ``simulate`` is the state after commands 0..k held one sample
each, compared with the measurement at t[k+1]), the per-channel tolerances, and the
train / held-out split. Everything goes through the rig's own compiled ``simulate``: there is
no second model.

Split: the first ``TRAIN_FRAC`` (60 %) of the session trains, the last 40 % is held out. A
contiguous split in time (rather than alternating blocks) because (a) the plant has state:
with alternating blocks the held-out blocks would start from a state the fit has shaped,
(b) training simulations can stop at 60 % (40 % cheaper), and (c) it is a forecast: effects
that grow in time (viscosity drift) are checked where they were not seen. It needs a session
whose cycle repeats in both parts; a session too short for both parts to hold at least
``MIN_PART_S`` seconds is refused.

Residuals are normalised per channel by the channel's tolerance ``tol`` (see
:func:`channel_specs`), so 1 means "at the level the sensors' accuracy allows". A within-
accuracy sensor error is not a missing effect: each channel's gain and offset are re-fitted
inside the bounds of its stated accuracy (closed form, on the training part only) before any
residual is scored, for the nominal model and every candidate alike.

Fitting: ``scipy.optimize.least_squares`` (trf, bounded, loss ``soft_l1``, f_scale 1 in
tolerance units), parameters in log10 where they span decades. Confidence intervals from the
Jacobian, covariance ``s^2 (J^T J)^-1`` inflated by ``n / n_eff`` for the residual's
autocorrelation (neighbouring samples are not independent).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from hil.analysis.replay import effective_conditions
from hil.config.channels import build_channels
from hil.errors import HilError
from plant import sensor_effects as se
from plant.effects import CATALOGUE
from plant import sensor_kernels as sk

TRAIN_FRAC = 0.6
MIN_PART_S = 1.0
WARMUP_FRAC = 0.02          # leading part of the session left out of every cost (initial state)
MAX_ROWS_PER_CHANNEL = 20000  # residual samples per channel in the fit (decimated evenly)
FIT_WINDOW_S = 20.0         # the fit uses the first 20 s of the training part at most
SCAN_WINDOW_S = 5.0         # the candidates' scan: the first 5 s (at least half the fit window)


# --------------------------------------------------------------------------------------------
# channels: accuracy, noise, tolerance

@dataclass
class ChannelSpec:
    name: str
    unit: str              # SI unit
    accuracy: float        # stated accuracy (SI), from the channel's driver / profile
    noise: float           # noise sigma estimated from the measurement (SI)
    full_scale: float      # span of the transducer (SI)
    tol: float = 0.0       # tolerance: systematic RMS residual allowed (SI)
    accuracy_source: str = ""
    tau: float = 0.0       # the transducer's declared response (first order), part of the model


def noise_sigma(y: np.ndarray) -> float:
    """Noise sigma from the second differences (a smooth signal contributes ~0):
    sigma = 1.4826 * MAD(d2) / sqrt(6)."""
    y = y[np.isfinite(y)]
    if y.size < 5:
        return 0.0
    d2 = np.diff(y, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def _driver_accuracy(profile, channels):
    """Accuracy, full scale and response time per channel from the transducer drivers
    (hil.config.channels); a channel without a driver, or a profile whose ``channels:``
    section the drivers refuse, falls back to :func:`channel_specs`' profile section or
    default."""
    out = {}
    try:
        chans = build_channels(profile)
    except HilError:    # a channels section the drivers refuse: fall back below
        chans = {}
    for c in channels:
        ch = chans.get(c)
        if ch is None or not ch.accuracy > 0:
            continue
        fs = ch.eng_max - ch.eng_min if ch.eng_max > ch.eng_min else None
        out[c] = (ch.accuracy, fs, "driver", ch.tau)
    return out


def channel_specs(profile, channels, meas: np.ndarray, rel_acc_default: float = 0.005):
    """The per-channel accuracy, noise and tolerance.

    tol = max(accuracy / 2, 3 * noise): a systematic residual whose RMS stays below half the
    stated accuracy has its peaks within the accuracy; 3 sigma keeps pure noise below it.
    A channel without a stated accuracy gets ``rel_acc_default`` of its measured span, and
    the report says so."""
    acc = _driver_accuracy(profile, channels)
    units = profile.model.channel_units
    specs = []
    for j, c in enumerate(channels):
        y = meas[:, j]
        fin = y[np.isfinite(y)]
        span = float(fin.max() - fin.min()) if fin.size else 1.0
        sigma = noise_sigma(y)
        a, fs, src, tau = acc.get(c, (None, None, "", 0.0))
        if a is None and c in profile.channel_accuracy:
            a, src = profile.channel_accuracy[c], "profile"
        if a is None:
            a, src = rel_acc_default * max(span, 1e-12), f"default {rel_acc_default:.1%} of span"
        if fs is None:
            fs = max(span, a)
        tol = max(0.5 * a, 3.0 * sigma, 1e-12)
        specs.append(ChannelSpec(c, units.get(c, "-"), a, sigma, fs, tol, src, tau))
    return specs


# --------------------------------------------------------------------------------------------
# the problem

class Problem:
    """Session + profile + the rig's compiled simulate, aligned and split."""

    def __init__(self, profile, session, progress=None):
        self.progress = progress or (lambda msg: None)
        src = session.source or session.name
        model = profile.model
        self.model = model
        self.session = session
        conditions = effective_conditions(session, profile)
        # the start position taken from the session's first samples (not from its sidecar)
        self.x0_from_start = ("init.x0" in conditions
                              and "init.x0" not in (session.conditions or {}))
        if conditions:
            profile = profile.with_conditions(conditions, source=f"{src}: conditions")
        self.profile = profile
        missing = [u for u in model.inputs if u not in session.commands]
        if missing:
            raise HilError(f"{src}: columns: no command column '{missing[0]}' (the profile's "
                           f"model needs commands {', '.join(model.inputs)})")
        unknown = [c for c in session.measurements if c not in model.channels]
        if unknown:
            raise HilError(f"{src}: columns: channel '{unknown[0]}' is not a channel of profile "
                           f"'{profile.name}' (channels: {', '.join(model.channels)})")
        self.channels = [c for c in model.channels if c in session.measurements]
        if not self.channels:
            raise HilError(f"{src}: columns: no measured channel to calibrate against")
        t = np.asarray(session.t, dtype=float)
        if t.size < 10:
            raise HilError(f"{src}: rows: {t.size} samples, too short to split into train and held-out parts")
        dts = np.diff(t)
        self.dt_s = float(np.median(dts))
        if not np.all(np.abs(dts - self.dt_s) <= 0.01 * self.dt_s + 1e-9):
            raise HilError(f"{src}: t[s]: sampling is not uniform (calibration needs a fixed sample time)")
        dur = t[-1] - t[0]
        if dur * (1.0 - TRAIN_FRAC) < MIN_PART_S:
            raise HilError(f"{src}: t[s]: session of {dur:.2f} s is too short to split "
                           f"(held-out part must hold >= {MIN_PART_S:g} s; need >= "
                           f"{MIN_PART_S / (1 - TRAIN_FRAC):.1f} s)")
        self.dt = profile.dt
        self.n_sub = max(1, int(round(self.dt_s / self.dt)))
        if abs(self.n_sub * self.dt - self.dt_s) > 0.01 * self.dt_s:
            # keep the sample time exact: shorten the step slightly (never lengthen it)
            self.n_sub = int(math.ceil(self.dt_s / self.dt))
        self.dt_step = self.dt_s / self.n_sub
        self.t = t[1:]
        self.U = np.ascontiguousarray(np.column_stack(
            [np.asarray(session.commands[u], dtype=float)[:-1] for u in model.inputs]))
        if not np.all(np.isfinite(self.U)):
            # hold the last command over missing cells
            for j in range(self.U.shape[1]):
                col = self.U[:, j]
                ok = np.isfinite(col)
                if not ok.any():
                    raise HilError(f"{src}: {model.inputs[j]}: command column is empty")
                idx = np.where(ok, np.arange(col.size), 0)
                np.maximum.accumulate(idx, out=idx)
                col[:] = col[idx]
                col[~np.isfinite(col)] = col[ok][0]
        self.command_notes = {}
        mode = getattr(getattr(profile, "logging", None), "commands", "hold")
        for j, u in enumerate(model.inputs):
            raw_col = np.asarray(session.commands[u], dtype=float)[:-1]
            k, phase = logged_every(raw_col, self.U[:, j])
            if k < 2:
                continue
            rate = 1.0 / (k * self.dt_s)
            two_valued = np.unique(self.U[:, j]).size <= 2
            if mode == "interpolate" and not two_valued:
                self.U[:, j] = interpolate_logged(self.U[:, j], k, phase)
                how = "interpolated linearly between the logged samples (profile logging.commands)"
            else:
                how = ("held (a two-valued command, a switch)" if two_valued else
                       "held for each logged sample (profile logging.commands: hold; "
                       "'interpolate' replays it as a line between the logged samples)")
            self.command_notes[u] = (f"logged at {rate:.4g} Hz (every {k}th sample of "
                                     f"{1 / self.dt_s:.4g} Hz), {how}")
            self.progress(f"command {u}: {self.command_notes[u]}")
        meas = np.column_stack([np.asarray(session.measurements[c], dtype=float)[1:]
                                for c in self.channels])
        for f in session.faults or []:
            if f.get("channel") in self.channels:
                j = self.channels.index(f["channel"])
                bad = (self.t >= f.get("t_start", -np.inf)) & (self.t <= f.get("t_end", np.inf))
                meas[bad, j] = np.nan
        self.meas = meas
        self.n = meas.shape[0]
        self.out_idx = np.array([model.output_index(c) for c in self.channels])
        self.i0 = int(WARMUP_FRAC * self.n)
        self.n_train = int(TRAIN_FRAC * self.n)
        self.specs = channel_specs(profile, self.channels, meas)
        self.tol = np.array([s.tol for s in self.specs])
        self.rig_sensor = se.rig_declares_sensor_effects(model.params, tuple(model.channels))
        # rows used in the fit (decimated), train and held-out
        # the fit sees at most FIT_WINDOW_S of the training part (cost of long sessions)
        self.n_fit = min(self.n_train, self.i0 + int(FIT_WINDOW_S / self.dt_s))
        step = max(1, int(math.ceil((self.n_fit - self.i0) / MAX_ROWS_PER_CHANNEL)))
        self.fit_rows = np.arange(self.i0, self.n_fit, step)
        self.val_rows = np.arange(self.n_train, self.n)
        self.train_rows = np.arange(self.i0, self.n_train)
        self.n_sims = 0
        self.sim_time = 0.0
        self._cache = {}       # last plant runs (sensor-only changes re-use them)
        self.no_nuisance: set = set()   # channels whose sensor_offset is on
        self.sensor_evidenced: set = set()   # channels whose sensor error the start showed (hil.analysis.start)
        self.x0_fitted = False          # init.x0 fitted to the start (hil.analysis.start)

    # ---- simulation
    def values(self, overrides: dict | None) -> dict:
        v = dict(self.profile.values)
        if overrides:
            v.update(overrides)
        return v

    def simulate(self, overrides: dict | None = None, rows: int | None = None) -> np.ndarray:
        """Channel series (rows x channels, SI) of the profile + ``overrides``; sensor
        effects applied (by the rig when it declares them, else by plant.sensor_effects)."""
        n = self.n if rows is None else int(rows)
        vals = self.values(overrides)
        p = self.model.params.vector({k: v for k, v in vals.items() if k in self.model.params})
        key = (p.tobytes(), n)
        if key in self._cache:
            Yc = self._cache[key].copy()
        else:
            x = self.model.init(p)
            Y = np.zeros((n, len(self.model.outputs)))
            t0 = time.perf_counter()
            self.model.simulate(x, self.U[:n], p, self.dt_step, self.n_sub, Y)
            self.sim_time += time.perf_counter() - t0
            self.n_sims += 1
            Yc = np.ascontiguousarray(Y[:, self.out_idx])
            for j, sp in enumerate(self.specs):   # the transducers' declared response
                if sp.tau > 0.0:
                    col = np.empty(n)
                    sk.first_order_lag(Yc[:, j].copy(), self.dt_s, sp.tau, col)
                    Yc[:, j] = col
            if len(self._cache) >= 4:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = Yc.copy()
        if not self.rig_sensor:
            s = se.sensor_vector(vals, tuple(self.channels))
            if s[0] > 0.5 or s[1] > 0.5:
                Yc = sk.apply_sensor_effects(Yc, self.dt_s, s)
        return Yc

    # ---- residuals
    def nuisance(self, Ym: np.ndarray, skip=()) -> tuple[np.ndarray, np.ndarray]:
        """Per-channel gain and offset within the stated accuracy, fitted on the training
        rows: y ~ g*y_model + o with |o| <= accuracy, |g - 1| * full_scale <= accuracy."""
        m = len(self.channels)
        g = np.ones(m)
        o = np.zeros(m)
        r = self.train_rows[self.train_rows < Ym.shape[0]]
        for j, s in enumerate(self.specs):
            if s.name in skip:
                continue
            y, x = self.meas[r, j], Ym[r, j]
            ok = np.isfinite(y) & np.isfinite(x)
            if ok.sum() < 3:
                continue
            y, x = y[ok], x[ok]
            gmax = s.accuracy / max(s.full_scale, 1e-300)
            xm, ym = x.mean(), y.mean()
            vx = float(np.mean((x - xm) ** 2))
            gj = 1.0 + (float(np.mean((x - xm) * (y - ym))) / vx - 1.0 if vx > 0 else 0.0)
            gj = min(max(gj, 1.0 - gmax), 1.0 + gmax)
            oj = min(max(float(np.mean(y - gj * x)), -s.accuracy), s.accuracy)
            g[j], o[j] = gj, oj
        return g, o

    def residual(self, Ym: np.ndarray, rows: np.ndarray, nuisance: bool = True) -> np.ndarray:
        """Normalised residual (meas - model)/tol on ``rows``, NaN where missing. Channels
        whose sensor_offset is switched on get no within-accuracy nuisance (the effect
        replaces it; the two would be the same parameter twice)."""
        if nuisance:
            g, o = self.nuisance(Ym, self.no_nuisance)
            model = Ym[rows] * g + o
        else:
            model = Ym[rows]
        return (self.meas[rows] - model) / self.tol

    def raw_residual(self, Ym, rows, nuisance=True) -> np.ndarray:
        return self.residual(Ym, rows, nuisance) * self.tol


def logged_every(raw: np.ndarray, held: np.ndarray, min_changes: int = 8) -> tuple[int, int]:
    """(k, phase): the command was logged every k-th sample (k = 1: at the session's rate).

    From the missing cells when the recorder left them empty (the logged samples are the
    finite ones, on a regular grid), else from where the held column changes: all changes
    on the grid phase + m*k for the largest such k (2..50), with at least ``min_changes``
    changes (a command that changes a few times tells nothing of its rate)."""
    fin = np.flatnonzero(np.isfinite(raw))
    if fin.size >= min_changes and fin.size < raw.size:
        d = np.diff(fin)
        k = int(np.median(d))
        if k >= 2 and np.all(d % k == 0):
            return k, int(fin[0] % k)
    ch = np.flatnonzero(np.diff(held) != 0) + 1
    if ch.size < min_changes:
        return 1, 0
    for k in range(50, 1, -1):
        if np.all((ch - ch[0]) % k == 0):
            return k, int(ch[0] % k)
    return 1, 0


def interpolate_logged(held: np.ndarray, k: int, phase: int) -> np.ndarray:
    """Linear interpolation of a command between its logged samples (the grid phase + m*k,
    each the value the recorder then held); held before the first and after the last."""
    idx = np.arange(phase, held.size, k)
    if idx.size < 2:
        return held
    return np.interp(np.arange(held.size), idx, held[idx])


def robust_cost(z: np.ndarray) -> float:
    """Mean soft_l1 cost of normalised residuals: 2*(sqrt(1+z^2)-1), NaN left out."""
    z = z[np.isfinite(z)]
    if z.size == 0:
        return math.nan
    return float(np.mean(2.0 * (np.sqrt(1.0 + z * z) - 1.0)))


def sys_rms(r: np.ndarray, sigma: float) -> float:
    """RMS of the systematic part of a raw residual: sqrt(max(mean r^2 - sigma^2, 0))."""
    r = r[np.isfinite(r)]
    if r.size == 0:
        return math.nan
    return float(math.sqrt(max(float(np.mean(r * r)) - sigma * sigma, 0.0)))


# --------------------------------------------------------------------------------------------
# candidates

@dataclass
class FitParam:
    name: str              # full dotted name, e.g. effects.pump_leakage.K
    lo: float
    hi: float
    log: bool
    probe: float           # value used to compute the candidate's signature
    unit: str = ""


@dataclass
class Candidate:
    effect: str
    params: list[FitParam]
    fixed: dict = field(default_factory=dict)    # other params of the effect, SI
    strength_exp: float | None = None            # residual ~ value^exp near the probe
    grid_step: float = 1.0                       # decades between scan points (log params)
    channel: str | None = None                   # per-channel (sensor) effects
    kind: str = "plant"                          # plant | sensor


# Probe values and fit ranges per catalogue effect. The ranges are wide on purpose (decades,
# log10-parametrised): the fit, not this table, finds the magnitude; the probe only gives
# the effect's signature and a starting point.
PLANT_SPECS = {
    "cylinder_friction": dict(params=[("Fc", 1.0, 1e6, True, 2000.0), ("b", 1.0, 1e7, True, 2000.0)],
                              strength_exp=1.0),
    "pump_leakage": dict(params=[("K", 1e-16, 1e-9, True, 1e-12)], strength_exp=1.0),
    "cylinder_leakage": dict(params=[("K", 1e-16, 1e-9, True, 1e-12)], strength_exp=1.0),
    # resonance-shifting effects: fine scan (a 1 % error of the natural frequency is a
    # tenth of a period after ten periods of ringing)
    "fluid_compliance": dict(params=[("E_extra", 3e7, 3e10, True, 1e9)], strength_exp=-1.0,
                             grid_step=0.05),
    "valve_deadband": dict(params=[("d", 0.0, 0.8, False, 0.1)], strength_exp=1.0),
    "base_compliance": dict(params=[("k", 1e4, 1e9, True, 1e6), ("c", 10.0, 1e7, True, 3e4)],
                            strength_exp=-1.0, grid_step=0.05),
    "viscosity_drift": dict(params=[("r", 0.05, 2.0, False, 0.6), ("tau", 0.5, 1e4, True, None)],
                            strength_exp=None),
    "accumulator_heat": dict(params=[("tau", 1e-2, 1e4, True, 3.0)], strength_exp=None,
                             grid_step=0.33),
    "pressure_friction": dict(params=[("f_c", 1e-4, 0.5, True, 0.02), ("v_ref", 1e-2, 1e6, True, 10.0)],
                              strength_exp=1.0),
    # the drive's speed-dependent losses, seen on p_el alone: P_ref at the effect's w_ref
    # (kept at the catalogue's 3000 rpm, so P_ref and n are not two names for one number)
    "no_load_loss": dict(params=[("P_ref", 1.0, 1e5, True, 100.0), ("n", 0.0, 3.0, False, 1.0)],
                         strength_exp=1.0),
}


def plant_candidates(profile, duration: float) -> list[Candidate]:
    """Catalogue effects the rig supports and the profile does not yet switch on (an effect
    without an entry in PLANT_SPECS is not a candidate: add its fit range there)."""
    model = profile.model
    on = set(profile.enabled_effects())
    out = []
    for e in model.effects:
        if e in on or e in se.SENSOR_EFFECTS or e not in PLANT_SPECS:
            continue
        spec = PLANT_SPECS[e]
        params = []
        for pname, lo, hi, log, probe in spec["params"]:
            full = f"effects.{e}.{pname}"
            if full not in model.params:
                continue
            decl = model.params.get(full)
            if probe is None:
                probe = duration / 3.0
            lo = max(lo, decl.min if math.isfinite(decl.min) else lo)
            hi = min(hi, decl.max if math.isfinite(decl.max) else hi)
            if log:
                lo = max(lo, 1e-300)
            params.append(FitParam(full, lo, hi, log, min(max(probe, lo), hi), decl.unit))
        if params:
            out.append(Candidate(e, params, strength_exp=spec["strength_exp"],
                                 grid_step=spec.get("grid_step", 1.0)))
    return out


# --------------------------------------------------------------------------------------------
# fit

@dataclass
class FitResult:
    candidate: Candidate
    values: dict                    # fitted + fixed effect params, SI (incl. the flag)
    ci95: dict                      # name -> (lo, hi)
    train_cost: float
    val_cost: float
    base_val_cost: float
    validation_gain: float
    nfev: int
    wall_s: float
    warnings: list = field(default_factory=list)
    corr: list | None = None
    Y: np.ndarray | None = None     # full-session channel series with the effect


def to_x(fp: FitParam, v: float) -> float:
    """The value in the fit's own coordinate (log10 for a log parameter)."""
    return math.log10(v) if fp.log else v


def _from_x(fp: FitParam, x: float) -> float:
    return 10.0 ** min(max(x, -300.0), 300.0) if fp.log else x


def n_eff_factor(z: np.ndarray) -> float:
    """n / n_eff of a residual series from its autocorrelation (Bartlett sum up to the first
    negative lag), >= 1."""
    z = z[np.isfinite(z)]
    if z.size < 20:
        return 1.0
    z = z - z.mean()
    v = float(np.dot(z, z))
    if v <= 0:
        return 1.0
    nlag = min(z.size // 4, 2000)
    f = np.fft.rfft(z, 2 * z.size)
    ac = np.fft.irfft(f * np.conj(f))[: nlag] / v
    s = 0.0
    for k in range(1, nlag):
        if ac[k] <= 0:
            break
        s += ac[k]
    return max(1.0, 1.0 + 2.0 * s)


def fit_candidate(prob: Problem, cand: Candidate, base: dict, base_val_cost: float,
                  x0: dict | None = None, max_nfev: int = 12, extra: list[FitParam] | None = None
                  ) -> FitResult:
    """Fit ``cand`` (plus ``extra`` tunables) on the training rows; score on the held-out rows."""
    t_start = time.perf_counter()
    fps = list(cand.params) + list(extra or [])
    flag = {f"effects.{cand.effect}.on": 1.0}
    fixed = dict(cand.fixed)

    def ov(x):
        d = dict(base)
        d.update(flag)
        d.update(fixed)
        for fp, xi in zip(fps, x):
            d[fp.name] = _from_x(fp, xi)
        return d

    rows = prob.fit_rows
    n_train_rows = prob.n_fit
    saved_skip = prob.no_nuisance
    if cand.effect == "sensor_offset" and cand.channel:
        prob.no_nuisance = set(saved_skip) | {cand.channel}

    def fun(x):
        Ym = prob.simulate(ov(x), rows=n_train_rows)
        z = prob.residual(Ym, rows)
        z = np.where(np.isfinite(z), z, 0.0)
        return z.ravel()

    xs = []
    lo, hi = [], []
    for fp in fps:
        v = (x0 or {}).get(fp.name, fp.probe)
        v = min(max(v, fp.lo if not fp.log else max(fp.lo, 1e-300)), fp.hi)
        xl, xh = to_x(fp, fp.lo), to_x(fp, fp.hi)
        xi = to_x(fp, v)
        eps = 1e-9 * max(1.0, abs(xh - xl))
        xs.append(min(max(xi, xl + eps), xh - eps))
        lo.append(xl)
        hi.append(xh)
    res = least_squares(fun, np.array(xs), bounds=(np.array(lo), np.array(hi)), loss="soft_l1",
                        f_scale=1.0, method="trf", max_nfev=max_nfev, diff_step=1e-3,
                        x_scale=np.array([1.0 if fp.log else max(abs(x), 1e-3 * (h - l) if math.isfinite(h - l) else 1.0)
                                          for fp, x, l, h in zip(fps, xs, lo, hi)]))
    x = res.x
    values = {**flag, **fixed}
    for fp, xi in zip(fps, x):
        values[fp.name] = _from_x(fp, xi)
    # CI from the Jacobian (robust-weighted J from least_squares), inflated for autocorrelation
    warnings = []
    ci = {}
    J = res.jac
    r = res.fun
    npar = len(fps)
    dof = max(r.size - npar, 1)
    s2 = float(np.dot(r, r)) / dof
    infl = n_eff_factor(r.reshape(-1, len(prob.channels))[:, int(np.argmax(np.std(r.reshape(-1, len(prob.channels)), axis=0)))])
    corr = None
    try:
        JTJ = J.T @ J
        cov = np.linalg.pinv(JTJ) * s2 * infl * (rows.size and (prob.train_rows.size / rows.size))
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        d = np.where(sd > 0, sd, 1.0)
        corr = cov / np.outer(d, d)
    except np.linalg.LinAlgError:
        sd = np.full(npar, np.inf)
    for i, fp in enumerate(fps):
        xi, si = x[i], sd[i]
        if not np.isfinite(si) or si == 0.0 and np.all(J[:, i] == 0):
            ci[fp.name] = (math.nan, math.nan)
            warnings.append(f"{fp.name}: not identifiable from this session (no sensitivity)")
            continue
        a, b = xi - 1.96 * si, xi + 1.96 * si
        ci[fp.name] = (_from_x(fp, a), _from_x(fp, b))
        if fp.log and si > 0.15 or (not fp.log and abs(xi) > 0 and 1.96 * si > 0.5 * abs(xi)):
            warnings.append(f"{fp.name}: poorly excited by this session (ci95 "
                            f"{_from_x(fp, a):.3g}..{_from_x(fp, b):.3g})")
        span = hi[i] - lo[i]
        if min(xi - lo[i], hi[i] - xi) < 1e-3 * span:
            warnings.append(f"{fp.name}: at the bound of its fit range ({_from_x(fp, xi):.3g})")
    if corr is not None:
        for i in range(npar):
            for j in range(i + 1, npar):
                if abs(corr[i, j]) > 0.95:
                    warnings.append(f"{fps[i].name} and {fps[j].name}: correlated "
                                    f"(r = {corr[i, j]:+.2f}), not separately identifiable here")
    train_cost = robust_cost(fun(x).reshape(-1))
    Y = prob.simulate(ov(x))
    val_cost = robust_cost(prob.residual(Y, prob.val_rows))
    gain = 1.0 - val_cost / base_val_cost if base_val_cost > 0 else 0.0
    prob.no_nuisance = saved_skip
    return FitResult(cand, values, ci, train_cost, val_cost, base_val_cost, gain, int(res.nfev),
                     time.perf_counter() - t_start, warnings,
                     corr.tolist() if corr is not None else None, Y)


def sensor_candidates(prob: Problem, Y_base: np.ndarray) -> list[Candidate]:
    """Per-channel sensor_offset and sensor_lag candidates (when the profile has them off).
    They re-use the base run (no new plant simulation); starting points in closed form."""
    vals = prob.profile.values
    out = []
    r = prob.train_rows
    for j, c in enumerate(prob.channels):
        s = prob.specs[j]
        if vals.get("effects.sensor_offset.on", 0.0) < 0.5:
            y, x = prob.meas[r, j], Y_base[r, j]
            ok = np.isfinite(y) & np.isfinite(x)
            g0, o0 = 1.0, 0.0
            if ok.sum() > 3 and np.std(x[ok]) > 0:
                g0, o0 = np.polyfit(x[ok], y[ok], 1)
            fs = max(s.full_scale, 10 * s.accuracy)
            g0 = float(min(max(g0, 0.5), 1.5))
            o0 = float(min(max(o0, -fs), fs))
            out.append(Candidate("sensor_offset", [
                FitParam(f"effects.sensor_offset.{c}.offset", -fs, fs, False, o0, s.unit),
                FitParam(f"effects.sensor_offset.{c}.gain", 0.5, 1.5, False, g0, "-")],
                channel=c, kind="sensor", fixed={}))
        if vals.get("effects.sensor_lag.on", 0.0) < 0.5:
            out.append(Candidate("sensor_lag", [
                FitParam(f"effects.sensor_lag.{c}.tau", max(prob.dt_s / 20, 1e-5), 2.0, True,
                         max(3 * prob.dt_s, 0.01), "s")], channel=c, kind="sensor"))
    return out


# --------------------------------------------------------------------------------------------
# effect shapes: a friction fitted as its parts, each part kept only where the data support it

@dataclass(frozen=True)
class ShapePart:
    """One part of an effect's law. ``params``: (name, lo, hi, log) of the effect's
    parameters that make the part; the part is absent when they take the catalogue's
    defaults (for a force, 0), so a part the data do not support is left out at its
    default, not fitted to a bound."""
    name: str
    params: tuple
    seed: tuple = ()        # (param, from param, factor): start of the full fit where the
                            # effect's usual fit has no value for it
    inverse: bool = False   # the part's size is 1/(its first parameter), absent as that
                            # parameter grows (pressure_friction's v_ref): its size is above
                            # zero where the parameter's 95 % upper limit is finite and
                            # inside the fit range


# The parts of cylinder_friction's law F = b*v + tanh(v/v_eps)*(Fc + Fs*exp(-(v/vs)^2)).
# Forces and the viscous coefficient are fitted linearly from 0 (0 is the part absent and a
# reachable value, which a log10 parameter never reaches); the Stribeck velocity in log10
# over [3 mm/s, 0.5 m/s]: below a few v_eps (1 mm/s) the hump merges with the sign's own
# ramp, above 0.5 m/s (beyond the rigs' piston speeds) it is a second Coulomb term.
SHAPES = {
    "cylinder_friction": (
        ShapePart("coulomb", (("Fc", 0.0, 1e6, False),)),
        ShapePart("stribeck", (("Fs", 0.0, 1e6, False), ("vs", 3e-3, 0.5, True)),
                  seed=(("Fs", "Fc", 0.2),)),
        ShapePart("viscous", (("b", 0.0, 1e7, False),)),
    ),
    # pressure_friction's F = F_p*(v/v_ref + f_c*tanh(v/v_eps)), F_p the seals' pressure
    # force: a Coulomb part (f_c, linear from 0, absent) and a viscous part 1/v_ref, absent at
    # the catalogue's v_ref = 1e9 m/s and fitted in log10 over [1 cm/s, 1000 km/s] (the
    # upper end a viscous force below 1e-6 of the pressure force at the rigs' speeds). The
    # law has no Stribeck term.
    "pressure_friction": (
        ShapePart("coulomb", (("f_c", 0.0, 0.5, False),)),
        ShapePart("viscous", (("v_ref", 1e-2, 1e6, True),), inverse=True),
    ),
}


def sign_smoothing(prob, effect: str, base: dict) -> dict | None:
    """The smoothing of a friction's sign at zero velocity, tanh(v/v_eps), as the shape fit
    holds it (stated, not fitted): the value the model runs with and where it comes from
    (the profile's leaf, an earlier round, or the catalogue's default). A fitted v_eps
    would trade with the Stribeck velocity and the breakaway force at every start and stop
    the data carry; held, a fitted vs within a few v_eps of it is flagged instead."""
    full = f"effects.{effect}.v_eps"
    if full not in prob.model.params:
        return None
    decl = next((q for q in CATALOGUE[effect].params if q.name == "v_eps"), None)
    if full in base:
        value, source = float(base[full]), "held at an earlier round's value"
    elif full in prob.profile.sources:
        value = float(prob.profile.values[full])
        source = f"held at the profile's value ({prob.profile.sources[full]})"
    else:
        value = float(prob.profile.values.get(full, decl.default))
        source = "held at the catalogue's default (plant.effects: numerical regularisation)"
    return {"param": full.removeprefix("effects."), "value": value, "unit": "m/s",
            "fitted": False, "source": source}


def shape_candidate(model, effect: str, parts, start: dict, kind: str = "plant") -> Candidate:
    """A candidate of ``effect`` with only the named ``parts`` fitted (starting at
    ``start``, full parameter names, SI); the other parts fixed at the catalogue's defaults
    (absent). ``kind`` is the candidate's it shapes (a re-fit of the profile's own effect
    stays one)."""
    defaults = {f"effects.{effect}.{p.name}": p.default for p in CATALOGUE[effect].params}
    params, fixed = [], {}
    for part in SHAPES[effect]:
        for pname, lo, hi, log in part.params:
            full = f"effects.{effect}.{pname}"
            if part.name in parts:
                unit = model.params.get(full).unit if full in model.params else ""
                v = start.get(full, defaults[full])
                params.append(FitParam(full, lo, hi, log, min(max(v, lo), hi), unit))
            else:
                fixed[full] = defaults[full]
    spec = PLANT_SPECS.get(effect, {})
    return Candidate(effect, params, fixed=fixed, strength_exp=spec.get("strength_exp"),
                     grid_step=spec.get("grid_step", 1.0), kind=kind)


def shape_start(effect: str, values: dict) -> dict:
    """Start of the full shape fit from a fit of the effect's usual parameters (``values``,
    full names, SI): those it fitted, each part's ``seed`` (a share of a fitted value: a
    part started at 0 would start on its bound), the catalogue's defaults for the rest."""
    out = {f"effects.{effect}.{p.name}": p.default for p in CATALOGUE[effect].params}
    out.update({k: v for k, v in values.items() if k in out})
    for part in SHAPES[effect]:
        for pname, src, factor in part.seed:
            if f"effects.{effect}.{pname}" not in values:
                out[f"effects.{effect}.{pname}"] = factor * out[f"effects.{effect}.{src}"]
    return out
