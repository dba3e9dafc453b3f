"""Cases for the calibration tests: command cycles and the secret effects, per rig.

Test side only (with hil.analysis.synthetic, which makes the sessions): hil.analysis.calibrate
never imports this.
Magnitudes: two per effect, both chosen so that the effect's systematic residual is beyond
the sensors' tolerance (half the stated accuracy) on at least one channel; an effect below
that is, by the issue's own definition, "within the sensors' accuracy" and must not be named.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from hil.analysis.synthetic import forklift_commands  # noqa: F401  (the cases' forklift cycle)

RPM = 2.0 * math.pi / 60.0


def _on(effect, **params):
    d = {f"effects.{effect}.on": 1.0}
    d.update({f"effects.{effect}.{k}": float(v) for k, v in params.items()})
    return d


# (case id, effect, overrides, {param: true value} to check within 15 %)
FORKLIFT_CASES = [
    ("cf_lo", "cylinder_friction", _on("cylinder_friction", Fc=800.0, b=1500.0), {"Fc": 800.0}),
    ("cf_hi", "cylinder_friction", _on("cylinder_friction", Fc=2500.0, b=4000.0), {"Fc": 2500.0, "b": 4000.0}),
    ("pl_lo", "pump_leakage", _on("pump_leakage", K=2e-13), {"K": 2e-13}),
    ("pl_hi", "pump_leakage", _on("pump_leakage", K=1e-12), {"K": 1e-12}),
    ("cl_lo", "cylinder_leakage", _on("cylinder_leakage", K=1e-13), {"K": 1e-13}),
    ("cl_hi", "cylinder_leakage", _on("cylinder_leakage", K=6e-13), {"K": 6e-13}),
    ("fc_lo", "fluid_compliance", _on("fluid_compliance", E_extra=2e9), {"E_extra": 2e9}),
    ("fc_hi", "fluid_compliance", _on("fluid_compliance", E_extra=4e8), {"E_extra": 4e8}),
    ("so_lo", "sensor_offset", _on("sensor_offset", **{"p_cyl.offset": 20e5, "p_cyl.gain": 1.0}), {"p_cyl.offset": 20e5}),
    ("so_hi", "sensor_offset", _on("sensor_offset", **{"p_pump.offset": 0.0, "p_pump.gain": 1.06}), {"p_pump.gain": 1.06}),
    ("sl_lo", "sensor_lag", _on("sensor_lag", **{"p_cyl.tau": 0.06}), {"p_cyl.tau": 0.06}),
    ("sl_hi", "sensor_lag", _on("sensor_lag", **{"x_fork.tau": 0.1}), {"x_fork.tau": 0.1}),
    ("vdr_lo", "viscosity_drift", _on("viscosity_drift", r=0.6, tau=6.0), {"r": 0.6}),
    ("vdr_hi", "viscosity_drift", _on("viscosity_drift", r=0.3, tau=6.0), {"r": 0.3}),
    # the drive's no-load losses (iron and windage: n between 1 and 2), seen on p_el alone
    ("nl_lo", "no_load_loss", _on("no_load_loss", P_ref=150.0, n=1.0), {"P_ref": 150.0, "n": 1.0}),
    ("nl_hi", "no_load_loss", _on("no_load_loss", P_ref=400.0, n=2.0), {"P_ref": 400.0, "n": 2.0}),
]


def periodic_pressure(f_hz=7.0, amp=4e5, channel="p_cyl"):
    """Outside the catalogue: a periodic disturbance on one pressure channel (e.g. a pump
    ripple or a pulsating load) added to the true pressure."""
    def disturb(t, channels, Y):
        Y = Y.copy()
        j = channels.index(channel)
        Y[:, j] += amp * np.sin(2 * np.pi * f_hz * t)
        return Y
    return disturb


def stick_slip_forklift(amp_n=3000.0, wavelength=0.05, area=None):
    """Outside the catalogue: a position-periodic friction (stick-slip on a scored rod),
    F = amp * (1 + sin(2 pi x / wavelength)) against the motion, seen as the pressure the
    cylinder needs: added to p_cyl and p_pump while the fork moves (a pressure-side shape,
    not a catalogue friction law)."""
    def disturb(t, channels, Y):
        Y = Y.copy()
        jx = channels.index("x_fork")
        x = Y[:, jx]
        v = np.gradient(x, t)
        moving = np.tanh(v / 0.005)
        A = area or 0.0028
        dp = moving * amp_n * (1 + np.sin(2 * np.pi * x / wavelength)) / A
        for c in ("p_cyl", "p_pump"):
            if c in channels:
                Y[:, channels.index(c)] += dp
        return Y
    return disturb


def wheel_loader_commands(fs: float = 500.0, pump_cmd: float = 0.531) -> dict:
    """A Group-I-like work cycle (18.5 s): lifts and lowerings at several valve openings,
    accumulator charges (ers_cmd, valve neutral: the boom sinks into the accumulator) in
    both the training and the held-out part, pauses; pump at 34 L/min."""
    segs = [(0.5, 0, 0), (2.5, 0.6, 0), (1.5, 0, 1), (0.5, 0, 0), (2.0, -0.5, 0), (0.5, 0, 0),
            (2.0, 1.0, 0), (1.5, 0, 1), (0.5, 0, 0), (2.5, 0.5, 0), (1.5, 0, 1), (1.5, -1.0, 0),
            (1.5, 0, 0)]
    rows = []
    for d, v, e in segs:
        n = int(round(d * fs))
        b = np.zeros((n, 3))
        b[:, 0], b[:, 1], b[:, 2] = v, e, pump_cmd
        rows.append(b)
    U = np.vstack(rows)
    return {"valve_cmd": U[:, 0], "ers_cmd": U[:, 1], "pump_cmd": U[:, 2]}


# (case id, effect, overrides, truth, -)
WHEEL_LOADER_CASES = [
    ("cf_lo", "cylinder_friction", _on("cylinder_friction", Fc=1500.0, b=3000.0), {"Fc": 1500.0}, None),
    ("cf_hi", "cylinder_friction", _on("cylinder_friction", Fc=5000.0, b=10000.0), {"Fc": 5000.0}, None),
    ("pl_lo", "pump_leakage", _on("pump_leakage", K=5e-13), {"K": 5e-13}, None),
    ("pl_hi", "pump_leakage", _on("pump_leakage", K=2e-12), {"K": 2e-12}, None),
    ("cl_lo", "cylinder_leakage", _on("cylinder_leakage", K=3e-13), {"K": 3e-13}, None),
    ("cl_hi", "cylinder_leakage", _on("cylinder_leakage", K=2e-12), {"K": 2e-12}, None),
    ("fc_lo", "fluid_compliance", _on("fluid_compliance", E_extra=3e9), {"E_extra": 3e9}, None),
    ("fc_hi", "fluid_compliance", _on("fluid_compliance", E_extra=6e8), {"E_extra": 6e8}, None),
    ("vd_lo", "valve_deadband", _on("valve_deadband", d=0.05), {"d": 0.05}, None),
    ("vd_hi", "valve_deadband", _on("valve_deadband", d=0.15), {"d": 0.15}, None),
    ("bc_lo", "base_compliance", _on("base_compliance", k=1.5e6, c=2e4), {"k": 1.5e6}, None),
    ("bc_hi", "base_compliance", _on("base_compliance", k=4e5, c=5e3), {"k": 4e5}, None),
    ("vdr_lo", "viscosity_drift", _on("viscosity_drift", r=0.3, tau=6.0), {"r": 0.3}, None),
    ("vdr_hi", "viscosity_drift", _on("viscosity_drift", r=0.1, tau=6.0), {"r": 0.1}, None),
    ("ah_lo", "accumulator_heat", _on("accumulator_heat", tau=8.0), {"tau": 8.0}, None),
    ("ah_hi", "accumulator_heat", _on("accumulator_heat", tau=1.5), {"tau": 1.5}, None),
    ("pf_lo", "pressure_friction", _on("pressure_friction", f_c=0.01), {"f_c": 0.01}, None),
    ("pf_hi", "pressure_friction", _on("pressure_friction", f_c=0.04), {"f_c": 0.04}, None),
    ("so_lo", "sensor_offset", _on("sensor_offset", **{"p3.offset": 20e5, "p3.gain": 1.0}), {"p3.offset": 20e5}, None),
    ("so_hi", "sensor_offset", _on("sensor_offset", **{"p1.offset": 0.0, "p1.gain": 1.05}), {"p1.gain": 1.05}, None),
    ("sl_lo", "sensor_lag", _on("sensor_lag", **{"p4.tau": 0.05}), {"p4.tau": 0.05}, None),
    ("sl_hi", "sensor_lag", _on("sensor_lag", **{"dl.tau": 0.1}), {"dl.tau": 0.1}, None),
]


# Grown seal friction on the wheel loader, whose profile has cylinder_friction on as a viscous
# part alone (b = 2459 N*s/m): the seals' viscous part grown to 4000 N*s/m, and a Coulomb
# force (1500 N) and a Stribeck hump (1000 N) on top, at three Stribeck velocities. Calibrated against the
# profile as it is (the friction a re-fit, hil.analysis.known). (case id, overrides, truth)
WL_PROFILE_B = 2459.0
GROWN_FRICTION_CASES = [
    (f"grown_vs{round(vs * 1e3)}",
     {"effects.cylinder_friction.Fc": 1500.0, "effects.cylinder_friction.Fs": 1000.0,
      "effects.cylinder_friction.vs": vs, "effects.cylinder_friction.b": 4000.0},
     {"Fc": 1500.0, "Fs": 1000.0, "vs": vs, "b": 4000.0})
    for vs in (0.005, 0.01, 0.02)]


def profile_without(rig: str, effect: str | None, tmp_dir, edit=None) -> "Path":
    """A snapshot of ``profiles/<rig>.yaml`` in ``tmp_dir`` with ``effect`` set to none (the
    profile under test must not declare the effect the session holds). The snapshot also
    keeps a test run stable while the repository profile is being edited. ``edit(raw)``:
    a change of the snapshot's YAML (a test's coarser solver step)."""
    from pathlib import Path
    import yaml
    from hil.profiles import PROFILE_DIR
    raw = yaml.safe_load((PROFILE_DIR / f"{rig}.yaml").read_text())
    if effect and effect in (raw.get("effects") or {}):
        raw["effects"][effect] = "none"
    if edit is not None:
        edit(raw)
    p = Path(tmp_dir) / f"{rig}_without_{effect or 'nothing'}.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def run_case(rig, tmp_path, cid, effect, overrides, *, disturb=None, seed=11, commands=None,
             fs=500.0, plots=False, hidden_start=None, edit_profile=None):
    """Generate a session (secret: overrides/disturb) and calibrate it against the profile
    without ``effect``. Returns (report, secret). Without the plots (``hil calibrate
    --no-plots``) unless asked: the report's figures are checked once
    (test_calibrate_forklift.py), and they cost a few CPU seconds a case.
    ``hidden_start``: the session starts at rest at this ``init.x0`` [m], which its sidecar
    does not say (a secret too). ``edit_profile``: profile_without's ``edit``."""
    from hil.analysis.calibrate import calibrate
    from hil.profiles import load_profile
    from hil.analysis.synthetic import generate
    pp = profile_without(rig, effect if effect and not effect.startswith("sensor_") else None,
                         tmp_path, edit=edit_profile)
    prof = load_profile(pp)
    if commands is None:
        commands = forklift_commands() if rig == "forklift" else wheel_loader_commands(fs)
    path = tmp_path / f"{cid}.csv"
    cond = None if hidden_start is None else {"init.x0": {"value": float(hidden_start), "unit": "m"}}
    secret = generate(prof, commands, fs, path, overrides=overrides, disturb=disturb, seed=seed,
                      conditions=cond)
    if cond is not None:
        import yaml
        side = path.with_suffix(".yaml")
        raw = yaml.safe_load(side.read_text())
        raw.pop("conditions", None)
        side.write_text(yaml.safe_dump(raw, sort_keys=False))
    t0 = time.perf_counter()
    rep = calibrate(path, str(pp), tmp_path / f"out_{cid}", progress=lambda m: None, plots=plots)
    record(rig, cid, effect, rep, time.perf_counter() - t0)
    return rep, secret


def record(rig, cid, effect, rep, wall_s):
    """With HIL_CALIB_RECORD=FILE, one JSON line per calibrated case (its verdict, what was
    selected, the parameters, the fit before and after), so that a test run also gives the
    confusion table: ``python -m tests.calib_confusion --from FILE``."""
    path = os.environ.get("HIL_CALIB_RECORD")
    if not path:
        return
    row = {"rig": rig, "case": cid, "effect": effect, "verdict": rep["verdict"],
           "selected": rep["selected"], "unexplained": sorted(rep["unexplained"]),
           "params": {k: v["value"] for k, v in rep["params"].items() if v.get("value") is not None},
           "before": {c: v["fit_pct"] for c, v in rep["before"].items()},
           "after": {c: v["fit_pct"] for c, v in rep["after"].items()},
           "simulations": rep["method"]["simulations"], "wall_s": round(wall_s, 1)}
    with open(path, "a") as fh:
        fh.write(json.dumps(row) + "\n")


def check_found(rep, effect, truth, tol=0.15):
    """The assertions of an effect case: named alone (a spurious second effect fails it),
    parameters within tol, held-out improved."""
    assert rep["verdict"] == "effect_found", (rep["verdict"], rep["selected"], rep["unexplained"])
    assert rep["selected"] == [effect], rep["selected"]
    for k, v in truth.items():
        got = rep["params"][f"{effect}.{k}"]["value"]
        assert abs(got / v - 1.0) <= tol, (k, got, v)
    sel = [c for c in rep["candidates"] if c["selected"] and c["effect"] == effect]
    assert sel and sel[0]["validation_gain"] > 0.2
    # held-out fit % improved (summed over the channels; an effect seen on a few channels can
    # cost a fraction of a point elsewhere), and no channel worse by more than 3 points
    gains = [rep["after"][c]["fit_pct"] - rep["before"][c]["fit_pct"] for c in rep["before"]
             if rep["after"][c]["fit_pct"] is not None and rep["before"][c]["fit_pct"] is not None]
    assert max(gains) > 0.0 and sum(gains) > 0.0 and min(gains) > -3.0, gains
    # and the held-out mean absolute error fell on the channel whose fit improved most
    best = max(rep["before"], key=lambda c: (rep["after"][c]["fit_pct"] or 0) - (rep["before"][c]["fit_pct"] or 0))
    assert rep["after"][best]["mae"] < rep["before"][best]["mae"]


def forklift_commands_to_stop(row_dt: float = 2e-3) -> dict:
    """The forklift's two lift-lower cycles (as forklift_commands) with lowerings long enough
    to put the fork back on its bottom stop, where it rests before the next lift: a start
    elsewhere then washes out at the first stop, a sensor's offset shows there (it reads
    the offset where the fork rests at 0)."""
    from hil.analysis.cycles import forklift_lift_cycle
    parts = []
    for up, dn, t_dn in ((2500, 2000, 3.5), (1800, 2600, 2.5)):
        parts.append(forklift_lift_cycle(speed_rpm=up, t_acc=0.5, t_const=2.0, t_dec=0.5,
                                         row_dt=row_dt)[1])
        parts.append(forklift_lift_cycle(speed_rpm=dn, t_acc=0.5, t_const=t_dn, t_dec=0.5,
                                         row_dt=row_dt, lower=True)[1])
    U = np.vstack(parts)
    return {"speed_ref": U[:, 0], "valve_open": U[:, 1]}
