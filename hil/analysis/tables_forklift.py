"""Minav 2011 reproduced: Table I (lifting 920 kg at 3000 rpm) and the Figure 8-9 results.

``build(calibrate=False) -> {"table_I": rows, "forklift_fig_8_9": rows}``; each row is
``{"name", "unit", "measured", "paper", "ours", "err_ours", "err_paper", "err_unit", "note"}``
with the errors against the measurement: relative in % for energies and the height
(``err_unit`` "%"), the difference in percentage points for efficiencies ("pt").

Table I is computed with the profile as it is (its calibrated values are named there, with
the rows they were fitted on); ``hil tables --calibrate`` re-runs the fit (``calibrate``) and
prints the values to write into the profile. The lift cycle (hil.analysis.cycles) is the
paper's acceleration / 3000 rpm / deceleration reference; its constant-speed duration is
chosen so that the fork travels the measured 1.7 m (so the height row matches by
construction, and says so).

The Figure 8-9 table uses no calibration beyond Table I's: the same profile, payload 0 kg or
920 kg, other speeds, the 10 kW machine through the profile's ``variants.cfm112m``.
"""

from __future__ import annotations

import math

import numpy as np

from hil.analysis.cycles import RPM, forklift_lift_cycle
from hil.config.profile import Profile, load_profile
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
    d = {n: float(y[O[n]] - y0[O[n]]) for n in ("E_el", "E_shaft", "E_hyd", "E_pot", "x_fork")}
    return {"height": d["x_fork"], "E_pot": d["E_pot"], "E_hyd": d["E_hyd"],
            "E_shaft": d["E_shaft"], "E_el": d["E_el"]}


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


def fig_8_9(profile: Profile) -> list[dict]:
    """The 0 kg / 920 kg results of Figures 8-9 (measured only; the paper gives no simulated
    values for them), ours without further calibration."""
    rows = []
    empty = {"load.payload": 0.0}
    speeds = (0.1, 0.15, 0.2)            # m/s, within the 3000 rpm of the internal gear pump
    lifts = [100 * (lambda e: e["E_pot"] / e["E_el"])(
        lift(profile, empty, fork_speed_to_rpm(profile, v), height=1.5)) for v in speeds]
    lowers = [100 * lower(profile, empty, fork_speed_to_rpm(profile, v, True))["efficiency"]
              for v in speeds]
    sp = ", ".join(f"{v:g}" for v in speeds)
    rows.append(_row("0 kg, gear + 4.5 kW: average lifting efficiency", "%", 55.0, None,
                     float(np.mean(lifts)), f"ours: mean over {sp} m/s, 1.5 m lifts"))
    rows.append(_row("0 kg, gear + 4.5 kW: average lowering efficiency", "%", 35.0, None,
                     float(np.mean(lowers)), f"ours: mean over {sp} m/s, 1.5 m lowerings"))
    p10 = variant(profile, "cfm112m")
    e = lift(p10, empty, fork_speed_to_rpm(profile, 0.1), height=1.5)
    rows.append(_row("0 kg, gear + 10 kW: minimum lifting efficiency (0.1 m/s)", "%", 35.0, None,
                     100 * e["E_pot"] / e["E_el"], "ours at 0.1 m/s, CFM112M variant"))
    v_max = 0.3
    rows.append(_row("0 kg, gear + 10 kW: minimum lowering efficiency (0.55 m/s)", "%", 22.0,
                     None, None, "not computed: 0.55 m/s needs ~7300 rpm with 13.3 cm^3/rev, "
                     "beyond the drive's voltage (no field weakening modelled)"))
    rows.append(_row("0 kg, axial piston + 4.5 kW: maximum lifting efficiency", "%", 60.0, None,
                     None, "axial piston machine missing: the paper gives no parameters"))
    rows.append(_row("0 kg, axial piston + 4.5 kW: maximum lowering efficiency", "%", 52.0, None,
                     None, "axial piston machine missing"))
    rows.append(_row("920 kg, axial piston + 10 kW: best lifting efficiency", "%", 68.0, None,
                     None, "axial piston machine missing"))
    rows.append(_row("920 kg, axial piston + 10 kW: best regeneration efficiency", "%", 69.0,
                     None, None, "axial piston machine missing"))
    e = lift(profile, None, fork_speed_to_rpm(profile, v_max), height=1.5)
    rows.append(_row("920 kg, above 0.3 m/s: average lifting efficiency", "%", 60.0, None,
                     100 * e["E_pot"] / e["E_el"],
                     "ours: gear + 4.5 kW at 0.3 m/s (~4000 rpm, the voltage limit)"))
    e = lower(profile, None, fork_speed_to_rpm(profile, v_max, True))
    rows.append(_row("920 kg, above 0.3 m/s: average lowering efficiency", "%", 55.0, None,
                     100 * e["efficiency"], "ours: gear + 4.5 kW at 0.3 m/s"))
    return rows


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


def build(calibrate: bool = False) -> dict:
    """Table I and the Figure 8-9 rows with profiles/forklift.yaml; with ``calibrate``, the
    calibrated parameters are re-fitted first (and printed, to be written into the profile)."""
    profile = load_profile("forklift")
    if calibrate:
        fitted = calibrate(profile)
        print("calibrated (SI) - write into the profile with their sources:")
        for k, v in fitted.items():
            print(f"  {k}: {v:.6g}  (row: {CALIBRATED[k]})")
        profile = profile.with_conditions(
            {k: {"value": v, "unit": profile.model.params.get(k).unit} for k, v in fitted.items()},
            source="hil tables --calibrate")
    return {"table_I": table_i(profile), "forklift_fig_8_9": fig_8_9(profile)}
