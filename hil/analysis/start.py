"""A session whose position reads elsewhere at its start: the lift started elsewhere, or the
position sensor reads off (gain and offset), or both. Told apart by what else they change.

A start elsewhere (``init.x0``: at rest there, the cylinder holding the load, where on the
bottom stop the stop holds it) changes the chamber volumes and the cylinder's pressure, so
the pressure dynamics and what follows from them on every channel; and it washes out when
the lift next reaches its stop. A sensor gain and offset change only the position reading,
for the whole session. So the three explanations (the start alone, the sensor's gain and
offset together alone, and both) are each fitted on the training part and scored against
every channel; the one that leaves the fewest channels beyond their tolerance is chosen, at
equal count the one with the lower robust cost, and both only where they do at least
``GAIN_MIN`` better than the better one alone (three parameters where one or two do). The
others are reported beside it as rivals with their scores.

Used by hil.analysis.calibrate before its rounds: a chosen start sets the replay's
``init.x0``; a chosen sensor error lets the rounds fit that channel's ``sensor_offset``
(gain and offset), which the start analysis has then tested against a start elsewhere on
every channel, so it is not refused for its size in stated accuracies (a plant effect does
not make a lift resting where the model has it read elsewhere at the first samples).
"""

from __future__ import annotations

import math

import numpy as np

from hil.analysis import fit as ft

RULE = ("the position reads elsewhere at the start: a start elsewhere (init.x0, at rest "
        "there: it changes the chamber volumes and the cylinder's pressure, so every channel), "
        "the position sensor's gain and offset (only its reading) and both are each fitted on "
        "the training part against every channel; chosen: the fewest channels beyond their "
        "tolerance, then the lower robust cost, both only at least {g:.0%} below the better "
        "one alone")

NAMES = ("start_elsewhere", "sensor_gain_offset", "both")


def position_channel(prob) -> str | None:
    """The rig's one position channel (in metres) among the measured ones, when the rig has
    an ``init.x0``; else None."""
    if "init.x0" not in prob.model.params:
        return None
    pos = [c for c in prob.model.channels if prob.model.channel_units.get(c) == "m"]
    return pos[0] if len(pos) == 1 and pos[0] in prob.channels else None


def _first(prob, j) -> float:
    m = prob.meas[:, j]
    m = m[np.isfinite(m)][:5]
    return float(np.median(m)) if m.size else 0.0


def alternatives(prob, pos: str) -> dict:
    """The three candidates (fit.Candidate) for channel ``pos``: ``init.x0`` in [its
    declared minimum, the largest reading], started at the first reading; the channel's
    sensor_offset (offset and gain, fit.sensor_candidates' start); both together."""
    j = prob.channels.index(pos)
    decl = prob.model.params.get("init.x0")
    y = prob.meas[:, j]
    lo = decl.min if math.isfinite(decl.min) else float(np.nanmin(y))
    hi = decl.max if math.isfinite(decl.max) else float(np.nanmax(y))
    hi = max(hi, lo + 10.0 * prob.specs[j].accuracy)
    x0 = min(max(_first(prob, j), lo), hi)
    fx = ft.FitParam("init.x0", lo, hi, False, x0, decl.unit)
    sens = next(c for c in ft.sensor_candidates(prob, prob.simulate({}))
                if c.effect == "sensor_offset" and c.channel == pos)
    return {"start_elsewhere": ft.Candidate("initial_state", [fx], kind="start"),
            "sensor_gain_offset": sens,
            "both": ft.Candidate("sensor_offset", [fx] + list(sens.params), channel=pos,
                                 kind="sensor")}


N_GRID = 20             # start positions scanned before the fits


def _scan(prob, pos: str, fx) -> tuple[float, tuple[float, float, float]]:
    """Where the fits with ``init.x0`` free start, from a scan of ``N_GRID`` positions over
    (0, 2 x the first reading + 10 accuracies] within the parameter's range: at each, the
    plant run on the training rows, scored by the robust cost on every channel as it is
    (the start alone) and with the channel's gain and offset in closed form (least squares
    of the reading on the model's position: both). A gradient fit from the first reading
    alone stalls: where the fork meets its stop, the cost is not smooth in the start.
    Returns (x0 alone, (x0, gain, offset) both)."""
    j = prob.channels.index(pos)
    top = min(fx.hi, 2.0 * abs(fx.probe) + 10.0 * prob.specs[j].accuracy)
    grid = np.linspace(max(fx.lo, 0.0), top, N_GRID + 1)[1:]
    rows = prob.fit_rows
    tr = prob.train_rows[prob.train_rows < prob.n_fit]
    saved = set(prob.no_nuisance)
    alone, both = (math.inf, fx.probe), (math.inf, fx.probe, 1.0, 0.0)
    try:
        for x0 in grid:
            Y = prob.simulate({"init.x0": float(x0)}, rows=prob.n_fit)
            prob.no_nuisance = saved
            c = ft.robust_cost(prob.residual(Y, rows))
            if c < alone[0]:
                alone = (c, float(x0))
            m, y = Y[tr, j], prob.meas[tr, j]
            ok = np.isfinite(m) & np.isfinite(y)
            g, o = 1.0, 0.0
            if ok.sum() > 3 and np.std(m[ok]) > 0:
                g, o = (float(v) for v in np.polyfit(m[ok], y[ok], 1))
            Ys = Y.copy()
            Ys[:, j] = g * Y[:, j] + o
            prob.no_nuisance = saved | {pos}
            c = ft.robust_cost(prob.residual(Ys, rows))
            if c < both[0]:
                both = (c, float(x0), g, o)
    finally:
        prob.no_nuisance = saved
    return alone[1], both[1:]


def _started(cand, values: dict):
    """``cand`` with its parameters' start values (``probe``) set from ``values``."""
    params = [ft.FitParam(fp.name, fp.lo, fp.hi, fp.log,
                          min(max(values.get(fp.name, fp.probe), fp.lo), fp.hi), fp.unit)
              for fp in cand.params]
    return ft.Candidate(cand.effect, params, fixed=dict(cand.fixed), channel=cand.channel,
                        kind=cand.kind)


def _score(prob, res) -> dict:
    """A fitted alternative's robust cost on the training rows the fit saw and each
    channel's systematic residual there (in tolerances)."""
    rows = prob.train_rows
    R = prob.raw_residual(res.Y, rows)
    sys = np.array([ft.sys_rms(R[:, j], prob.specs[j].noise) for j in range(len(prob.channels))])
    beyond = [c for j, c in enumerate(prob.channels) if sys[j] > prob.tol[j]]
    return {"train_cost": float(res.train_cost), "channels_beyond": beyond,
            "residual_tol": {c: float(sys[j] / prob.tol[j]) for j, c in enumerate(prob.channels)}}


def decide(prob, pos: str, gain_min: float, max_nfev: int, progress) -> dict:
    """Fit the three alternatives (RULE) and choose. Returns the report's entry:
    ``chosen``, each alternative's ``params`` (SI, ``init.x0`` and the channel's
    ``sensor_offset``), ``train_cost``, ``channels_beyond`` and ``residual_tol``, the
    ``rivals`` (the other two, best first), the ``rule``; ``_results`` holds the fits."""
    Y = prob.simulate({}, rows=prob.n_fit)
    base_cost = ft.robust_cost(prob.residual(Y, prob.fit_rows))
    out, res = {}, {}
    alts = alternatives(prob, pos)
    fx = alts["start_elsewhere"].params[0]
    x0, (x0b, g, o) = _scan(prob, pos, fx)
    alts["start_elsewhere"] = _started(alts["start_elsewhere"], {"init.x0": x0})
    x0 = x0b
    alts["both"] = _started(alts["both"], {"init.x0": x0,
                                           f"effects.sensor_offset.{pos}.gain": g,
                                           f"effects.sensor_offset.{pos}.offset": o})
    for name, cand in alts.items():
        saved = set(prob.no_nuisance)
        r = ft.fit_candidate(prob, cand, {}, base_cost, max_nfev=max_nfev)
        prob.no_nuisance = saved
        res[name] = r
        params = {k: float(v) for k, v in r.values.items()
                  if k == "init.x0" or k.startswith(f"effects.sensor_offset.{pos}.")}
        out[name] = {"params": params, **_score(prob, r)}
        progress(f"  start: {name}: training cost {r.train_cost:.4g}, beyond tolerance "
                 f"{', '.join(out[name]['channels_beyond']) or 'none'}")
    key = lambda n: (len(out[n]["channels_beyond"]), out[n]["train_cost"])  # noqa: E731
    single = min(NAMES[:2], key=key)
    b = out["both"]
    s = out[single]
    better = (len(b["channels_beyond"]) < len(s["channels_beyond"]) or
              len(b["channels_beyond"]) == len(s["channels_beyond"])
              and b["train_cost"] <= (1.0 - gain_min) * s["train_cost"])
    chosen = "both" if better else single
    rivals = sorted((n for n in NAMES if n != chosen), key=key)
    progress(f"  start: chosen {chosen} (rivals {', '.join(rivals)})")
    return {"channel": pos, "chosen": chosen, "training_cost_as_given": base_cost,
            "alternatives": out, "rivals": rivals, "rule": RULE.format(g=gain_min),
            "_results": res}


def text(d: dict, unit_factor: float = 1e3, unit: str = "mm") -> str:
    """One line for report.md and the warnings: what was chosen, and each rival with its
    score."""
    def desc(n):
        a = d["alternatives"][n]
        ps = []
        if "init.x0" in a["params"] and n != "sensor_gain_offset":
            ps.append(f"init.x0 = {a['params']['init.x0'] * unit_factor:.4g} {unit}")
        if n != "start_elsewhere":
            o = a["params"].get(f"effects.sensor_offset.{d['channel']}.offset")
            g = a["params"].get(f"effects.sensor_offset.{d['channel']}.gain")
            if o is not None and g is not None:
                ps.append(f"gain {g:.4g}, offset {o * unit_factor:.4g} {unit}")
        beyond = ", ".join(a["channels_beyond"]) or "none"
        return (f"{n} ({'; '.join(ps)}: training cost {a['train_cost']:.4g}, beyond "
                f"tolerance {beyond})")
    return (f"{d['channel']} reads elsewhere at the start: taken as {desc(d['chosen'])}; "
            f"rivals: " + ", ".join(desc(n) for n in d["rivals"]))
