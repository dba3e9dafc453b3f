"""Minav 2011 reproduced: Table I (lifting 920 kg at 3000 rpm) and the Figure 8-9 results.

``build(calibrate=False) -> {"table_I": rows, "forklift_fig_8_9": rows,
"_forklift_fig_8_9_summary": {...}}``; each row is ``{"name", "unit", "measured", "paper",
"ours", "err_ours", "err_paper", "err_unit", "note"}`` with the errors against the
measurement: relative in % for energies and the height (``err_unit`` "%"), the difference in
percentage points for efficiencies ("pt"). ``ours`` is the profile as it is; ``ours_after``
and ``err_after`` the same with the ``no_load_loss`` effect fitted below.

Table I is computed with the profile as it is (its calibrated values are named there, with
the rows they were fitted on); ``hil tables --calibrate`` re-runs the fit (``calibrate``) and
prints the values to write into the profile. The lift cycle (hil.analysis.cycles) is the
paper's acceleration / 3000 rpm / deceleration reference; its constant-speed duration is
chosen so that the fork travels the measured 1.7 m (so the height row matches by
construction, and says so).

The Figure 8-9 points (FIG_POINTS: the values the paper's text states) use the same profile,
payload 0 kg or 920 kg, other speeds, the 10 kW machine through ``variants.cfm112m``. Before:
no calibration beyond Table I's. After: the loop a session gets from ``hil calibrate``, on the
paper's own measurements: the residual (too optimistic at light load and low speed) names
the drive's no-load losses (``no_load_loss``), which are fitted on the training points
(the lifts of the 4.5 kW machine) with Table I matched, and scored on the test points (the
lowerings, and the 10 kW machine), which the fit does not see.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from hil.analysis.cycles import RPM, forklift_lift_cycle
from hil.profiles import Profile, load_profile
from plant.rigs import forklift as F

ROW_DT = 1e-3

# Table I of Minav 2011: (name, unit, measured, simulated by the paper)
TABLE_I = [
    ("height of movement", "m", 1.7, 1.67),
    ("potential energy", "J", 50800.0, 51000.0),
    ("hydraulic energy", "J", 53800.0, 53700.0),
    ("shaft energy (to hydraulic-mechanical conversion)", "J", 68900.0, 67800.0),
    ("motor (electric) energy", "J", 80300.0, 79400.0),
    ("efficiency of the hydraulic part", "%", 94.5, 95.0),
    ("electric motor efficiency", "%", 85.8, 85.4),
    ("efficiency shaft to hydraulic-mechanical", "%", 73.8, 75.2),
    ("hydraulic pump efficiency", "%", 78.1, 80.9),
    ("total lifting efficiency", "%", 63.3, 64.2),
]

# parameter -> Table I row it is calibrated on (the profile's sources say the same)
CALIBRATED = {
    "load.extra": "potential energy (with the height)",
    "valve.dp_nom": "hydraulic energy",
    "pump.Tv": "shaft energy (to hydraulic-mechanical conversion)",
    "conv.U_loss": "motor (electric) energy",
}


def variant(profile: Profile, name: str) -> Profile:
    """The profile with one of its ``variants:`` applied (e.g. ``cfm112m``, the 10 kW PMSM)."""
    return profile.variant(name)


def simulate_cycle(profile: Profile, t, U, overrides: dict | None = None, dt: float | None = None):
    """Run the forklift plant over a cycle; returns (Y, outputs index, p, dt)."""
    dt = dt or profile.dt
    n_sub = int(round(ROW_DT / dt))
    if abs(n_sub * dt - ROW_DT) > 1e-9 * ROW_DT:
        raise ValueError(f"solver.dt {dt} s does not divide the row period {ROW_DT} s")
    p = profile.param_vector(overrides)
    F.SPEC.validate(p, dt)
    x = F.init(p)
    Y = np.zeros((len(t), F.N_OUT))
    F.simulate(x, np.ascontiguousarray(U), p, dt, n_sub, Y)
    return Y, {n: i for i, n in enumerate(F.OUTPUTS)}, p, dt


def energies(Y, O, y0) -> dict:
    """Table I quantities over a run (from the initial output row y0 to the last row)."""
    y = Y[-1]
    d = {n: float(y[O[n]] - y0[O[n]])
         for n in ("E_el", "E_shaft", "E_hyd", "E_pot", "x_fork", "E_no_load")}
    return {"height": d["x_fork"], "E_pot": d["E_pot"], "E_hyd": d["E_hyd"],
            "E_shaft": d["E_shaft"], "E_el": d["E_el"], "E_no_load": d["E_no_load"]}


def lift(profile: Profile, overrides=None, speed_rpm=3000.0, height=1.7, dt=None,
         t_acc=1.0, t_dec=1.0, iterations=3):
    """A full lift from the bottom to ``height`` (constant-speed time found by the secant
    rule on the fork travel). Returns the Table I quantities and the cycle's t_const."""
    p = profile.param_vector(overrides)
    y0 = F.initial_outputs(p)
    v_est = speed_rpm * RPM * profile.values["pump.Vth"] / (2 * math.pi) \
        * profile.values["pump.eta_vol"] / profile.values["cyl.A"]
    tc = [max(height / v_est - 0.5 * (t_acc + t_dec), 0.1)]
    hs = []
    for k in range(iterations):
        t, U = forklift_lift_cycle(speed_rpm=speed_rpm, t_acc=t_acc, t_const=tc[-1],
                                   t_dec=t_dec, t_post=0.05, row_dt=ROW_DT)
        Y, O, _, _ = simulate_cycle(profile, t, U, overrides, dt)
        e = energies(Y, O, y0)
        hs.append(e["height"])
        if abs(e["height"] - height) < 1e-5 * height:
            break
        if len(tc) == 1:
            slope = v_est
        else:
            slope = (hs[-1] - hs[-2]) / (tc[-1] - tc[-2])
        tc.append(tc[-1] + (height - e["height"]) / slope)
    e["t_const"] = tc[len(hs) - 1]
    return e


def lower(profile: Profile, overrides=None, speed_rpm=3000.0, x_start=1.6, x_end=0.1, dt=None,
          t_acc=1.0, t_dec=1.0):
    """Lowering from rest at ``x_start`` (load held by the cylinder) by about x_start - x_end.
    Returns the energies (E_el < 0 when regenerating) and the released potential energy."""
    ov = dict(overrides or {})
    ov["init.x0"] = x_start
    p = profile.param_vector(ov)
    y0 = F.initial_outputs(p)
    eta = profile.values["pump.eta_vol"]
    v_est = speed_rpm * RPM * profile.values["pump.Vth"] / (2 * math.pi) * (2 - eta) \
        / profile.values["cyl.A"]
    t_const = max((x_start - x_end) / v_est - 0.5 * (t_acc + t_dec), 0.1)
    t, U = forklift_lift_cycle(speed_rpm=speed_rpm, t_acc=t_acc, t_const=t_const, t_dec=t_dec,
                               t_post=0.05, row_dt=ROW_DT, lower=True)
    Y, O, _, _ = simulate_cycle(profile, t, U, ov, dt)
    e = energies(Y, O, y0)
    e["released_pe"] = -e["E_pot"]
    e["efficiency"] = -e["E_el"] / e["released_pe"] if e["released_pe"] > 0 else float("nan")
    return e


def table_i_values(e: dict) -> list[float]:
    """Our Table I column from the lift quantities."""
    return [e["height"], e["E_pot"], e["E_hyd"], e["E_shaft"], e["E_el"],
            100 * e["E_pot"] / e["E_hyd"], 100 * e["E_shaft"] / e["E_el"],
            100 * e["E_pot"] / e["E_shaft"], 100 * e["E_hyd"] / e["E_shaft"],
            100 * e["E_pot"] / e["E_el"]]


def _row(name, unit, measured, paper, ours, note=""):
    pct = unit == "%"
    def err(v):
        if v is None or measured is None or (isinstance(v, float) and math.isnan(v)):
            return None
        return (v - measured) if pct else 100.0 * (v - measured) / measured
    return {"name": name, "unit": unit, "measured": measured, "paper": paper, "ours": ours,
            "err_ours": err(ours), "err_paper": err(paper), "err_unit": "pt" if pct else "%",
            "note": note}


def table_i(profile: Profile) -> list[dict]:
    e = lift(profile)
    ours = table_i_values(e)
    rows = []
    for (name, unit, meas, paper), v in zip(TABLE_I, ours):
        note = ""
        if name == "height of movement":
            note = f"matched by construction: constant-speed time {e['t_const']:.3f} s"
        cal = [k for k, r in CALIBRATED.items() if r.startswith(name)]
        if cal:
            note = (note + "; " if note else "") + "calibrated on this row: " + ", ".join(cal)
        rows.append(_row(name, unit, meas, paper, v, note))
    return rows


def fork_speed_to_rpm(profile: Profile, v: float, lowering: bool = False) -> float:
    eta = profile.values["pump.eta_vol"]
    q = v * profile.values["cyl.A"] / ((2 - eta) if lowering else eta)
    return q / (profile.values["pump.Vth"] / (2 * math.pi)) / RPM


# The Figures 8-9 results the paper states in its text (sec. IV; the curves themselves are
# not tabulated): (key, row name, measured %, split). The no-load loss is fitted on the
# lifting points of the 4.5 kW machine ("train") and scored on the lowering points and on the
# 10 kW machine ("test"), which the fit does not see.
FIG_POINTS = [
    ("lift_0kg", "0 kg, gear + 4.5 kW: average lifting efficiency", 55.0, "train"),
    ("lower_0kg", "0 kg, gear + 4.5 kW: average lowering efficiency", 35.0, "test"),
    ("lift_0kg_10kw", "0 kg, gear + 10 kW: minimum lifting efficiency (0.1 m/s)", 35.0, "test"),
    ("lift_920kg", "920 kg, above 0.3 m/s: average lifting efficiency", 60.0, "train"),
    ("lower_920kg", "920 kg, above 0.3 m/s: average lowering efficiency", 55.0, "test"),
]
FIG_SPEEDS = (0.1, 0.15, 0.2)     # m/s: the 0 kg averages, within the gear pump's 3000 rpm
FIG_V_MAX = 0.3                   # m/s: "above 0.3 m/s" (~4000 rpm, the drive's voltage limit)
# Rated powers (Minav 2011 sec. II: the CFM90M 4.5 kW; a 10 kW machine, the CFM112M): the
# 10 kW drive's no-load loss is the 4.5 kW drive's fitted loss scaled by their ratio (assumed:
# no-load losses of a motor and its converter grow with the rating; the paper gives neither).
RATED_W = {"cfm90m": 4500.0, "cfm112m": 10000.0}
NL = "effects.no_load_loss."


def _eta_lift(profile, ov, v):
    e = lift(profile, ov, fork_speed_to_rpm(profile, v), height=1.5)
    return 100 * e["E_pot"] / e["E_el"]


def _eta_lower(profile, ov, v):
    return 100 * lower(profile, ov, fork_speed_to_rpm(profile, v, True))["efficiency"]


def fig_points(profile: Profile, keys=None, overrides: dict | None = None,
               overrides_10kw: dict | None = None) -> dict:
    """Our value [%] of each Figure 8-9 point in ``keys`` (default all) with ``overrides`` on
    the 4.5 kW machine and ``overrides_10kw`` (default the same) on the 10 kW variant."""
    keys = [k for k, *_ in FIG_POINTS] if keys is None else list(keys)
    ov = dict(overrides or {})
    ov10 = dict(ov if overrides_10kw is None else overrides_10kw)
    empty = {**ov, "load.payload": 0.0}
    out = {}
    for k in keys:
        if k == "lift_0kg":
            out[k] = float(np.mean([_eta_lift(profile, empty, v) for v in FIG_SPEEDS]))
        elif k == "lower_0kg":
            out[k] = float(np.mean([_eta_lower(profile, empty, v) for v in FIG_SPEEDS]))
        elif k == "lift_0kg_10kw":
            # the speed from the 4.5 kW profile: the same pump, fork speed -> rpm
            e = lift(variant(profile, "cfm112m"), {**ov10, "load.payload": 0.0},
                     fork_speed_to_rpm(profile, 0.1), height=1.5)
            out[k] = 100 * e["E_pot"] / e["E_el"]
        elif k == "lift_920kg":
            out[k] = _eta_lift(profile, ov, FIG_V_MAX)
        elif k == "lower_920kg":
            out[k] = _eta_lower(profile, ov, FIG_V_MAX)
        else:
            raise KeyError(k)
    return out


E_EL_TABLE_I = TABLE_I[4][2]     # J: Table I's measured motor (electric) energy


def match_electric_energy(profile: Profile, overrides: dict, target: float = E_EL_TABLE_I) -> float:
    """conv.U_loss that gives Table I's motor (electric) energy with ``overrides`` on (secant;
    E_el is linear in U_loss, the converter loss being booked at the DC link only)."""
    ov = dict(overrides)
    x0, x1 = 0.0, 10.0
    ov["conv.U_loss"] = x0
    f0 = lift(profile, ov)["E_el"] - target
    ov["conv.U_loss"] = x1
    f1 = lift(profile, ov)["E_el"] - target
    return x1 - f1 * (x1 - x0) / (f1 - f0)


def no_load_overrides(profile: Profile, share: float, n: float,
                      _cache: dict | None = None) -> tuple[dict, dict]:
    """The no_load_loss effect with speed exponent ``n`` taking ``share`` of the drive loss
    beyond copper that Table I leaves (its electric energy minus that of the model without
    converter loss), the converter loss (conv.U_loss) the rest: U_loss = (1 - share) times
    the value that matches Table I without the effect (both losses are booked at the DC link
    only, so E_el is linear in each). Returns (overrides of the 4.5 kW machine, of the 10 kW
    machine). ``_cache`` keeps the Table I runs across calls of one fit."""
    c = {} if _cache is None else _cache
    if "U_full" not in c:
        c["U_full"] = match_electric_energy(profile, {})
    if ("nl", n) not in c:
        e = lift(profile, {NL + "on": 1.0, NL + "P_ref": 1.0, NL + "n": n, "conv.U_loss": 0.0})
        budget = E_EL_TABLE_I - (e["E_el"] - e["E_no_load"])   # J: converter + no-load
        c[("nl", n)] = budget / e["E_no_load"]                   # P_ref that takes all of it
    ov = {NL + "on": 1.0, NL + "n": n, NL + "P_ref": share * c[("nl", n)],
          "conv.U_loss": (1.0 - share) * c["U_full"]}
    ov10 = dict(ov)
    ov10[NL + "P_ref"] = ov[NL + "P_ref"] * RATED_W["cfm112m"] / RATED_W["cfm90m"]
    return ov, ov10


def fit_no_load(profile: Profile, measured: dict | None = None, points=None,
                overrides=None) -> dict:
    """Fit the no_load_loss effect on the training points of FIG_POINTS: bounded least squares
    over (share, n) in [0, 1] x [0, 3] of ours - measured [points], with Table I matched at
    every evaluation (no_load_overrides). Only the training points are evaluated and read;
    ``measured`` (key -> %), ``points`` (the evaluator, fig_points) and ``overrides``
    (no_load_overrides) can be replaced, so that a test can check that."""
    meas = {k: m for k, _, m, _ in FIG_POINTS}
    meas.update(measured or {})
    train = [k for k, _, _, sp in FIG_POINTS if sp == "train"]
    points = points or fig_points
    overrides = overrides or no_load_overrides
    cache: dict = {}
    runs: dict = {}

    def resid(x):
        key = (round(float(x[0]), 12), round(float(x[1]), 12))
        if key not in cache:
            ov, ov10 = overrides(profile, *key, _cache=runs)
            vals = points(profile, train, ov, ov10)
            cache[key] = np.array([vals[k] - meas[k] for k in train])
        return cache[key]

    lo, hi = np.array([0.0, 0.0]), np.array([1.0, 3.0])
    r = least_squares(resid, x0=np.array([0.5, 1.0]), bounds=(lo, hi), method="trf",
                      diff_step=1e-3, x_scale=np.array([0.2, 0.5]), xtol=1e-6, ftol=1e-6)
    share, n = (float(v) for v in r.x)
    ov, ov10 = overrides(profile, share, n, _cache=runs)
    at_bound = {nm: bool(min(v - l, h - v) < 1e-4 * (h - l))
                for nm, v, l, h in (("share", share, 0.0, 1.0), ("n", n, 0.0, 3.0))}
    return {"share": share, "n": n, "P_ref_W": ov[NL + "P_ref"],
            "P_ref_10kw_W": ov10[NL + "P_ref"], "U_loss_V": ov["conv.U_loss"],
            "at_bound": at_bound, "train": train, "overrides": ov, "overrides_10kw": ov10,
            "train_rms_pt": float(np.sqrt(np.mean(r.fun ** 2))), "evaluations": len(cache)}


def fig_8_9(profile: Profile, fit: dict | None = None) -> list[dict]:
    """The Figures 8-9 results (measured only; the paper gives no simulated values for them):
    ours before (the profile calibrated on Table I only) and after the no_load_loss effect
    fitted on the training points (``fit``: fit_no_load's result, computed if not given)."""
    fit = fit if fit is not None else fit_no_load(profile)
    before = fig_points(profile)
    after = fig_points(profile, overrides=fit["overrides"], overrides_10kw=fit["overrides_10kw"])
    sp = ", ".join(f"{v:g}" for v in FIG_SPEEDS)
    notes = {"lift_0kg": f"ours: mean over {sp} m/s, 1.5 m lifts",
             "lower_0kg": f"ours: mean over {sp} m/s, 1.5 m lowerings",
             "lift_0kg_10kw": "ours at 0.1 m/s, CFM112M variant (no-load loss scaled 10/4.5)",
             "lift_920kg": "ours: gear + 4.5 kW at 0.3 m/s (~4000 rpm, the voltage limit)",
             "lower_920kg": "ours: gear + 4.5 kW at 0.3 m/s"}
    rows = []
    for key, name, meas, split in FIG_POINTS:
        r = _row(name, "%", meas, None, before[key], notes[key])
        r.update(split=split, ours_after=after[key], err_after=after[key] - meas)
        rows.append(r)
    missing = [
        ("0 kg, gear + 10 kW: minimum lowering efficiency (0.55 m/s)", 22.0,
         "not computed: 0.55 m/s needs ~7300 rpm with 13.3 cm^3/rev, beyond the drive's "
         "voltage (no field weakening modelled)"),
        ("0 kg, axial piston + 4.5 kW: maximum lifting efficiency", 60.0,
         "axial piston machine missing: the paper gives no parameters"),
        ("0 kg, axial piston + 4.5 kW: maximum lowering efficiency", 52.0,
         "axial piston machine missing"),
        ("920 kg, axial piston + 10 kW: best lifting efficiency", 68.0,
         "axial piston machine missing"),
        ("920 kg, axial piston + 10 kW: best regeneration efficiency", 69.0,
         "axial piston machine missing"),
    ]
    for name, meas, note in missing:
        r = _row(name, "%", meas, None, None, note)
        r.update(split="-", ours_after=None, err_after=None)
        rows.append(r)
    return rows


def fig_8_9_summary(rows: list[dict], fit: dict) -> dict:
    """The loop's figures: the fitted parameters and the mean absolute error [points] on the
    training and on the test points, before and after."""
    def mean_abs(split, col):
        return float(np.mean([abs(r[col]) for r in rows if r.get("split") == split]))
    return {
        "effect": "no_load_loss",
        "law": "P = P_ref*(|Omega|/w_ref)^n at the DC link, w_ref = 314.159 rad/s (3000 rpm)",
        "fitted": {k: fit[k] for k in ("share", "n", "P_ref_W", "P_ref_10kw_W", "U_loss_V",
                                      "at_bound", "train_rms_pt", "evaluations")},
        "train": [r["name"] for r in rows if r.get("split") == "train"],
        "test": [r["name"] for r in rows if r.get("split") == "test"],
        "train_mean_abs_err_pt": {"before": mean_abs("train", "err_ours"),
                                  "after": mean_abs("train", "err_after")},
        "test_mean_abs_err_pt": {"before": mean_abs("test", "err_ours"),
                                 "after": mean_abs("test", "err_after")},
    }


def fig_8_9_sensitivity(profile: Profile, fit: dict) -> dict:
    """Ours - measured [points] at every Figure 8-9 point for the alternatives the fit did not
    choose: the whole Table I budget as an iron-like (n = 1) or eddy-like (n = 2) loss, and
    the fitted loss on the 10 kW machine without the rated-power scaling."""
    meas = {k: m for k, _, m, _ in FIG_POINTS}

    def errs(vals):
        return {k: v - meas[k] for k, v in vals.items()}
    out = {}
    for n in (1.0, 2.0):
        ov, ov10 = no_load_overrides(profile, 1.0, n)
        out[f"share_1_n_{n:g}"] = {"P_ref_W": ov[NL + "P_ref"],
                                   "err_pt": errs(fig_points(profile, None, ov, ov10))}
    out["10kw_unscaled"] = {"P_ref_W": fit["P_ref_W"], "err_pt": errs(fig_points(
        profile, ["lift_0kg_10kw"], fit["overrides"], fit["overrides"]))}
    return out


def with_overrides(profile: Profile, overrides: dict, source: str) -> Profile:
    """The profile with SI ``overrides`` written in as conditions (each with its unit)."""
    return profile.with_conditions(
        {k: {"value": v, "unit": profile.model.params.get(k).unit} for k, v in overrides.items()},
        source=source)


def calibrate(profile: Profile, rounds: int = 4, verbose: bool = True) -> dict:
    """Fit the calibrated parameters, each on its Table I row, by the secant rule (each energy
    is close to linear in its parameter), in the chain's order. Returns {param: SI value}."""
    targets = {"valve.dp_nom": ("E_hyd", 53800.0), "pump.Tv": ("E_shaft", 68900.0),
               "conv.U_loss": ("E_el", 80300.0)}
    g = profile.values["env.g"]
    m_fixed = sum(profile.values[k] for k in ("load.payload", "load.tare", "load.piston"))
    ov = {"load.extra": 50800.0 / (g * 1.7) - m_fixed}
    for k in targets:
        ov[k] = profile.values[k]
    for r in range(rounds):
        for k, (q, target) in targets.items():
            x0 = ov[k]
            f0 = lift(profile, ov)[q] - target
            x1 = x0 * 1.05 if x0 != 0 else 1.0
            ov[k] = x1
            f1 = lift(profile, ov)[q] - target
            ov[k] = max(x1 - f1 * (x1 - x0) / (f1 - f0), 0.0) if f1 != f0 else x1
        if verbose:
            e = lift(profile, ov)
            print(f"calibration round {r + 1}: " + ", ".join(f"{k}={v:.6g}" for k, v in ov.items())
                  + f" -> E_hyd={e['E_hyd']:.0f} E_shaft={e['E_shaft']:.0f} E_el={e['E_el']:.0f}")
    return ov


# build's keyword ``calibrate`` (the providers' protocol, hil.analysis.tables) hides the function
_calibrate_table_i = calibrate


def build(calibrate: bool = False) -> dict:
    """Table I and the Figure 8-9 rows with profiles/forklift.yaml; with ``calibrate``, the
    calibrated parameters are re-fitted first (and printed, to be written into the profile)."""
    profile = load_profile("forklift")
    if calibrate:
        fitted = _calibrate_table_i(profile)
        print("calibrated (SI) - write into the profile with their sources:")
        for k, v in fitted.items():
            print(f"  {k}: {v:.6g}  (row: {CALIBRATED[k]})")
        profile = with_overrides(profile, fitted, "hil tables --calibrate")
    fit = fit_no_load(profile)
    rows = fig_8_9(profile, fit)
    # Table I with the fitted effect on (conv.U_loss re-matched): still matched
    t1 = table_i(profile)
    for r, ra in zip(t1, table_i(with_overrides(profile, fit["overrides"], "no_load_loss fit"))):
        r.update(ours_after=ra["ours"], err_after=ra["err_ours"])
    summary = fig_8_9_summary(rows, fit)
    summary["sensitivity"] = fig_8_9_sensitivity(profile, fit)
    return {"table_I": t1, "forklift_fig_8_9": rows, "_forklift_fig_8_9_summary": summary}
