"""Tables 4 and 5 of Rudzki 2025 (wheel loader boom), measured beside ours.

Table 4 (Group I, 12 cases G1..G3 x S1..S4): dp1 = p1 - p2, dp2 = p2 - p3 during the lift,
v1 / v2 piston speed lifting / lowering, Q1 / Q2 cylinder flow lifting / lowering.

Our numbers come from the steady-state solution of the plant's own component equations
(``plant.rigs.wheel_loader.steady_state``; tests/test_wheel_loader_steady.py shows that the
dynamic plant settles to it) at mid stroke. What is calibrated (what the paper does not give):

- the spool opening u_j of each opening S1..S4 and the pump setting c_j of each opening
  (fraction of 64 L/min): the paper "numerically changed the pump flow in the model" per case
  to obtain the measured speeds; here one value per opening, shared by the three loads;
- the valve's land areas P->A and A->T (the open-centre gallery's area and closing point
  are assumed, see the profile);
- hose L1 length, hose L2 length and bore, the cylinder-port fitting bore;
- the piston diameter (the paper gives none; Q/v carries it);
- the loads G1..G3 (mass in the bucket).

That is 18 parameters for 72 numbers (``n_calibrated`` in the summary). The error is
reported by leave-one-case-out cross-validation: fit on 11 cases, predict the 12th
(``ours``), for each case.

Table 5 (Group II, step lowering at G1..G3): T, omega = 2 pi/T, logarithmic decrement,
zeta = d/sqrt(4 pi^2 + d^2), extracted from the simulated p3 trace after a pulse lowering as
one would from a measurement (a least-squares damped sine, ``extract_oscillation``). The
loads and the hydraulic parameters are those of the 12-case Table 4 fit. Damping model: the
seal friction proportional to the cap chamber's pressure force (effect ``pressure_friction``
with form = cap_only, the paper's eta_mh made velocity dependent) replaces the profile's
constant friction (nominal = replaced, ``T5_FRICTION``): with it the damping ratio rises with
the load, as measured; with both chambers' pressure forces (form = both_chambers, reported
beside as ``damping_forms``, keys ``w_rod_0_cap_chamber`` and ``w_rod_1_both_chambers``) it
is about flat, and a constant viscous or Coulomb friction gives a zeta that falls with the load. The
form was chosen among five on G1 and G3 (docs/analysis.md). Calibrated on
Table 5: the extra hydraulic compliance E_extra (``fluid_compliance``: hose flexibility, as
the paper tuned "flexibility of hoses") on G2's T, and the friction's v_ref on G2's zeta.
G2's T, omega, decrement and zeta are therefore fitted, not evidence; G1's and G3's are
predictions (of a form chosen on them, for the decrement and zeta).

What sets the period (``period`` in the summary): the paper's Ec alone, the tyres
(base_compliance) with an assumed and with a fitted (on G2's T) stiffness, the calibrated
compliance, both; the loads the measured periods imply, and the predictions with those
loads (a sensitivity, since Table 4 hardly identifies the loads).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq, curve_fit, least_squares, minimize, minimize_scalar

from hil.analysis.metrics import indices
from hil.profiles import load_profile
from plant.rigs import wheel_loader as wl

CASES = ("1A", "1B", "1C", "1D", "2A", "2B", "2C", "2D", "3A", "3B", "3C", "3D")
COLS = ("dp1", "dp2", "v1", "v2", "Q1", "Q2")
UNITS = {"dp1": "bar", "dp2": "bar", "v1": "mm/s", "v2": "mm/s", "Q1": "L/min", "Q2": "L/min"}
# Rudzki 2025 Table 4
T4 = {"1A": (1.60, 1.25, 8.13, 8.96, 2.18, 2.33), "1B": (5.30, 1.60, 10.79, 10.78, 3.95, 3.91),
      "1C": (8.60, 4.20, 37.39, 40.26, 11.52, 12.48), "1D": (19.40, 13.80, 101.58, 60.76, 34.02, 21.02),
      "2A": (2.20, 1.40, 7.73, 8.89, 2.24, 2.78), "2B": (6.80, 1.82, 9.72, 10.29, 3.72, 4.38),
      "2C": (10.90, 4.60, 36.63, 42.02, 11.60, 13.06), "2D": (25.70, 14.00, 99.08, 60.93, 34.18, 21.08),
      "3A": (2.80, 1.60, 7.59, 8.64, 2.20, 3.30), "3B": (7.80, 2.14, 9.81, 10.23, 3.29, 4.96),
      "3C": (12.20, 5.26, 36.95, 44.45, 11.04, 14.89), "3D": (28.10, 15.20, 101.36, 61.79, 33.95, 22.85)}
# Rudzki 2025 Table 7: the paper's mean absolute error of its own simulated dp1, dp2 traces [bar]
T7_DP = {"1A": (3.56, 1.24), "1B": (10.34, 0.58), "1C": (5.40, 3.80), "1D": (3.69, 1.61),
         "2A": (0.59, 2.09), "2B": (2.04, 0.97), "2C": (1.13, 5.81), "2D": (0.72, 2.51),
         "3A": (1.50, 2.91), "3B": (6.20, 1.34), "3C": (3.33, 7.01), "3D": (2.02, 3.10)}
# Rudzki 2025 Table 5 and Table 8 (the paper's mean absolute error of T, omega, d, zeta)
T5 = {"G1": (0.32, 19.63, 0.81, 0.13), "G2": (0.40, 15.70, 0.85, 0.13), "G3": (0.45, 13.96, 0.88, 0.14)}
T8 = {"G1": (0.06, 2.01, 0.04, 0.01), "G2": (0.06, 6.16, 0.08, 0.01), "G3": (0.07, 1.20, 0.15, 0.03)}
T5_COLS = ("T", "omega", "log_decrement", "zeta")
T5_UNITS = {"T": "s", "omega": "1/s", "log_decrement": "-", "zeta": "-"}

PUMP_TEST = 34.0 / 64.0      # pump setting of the Table 5 and Table 9 tests
# Table 5's damping model: the seal friction proportional to the cap chamber's pressure
# force (effect pressure_friction, form = cap_only, v_ref calibrated here on G2's zeta)
# replaces the profile's constant friction (nominal = replaced; the profile's
# cylinder_friction switched off, which that choice excludes); the form with both chambers
# (form = both_chambers) is reported beside. Choices, not numbers: (effect, option) -> choice.
T5_FRICTION = {("pressure_friction", "form"): "cap_only",
               ("pressure_friction", "nominal"): "replaced"}
T5_OFF = ("cylinder_friction",)
# the machine on its tyres, for the period study of Table 5 only (assumed, not fitted):
TYRE_K = 400e3               # N/m, front tyres' vertical stiffness
TYRE_C = 10e3                # N*s/m

# calibrated parameters of Table 4: name, initial guess, lower, upper (SI)
FIT = (
    ("S1", 0.5, 0.06, 1.0), ("S2", 0.5, 0.06, 1.0), ("S3", 0.5, 0.06, 1.0), ("S4", 1.0, 0.06, 1.0),
    ("c1", 2.6 / 64, 0.005, 1.0), ("c2", 4.2 / 64, 0.005, 1.0), ("c3", 12.5 / 64, 0.005, 1.0),
    ("c4", 34.5 / 64, 0.005, 1.0),
    ("valve.a_PA", 14e-6, 1e-7, 5e-4), ("valve.a_AT", 5e-6, 1e-7, 5e-4),
    ("line.L1.L", 1.5, 0.3, 8.0), ("line.L2.L", 2.0, 0.3, 8.0), ("line.L2.D", 10e-3, 5e-3, 25e-3),
    ("fitting.D", 8e-3, 1.5e-3, 40e-3), ("cyl.D", 60e-3, 40e-3, 90e-3),
    ("G1", 100.0, 0.0, 2500.0), ("G2", 500.0, 0.0, 2500.0), ("G3", 900.0, 0.0, 2500.0),
)
FIT_NAMES = tuple(f[0] for f in FIT)
N_FIT = len(FIT)


def base_vector(profile) -> np.ndarray:
    return profile.param_vector()


def _apply(p0: np.ndarray, th: np.ndarray) -> np.ndarray:
    p = p0.copy()
    for k, n in enumerate(FIT_NAMES):
        if "." in n:
            p[wl.SPEC.index(n)] = th[k]
    return p


def predict_t4(p0: np.ndarray, th: np.ndarray, cases=CASES) -> np.ndarray:
    """Rows (dp1 bar, dp2 bar, v1 mm/s, v2 mm/s, Q1 L/min, Q2 L/min) for the cases."""
    p = _apply(p0, th)
    x = 0.5 * p[wl.SPEC.index("cyl.stroke")]
    out = np.zeros(7)
    rows = []
    for c in cases:
        j = "ABCD".index(c[1])
        p[wl.SPEC.index("load.m")] = th[FIT_NAMES.index("G" + c[0])]
        u, cp = th[j], th[4 + j]
        wl.steady_state(p, u, cp, x, out)
        r = [(out[0] - out[1]) / 1e5, (out[1] - out[2]) / 1e5, out[4] * 1e3, 0.0, out[5] * 6e4, 0.0]
        wl.steady_state(p, -u, cp, x, out)
        r[3] = -out[4] * 1e3
        r[5] = -out[5] * 6e4
        rows.append(r)
    return np.array(rows)


def _resid(th, p0, cases, meas):
    m = predict_t4(p0, th, cases)
    return np.concatenate([((m[:, :2] - meas[:, :2]) / 1.5).ravel(),
                           ((m[:, 2:] - meas[:, 2:]) / meas[:, 2:] / 0.05).ravel()])


def _starts():
    x0 = np.array([f[1] for f in FIT])
    x1 = x0.copy()
    for k, n in enumerate(FIT_NAMES):       # a second, smaller-valve start
        if n in ("S1", "S2", "S3"):
            x1[k] = 0.3
        if n == "line.L2.D":
            x1[k] = 8e-3
    return (x0, x1)


def fit_t4(p0: np.ndarray, cases=CASES):
    """Least squares on the given cases (dp in units of 1.5 bar, the rest relative in units of
    5 %), from two fixed starts; returns the best parameter vector."""
    meas = np.array([T4[c] for c in cases])
    lo = np.array([f[2] for f in FIT])
    hi = np.array([f[3] for f in FIT])
    best = None
    for x0 in _starts():
        sol = least_squares(_resid, x0, bounds=(lo, hi), args=(p0, cases, meas),
                            x_scale=np.maximum(np.abs(x0), 1e-3 * (hi - lo)), max_nfev=300)
        if best is None or sol.cost < best.cost:
            best = sol
    return best.x


def q_v_floor() -> dict:
    """The data's own consistency of Q and v (Table 4): a model with Q = A v + l (A one area
    for all cases, l a leak per load, l = 0 for a rigid leak-free cylinder, or a leak that
    grows with the load: 0 <= l1 <= l2 <= l3) can at best reach, per case, the smaller of
    |A v + l - Q|/Q and |A v + l - Q|/(A v) as err(Q) + err(v). Returned: the minimum over A
    (and l) of the mean over the 12 cases of that sum, for lifting and lowering. Both columns
    within 0.05 need the sum <= 0.10."""
    M = np.array([T4[c] for c in CASES])
    g = np.array([int(c[0]) - 1 for c in CASES])
    out = {}
    for lab, (Q, v) in {"lift": (M[:, 4], M[:, 2]), "lower": (M[:, 5], M[:, 3])}.items():
        Av = v * 60.0 / 1e4                       # L/min per cm^2 of area
        def f(x, leak):
            l = np.cumsum(np.asarray(x[1:]) ** 2) if leak else np.zeros(3)
            r = x[0] * Av + l[g] - Q
            return float(np.mean(np.minimum(np.abs(r) / Q, np.abs(r) / (x[0] * Av))))
        res = {}
        for leak in (False, True):
            best = None
            for A0 in (45.0, 50.0, 55.0, 60.0):
                for s0 in ((0.1, 0.5, 1.0) if leak else (0.0,)):
                    x0 = [A0, s0, s0, s0] if leak else [A0]
                    sol = minimize(f, x0, args=(leak,), method="Nelder-Mead",
                                   options=dict(xatol=1e-7, fatol=1e-10, maxiter=40000))
                    if best is None or sol.fun < best.fun:
                        best = sol
            key = "load_growing_leak" if leak else "rigid_leak_free"
            res[key] = {"mean_err_Q_plus_err_v": float(best.fun), "A_cm2": float(best.x[0])}
            if leak:
                res[key]["leak_L_min"] = [float(v) for v in np.cumsum(best.x[1:] ** 2)]
        out[lab] = res
    return out


def shared_flow_floor(n_w: int = 41) -> dict:
    """What a model of the issue's calibration scheme can reach on the lifting pair (Q1, v1):
    one flow per opening shared by the three loads (the pump setting c_j and spool u_j are
    per opening), one piston area for all cases, no leak (the lifting Q/v has no load trend),
    so Q1 = q_j and v1 = q_j / A. Fitted by weighted least squares of the relative errors,
    w (err Q)^2 + (1 - w) (err v)^2, the q_j in closed form (a weighted mean) and A by a
    bounded 1-D search; w is swept and the one that makes the larger of the two mean errors
    smallest is reported, in sample and by leave-one-case-out (fit on 11, predict the 12th).
    Beside it, the per-column floor if Q1 and v1 were each one value per opening with no tie
    between them (a different area per opening): their leave-one-out error from the other two
    loads' mean."""
    Q = np.array([[T4[f"{g}{j}"][4] for j in "ABCD"] for g in "123"])          # L/min
    v = np.array([[T4[f"{g}{j}"][2] for j in "ABCD"] for g in "123"]) * 0.006  # L/min per cm^2

    def fit(keep, w):
        def q_of(A):
            wq, wv = w / Q ** 2, (1 - w) / (A * v) ** 2
            num = np.where(keep, wq * Q + wv * A * v, 0.0).sum(axis=0)
            return num / np.where(keep, wq + wv, 0.0).sum(axis=0)

        def cost(A):
            q = q_of(A)
            r = w * ((q - Q) / Q) ** 2 + (1 - w) * ((q / A - v) / v) ** 2
            return float(np.where(keep, r, 0.0).sum())
        A = minimize_scalar(cost, bounds=(30.0, 90.0), method="bounded",
                            options={"xatol": 1e-6}).x
        return q_of(A), A

    def errs(q, A):
        return np.abs(q - Q) / Q, np.abs(q / A - v) / v
    best_in = best_cv = None
    for w in np.linspace(0.05, 0.95, n_w):
        q, A = fit(np.ones(Q.shape, bool), w)
        eq, ev = errs(q, A)
        cand = (max(eq.mean(), ev.mean()), float(w), float(eq.mean()), float(ev.mean()), float(A))
        best_in = cand if best_in is None or cand < best_in else best_in
        cq, cv = [], []
        for i in range(3):
            for j in range(4):
                keep = np.ones(Q.shape, bool)
                keep[i, j] = False
                q, A = fit(keep, w)
                eq, ev = errs(q, A)
                cq.append(eq[i, j])
                cv.append(ev[i, j])
        cand = (max(np.mean(cq), np.mean(cv)), float(w), float(np.mean(cq)), float(np.mean(cv)))
        best_cv = cand if best_cv is None or cand < best_cv else best_cv
    free = {}
    for name, x in (("Q1", Q), ("v1", v)):
        loo = [abs(x[i, j] - 0.5 * (x[:, j].sum() - x[i, j])) / x[i, j] for i in range(3) for j in range(4)]
        free[name] = float(np.mean(loo))
    return {"in_sample": {"w": best_in[1], "err_Q1": best_in[2], "err_v1": best_in[3], "A_cm2": best_in[4]},
            "loo": {"w": best_cv[1], "err_Q1": best_cv[2], "err_v1": best_cv[3]},
            "loo_one_value_per_opening_per_column": free}


def _summary(measured: np.ndarray, ours: np.ndarray) -> dict:
    out = {}
    for k, c in enumerate(COLS):
        ix = indices(measured[:, k], ours[:, k])
        out[c] = {"mae": ix["mae"], "mean_rel": ix["mean_rel"], "k_ps": ix["k_ps"], "unit": UNITS[c]}
    return out


def flow_only_floor(col: int = 0) -> dict:
    """What any model in which the column (default dp1) depends on the opening and the flow
    alone can reach, from the data: at each opening S1..S4 the three loads pass nearly the same
    flow (Table 4), so such a model gives one value per opening. In sample its best MAE is the
    mean absolute deviation from the per-opening median; leave-one-case-out it predicts the
    held case from the other two loads (their mean). [bar]"""
    ins, cv = [], []
    for j in "ABCD":
        x = np.array([T4[f"{g}{j}"][col] for g in "123"])
        ins.extend(np.abs(x - np.median(x)))
        cv.extend(abs(x[i] - 0.5 * (x.sum() - x[i])) for i in range(3))
    return {"in_sample_mae": float(np.mean(ins)), "loo_mae": float(np.mean(cv))}


def table_4(profile, progress=print):
    p0 = base_vector(profile)
    meas = np.array([T4[c] for c in CASES])
    progress("table_4: fit on all 12 cases ...")
    th_all = fit_t4(p0)
    insample = predict_t4(p0, th_all)
    held = np.zeros_like(meas)
    for i, c in enumerate(CASES):
        progress(f"table_4: leave-one-case-out, predicting {c} ...")
        train = tuple(x for x in CASES if x != c)
        th = fit_t4(p0, train)
        held[i] = predict_t4(p0, th, (c,))[0]
    rows = []
    for i, c in enumerate(CASES):
        for k, col in enumerate(COLS):
            r = {"name": f"{c}.{col}", "unit": UNITS[col], "measured": float(meas[i, k]),
                 "paper": None, "ours": float(held[i, k]), "in_sample": float(insample[i, k])}
            r["paper_mean_abs_err"] = T7_DP[c][k] if k < 2 else None
            rows.append(r)
    qv = [166.667 * T4[c][4] / T4[c][2] for c in CASES] + [166.667 * T4[c][5] / T4[c][3] for c in CASES]
    A_cap = math.pi / 4 * th_all[FIT_NAMES.index("cyl.D")] ** 2
    n_cyl = float(p0[wl.SPEC.index("cyl.n")])
    extra = {
        "cv": "leave-one-case-out (fit on 11, predict the 12th), 12 folds",
        "n_calibrated": N_FIT,
        "calibrated": {n: float(v) for n, v in zip(FIT_NAMES, th_all)},
        "cv_summary": _summary(meas, held),
        "in_sample_summary": _summary(meas, insample),
        "measured_Q_over_v_cm2": {"min": min(qv), "max": max(qv), "lift": qv[:12], "lower": qv[12:]},
        "model_Q_over_v_cm2": n_cyl * A_cap * 1e4,
        "flow_only_floor_bar": {"dp1": flow_only_floor(0), "dp2": flow_only_floor(1)},
        "q_v_floor": q_v_floor(),
        "shared_flow_floor": shared_flow_floor(),
    }
    return rows, extra, th_all


# ----------------------------------------------------------------------------- Table 5
def step_lowering(p: np.ndarray, dt: float, t_pulse=0.3, t_total=4.0, t_start=0.5, u=-1.0):
    """Pulse lowering from mid stroke: valve_cmd = u for t_pulse, then closed. Returns (t, Y)
    at 1 kHz."""
    n_sub = max(1, int(round(1e-3 / dt)))
    n = int(round(t_total / 1e-3))
    U = np.zeros((n, 3))
    U[:, 2] = PUMP_TEST
    k0 = int(round(t_start / 1e-3))
    U[k0:k0 + int(round(t_pulse / 1e-3)), 0] = u
    x = wl.init(p)
    Y = np.zeros((n, wl.N_OUT))
    wl.simulate(x, U, p, 1e-3 / n_sub, n_sub, Y)
    return (np.arange(n) + 1) * 1e-3, Y


def extract_oscillation(t, p3, t_from, window=2.5):
    """T, omega, log decrement and zeta from a pressure trace after t_from, as from a
    measurement: the damped oscillation is fitted by least squares with
    A exp(-sigma t) cos(w_d t + phi) + C + D t over ``window`` seconds (start value of w_d
    from the spectrum's peak). T = 2 pi / w_d, omega = 2 pi / T, log decrement
    d = sigma T, zeta = d / sqrt(4 pi^2 + d^2). Returns None if no oscillation is found."""
    k = (t > t_from) & (t < t_from + window)
    tt = t[k] - t_from
    s = (p3[k] - np.mean(p3[k])) / 1e5
    if len(s) < 50 or np.std(s) < 1e-6:
        return None
    spec = np.abs(np.fft.rfft((s - np.polyval(np.polyfit(tt, s, 1), tt)) * np.hanning(len(s))))
    f = np.fft.rfftfreq(len(s), tt[1] - tt[0])
    spec[f < 0.5] = 0.0
    w0 = 2 * math.pi * f[int(np.argmax(spec))]

    def model(x, A, sig, w, ph, C, D):
        return A * np.exp(-sig * x) * np.cos(w * x + ph) + C + D * x

    best = None
    for ph0 in (0.0, math.pi / 2, math.pi, -math.pi / 2):
        try:
            popt, _ = curve_fit(model, tt, s, p0=(np.max(np.abs(s)), 0.2 * w0 / (2 * math.pi) * 2, w0, ph0, 0.0, 0.0),
                                maxfev=4000)
        except Exception:
            continue
        r = float(np.sum((model(tt, *popt) - s) ** 2))
        if popt[2] > 0 and popt[1] > 0 and (best is None or r < best[0]):
            best = (r, popt)
    if best is None:
        return None
    sig, w = best[1][1], best[1][2]
    T = 2 * math.pi / w
    d = sig * T
    return {"T": T, "omega": 2 * math.pi / T, "log_decrement": d,
            "zeta": d / math.sqrt(4 * math.pi ** 2 + d * d)}


def _osc(p, dt):
    t, Y = step_lowering(p, dt)
    return extract_oscillation(t, Y[:, 2], 0.5 + 0.3 + 0.02)


def table_5(profile, th_all, progress=print):
    p0 = _apply(base_vector(profile), th_all)
    dt = profile.dt
    I = wl.SPEC.index
    loads = {g: float(th_all[FIT_NAMES.index(g)]) for g in ("G1", "G2", "G3")}

    def vec(g, E, cv, base_on=0.0, fc_on=1.0, k=TYRE_K, c=TYRE_C, L=None, form=None):
        p = p0.copy()
        p[I("load.m")] = (L or loads)[g]
        p[I("effects.fluid_compliance.on")] = fc_on
        p[I("effects.fluid_compliance.E_extra")] = E
        choices = dict(T5_FRICTION)
        if form is not None:
            choices[("pressure_friction", "form")] = form
        for (eff, opt), choice in choices.items():
            p[I(f"effects.{eff}.{opt}")] = wl.SPEC.option_code(eff, opt, choice)
        for eff in T5_OFF:
            p[I(f"effects.{eff}.on")] = 0.0
        p[I("effects.pressure_friction.on")] = 1.0
        p[I("effects.pressure_friction.v_ref")] = 1.0 / cv
        p[I("effects.base_compliance.on")] = base_on
        p[I("effects.base_compliance.k")] = k
        p[I("effects.base_compliance.c")] = c
        return p

    def _T_at(p):
        o = _osc(p, dt)
        return o["T"] if o else 10.0

    def _z_at(p):
        o = _osc(p, dt)
        return o["zeta"] if o else 1.0

    def T_of(E, cv):
        o = _osc(vec("G2", E, cv), dt)
        return o["T"] if o else 10.0

    def z_of(E, cv):
        o = _osc(vec("G2", E, cv), dt)
        return o["zeta"] if o else 1.0

    progress("table_5: calibrating E_extra on G2.T and the pressure friction c_v on G2.zeta ...")
    def root(f, lo, hi):
        try:
            return math.exp(brentq(f, math.log(lo), math.log(hi), xtol=1e-3)), True
        except ValueError:          # no sign change: the target is outside what the range gives
            flo, fhi = f(math.log(lo)), f(math.log(hi))
            return (lo if abs(flo) < abs(fhi) else hi), False

    E, cv = 100e6, 0.5
    ok = True
    for _ in range(3):
        E, ok1 = root(lambda lE: T_of(math.exp(lE), cv) - T5["G2"][0], 2e7, 3e9)
        cv, ok2 = root(lambda lc: z_of(E, math.exp(lc)) - T5["G2"][3], 1e-3, 10.0)
        ok = ok1 and ok2
    rows = []
    preds = {}
    for g in ("G1", "G2", "G3"):
        o = _osc(vec(g, E, cv), dt)
        preds[g] = o
        for k, col in enumerate(T5_COLS):
            rows.append({"name": f"{g}.{col}", "unit": T5_UNITS[col], "measured": T5[g][k],
                         "paper": None, "ours": (o[col] if o else None),
                         "calibrated_on_this": g == "G2",
                         "paper_mean_abs_err": T8[g][k]})
    # what sets the period: hydraulic stiffness with the paper's Ec alone; + tyres; ours;
    # and the tyres alone with their stiffness fitted on G2.T instead of E_extra
    progress("table_5: what sets the period (Ec alone, tyres, tyre stiffness fitted on G2.T) ...")
    def T_tyre(k):
        o = _osc(vec("G2", 1e12, cv, base_on=1.0, fc_on=0.0, k=k), dt)
        return o["T"] if o else 10.0
    # bracket on the branch where the extracted p3 period is the body-on-tyres mode (above
    # about 7e5 N/m the damped-sine fit locks onto the fast hydraulic mode instead)
    k_fit, ok_k = root(lambda lk: T_tyre(math.exp(lk)) - T5["G2"][0], 2e5, 7e5)
    period = {}
    for g in ("G1", "G2", "G3"):
        o_ec = _osc(vec(g, 1e12, cv, base_on=0.0, fc_on=0.0), dt)
        o_ty = _osc(vec(g, 1e12, cv, base_on=1.0, fc_on=0.0), dt)
        o_tf = _osc(vec(g, 1e12, cv, base_on=1.0, fc_on=0.0, k=k_fit), dt)
        o_both = _osc(vec(g, E, cv, base_on=1.0, fc_on=1.0), dt)
        period[g] = {"T_hydraulic_Ec_only_s": o_ec["T"] if o_ec else None,
                     "T_Ec_plus_tyres_s": o_ty["T"] if o_ty else None,
                     "T_tyres_k_fitted_on_G2_s": o_tf["T"] if o_tf else None,
                     "zeta_tyres_k_fitted_on_G2": o_tf["zeta"] if o_tf else None,
                     "T_calibrated_compliance_s": preds[g]["T"] if preds[g] else None,
                     "T_calibrated_compliance_plus_tyres_s": o_both["T"] if o_both else None,
                     "load_kg": loads[g]}
    period["tyre_k_fitted_on_G2_T_N_per_m"] = k_fit
    period["tyre_k_fit_converged"] = ok_k
    # the loads the measured periods imply if T^2 is proportional to the inertia about the
    # boom pivot (a linear spring that does not depend on the load), G1 from Table 4
    J1 = float(p0[I("boom.J")] + loads["G1"] * p0[I("load.R")] ** 2)
    period["loads_implied_by_T_kg"] = {
        g: (J1 * (T5[g][0] / T5["G1"][0]) ** 2 - float(p0[I("boom.J")])) / float(p0[I("load.R")]) ** 2
        for g in ("G1", "G2", "G3")}
    # sensitivity (not the reported figures): Table 4 hardly identifies the loads; with the
    # loads the periods imply (T then agrees by construction), recalibrate E_extra and c_v on
    # G2 as above and see what the damping predictions become; and what Table 4's fit costs
    # with those loads held
    progress("table_5: sensitivity to the loads (those the measured periods imply) ...")
    LT = {g: max(0.0, v) for g, v in period["loads_implied_by_T_kg"].items()}
    ET, cvT = E, cv
    for _ in range(2):
        ET, _ok = root(lambda lE: _T_at(vec("G2", math.exp(lE), cvT, L=LT)) - T5["G2"][0], 2e7, 3e9)
        cvT, _ok = root(lambda lc: _z_at(vec("G2", ET, math.exp(lc), L=LT)) - T5["G2"][3], 1e-3, 10.0)
    sens = {"loads_kg": LT, "E_extra_Pa": ET, "v_ref_m/s": 1.0 / cvT}
    for g in ("G1", "G2", "G3"):
        o = _osc(vec(g, ET, cvT, L=LT), dt)
        sens[g] = {c: (o[c] if o else None) for c in T5_COLS}
    p4 = base_vector(profile)
    meas4 = np.array([T4[c] for c in CASES])
    lo = np.array([f[2] for f in FIT])
    hi = np.array([f[3] for f in FIT])
    x = np.array(th_all, dtype=float)
    for g in ("G1", "G2", "G3"):
        j = FIT_NAMES.index(g)
        lo[j], hi[j], x[j] = LT[g], LT[g] + 1e-6, LT[g] + 5e-7
    sol = least_squares(_resid, x, bounds=(lo, hi), args=(p4, CASES, meas4),
                        x_scale=np.maximum(np.abs(x), 1e-3 * (hi - lo)), max_nfev=300)
    c_free = 0.5 * float(np.sum(_resid(np.asarray(th_all), p4, CASES, meas4) ** 2))
    sens["table_4_cost_free_loads"] = c_free
    sens["table_4_cost_loads_held"] = float(sol.cost)
    period["sensitivity_loads_from_T"] = sens
    summ = _predicted_errors(preds)
    # the damping form beside: the seals pressed by both chambers' pressure forces
    # (form = both_chambers), its v_ref calibrated on G2's zeta in the same way, E_extra as above
    progress("table_5: the damping form with both chambers' pressure forces ...")
    both = "both_chambers"
    cv1, ok_1 = root(lambda lc: _z_at(vec("G2", E, math.exp(lc), form=both)) - T5["G2"][3], 1e-3, 10.0)
    preds1 = {g: _osc(vec(g, E, cv1, form=both), dt) for g in ("G1", "G2", "G3")}
    forms = {"w_rod_0_cap_chamber": _damping_form(1.0 / cv, ok, preds),
             "w_rod_1_both_chambers": _damping_form(1.0 / cv1, ok_1, preds1)}
    extra = {"calibrated": {"effects.fluid_compliance.E_extra_Pa": E,
                            "effects.pressure_friction.v_ref_m/s": 1.0 / cv,
                            "fitted_numbers": ["G2.T (and so G2.omega)", "G2.zeta (and so G2.log_decrement)"],
                            "calibration_converged": ok,
                            "loads_kg_from_table_4": loads},
             "summary": summ, "period": period, "damping_forms": forms}
    return rows, extra


def _damping_form(v_ref: float, converged: bool, preds: dict) -> dict:
    """One damping form's calibrated v_ref, its decrement and zeta at G1..G3, and the errors
    of the predicted G1 and G3."""
    cols = ("log_decrement", "zeta")
    return {"v_ref_m/s": v_ref, "calibration_converged": converged,
            "predicted": _predicted_errors(preds, cols),
            **{g: {c: (o[c] if o else None) for c in cols} for g, o in preds.items()}}


def _predicted_errors(preds: dict, cols=T5_COLS) -> dict:
    """Mean relative and absolute error of the predicted loads G1 and G3 (G2 is calibrated)."""
    out = {}
    for col in cols:
        k = T5_COLS.index(col)
        meas = np.array([T5[g][k] for g in ("G1", "G3")])
        ours = np.array([preds[g][col] if preds[g] else np.nan for g in ("G1", "G3")])
        out[col] = {"mean_rel_predicted_G1_G3": float(np.mean(np.abs((meas - ours) / meas))),
                    "mae_predicted_G1_G3": float(np.mean(np.abs(meas - ours)))}
    return out


def build(calibrate: bool = False) -> dict:
    """Tables 4 and 5 with profiles/wheel_loader.yaml. ``calibrate`` changes nothing here:
    both tables are fits already (the 18 parameters of Table 4, E_extra and v_ref of Table 5)."""
    prof = load_profile("wheel_loader")
    rows4, extra4, th_all = table_4(prof)
    rows5, extra5 = table_5(prof, th_all)
    return {"table_4": rows4, "table_5": rows5,
            "_table_4_summary": extra4, "_table_5_summary": extra5}
