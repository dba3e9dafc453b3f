"""``hil calibrate SESSION --profile P --out DIR``: residual -> missing effect -> fit ->
error before and after, on data the fit did not see.

Steps (issue 8):

1. Replay the session's commands through the profile's plant (hil.analysis.fit.Problem:
   the rig's compiled ``simulate``, the transducers' declared response) and form each
   channel's residual. Each channel's gain and offset are re-fitted within its stated
   accuracy first: an error the sensor's datasheet allows is not a missing effect.
2. If no channel's systematic residual exceeds its tolerance (half the stated accuracy, or
   3 noise sigma if larger) on the held-out part: ``no_missing_effect``. Nothing is fitted,
   so nothing can be invented.
3. Diagnose (hil.analysis.diagnose): correlations with the named signatures, spectrum, and
   the plant-computed signature of every candidate effect; rank.
4. Fit the best-ranked plant effects and every per-channel sensor effect (they cost no new
   simulation) on the first 60 % (hil.analysis.fit); score each on the last 40 %. Select
   the largest held-out gain if it is at least ``GAIN_MIN`` and it brings at least one
   channel's held-out systematic residual down by half a tolerance. A friction is fitted as
   its parts (Coulomb, Stribeck, viscous: fit_shape), each kept where the data support it.
   The candidates include the effects the profile already has, re-fitted
   (hil.analysis.known), and a drifting effect only with a trend across the session's
   windows (hil.analysis.drift); a sensor gain and offset more than ``SENSOR_MAX_FACTOR``
   stated accuracies off is not a sensor effect.
5. Repeat for a second and a third effect, on top of the earlier ones, while a significant,
   structured residual remains (it follows an input or signature, or has a spectral peak);
   then re-fit the selected effects together and keep each only while it improves the
   held-out error against the others without it (joint_refit).
6. Verdict: ``effect_found`` when effects were selected and what remains is within
   tolerance or shows no structure; ``unexplained_residual`` otherwise, with each remaining
   channel's signature (what it correlates with, its spectral peak), and per channel the
   share of its residual the selected effects removed (``share_removed``).

Before the rounds, a position that reads elsewhere at the start is told apart as a start
elsewhere, the position sensor's gain and offset, or both (hil.analysis.start).

Declared tunables: a profile parameter leaf may carry ``tunable: true`` (optionally
``bounds: [lo, hi]`` in the leaf's unit; default +-30 % of the value); tunables are fitted
together with each candidate effect.

Output: DIR/report.json (verdict, selected effects, fitted ``params`` with their 95 %
intervals, the error ``before`` and ``after`` per channel, ``unexplained``,
``indistinguishable`` (rivals the session does not tell from a selected effect),
``warnings``, ``method``), DIR/report.md, DIR/fit.png,
DIR/residual.png, DIR/profile.yaml (the input profile with the selected effects under
``effects:``, labelled ``calibrated: hil calibrate on SESSION, ...``).
"""

from __future__ import annotations

import copy
import json
import math
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from hil.analysis import diagnose as dg
from hil.analysis import drift as dr
from hil.analysis import known as kn
from hil.analysis import laws
from hil.analysis import start as sa
from hil.analysis import fit as ft
from hil.analysis.metrics import indices
from hil.analysis.replay import read_sensor_effects
from hil.profiles import load_profile
from hil.config.units import from_si
from hil.io.sessions import load_session
from hil.io.checks import check_session
from plant import sensor_effects as se
from plant.effects import CATALOGUE

GAIN_MIN = 0.2          # held-out robust-cost reduction needed to accept an effect
N_PLANT_FITS = 3        # best-ranked plant candidates fitted per round
MAX_EFFECTS = 3         # effects selected in rounds, then re-fitted together (joint_refit)
JOINT_REFIT = True
MAX_NFEV = 10

DISPLAY = {"Pa": ("bar", 1e-5), "m": ("mm", 1e3), "rad/s": ("rpm", 60 / (2 * math.pi)),
           "N*m": ("N*m", 1.0), "W": ("W", 1.0)}


_JOBS: list = []


def _run_job(i):
    fn, a = _JOBS[i]
    return fn(*a)


TIE_FRAC = 0.01         # a rival within 1 % of the selected effect's held-out cost: not told apart
PARALLEL = True         # False: pmap runs serially (a Dask worker, hil.analysis.fleet, may not fork)


def pmap(fn, args_list):
    """Map over the machine's cores (fork: the children share the compiled plant and the
    problem's arrays); serial for one job, one core or ``PARALLEL`` False."""
    n = min(len(args_list), os.cpu_count() or 1, 2 if os.cpu_count() and os.cpu_count() <= 2 else 4)
    if n <= 1 or not PARALLEL:
        return [fn(*a) for a in args_list]
    global _JOBS
    _JOBS = [(fn, a) for a in args_list]     # inherited by the forked children, not pickled
    try:
        with mp.get_context("fork").Pool(n) as pool:
            return pool.map(_run_job, range(len(args_list)), chunksize=1)
    finally:
        _JOBS = []


def _fit_job(prob, c, current, cur_val, x0, max_nfev, extra):
    """One candidate's fit; returns (result, plant runs, their wall time). The counters are
    put back, so that the caller adds them once whether the job ran here or in a child."""
    n0, t0 = prob.n_sims, prob.sim_time
    res = ft.fit_candidate(prob, c, current, cur_val, x0=x0, max_nfev=max_nfev, extra=extra)
    n, t = prob.n_sims - n0, prob.sim_time - t0
    prob.n_sims, prob.sim_time = n0, t0
    return res, n, t


def print_progress(msg: str) -> None:
    print(f"calibrate: {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------
# input

def tunables(profile) -> list[ft.FitParam]:
    """Profile leaves marked ``tunable: true`` (checked at load: ``Profile.tunables``)."""
    out = []
    for name, bnds in profile.tunables.items():
        v = profile.values[name]
        decl = profile.model.params.get(name)
        lo, hi = bnds if bnds is not None else sorted((0.7 * v, 1.3 * v))
        lo = max(lo, decl.min) if math.isfinite(decl.min) else lo
        hi = min(hi, decl.max) if math.isfinite(decl.max) else hi
        out.append(ft.FitParam(name, lo, hi, False, v, decl.unit))
    return out


# --------------------------------------------------------------------------------------------
# the loop

def _param_unit(prob, name):
    if name in prob.model.params:
        u = prob.model.params.get(name).unit
    else:
        u = se.sensor_table(tuple(prob.model.channels)).get(name).unit
    if u == "SI":
        ch = name.split(".")[2]
        u = prob.model.channel_units.get(ch, "-")
    return u


def _channel_sys(prob, Y, rows):
    R = prob.raw_residual(Y, rows)
    return np.array([ft.sys_rms(R[:, j], prob.specs[j].noise) for j in range(len(prob.channels))])


def _plausible(prob, r) -> bool:
    """Sensor effects must be beyond what the timing convention and the datasheet allow: a
    lag of less than two samples is indistinguishable from where a recorder puts its time
    stamp, an offset / gain error within the stated accuracy is the sensor's own."""
    c = r.candidate
    if c.effect == "sensor_lag":
        return r.values[c.params[0].name] >= 2.0 * prob.dt_s
    if c.effect == "sensor_offset":
        s = prob.specs[prob.channels.index(c.channel)]
        off = abs(r.values[c.params[0].name])
        g = abs(r.values[c.params[1].name] - 1.0) * s.full_scale
        return max(off, g) > s.accuracy
    return True


SENSOR_MAX_FACTOR = 10.0   # a sensor effect's largest error, in stated accuracies


def sensor_beyond_accuracy(prob, r) -> str | None:
    """Why a fitted ``sensor_offset`` is not a sensor effect, or None when it may be one.

    Its error on this session's readings, max |(gain - 1)*y + offset| over the measured
    values y, must stay within ``SENSOR_MAX_FACTOR`` times the channel's stated accuracy (the
    drivers' datasheet figure: Kobold SEN-8600 3 bar, Kuebler D8 0.1 mm). A transducer out
    of its calibration by a few accuracies is a sensor effect; one that reads tens of
    accuracies off fits something else (a draw wire whose gain and offset follow a creeping
    boom): the residual is then another effect's, or unexplained."""
    c = r.candidate
    if c.effect != "sensor_offset" or c.channel in prob.sensor_evidenced:
        # (a position read elsewhere at the start, taken as the sensor's against a start
        # elsewhere on every channel: hil.analysis.start)
        return None
    j = prob.channels.index(c.channel)
    s = prob.specs[j]
    y = prob.meas[:, j]
    y = y[np.isfinite(y)]
    if y.size == 0:
        return None
    g = r.values[c.params[1].name]
    o = r.values[c.params[0].name]
    err = float(max(abs((g - 1.0) * y.min() + o), abs((g - 1.0) * y.max() + o)))
    if err <= SENSOR_MAX_FACTOR * s.accuracy:
        return None
    u, f = DISPLAY.get(s.unit, (s.unit, 1.0))
    return (f"gain {g:.4g} and offset {o * f:.4g} {u} read up to {err * f:.3g} {u} off, "
            f"{err / s.accuracy:.0f} times the stated accuracy {s.accuracy * f:.3g} {u} "
            f"({s.accuracy_source}): not a sensor effect (at most {SENSOR_MAX_FACTOR:g} times)")


def refused_sensor_structure(channels: dict, refused: dict) -> None:
    """A channel left beyond its tolerance whose residual a sensor gain and offset would
    explain, refused as beyond the stated accuracy (:func:`sensor_beyond_accuracy`), has
    structure (it follows that gain and offset), so it is ``unexplained``, not a plain
    imperfection; its signature says why."""
    for c, why in refused.items():
        d = channels.get(c)
        if d is None or d["verdict"] != "imperfection":
            continue
        d["verdict"] = "unexplained"
        d["signature"] += f"; follows a sensor gain and offset, refused: {why}"


def _cand_key(c):
    return c.effect if c.channel is None else f"{c.effect}.{c.channel}"


LEFTOVER_RULE = (
    "a channel whose held-out systematic residual is within its tolerance is within_tolerance "
    "(or carries the effects that brought it there); beyond it, a residual with no structure "
    "(no correlation |r| >= {r:g} with the inputs, the time or any signature, no spectral "
    "peak) is the model's plain imperfection, reported with its size, whether or not an "
    "effect was selected; a residual with structure is unexplained").format(r=dg.R_SIGNIFICANT)


def tolerance_rule(spec) -> str:
    """How a channel's tolerance was set (fit.channel_specs: max(accuracy/2, 3 noise sigma))."""
    if spec.tol > 0.5 * spec.accuracy * (1.0 + 1e-9):
        return "3 x noise sigma (above half the stated accuracy)"
    return f"half the stated accuracy ({spec.accuracy_source or 'accuracy'})"


def channel_verdicts(prob, sys0, sys_f, desc_f, selected) -> dict:
    """Per channel: ``verdict`` (effect / within_tolerance / imperfection / unexplained, see
    LEFTOVER_RULE), the ``effects`` it carries (a selected effect whose fit lowered this
    channel's held-out systematic residual from beyond its tolerance by at least half a
    tolerance), the residual before and after, its signature."""
    out = {}
    for j, c in enumerate(prob.channels):
        s = prob.specs[j]
        tol = prob.tol[j]
        carried = [_cand_key(r.candidate) for r in selected
                   if getattr(r, "sys_before", None) is not None and r.sys_before[j] > tol
                   and r.sys_before[j] - r.sys_after[j] >= 0.5 * tol]
        if sys_f[j] <= tol:
            v = "effect" if carried else "within_tolerance"
        elif not dg.is_structured(desc_f[c]):
            v = "imperfection"
        else:
            v = "unexplained"
        u, f = DISPLAY.get(s.unit, (s.unit, 1.0))
        out[c] = {"verdict": v, "effects": carried, "unit": s.unit,
                  "residual_rms_before": float(sys0[j]), "residual_rms": float(sys_f[j]),
                  "share_removed": share_removed(sys0[j], sys_f[j]),
                  "tolerance": float(tol),
                  "signature": dg.signature_text(c, desc_f[c], u, sys_f[j] * f, tol * f),
                  "correlations": {n: round(r, 3) for n, r in desc_f[c]["corr"][:4]},
                  "spectral_peak_hz": desc_f[c]["peak"]["f_hz"] if desc_f[c]["peak"] else None}
    return out


def share_removed(before: float, after: float) -> float | None:
    """The share of a channel's held-out systematic residual (rms) that the selected effects
    removed, 1 - after / before: 1 all of it, 0 none, negative where they made it larger;
    None for a channel without a systematic residual before."""
    if not (math.isfinite(before) and math.isfinite(after)) or before <= 0.0:
        return None
    return float(1.0 - after / before)


def removed_text(report: dict) -> list[str]:
    """report.md's lines on how much of each channel's residual the selected effects
    removed, for the channels beyond their tolerance before: the rms before and after and
    the share removed, and whether that explains the channel (within its tolerance after)
    or only part of it."""
    out = []
    for c, d in report["channels"].items():
        if d["residual_rms_before"] <= d["tolerance"]:
            continue
        u, f = DISPLAY.get(d["unit"], (d["unit"], 1.0))
        sh = d.get("share_removed")
        how = ("explained: within its tolerance after" if d["residual_rms"] <= d["tolerance"]
               else "partial: still beyond its tolerance" if sh is not None and sh > 0.0
               else "not explained")
        by = f" by {', '.join(d['effects'])}" if d["effects"] else ""
        out.append(f"- {c}: {d['residual_rms_before'] * f:.3g} {u} rms before, "
                   f"{d['residual_rms'] * f:.3g} {u} after (tolerance {d['tolerance'] * f:.3g} "
                   f"{u}): {'-' if sh is None else f'{sh:.0%}'} removed{by}; {how}")
    return out


def not_identifiable(fp, value, lo, hi) -> str | None:
    """Why the data do not identify a fitted parameter, or None when they do: it ended at a
    bound of its fit range (the fit pushed it there: the data want less, or more, than the
    range allows), it has no finite 95 % interval, or the interval spans more than two
    decades (log parameters) or twice the value (linear ones). Such a parameter is reported
    as not identifiable, without its interval, not as a number with a meaningless one."""
    span = fp.hi / fp.lo if fp.log and fp.lo > 0 else fp.hi - fp.lo
    near = 0.01 * (math.log10(span) if fp.log and span > 0 else span)
    if fp.log and value > 0 and fp.lo > 0:
        at_lo = math.log10(value / fp.lo) <= near
        at_hi = math.log10(fp.hi / value) <= near
    else:
        at_lo, at_hi = value - fp.lo <= near, fp.hi - value <= near
    if at_lo or at_hi:
        return f"at the {'lower' if at_lo else 'upper'} bound of its fit range ({value:.3g})"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "no finite 95 % interval (the data carry no sensitivity to it)"
    if fp.log and (lo <= 0 or hi / lo > 100.0):
        return f"95 % interval {lo:.3g} .. {hi:.3g} spans more than two decades"
    if not fp.log and hi - lo > 2.0 * abs(value):
        return f"95 % interval {lo:.3g} .. {hi:.3g} wider than twice the value"
    return None


def _start_mismatch(prob, Y) -> dict:
    """Channels whose first samples (the first 20 ms, at least 5) differ from the model's
    start by more than twice the stated accuracy (and 5 tolerances), by a difference the
    held-out part (the session's last 40 %) does not keep (a sensor offset stays to the end;
    a start elsewhere has washed out by then): {channel: (measured, model)}."""
    r = np.arange(0, min(prob.n, max(5, int(round(0.02 / prob.dt_s)))))
    out = {}
    for j, c in enumerate(prob.channels):
        m = prob.meas[r, j]
        ok = np.isfinite(m)
        if not ok.any():
            continue
        a, b = float(np.median(m[ok])), float(np.median(Y[r, j][ok]))
        thr = max(2.0 * prob.specs[j].accuracy, 5.0 * prob.tol[j])
        d_end = float(np.nanmedian(prob.meas[prob.val_rows, j] - Y[prob.val_rows, j]))
        if abs(a - b) > thr and abs((a - b) - d_end) > thr:
            out[c] = (a, b)
    return out


def initial_state(prob, progress=print_progress, explained: dict | None = None) -> tuple[str, str | None]:
    """How the replay starts, and a warning when the session does not start there.

    The replay starts from the rig's initial state; a rig with ``init.x0`` starts at rest at
    the measured position when the session starts elsewhere
    (hil.analysis.replay.effective_conditions: the sidecar's conditions, else the position
    channel's first samples). A session cut from a longer recording can still start in
    motion or under a pressure that position does not set (the line of a stopped pump):
    the difference would be fitted as an offset. Such a start is reported in a warning that
    names the channels (see :func:`_start_mismatch`; ``explained``: the overrides of a
    sensor error hil.analysis.start took the position's start for). Returns (note, warning
    or None)."""
    if prob.x0_fitted:
        u, f = DISPLAY.get("m", ("m", 1.0))
        note = (f"at rest at init.x0 = {prob.profile.values['init.x0'] * f:.4g} {u}, fitted: "
                "the position read elsewhere at the start, taken as a start elsewhere "
                "(hil.analysis.start)")
    elif getattr(prob, "x0_from_start", False):
        u, f = DISPLAY.get("m", ("m", 1.0))
        note = (f"at rest at init.x0 = {prob.profile.values['init.x0'] * f:.4g} {u}, from the "
                f"first samples of the position channel (pressure in equilibrium)")
    elif "init.x0" in (prob.session.conditions or {}):
        note = "the session's conditions (init.x0 from its sidecar)"
    else:
        note = "the profile's initial state"
    bad = _start_mismatch(prob, prob.simulate(explained or {}))
    if not bad:
        return note, None
    parts = []
    for c, (a, b) in bad.items():
        unit = prob.specs[prob.channels.index(c)].unit
        u, f = DISPLAY.get(unit, (unit, 1.0))
        parts.append(f"{c} {a * f:.4g} {u} measured against {b * f:.4g} {u} in the model")
    w = ("the session does not start at the model's initial state (" + ", ".join(parts)
         + f"): cut from a longer recording or started in motion? The replay starts from "
           f"{note}; what follows from the start persists as offsets, so no sensor offset "
           "is fitted on this session")
    progress(f"warning: {w}")
    return note, w


def _start_or_sensor(prob, pos, progress):
    """The position reads elsewhere at the start (hil.analysis.start): a start elsewhere,
    the sensor's gain and offset, or both, chosen against every channel. A chosen start
    sets the replay's ``init.x0``; a chosen sensor error makes the channel's sensor_offset
    a candidate the rounds may select whatever its size in stated accuracies
    (``prob.sensor_evidenced``). Returns (note, warning or None, the report's entry)."""
    d = sa.decide(prob, pos, GAIN_MIN, MAX_NFEV, progress)
    vals = d["alternatives"][d["chosen"]]["params"]
    if d["chosen"] != "sensor_gain_offset":
        prob.profile = prob.profile.with_conditions(
            {"init.x0": {"value": vals["init.x0"], "unit": "m"}},
            source="hil calibrate: the start fitted (hil.analysis.start)")
        prob._cache.clear()
        prob.x0_fitted = True
    explained = {}
    if d["chosen"] != "start_elsewhere":
        prob.sensor_evidenced = {pos}
        explained = {"effects.sensor_offset.on": 1.0,
                     **{k: v for k, v in vals.items() if k.startswith("effects.sensor_offset.")}}
    progress(f"  {sa.text(d)}")
    note, warning = initial_state(prob, progress, explained=explained)
    return note, warning, d


def _to_fit(ranked) -> list:
    """The plant candidates to fit, from the ranking [(cand, r2, x0, scan gain)], best first:
    the new effects within half the best new one's scan gain (at most ``N_PLANT_FITS``), and
    beside them the re-fits of the profile's own effects (hil.analysis.known) within half
    the best scan gain of all. A re-fit does not take a new effect's place in the fits: the
    two compete on the held-out part, where a new effect that explains the session beats a
    known one stretched to it."""
    new = [x for x in ranked if x[0].kind != kn.KIND]
    old = [x for x in ranked if x[0].kind == kn.KIND]
    g_new = max((g for *_, g in new), default=0.0)
    g_all = max((g for *_, g in ranked), default=0.0)
    out = [(c, r2, x0) for c, r2, x0, g in new if g > max(0.05, 0.5 * g_new)][:N_PLANT_FITS]
    out += [(c, r2, x0) for c, r2, x0, g in old if g > max(0.05, 0.5 * g_all)][:N_PLANT_FITS]
    return out


def _drift_review(prob, results, cands, current, cur_val, tun, progress) -> dict:
    """Time-varying effects (hil.analysis.drift): the windows' trend test of every drifting
    candidate of the round, its fit when the trend is significant and the ranking left it
    out; results that may not be selected get ``blocked``. Returns {effect: trend}."""
    def fit(c, x0):
        return ft.fit_candidate(prob, c, current, cur_val, x0=x0, max_nfev=MAX_NFEV, extra=tun)
    return dr.review(prob, results, cands, current, cur_val, fit, progress, pmap=pmap)


# --------------------------------------------------------------------------------------------
# one rule for effects, the parts of an effect's law, and the joint refit

KEEP_RULE = (f"held-out robust cost at least {GAIN_MIN:.0%} lower with it than without it "
             "(the rest re-fitted), and one channel's held-out systematic residual at least "
             "half a tolerance lower")


def _kept_by_rule(gain: float, improvement: float) -> bool:
    """The rule an effect is selected by in a round, and kept by in the joint refit:
    KEEP_RULE."""
    return gain >= GAIN_MIN and improvement >= 0.5


def selectable(prob, results) -> list:
    """The round's candidates that may be selected: KEEP_RULE (held-out gain and a channel's
    improvement), a plausible sensor effect (_plausible), and not refused (``blocked``: a
    sensor effect beyond its accuracy, a drift that is none)."""
    return [r for r in results if _kept_by_rule(r.validation_gain, r.improvement)
            and _plausible(prob, r) and not getattr(r, "blocked", None)]


def _with_without(prob, Y_with, cost_with, Y_without, cost_without):
    """(held-out gain, improvement in tolerances) of a model over the same model without a
    part or an effect."""
    gain = 1.0 - cost_with / cost_without if cost_without > 0 else 0.0
    imp = float(np.max((_channel_sys(prob, Y_without, prob.val_rows)
                        - _channel_sys(prob, Y_with, prob.val_rows)) / prob.tol))
    return gain, imp


def _add_counts(prob, outs):
    res = []
    for r, n, t in outs:
        prob.n_sims += n
        prob.sim_time += t
        res.append(r)
    return res


PART_GAIN_MIN = 0.1     # held-out gain a part of an effect's law must bring over the other parts
SHAPE_CONTINUE = 3      # continuations of a shape's full fit while its training cost falls

SHAPE_RULE = ("each part of the law (Coulomb, Stribeck, viscous) is fitted together with the "
              f"others and kept while the data support it: held-out robust cost at least "
              f"{PART_GAIN_MIN:.0%} lower with it than without it (the other parts re-fitted), "
              "and its size (a force, a force fraction or a viscous coefficient, for "
              "pressure_friction's viscous part 1/v_ref) with a 95 % interval above zero; "
              "the weakest part that fails is left out at its catalogue default (absent) and "
              "the others are re-fitted, until every remaining part passes; the last part "
              "stands or falls with the effect")


def _part_kept(effect, part, fit, gain) -> bool:
    """SHAPE_RULE for one part, in ``fit`` (the fit with it). No channel-improvement test
    as for an effect: whether the effect exists is settled; a part within every channel's
    tolerance can still be identified, and leaving it out biases the others (a Coulomb
    force absorbing a viscous part's mean)."""
    sp = next(sp for sp in ft.SHAPES[effect] if sp.name == part)
    pname, _, p_hi, _ = sp.params[0]
    lo, hi = fit.ci95.get(f"effects.{effect}.{pname}", (math.nan, math.nan))
    if sp.inverse:      # size 1/param: above zero while the parameter's upper limit is bounded
        return gain >= PART_GAIN_MIN and math.isfinite(hi) and hi < p_hi
    return gain >= PART_GAIN_MIN and math.isfinite(lo) and lo > 0.0


def fit_shape(prob, res, base: dict, base_val: float, Y_base, extra, progress=print_progress):
    """The effect of ``res`` (one with a shape, fit.SHAPES) fitted as its parts.

    All parts are fitted together from ``res``'s values (fit.shape_start), then parts are
    left out one at a time, weakest first, while one fails SHAPE_RULE against the others
    re-fitted without it. Returns the FitResult of the supported parts, with ``shape``:
    each part's status (``supported`` / ``not_supported``), its held-out gain and
    improvement, and for a part left out the reason, with its size in the fit it was left
    out of (or that that fit drove it to 0)."""
    e = res.candidate.effect
    kind = res.candidate.kind            # a re-fit of the profile's own effect stays one
    start = ft.shape_start(e, res.values)
    start.update({fp.name: res.values[fp.name] for fp in extra if fp.name in res.values})
    names = [p.name for p in ft.SHAPES[e]]
    full = ft.shape_candidate(prob.model, e, names, start, kind)
    cur = _add_counts(prob, [_fit_job(prob, full, base, base_val, start, 2 * MAX_NFEV, extra)])[0]
    for _ in range(SHAPE_CONTINUE):
        # the parts trade off (a Stribeck hump reaching the working speeds against the
        # Coulomb force and the viscous part): a fit stopped by its evaluation limit goes on
        # from its end while its training cost falls, so that the parts are judged on a
        # converged fit (the wheel loader's hump at 20 mm/s needed 38 evaluations)
        if cur.nfev < 2 * MAX_NFEV:
            break
        nxt = _add_counts(prob, [_fit_job(prob, full, base, base_val, cur.values, 2 * MAX_NFEV,
                                          extra)])[0]
        if not nxt.train_cost < (1.0 - 1e-3) * cur.train_cost:
            break
        cur = nxt
    progress(f"    {e} shape ({', '.join(names)}): held-out gain {cur.validation_gain:+.1%}")
    kept = list(names)
    parts: dict = {}
    while len(kept) > 1:
        rests = [[q for q in kept if q != p] for p in kept]
        outs = _add_counts(prob, pmap(_fit_job, [
            (prob, ft.shape_candidate(prob.model, e, rest, cur.values, kind), base, base_val,
             cur.values, MAX_NFEV, extra) for rest in rests]))
        trials = []
        for p, r in zip(kept, outs):
            gain, imp = _with_without(prob, cur.Y, cur.val_cost, r.Y, r.val_cost)
            parts[p] = {"status": "supported", "held_out_gain": gain, "improvement_tol": imp}
            trials.append((p, gain, imp, r))
        p, gain, imp, r = min(trials, key=lambda t: (_part_kept(e, t[0], cur, t[1]), t[1]))
        if _part_kept(e, p, cur, gain):
            break
        parts[p].update(status="not_supported", reason=_left_out_reason(prob, e, p, cur, gain, imp))
        progress(f"    {e}: {p} part not supported (held-out gain {gain:+.1%}, "
                 f"{imp:.2f} tolerance); left out")
        kept.remove(p)
        cur = r
    if len(kept) == 1:
        gain, imp = _with_without(prob, cur.Y, cur.val_cost, Y_base, base_val)
        parts[kept[0]] = {"status": "supported", "held_out_gain": gain, "improvement_tol": imp,
                          "note": "the last part: it stands or falls with the effect"}
    cur.shape = {"parts": {p: parts[p] for p in names}, "supported": kept, "rule": SHAPE_RULE,
                 "sign_smoothing": ft.sign_smoothing(prob, e, base)}
    cur.warnings = _shape_warnings(cur)
    sm, vs = cur.shape["sign_smoothing"], cur.values.get(f"effects.{e}.vs")
    if sm and "stribeck" in kept and vs is not None and vs < 3.0 * sm["value"]:
        cur.warnings.append(f"effects.{e}.vs: {vs:.3g} m/s within three times the sign's "
                            f"smoothing v_eps = {sm['value']:.3g} m/s (held): the hump merges "
                            "with the sign's ramp, vs and the breakaway force trade off with it")
    progress(f"    {e}: supported parts {', '.join(kept)}; held-out gain {cur.validation_gain:+.1%}")
    return cur


def _left_out_reason(prob, effect, part, fit, gain, imp) -> str:
    """Why a part is left out, with its force parameter's value and 95 % interval in the
    fit it was left out of (or that that fit drove it to 0, where the Jacobian gives no
    interval)."""
    sp = next(sp for sp in ft.SHAPES[effect] if sp.name == part)
    pname = sp.params[0][0]
    full = f"effects.{effect}.{pname}"
    fp = next(f for f in fit.candidate.params if f.name == full)
    val = fit.values[full]
    lo, hi = fit.ci95.get(full, (math.nan, math.nan))
    unit = _param_unit(prob, full)
    need = (f"a 95 % interval of 1/{pname} above zero" if sp.inverse
            else f"a 95 % interval of {pname} above zero")
    txt = (f"{part} part not supported by the data (held-out gain with it {gain:+.1%}, needs "
           f"{PART_GAIN_MIN:+.0%} and {need}): left out, ")
    x, x_lo, x_hi = (ft.to_x(fp, v) for v in (val, fp.lo, fp.hi))
    if (x_hi - x if sp.inverse else x - x_lo) <= 1e-6 * (x_hi - x_lo):
        # at the bound the Jacobian says nothing (trf's column there is not a sensitivity)
        return txt + f"the fit with it drove {pname} to {fp.hi if sp.inverse else fp.lo:g} {unit}"
    if math.isfinite(lo) and math.isfinite(hi) and hi > 0:
        return txt + f"in the fit with it {pname} = {val:.3g} {unit}, 95 % {lo:.3g} .. {hi:.3g}"
    return txt + f"the data put no bound on {pname}"


def _shape_warnings(r) -> list:
    """fit_candidate's warnings of a shape fit, without the bound warning of a linear part
    parameter that is not at a bound (its range starts at 0, the part absent, and spans
    decades: the generic "within 1e-3 of the span" test would flag any ordinary value)."""
    out = []
    for w in r.warnings:
        fp = next((f for f in r.candidate.params if w.startswith(f"{f.name}: at the bound")), None)
        if fp is not None and not fp.log:
            v = r.values[fp.name]
            if fp.lo + 1e-6 * (fp.hi - fp.lo) < v < fp.hi - 1e-3 * (fp.hi - fp.lo):
                continue
        out.append(w)
    return out


def shape_params(prob, r) -> dict:
    """report.json ``params`` entries of an effect fitted as its parts: the supported parts'
    parameters with their ci95 (a force or viscous coefficient of a supported part has an
    interval above 0 by the rule, so its lower fit bound, 0, is not a reason; its interval
    and upper bound are checked as for any parameter); the parts left out as not supported,
    with the reason and no number."""
    e = r.candidate.effect
    fitted = {fp.name: fp for fp in r.candidate.params}
    out = {}
    for part in ft.SHAPES[e]:
        st = r.shape["parts"][part.name]
        for pname, *_ in part.params:
            full = f"effects.{e}.{pname}"
            key = full.removeprefix("effects.")
            unit = _param_unit(prob, full)
            if st["status"] != "supported" or full not in fitted:
                out[key] = {"value": None, "unit": unit, "ci95": [None, None],
                            "identifiable": False, "part": part.name, "supported": False,
                            "not_identifiable": st.get("reason", f"{part.name} part left out")}
                continue
            fp, val = fitted[full], r.values[full]
            lo, hi = r.ci95.get(full, (math.nan, math.nan))
            if fp.log:
                why = not_identifiable(fp, val, lo, hi)
            elif not (math.isfinite(lo) and math.isfinite(hi)):
                why = "no finite 95 % interval (the data carry no sensitivity to it)"
            elif hi - lo > 2.0 * abs(val):
                why = f"95 % interval {lo:.3g} .. {hi:.3g} wider than twice the value"
            elif fp.hi - val <= 0.01 * (fp.hi - fp.lo):
                why = f"at the upper bound of its fit range ({val:.3g})"
            else:
                why = None
            out[key] = {"value": val, "unit": unit,
                        "ci95": [lo, hi] if why is None else [None, None],
                        "identifiable": why is None, "part": part.name, "supported": True,
                        **({"not_identifiable": why} if why else {})}
    return out


JOINT_RULE = ("after the rounds, the selected effects are re-fitted together on the training "
              "part; each is then kept only while it improves the held-out error: "
              + KEEP_RULE + " (the other effects re-fitted without it; for the last one, the "
              "nominal model); the weakest that fails is dropped and the rest re-fitted, until "
              "every remaining effect passes")


def _joint_candidate(results) -> ft.Candidate:
    params, fixed = [], {}
    for r in results:
        c = r.candidate
        fixed[f"effects.{c.effect}.on"] = 1.0
        fixed.update(c.fixed)
        params += [fp for fp in c.params if fp.name not in {p.name for p in params}]
    return ft.Candidate("+".join(_cand_key(r.candidate) for r in results), params,
                        fixed=fixed, kind="joint")


def _fit_set(prob, results, base, base_val, x0, max_nfev, extra):
    """The effects of ``results`` fitted together (as _fit_job: result, runs, their time);
    channels with a sensor_offset among them get no within-accuracy nuisance re-fit."""
    saved = prob.no_nuisance
    prob.no_nuisance = {r.candidate.channel for r in results if r.candidate.effect == "sensor_offset"}
    try:
        return _fit_job(prob, _joint_candidate(results), base, base_val, x0, max_nfev, extra)
    finally:
        prob.no_nuisance = saved


def _effect_part(prob, joint, r, extra, with_tunables):
    """The FitResult of one effect ``r`` inside a joint fit: its parameters, intervals and
    warnings from the joint fit (tunables on the first effect only)."""
    names = [fp.name for fp in r.candidate.params]
    if with_tunables:
        names += [fp.name for fp in extra if fp.name in joint.values]
    vals = {f"effects.{r.candidate.effect}.on": 1.0, **r.candidate.fixed,
            **{k: joint.values[k] for k in names}}
    ci = {k: joint.ci95[k] for k in names if k in joint.ci95}
    warns = [w for w in joint.warnings if any(n in w for n in names)]
    out = ft.FitResult(r.candidate, vals, ci, joint.train_cost, joint.val_cost, joint.base_val_cost,
                       joint.validation_gain, joint.nfev, joint.wall_s, warns, None, joint.Y)
    out.signature_r2 = getattr(r, "signature_r2", None)
    out.shape = getattr(r, "shape", None)
    if out.shape:
        out.warnings = _shape_warnings(out)
    return out


def joint_refit(prob, selected, base: dict, base_val: float, Y0, extra, progress=print_progress):
    """JOINT_RULE on the effects the rounds selected (two or more). Returns (kept effects as
    FitResults with their joint values, ``validation_gain`` and ``sys_before`` / ``sys_after``
    against the model without them; the joint model's channel series; its held-out cost; the
    report's ``joint_refit`` entry)."""
    x0 = {}
    for r in selected:
        x0.update(r.values)
    chain_val = selected[-1].val_cost
    joint = _add_counts(prob, [_fit_set(prob, selected, base, base_val, x0, 2 * MAX_NFEV, extra)])[0]
    progress(f"  joint refit of {', '.join(_cand_key(r.candidate) for r in selected)}: held-out "
             f"cost {joint.val_cost:.4g} (rounds: {chain_val:.4g})")
    used = "joint"
    if joint.val_cost > chain_val:
        # the rounds' values predict the held-out part better: keep them, check each effect
        used = "rounds"
        ci = {k: v for r in selected for k, v in r.ci95.items()}
        warns = [w for r in selected for w in r.warnings]
        joint = ft.FitResult(_joint_candidate(selected), x0, ci, math.nan, chain_val, base_val,
                             1.0 - chain_val / base_val, 0, 0.0, warns, None, selected[-1].Y)
    kept = list(selected)
    checks, dropped = [], []
    while kept:
        rests = [[q for q in kept if q is not r] for r in kept]
        outs = iter(_add_counts(prob, pmap(_fit_set, [
            (prob, rest, base, base_val, joint.values, MAX_NFEV, extra) for rest in rests if rest])))
        trials = []
        for r, rest in zip(kept, rests):
            fr = next(outs) if rest else None
            Yw, cw = (fr.Y, fr.val_cost) if fr is not None else (Y0, base_val)
            gain, imp = _with_without(prob, joint.Y, joint.val_cost, Yw, cw)
            part = _effect_part(prob, joint, r, extra, r is kept[0])
            ok = _kept_by_rule(gain, imp) and _plausible(prob, part)
            trials.append((r, gain, imp, ok, fr, Yw))
        r, gain, imp, ok, fr, Yw = min(trials, key=lambda t: (t[3], t[1]))
        if ok:
            break
        key = _cand_key(r.candidate)
        progress(f"  joint refit: {key} dropped (held-out gain {gain:+.1%} over the others, "
                 f"{imp:.2f} tolerance)")
        dropped.append({"effect": key, "held_out_gain": gain, "improvement_tol": imp})
        kept.remove(r)
        if fr is None:
            joint = None
            break
        joint = fr
    out = []
    for r, gain, imp, ok, fr, Yw in (trials if kept else []):
        if r not in kept:
            continue
        part = _effect_part(prob, joint, r, extra, r is kept[0])
        part.validation_gain, part.base_val_cost = gain, (fr.val_cost if fr else base_val)
        part.improvement = imp
        part.sys_before = _channel_sys(prob, Yw, prob.val_rows)
        part.sys_after = _channel_sys(prob, joint.Y, prob.val_rows)
        checks.append({"effect": _cand_key(r.candidate), "held_out_gain": gain,
                       "improvement_tol": imp, "kept": True})
        out.append(part)
    rep = {"effects": [_cand_key(r.candidate) for r in selected], "rule": JOINT_RULE,
           "held_out_cost_rounds": chain_val,
           "held_out_cost_joint": joint.val_cost if joint is not None else base_val,
           "values_from": used, "kept": checks, "dropped": dropped}
    if joint is None:
        return [], Y0, base_val, rep
    return out, joint.Y, joint.val_cost, rep


def tied_with(best, ok) -> list:
    """The plant candidates among ``ok`` (those that pass the selection) that explain the
    held-out part as well as ``best`` does, to within TIE_FRAC of its held-out cost: the
    session cannot tell them apart (on a lift-lower cycle with the valve open, a pump and a
    cylinder leakage drain the same connected volume), so the report names them beside the
    selected effect instead of implying the choice was made by the data."""
    if best.candidate.kind == "sensor":
        return []
    return [r for r in ok if r is not best and r.candidate.kind != "sensor"
            and r.candidate.effect != best.candidate.effect
            and r.val_cost <= best.val_cost * (1.0 + TIE_FRAC)]


def run_calibration(session, profile, progress=print_progress) -> dict:
    t_start = time.perf_counter()
    profile = read_sensor_effects(profile)
    prob = ft.Problem(profile, session, progress)
    progress(f"session {session.name}: {prob.n} samples at {1 / prob.dt_s:.0f} Hz, "
             f"{len(prob.channels)} channels; train t < {prob.t[prob.n_train]:.2f} s, held out after")
    base: dict = {}
    start_note, start_warning = initial_state(prob, progress)
    start_rep = None
    pos = sa.position_channel(prob)
    if start_warning and pos is not None and pos in _start_mismatch(prob, prob.simulate({})):
        start_note, start_warning, start_rep = _start_or_sensor(prob, pos, progress)
    Y0 = prob.simulate(base)
    progress(f"nominal replay: {prob.sim_time:.2f} s wall")
    base_val = ft.robust_cost(prob.residual(Y0, prob.val_rows))
    sig = dg.named_signatures(prob)
    tun = tunables(profile)
    all_rows = np.arange(prob.i0, prob.n)
    sys0 = _channel_sys(prob, Y0, prob.val_rows)
    desc0 = dg.describe(prob, prob.raw_residual(Y0, np.arange(prob.n)), all_rows, sig)
    significant0 = [c for j, c in enumerate(prob.channels) if sys0[j] > prob.tol[j]]
    for j, c in enumerate(prob.channels):
        s = prob.specs[j]
        progress(f"  {c}: held-out systematic residual {sys0[j]:.3g} {s.unit} rms, "
                 f"tolerance {s.tol:.3g} ({'significant' if c in significant0 else 'within'})")

    selected: list[ft.FitResult] = []
    candidates_report = []
    current = dict(base)
    Ycur, cur_val = Y0, base_val
    warnings: list[str] = [start_warning] if start_warning else []
    if start_rep is not None:
        warnings.append(sa.text(start_rep))
    warnings += [f"command {u}: {n}" for u, n in prob.command_notes.items()
                 if "held for each logged sample" in n]
    done_keys: set[str] = set()
    drift_report: dict = {}
    refused_sensor: dict = {}      # channel -> why its (otherwise winning) sensor effect was refused
    ties: dict = {}                # selected effect -> (the rivals it is not told from, the warning)

    for rnd in range(MAX_EFFECTS):
        sys_c = _channel_sys(prob, Ycur, prob.val_rows)
        desc = dg.describe(prob, prob.raw_residual(Ycur, np.arange(prob.n)), all_rows, sig)
        sig_ch = [c for j, c in enumerate(prob.channels) if sys_c[j] > prob.tol[j]]
        if not sig_ch:
            break
        if rnd > 0 and not any(dg.is_structured(desc[c]) for c in sig_ch):
            break
        progress(f"round {rnd + 1}: residual beyond tolerance on {', '.join(sig_ch)}; ranking candidates")
        cands = [c for c in ft.plant_candidates(profile, float(prob.t[-1] - prob.t[0]))
                 if c.effect not in done_keys]
        # the effects the profile already has, their parameters re-fitted (wear, drift)
        cands += kn.refit_candidates(profile, done_keys)
        Yb_train = prob.simulate(current, rows=prob.n_fit)
        ranked = dg.sensitivity_rank(prob, cands, current, Yb_train, progress, pmap=pmap)
        to_fit = _to_fit(ranked)
        # a session that starts elsewhere leaves offsets behind (oil the model's empty line
        # takes from the cylinder lowers the load for the whole session): no sensor offset
        # is fitted on it, the warning says why
        scands = [c for c in ft.sensor_candidates(prob, Ycur)
                  if _cand_key(c) not in done_keys
                  and not (start_warning and c.effect == "sensor_offset")]
        results = []
        progress(f"  fitting {', '.join(c.effect for c, *_ in to_fit) or 'no plant effect'} ...")
        fits = pmap(_fit_job, [(prob, c, current, cur_val, x0, MAX_NFEV, tun) for c, r2, x0 in to_fit])
        for (c, r2, x0), (res, nsim, tsim) in zip(to_fit, fits):
            prob.n_sims += nsim
            prob.sim_time += tsim
            res.signature_r2 = r2
            progress(f"    {c.effect}: held-out gain {res.validation_gain:+.1%} "
                     f"({res.nfev} evaluations, {res.wall_s:.1f} s)")
            if c.effect in ft.SHAPES and res.validation_gain >= 0.5 * GAIN_MIN:
                # a contender (its usual fit wins half the selection's gain): fit its parts
                res = fit_shape(prob, res, current, cur_val, Ycur, tun, progress)
                res.signature_r2 = r2
            results.append(res)
        for c in scands:
            res = ft.fit_candidate(prob, c, current, cur_val, max_nfev=MAX_NFEV)
            res.signature_r2 = None
            results.append(res)
        trends = _drift_review(prob, results, cands, current, cur_val, tun, progress)
        best_s = max((r for r in results if r.candidate.kind == "sensor"),
                     key=lambda r: r.validation_gain, default=None)
        if best_s is not None:
            progress(f"  best sensor effect: {_cand_key(best_s.candidate)} held-out gain "
                     f"{best_s.validation_gain:+.1%}")
        for r in results:
            sysr = _channel_sys(prob, r.Y, prob.val_rows)
            r.improvement = float(np.max((sys_c - sysr) / prob.tol))
            r.sys_after = sysr
            r.sys_before = sys_c
            candidates_report.append(_cand_json(prob, r, rnd))
        for r in results:
            why = sensor_beyond_accuracy(prob, r)
            if why:
                r.blocked = why
                if _kept_by_rule(r.validation_gain, r.improvement):
                    refused_sensor.setdefault(r.candidate.channel, why)
        for cj, r in zip(candidates_report[-len(results):], results):
            if getattr(r, "blocked", None):
                cj["blocked"] = r.blocked
        ok = selectable(prob, results)
        for e, tr in trends.items():     # the first round's test, or the one that selects
            if e not in drift_report or tr["significant"]:
                drift_report[e] = {"round": rnd + 1, **tr, "selected": False}
        if not ok:
            progress("  no candidate explains the residual on the held-out part")
            break
        best = max(ok, key=lambda r: r.validation_gain)
        picked = best
        if best.candidate.kind == "plant" and best.nfev >= MAX_NFEV:
            progress(f"  polishing {best.candidate.effect} ...")
            x0 = {fp.name: best.values[fp.name] for fp in best.candidate.params}
            x0.update({fp.name: best.values[fp.name] for fp in tun if fp.name in best.values})
            pol = ft.fit_candidate(prob, best.candidate, current, cur_val, x0=x0,
                                   max_nfev=2 * MAX_NFEV, extra=tun)
            if pol.val_cost < best.val_cost:
                pol.signature_r2 = best.signature_r2
                pol.improvement, pol.sys_after = best.improvement, best.sys_after
                pol.sys_before = best.sys_before
                pol.shape = getattr(best, "shape", None)
                if pol.shape:
                    pol.warnings = _shape_warnings(pol)
                best = pol
        progress(f"  selected {_cand_key(best.candidate)} (held-out gain {best.validation_gain:+.1%})")
        rivals = tied_with(best, ok)
        if rivals:
            key = _cand_key(best.candidate)
            w = (f"{key}: the session does not tell it from "
                 + ", ".join(f"{_cand_key(r.candidate)} (held-out gain {r.validation_gain:+.2%} "
                             f"against {best.validation_gain:+.2%})" for r in rivals)
                 + f", a held-out cost within {TIE_FRAC:.0%}: the larger gain is kept; a session "
                 "that separates them decides (for the two leakages, a hold with the valve "
                 "closed, where only the cylinder's lowers the load)")
            progress(f"  {w}")
            ties[key] = ([{"effect": _cand_key(r.candidate), "held_out_gain": r.validation_gain,
                           "params": _short_params(r.values)} for r in rivals], w)
        selected.append(best)
        done_keys.add(_cand_key(best.candidate))
        if best.candidate.effect in drift_report and (
                best.candidate.kind == "drift" or best.candidate.effect in dr.DRIFTS
                and dr.DRIFTS[best.candidate.effect].plain_is_drift):
            drift_report[best.candidate.effect]["selected"] = True
        for w in best.warnings:
            warnings.append(f"{_cand_key(best.candidate)}: {w}")
        current.update(best.values)
        if best.candidate.effect == "sensor_offset":
            prob.no_nuisance.add(best.candidate.channel)
        Ycur, cur_val = best.Y, best.val_cost
        for cj, r in zip(candidates_report[-len(results):], results):
            if r is picked:
                cj["selected"] = True

    joint_rep = None
    if JOINT_REFIT and len(selected) >= 2:
        selected, Ycur, cur_val, joint_rep = joint_refit(prob, selected, base, base_val, Y0,
                                                         tun, progress)
        for d in joint_rep["dropped"]:
            for cj in candidates_report:
                if cj["selected"] and _cand_key_json(cj) == d["effect"]:
                    cj["selected"] = False
                    cj["dropped_in_joint_refit"] = True
        warnings = [w for w in warnings if not any(w.startswith(f"{k}: ") for k in joint_rep["effects"])]
        warnings += [f"{_cand_key(r.candidate)}: {w}" for r in selected for w in r.warnings]
        prob.no_nuisance = {r.candidate.channel for r in selected if r.candidate.effect == "sensor_offset"}
        current = dict(base)
        for r in selected:
            current.update(r.values)

    # verdict, per channel and overall
    sys_f = _channel_sys(prob, Ycur, prob.val_rows)
    desc_f = dg.describe(prob, prob.raw_residual(Ycur, np.arange(prob.n)), prob.val_rows, sig)
    channels = channel_verdicts(prob, sys0, sys_f, desc_f, selected)
    refused_sensor_structure(channels, refused_sensor)
    unexplained = {c: {k: d[k] for k in ("signature", "correlations", "spectral_peak_hz")}
                   for c, d in channels.items() if d["verdict"] == "unexplained"}
    if unexplained:
        verdict = "unexplained_residual"
    elif selected:
        verdict = "effect_found"
    else:
        verdict = "no_missing_effect"
    # beyond the catalogue: the law the unexplained channels follow (hil.analysis.laws)
    proposed = (laws.propose(prob, current, Ycur, list(unexplained), cur_val, progress)
                if unexplained else None)
    for c, d in channels.items():
        progress(f"  {c}: {d['verdict']}" + (f" ({', '.join(d['effects'])})" if d["effects"] else "")
                 + f", held-out systematic residual {d['residual_rms']:.3g} {d['unit']} rms")
    progress(f"verdict: {verdict}" + (f" ({', '.join(_cand_key(r.candidate) for r in selected)})" if selected else ""))

    # before / after on the held-out part, no nuisance (the profile as given / as written)
    before, after = {}, {}
    for j, c in enumerate(prob.channels):
        s = prob.specs[j]
        v = prob.val_rows
        before[c] = indicator(prob.meas[v, j], Y0[v, j], s)
        after[c] = indicator(prob.meas[v, j], Ycur[v, j], s)
    params = {}
    for r in selected:
        if getattr(r, "shape", None):
            sp = shape_params(prob, r)
            if r.candidate.kind == kn.KIND:      # a re-fit: each supported part's change
                for short, d in sp.items():
                    if d.get("value") is not None:
                        d.update(_refit_change(profile, "effects." + short, d["value"]))
            params.update(sp)
        fps = {fp.name: fp for fp in r.candidate.params if not getattr(r, "shape", None)}
        for name, val in r.values.items():
            if name.endswith(".on") or name not in fps:
                continue
            lo, hi = r.ci95.get(name, (math.nan, math.nan))
            why = not_identifiable(fps[name], val, lo, hi)
            params[name.removeprefix("effects.")] = {
                "value": val, "unit": _param_unit(prob, name),
                "ci95": ([lo if math.isfinite(lo) else None, hi if math.isfinite(hi) else None]
                         if why is None else [None, None]),
                "identifiable": why is None,
                **({"not_identifiable": why} if why else {}),
                **(_refit_change(profile, name, val) if r.candidate.kind == kn.KIND else {})}
        for fp in tun:
            if fp.name in r.values:
                lo, hi = r.ci95.get(fp.name, (math.nan, math.nan))
                params[fp.name] = {"value": r.values[fp.name], "unit": fp.unit,
                                   "ci95": [lo, hi], "tunable": True}
    kept_keys = {_cand_key(r.candidate) for r in selected}   # after the joint refit
    report = {
        "session": session.name, "profile": profile.name,
        "verdict": verdict,
        "selected": sorted({r.candidate.effect for r in selected},
                           key=[r.candidate.effect for r in selected].index),
        "known_effects": {r.candidate.effect: kn.changes(r, profile) for r in selected
                          if r.candidate.kind == kn.KIND},
        "candidates": candidates_report,
        "params": params,
        "shapes": {r.candidate.effect: r.shape for r in selected if getattr(r, "shape", None)},
        "joint_refit": joint_rep,
        "before": before, "after": after,
        "channels": channels,
        "unexplained": unexplained,
        "proposed": ({k: v for k, v in proposed.items() if not k.startswith("_")}
                     if proposed else None),
        "drift": drift_report,
        "imperfections": {c: {"residual_rms": d["residual_rms"], "unit": d["unit"],
                              "signature": d["signature"]}
                          for c, d in channels.items() if d["verdict"] == "imperfection"},
        "indistinguishable": {k: t[0] for k, t in ties.items() if k in kept_keys},
        "initial_state": ({k: v for k, v in start_rep.items() if not k.startswith("_")}
                          if start_rep else None),
        "warnings": warnings + [t[1] for k, t in ties.items() if k in kept_keys],
        "method": {
            "split": f"train: first {ft.TRAIN_FRAC:.0%} (t < {prob.t[prob.n_train]:.3f} s), "
                     f"held out: last {1 - ft.TRAIN_FRAC:.0%}; before/after on the held-out part",
            "loss": "soft_l1, residuals in tolerance units", "gain_min": GAIN_MIN,
            "tolerance": {c: {"value": prob.specs[j].tol, "unit": prob.specs[j].unit,
                              "accuracy": prob.specs[j].accuracy,
                              "accuracy_source": prob.specs[j].accuracy_source,
                              "noise_sigma": prob.specs[j].noise,
                              "set_by": tolerance_rule(prob.specs[j])}
                          for j, c in enumerate(prob.channels)},
            "leftover_rule": LEFTOVER_RULE,
            "shape_rule": SHAPE_RULE,
            "joint_rule": JOINT_RULE if JOINT_REFIT else None,
            "max_effects": MAX_EFFECTS,
            "initial_state": start_note,
            "commands": {u: prob.command_notes.get(u, "logged at the session's rate")
                         for u in prob.model.inputs},
            "diagnosis_before": {c: {"corr": [[n, round(r, 3)] for n, r in desc0[c]["corr"][:4]],
                                     "peak": desc0[c]["peak"]} for c in prob.channels},
            "simulations": prob.n_sims, "sim_wall_s": prob.sim_time,
            "wall_s": time.perf_counter() - t_start,
        },
    }
    report["_internal"] = {"prob": prob, "Y0": Y0, "Y1": Ycur, "selected": selected,
                           "proposed": proposed}
    return report


def _refit_change(profile, name, val) -> dict:
    """A re-fitted parameter of an effect the profile has on: its profile value and the
    relative change from it (hil.analysis.known)."""
    old = float(profile.values.get(name, 0.0))
    return {"profile_value": old, "change": (val / old - 1.0) if old != 0.0 else None}


def indicator(y, m, spec):
    d = indices(y, m, rel_floor=max(spec.accuracy, 0.02 * spec.full_scale))
    d.pop("n", None)
    d = {k: (None if (isinstance(v, float) and not math.isfinite(v)) else v) for k, v in d.items()}
    d["unit"] = spec.unit
    return d


def _cand_key_json(d):
    return d["effect"] if not d.get("channel") else f"{d['effect']}.{d['channel']}"


def _short_params(values: dict) -> dict:
    """A fit's values as the report names them (no ``effects.`` prefix, no ``on`` switch)."""
    return {k.removeprefix("effects."): v for k, v in values.items() if not k.endswith(".on")}


def _cand_json(prob, r, rnd):
    c = r.candidate
    d = {"effect": c.effect, "kind": c.kind, "round": rnd + 1,
         "params": _short_params(r.values),
         "validation_gain": r.validation_gain,
         "train_cost": r.train_cost, "val_cost": r.val_cost, "base_val_cost": r.base_val_cost,
         "signature_r2": getattr(r, "signature_r2", None),
         "improvement_tol": getattr(r, "improvement", None),
         "ci95": {k.removeprefix("effects."): list(v) for k, v in r.ci95.items()},
         "warnings": r.warnings, "evaluations": r.nfev, "wall_s": r.wall_s, "selected": False}
    if c.channel:
        d["channel"] = c.channel
    if getattr(r, "shape", None):
        d["supported_parts"] = list(r.shape["supported"])
    return d


# --------------------------------------------------------------------------------------------
# output

def clean_json(o):
    if isinstance(o, dict):
        return {k: clean_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean_json(v) for v in o]
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def complete_raw(profile_path: Path) -> dict:
    """The profile as the loader read it, standing on its own: a ``base:``'s sections merged
    in (hil.profiles: each section of the file replaces the base's whole), ``base``
    dropped, and a relative ``contract.file`` made absolute as the loader resolved it (from
    the profile's folder), so that the written profile is complete and loads from any
    folder."""
    prof = load_profile(profile_path)
    raw = copy.deepcopy(prof.raw)
    raw.pop("base", None)
    con = raw.get("contract")
    if isinstance(con, dict) and isinstance(con.get("file"), str):
        f = Path(con["file"])
        if not f.is_absolute():
            con["file"] = str((Path(prof.path).parent / f).resolve())
    return raw


def write_profile(profile_path: Path, report: dict, session_name: str, out: Path,
                  adopt: bool = False) -> Path:
    """The input profile (complete: :func:`complete_raw`) with the selected effects written
    under ``effects:`` (or, for sensor effects of a rig that does not declare them, under
    ``sensor_effects:``)."""
    raw = complete_raw(profile_path)
    internal = report["_internal"]
    prob = internal["prob"]
    model = prob.model
    for r in internal["selected"]:
        e = r.candidate.effect
        gain = r.validation_gain
        fitted = {fp.name for fp in r.candidate.params}
        src = (f"calibrated: hil calibrate on {session_name}, soft_l1 least squares on the first "
               f"{ft.TRAIN_FRAC:.0%}, held-out gain {gain:.1%}")
        if e in se.SENSOR_EFFECTS and not prob.rig_sensor:
            sec = raw.get("sensor_effects") or {}
            raw["sensor_effects"] = sec
        else:
            sec = raw.get("effects") or {}
            raw["effects"] = sec
        entry = sec.get(e) if isinstance(sec.get(e), dict) else {}
        if e in se.SENSOR_EFFECTS:
            ch = r.candidate.channel
            chentry = entry.setdefault(ch, {})
            for fp in r.candidate.params:
                pn = fp.name.split(".")[-1]
                lo, hi = r.ci95.get(fp.name, (math.nan, math.nan))
                chentry[pn] = {"value": float(r.values[fp.name]), "unit": _param_unit(prob, fp.name),
                               "source": f"{src}, ci95 [{lo:.4g}, {hi:.4g}]"}
        elif r.candidate.kind == kn.KIND:
            # an effect the profile has: the re-fitted parameters change, the rest stay
            for full in sorted(fitted):
                pn = full.split(".")[-1]
                lo, hi = r.ci95.get(full, (math.nan, math.nan))
                old = prob.profile.values.get(full, 0.0)
                entry[pn] = {"value": float(r.values[full]), "unit": model.params.get(full).unit,
                             "source": f"{src}, ci95 [{lo:.4g}, {hi:.4g}] (re-fitted: the "
                                       f"profile had {old:.4g})"}
        else:
            for p in CATALOGUE[e].params:
                full = f"effects.{e}.{p.name}"
                if full in fitted:
                    lo, hi = r.ci95.get(full, (math.nan, math.nan))
                    entry[p.name] = {"value": float(r.values[full]), "unit": model.params.get(full).unit,
                                     "source": f"{src}, ci95 [{lo:.4g}, {hi:.4g}]"}
                else:
                    left_out = [st for part, st in (getattr(r, "shape", None) or {"parts": {}})["parts"].items()
                                if st["status"] != "supported"
                                and any(pn == p.name for sp in ft.SHAPES[e] if sp.name == part
                                        for pn, *_ in sp.params)]
                    entry[p.name] = {"value": float(r.values.get(full, p.default)),
                                     "unit": model.params.get(full).unit,
                                     "source": (f"catalogue default (part absent): {left_out[0]['reason']} "
                                                "(hil calibrate)" if left_out else
                                                "catalogue default, not fitted (hil calibrate)")}
        sec[e] = entry
        for other in _carried_effects(r):
            # an effect the selected one carries (a laminar leakage a viscosity drift scales)
            oe = {}
            for p in CATALOGUE[other].params:
                full = f"effects.{other}.{p.name}"
                if full in r.values:
                    lo, hi = r.ci95.get(full, (math.nan, math.nan))
                    oe[p.name] = {"value": float(r.values[full]), "unit": model.params.get(full).unit,
                                  "source": f"{src}, ci95 [{lo:.4g}, {hi:.4g}] (fitted with {e})"}
            sec[other] = oe
        for fp in tunables_in(r, prob):
            set_leaf(raw, fp.name, float(r.values[fp.name]), src, fp.unit)
    if adopt and internal.get("proposed"):      # --adopt: the proposed laws as learned terms
        laws.adopt_into(raw, internal["proposed"], model, session_name)
    path = out / "profile.yaml"
    head = (f"# {raw.get('name', '')}: calibrated by hil calibrate on {session_name} "
            f"(verdict {report['verdict']}); see report.md\n")
    path.write_text(head + yaml.safe_dump(raw, sort_keys=False, allow_unicode=True))
    return path


def _carried_effects(r) -> list[str]:
    """The effects a selected result switches on beside its own (hil.analysis.drift: the
    leakage a viscosity drift carries)."""
    e = r.candidate.effect
    return [k.split(".")[1] for k in r.candidate.fixed
            if k.startswith("effects.") and k.endswith(".on") and k.split(".")[1] != e]


def tunables_in(r, prob):
    return [fp for fp in tunables(prob.profile) if fp.name in r.values]


def set_leaf(raw, dotted, value, src, si_unit):
    """A parameter leaf under ``params:`` set to ``value`` (SI): in the leaf's own unit when
    it has one, else in SI with ``si_unit`` written beside it (a value without its unit does
    not load)."""
    node = raw.setdefault("params", {})
    parts = dotted.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    leaf = node.get(parts[-1], {})
    if not isinstance(leaf, dict):
        leaf = {}
    if leaf.get("unit"):
        leaf["value"] = float(from_si(value, leaf["unit"]))
    else:
        leaf["value"], leaf["unit"] = float(value), si_unit
    leaf["source"] = src
    node[parts[-1]] = leaf


def fmt_num(v, f=1.0):
    """A report number (times ``f``, a display factor) in 4 significant digits; ``-`` for None."""
    if v is None:
        return "-"
    return f"{v * f:.4g}"


def error_table(report: dict) -> list[str]:
    """The report's "Error before and after (held-out part)" section, as markdown lines: per
    channel its mae (in the channel's display unit), mean_rel, k_ps and fit %."""
    lines = ["## Error before and after (held-out part)", "",
             "| channel | unit | mae before | mae after | mean_rel before | mean_rel after | "
             "k_ps before | k_ps after | fit % before | fit % after |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c, b in report["before"].items():
        a = report["after"][c]
        u, f = DISPLAY.get(b["unit"], (b["unit"], 1.0))
        lines.append(f"| {c} | {u} | {fmt_num(b['mae'], f)} | {fmt_num(a['mae'], f)} | {fmt_num(b['mean_rel'])} | "
                     f"{fmt_num(a['mean_rel'])} | {fmt_num(b['k_ps'])} | {fmt_num(a['k_ps'])} | "
                     f"{fmt_num(b['fit_pct'])} | {fmt_num(a['fit_pct'])} |")
    return lines


def tolerance_table(report: dict) -> list[str]:
    """The report's "Tolerances" section, as markdown lines: per channel its accuracy and
    where it comes from, the noise, the tolerance and what set it."""
    lines = ["## Tolerances", "", "| channel | accuracy | from | noise sigma | tolerance | set by |",
             "|---|---|---|---|---|---|"]
    for c, t in report["method"]["tolerance"].items():
        u, f = DISPLAY.get(t["unit"], (t["unit"], 1.0))
        lines.append(f"| {c} | {t['accuracy'] * f:.3g} {u} | {t['accuracy_source']} | "
                     f"{t['noise_sigma'] * f:.3g} {u} | {t['value'] * f:.3g} {u} | {t['set_by']} |")
    return lines


def write_markdown(report: dict, out: Path) -> Path:
    lines = [f"# Calibration of {report['profile']} on {report['session']}", "",
             f"**Verdict: {report['verdict']}**" + (f" — selected: {', '.join(report['selected'])}"
                                                     if report["selected"] else ""), "",
             report["method"]["split"] + ".", "", *error_table(report)]
    lines += ["", "## Fitted parameters", ""]
    if report["params"]:
        lines += ["| parameter | value | unit | ci95 |", "|---|---|---|---|"]
        for k, v in report["params"].items():
            ci = v["ci95"]
            ci_txt = (f"{fmt_num(ci[0])} .. {fmt_num(ci[1])}" if v.get("identifiable", True)
                      else f"not identifiable: {v['not_identifiable']}")
            lines.append(f"| {k} | {fmt_num(v['value'])} | {v['unit']} | {ci_txt} |")
    else:
        lines.append("none")
    for e, sh in (report.get("shapes") or {}).items():
        lines += ["", f"## Shape of {e}", "", f"Supported parts: {', '.join(sh['supported'])}.", "",
                  "| part | status | held-out gain with it | improvement (tolerances) | note |",
                  "|---|---|---|---|---|"]
        for part, st in sh["parts"].items():
            lines.append(f"| {part} | {st['status']} | {st['held_out_gain']:+.1%} | "
                         f"{st['improvement_tol']:.2f} | {st.get('reason', st.get('note', ''))} |")
        lines += ["", sh["rule"] + "."]
        sm = sh.get("sign_smoothing")
        if sm:
            lines += ["", f"Sign at zero velocity: tanh(v / {sm['param'].split('.')[-1]}), "
                          f"{sm['param']} = {fmt_num(sm['value'] * 1e3)} mm/s, not fitted: "
                          f"{sm['source']}."]
    jr = report.get("joint_refit")
    if jr:
        lines += ["", "## Joint refit", "", f"Effects from the rounds: {', '.join(jr['effects'])}; "
                  f"held-out cost {jr['held_out_cost_rounds']:.4g} after the rounds, "
                  f"{jr['held_out_cost_joint']:.4g} after the joint refit (values from the "
                  f"{jr['values_from']}).", "",
                  "| effect | held-out gain over the others | improvement (tolerances) | kept |",
                  "|---|---|---|---|"]
        for d in jr["kept"] + jr["dropped"]:
            lines.append(f"| {d['effect']} | {d['held_out_gain']:+.1%} | {d['improvement_tol']:.2f} | "
                         f"{'yes' if d in jr['kept'] else 'no: dropped'} |")
        lines += ["", jr["rule"] + "."]
    lines += ["", "## Candidates", "", "| round | effect | channel | held-out gain | signature r2 | "
              "selected | warnings |", "|---|---|---|---|---|---|---|"]
    for c in sorted(report["candidates"], key=lambda c: (c["round"], -c["validation_gain"])):
        r2 = c.get("signature_r2")
        lines.append(f"| {c['round']} | {c['effect']} | {c.get('channel', '')} | "
                     f"{c['validation_gain']:+.1%} | {'-' if r2 is None else f'{r2:.2f}'} | "
                     f"{'yes' if c['selected'] else ''} | "
                     f"{'; '.join(c['warnings'] + ([c['blocked']] if c.get('blocked') else []))} |")
    lines += _markdown_drift_known(report)
    ist = report.get("initial_state")
    if ist:
        lines += ["", "## Where the session starts", "", sa.text(ist) + ".", "", ist["rule"] + "."]
    lines += ["", "## Verdict per channel", "", "| channel | verdict | effects | held-out "
              "systematic residual before | after | removed | tolerance |",
              "|---|---|---|---|---|---|---|"]
    for c, d in report["channels"].items():
        u, f = DISPLAY.get(d["unit"], (d["unit"], 1.0))
        sh = d.get("share_removed")
        lines.append(f"| {c} | {d['verdict']} | {', '.join(d['effects']) or '-'} | "
                     f"{d['residual_rms_before'] * f:.3g} {u} | {d['residual_rms'] * f:.3g} {u} | "
                     f"{'-' if sh is None else f'{sh:.0%}'} | {d['tolerance'] * f:.3g} {u} |")
    lines += ["", report["method"]["leftover_rule"] + "."]
    removed = removed_text(report)
    if removed:
        lines += ["", "## How much of the residual was removed (held-out part)", ""] + removed
    if report["unexplained"]:
        lines += ["", "## Unexplained residual", ""]
        for c, d in report["unexplained"].items():
            lines.append(f"- {d['signature']}")
    if report["imperfections"]:
        lines += ["", "## Plain imperfection (no structure)", ""]
        for c, d in report["imperfections"].items():
            lines.append(f"- {d['signature']}")
    if report["warnings"]:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in report["warnings"]]
    lines += laws.markdown(report.get("proposed"))
    lines += ["", *tolerance_table(report)]
    lines += ["", f"{report['method']['simulations']} plant runs, "
              f"{report['method']['wall_s']:.1f} s wall.", "",
              "![fit](fit.png)", "", "![residual](residual.png)", ""]
    p = out / "report.md"
    p.write_text("\n".join(lines))
    return p


def _markdown_drift_known(report: dict) -> list[str]:
    """report.md's sections on drifting effects (the windows' trend test) and on re-fitted
    effects of the profile (their change from the profile's value)."""
    lines = []
    if report.get("drift"):
        lines += ["", "## Drift: windows across the session", "",
                  "| effect | round | windows (t s: value) | t / critical | drift | rate |",
                  "|---|---|---|---|---|---|"]
        for e, d in report["drift"].items():
            ws = ", ".join(f"{w['t_s']:.1f}: {w['value']:.3g}" + ("" if w["informative"] else " (-)")
                           for w in d["windows"])
            tt = (f"{d['t_stat']:+.2f} / {d['t_crit']:.2f}" if d.get("t_stat") is not None else "-")
            rate = (f"{d['rate']:+.3g} {d['rate_unit']} ({d['rate_definition']})"
                    if d.get("rate") is not None else "-")
            verdict = ("selected" if d["selected"] else "named" if d["significant"]
                       else f"no: {d.get('why', '')}")
            lines.append(f"| {e} | {d['round']} | {d['quantity']}: {ws} | {tt} | {verdict} | {rate} |")
    if report.get("known_effects"):
        lines += ["", "## Effects of the profile, re-fitted", "",
                  "| parameter | profile | fitted | change |", "|---|---|---|---|"]
        for e, ps in report["known_effects"].items():
            for k, v in ps.items():
                ch = "-" if v["change"] is None else f"{v['change']:+.1%}"
                lines.append(f"| {k} | {v['profile_value']:.4g} | {v['value']:.4g} | {ch} |")
    return lines


PLOT_BINS = 1600        # columns of a plot's envelope: twice the 800 pixels of fit.png's width


def envelope(t: np.ndarray, y: np.ndarray, bins: int = PLOT_BINS) -> tuple[np.ndarray, np.ndarray]:
    """A trace reduced to what a plot of ``bins`` columns can show: in each column its first,
    smallest and largest sample, in time order, and the trace's last sample, so that a spike
    or a step stays where it is. A trace of at most three samples a column is returned as it
    is. (Drawing every one of a session's tens of thousands of samples cost seconds a report
    and showed nothing more.)"""
    n = len(t)
    if n <= 3 * bins:
        return t, y
    edges = np.linspace(0, n, bins + 1).astype(np.int64)
    col = np.repeat(np.arange(bins), np.diff(edges))      # each sample's column
    keep = [edges[:-1], np.array([n - 1])]
    for fn in (np.fmin.reduceat, np.fmax.reduceat):
        v = fn(y, edges[:-1])
        # the index of that value in its column (the first one, where it occurs twice)
        hit = np.flatnonzero(y == v[col])
        first = np.full(bins, -1, dtype=np.int64)
        first[col[hit][::-1]] = hit[::-1]
        keep.append(first[first >= 0])
    idx = np.unique(np.concatenate(keep))
    return t[idx], y[idx]


def write_plots(report: dict, out: Path) -> list[Path]:
    import matplotlib          # heavy: imported only when the report is written
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    it = report["_internal"]
    prob, Y0, Y1 = it["prob"], it["Y0"], it["Y1"]
    m = len(prob.channels)
    t = prob.t
    t_split = t[prob.n_train]
    paths = []
    for kind in ("fit", "residual"):
        fig, axes = plt.subplots(m, 1, figsize=(10, 2.2 * m + 0.6), sharex=True, squeeze=False)
        for j, c in enumerate(prob.channels):
            ax = axes[j, 0]
            u, f = DISPLAY.get(prob.specs[j].unit, (prob.specs[j].unit, 1.0))
            if kind == "fit":
                ax.plot(*envelope(t, prob.meas[:, j] * f), "k", lw=0.8, label="measured")
                ax.plot(*envelope(t, Y0[:, j] * f), "C3", lw=0.8, label="model before")
                ax.plot(*envelope(t, Y1[:, j] * f), "C0", lw=0.8, ls="--", label="model after")
            else:
                ax.plot(*envelope(t, (prob.meas[:, j] - Y0[:, j]) * f), "C3", lw=0.6,
                        label="residual before")
                ax.plot(*envelope(t, (prob.meas[:, j] - Y1[:, j]) * f), "C0", lw=0.6,
                        label="residual after")
                tl = prob.specs[j].tol * f
                ax.axhspan(-tl, tl, color="0.85", zorder=0)
            ax.axvline(t_split, color="0.4", lw=0.8, ls=":")
            ax.set_ylabel(f"{c} [{u}]")
            if j == 0:
                ax.legend(loc="upper right", fontsize=7, ncol=3)
        axes[-1, 0].set_xlabel("t [s] (dotted: train | held out)")
        fig.suptitle(f"{report['session']}: {report['verdict']} "
                     f"{', '.join(report['selected'])}", fontsize=9)
        fig.tight_layout()
        p = out / f"{kind}.png"
        fig.savefig(p, dpi=80)
        plt.close(fig)
        paths.append(p)
    return paths


def write_outputs(report: dict, profile_path: Path, out: Path, plots: bool = True,
                  adopt: bool = False) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    public = {k: v for k, v in report.items() if k != "_internal"}
    (out / "report.json").write_text(json.dumps(clean_json(public), indent=2))
    write_markdown(public, out)
    if plots:
        write_plots(report, out)
    write_profile(profile_path, report, report["session"], out, adopt=adopt)
    return public


def calibrate(session_path, profile_name, out_dir, progress=print_progress, plots: bool = True,
              adopt: bool = False) -> dict:
    """Load the profile and the session, run the calibration, write DIR's files; returns
    the public report (report.json's content). ``plots`` False (``--no-plots``): no fit.png
    and residual.png, the rest the same (matplotlib's two figures cost a few CPU seconds a
    session, a fifth to a third of a short session's calibration: worth it for a fleet of
    hundreds, and for the test cases, of which one checks the plots)."""
    profile = load_profile(profile_name)
    session = load_session(session_path, profile)
    check_session(session, profile)
    report = run_calibration(session, profile, progress)
    out = Path(out_dir)
    if adopt and report.get("proposed"):
        report["proposed"]["adopted"] = sorted((report["_internal"]["proposed"] or {}).get("_adopt", {}))
    public = write_outputs(report, profile.path, out, plots=plots, adopt=adopt)
    progress(f"wrote {out / 'report.json'}, report.md, "
             + ("fit.png, residual.png, " if plots else "") + "profile.yaml")
    return public
