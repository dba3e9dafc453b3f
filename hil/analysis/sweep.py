"""The accumulator study (``hil sweep accumulator``, hil.commands.sweep): the Table 9 study of Rudzki 2025 (Figure 12) with our plant.

25 cases: pre-charge 20, 40, 60, 80, 100 bar x nominal volume 2, 1.5, 1, 0.7, 0.5 L; load in
the bucket 1400 kg; pump 34 L/min; the Figure 11 cycle (hil.analysis.cycles_wheel_loader)
from the top of the stroke, accumulator at its pre-charge. The six criteria, as the paper
defines them (sec. 3):

(a) E_rec: energy recovered, the paper's formula E = (1/10) p2 V2/(n-1) (1 - (p1/p2)^((n-1)/n))
    [kJ; bar, dm^3], n = 1.4, p1 the gas pressure before charging, p2 and V2 after charging.
    (Our plant's own integral of p dV is reported beside it: E_rec_model_kJ.)
(b) eta_uoe = E_released / E_recovered over the cycle (E_released by the same formula,
    from the state before discharging to the state after it).
(c) soc_mean: mean over the cycle of SOC_i = (p_i - p_min)/(p_max - p_min), p_min and p_max
    the lowest and highest accumulator pressure of the cycle.
(d) i_uoe = h_UOE / h_max: the height the load's centre of gravity is raised on stored
    energy (phase C) over the height of the whole lift.
(e) E_8h = E_rec * n_cycles, n_cycles = 8 h / t_cycle, t_cycle the time of our cycle until
    the boom is back at the top [MJ].
(f) saving = 1 - N_UOE / N: the supply energy sum(p1 Q / eta_c) over the lift (from the start
    of discharging until the top), eta_c = 0.9, with ERS over the same cycle without it.

Energy audit per case: the thermodynamic storage bound of that accumulator between its
pre-charge and the relief pressure (isothermal, the largest of all polytropic paths:
p0 V0 ln(p_relief/p0); the adiabatic n = 1.4 value beside it) and the potential energy the
boom and load release from the top to the bottom. Every paper figure is checked against both.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import time
from pathlib import Path

import numpy as np

from hil.analysis.cycles_wheel_loader import figure_11_cycle
from hil.analysis.fleet import dask_map
from hil.errors import HilError
from plant.rigs import wheel_loader as wl

PRECHARGE_BAR = (20.0, 40.0, 60.0, 80.0, 100.0)
VOLUME_L = (2.0, 1.5, 1.0, 0.7, 0.5)
LOAD_KG = 1400.0
PUMP_CMD = 34.0 / 64.0
ETA_C = 0.9
N_PAPER = 1.4
SHIFT_S = 8 * 3600.0
RATE = 1000.0

# Rudzki et al. 2025, sec. 3: the paper's reported figures (criterion, precharge bar, volume L, value)
PAPER_FIGURES = (
    ("E_rec_kJ", 60.0, 2.0, 524.74, "max"), ("E_rec_kJ", 60.0, 0.5, 271.96, "max for 0.5 L (pre-charge assumed 60 bar)"),
    ("E_rec_kJ", 100.0, 0.5, 185.16, "min"),
    ("eta_uoe", 20.0, 1.5, 0.998, "max"), ("eta_uoe", 20.0, 1.0, 0.998, "max"), ("eta_uoe", 100.0, 0.5, 0.96, "min"),
    ("soc_mean", 40.0, 1.0, 0.65, "max"), ("soc_mean", 100.0, 0.5, 0.37, "min"),
    ("i_uoe", 40.0, 2.0, 0.28, "max (2 L)"), ("i_uoe", 40.0, 0.5, 0.08, "0.5 L"),
    ("E_8h_MJ", 60.0, 2.0, 697.7, "max"), ("E_8h_MJ", 60.0, 0.5, 381.3, "max for 0.5 L (pre-charge assumed 60 bar)"),
    ("E_8h_MJ", 100.0, 0.5, 247.6, "min"),
    ("saving", 40.0, 2.0, 0.11, "max"), ("saving", 40.0, 0.5, 0.044, "0.5 L"), ("saving", 100.0, 0.5, 0.0013, "min"),
)
PAPER_OPTIMUM_BAR = {"E_rec_kJ": 60.0, "eta_uoe": 20.0, "soc_mean": "40 (60 in the conclusions)",
                     "i_uoe": 40.0, "E_8h_MJ": 60.0, "saving": 40.0}
CRITERIA = ("E_rec_kJ", "eta_uoe", "soc_mean", "i_uoe", "E_8h_MJ", "saving")


def paper_energy_kJ(p_low_bar, p_high_bar, V_high_dm3, n=N_PAPER):
    """Criterion (a)'s formula [kJ] (bar, dm^3)."""
    if p_high_bar <= p_low_bar:
        return 0.0
    return 0.1 * p_high_bar * V_high_dm3 / (n - 1.0) * (1.0 - (p_low_bar / p_high_bar) ** ((n - 1.0) / n))


def storage_bounds_kJ(p0_bar, V0_L, p_relief_bar):
    """(isothermal bound, adiabatic n=1.4 value) of the energy the gas can store between its
    pre-charge and the relief pressure [kJ]."""
    iso = 0.1 * p0_bar * V0_L * math.log(p_relief_bar / p0_bar)
    V2 = V0_L * (p0_bar / p_relief_bar) ** (1.0 / N_PAPER)
    return iso, paper_energy_kJ(p0_bar, p_relief_bar, V2)


def criteria(t, Y, phase, outputs, V0_L, p0_bar, E_supply_base_J, vmin_frac=0.1):
    """The six criteria (a)-(f) from one simulated ERS cycle (rows at RATE). ``Y`` columns are
    ``outputs``; ``phase`` indexes cycles_wheel_loader.PHASES; E_supply_base_J is the supply
    energy of the same lift without ERS."""
    o = {n: i for i, n in enumerate(outputs)}
    pa = Y[:, o["p_acc"]] / 1e5
    pg = np.maximum(pa, p0_bar)          # gas pressure (an empty accumulator's port can fall below p0)
    Vs = Y[:, o["V_acc"]] * 1e3                       # stored oil, dm^3
    Vg = np.maximum(V0_L - np.maximum(Vs, 0.0), V0_L * vmin_frac)
    iA = np.where(phase == 0)[0]
    iC = np.where(phase == 3)[0]
    iD = np.where(phase == 4)[0]
    k0, kA = iA[0], iA[-1]
    kC0, kC1 = iC[0], iC[-1]
    E_rec = paper_energy_kJ(pg[k0], pg[kA], Vg[kA])
    E_rel = paper_energy_kJ(pg[kC1], pg[kC0], Vg[kC0])
    eta = E_rel / E_rec if E_rec > 0 else float("nan")
    pmin, pmax = float(np.min(pa)), float(np.max(pa))
    soc = (pa - pmin) / (pmax - pmin) if pmax > pmin else np.zeros_like(pa)
    hl = Y[:, o["h_load"]]
    h_bot = float(np.min(hl))
    h_top = float(np.max(hl[iD]))
    h_uoe = float(hl[kC1] - hl[kC0])
    i_uoe = max(h_uoe, 0.0) / (h_top - h_bot) if h_top > h_bot else float("nan")
    dl = Y[:, o["dl"]]
    top = float(np.max(dl))
    reach = iD[dl[iD] >= top - 1e-3]
    k_top = int(reach[0]) if len(reach) else int(iD[-1])
    t_cycle = float(t[k_top] - t[0] + (t[1] - t[0]))
    n_cyc = SHIFT_S / t_cycle
    p1 = Y[:, o["p1"]]
    Qp = Y[:, o["Q_pump"]]
    dt = t[1] - t[0]
    E_sup = float(np.sum(p1[kC0:k_top + 1] * Qp[kC0:k_top + 1]) * dt / ETA_C)
    saving = 1.0 - E_sup / E_supply_base_J if E_supply_base_J > 0 else float("nan")
    return {"E_rec_kJ": E_rec, "eta_uoe": eta, "soc_mean": float(np.mean(soc)), "i_uoe": i_uoe,
            "E_8h_MJ": E_rec * n_cyc / 1000.0, "saving": saving, "t_cycle_s": t_cycle,
            "p_acc_after_charge_bar": float(pa[kA]), "E_released_kJ": E_rel,
            "E_supply_kJ": E_sup / 1e3, "h_uoe_m": h_uoe}


def _run_case(args):
    """One case in a worker: (precharge_bar, volume_L, p vector, dt, base supply) -> dict."""
    pre, vol, p, dt, E_base = args
    p = p.copy()
    p[wl.SPEC.index("acc.p0")] = pre * 1e5
    p[wl.SPEC.index("acc.V0")] = vol * 1e-3
    U, phase = figure_11_cycle(PUMP_CMD, RATE)
    n_sub = max(1, int(round(1.0 / (RATE * dt))))
    x = wl.init(p)
    Y = np.zeros((len(U), wl.N_OUT))
    wl.simulate(x, U, p, 1.0 / (RATE * n_sub), n_sub, Y)
    t = (np.arange(len(U)) + 1) / RATE
    c = criteria(t, Y, phase, wl.OUTPUTS, vol, pre, E_base, p[wl.SPEC.index("acc.vmin_frac")])
    o = {n: i for i, n in enumerate(wl.OUTPUTS)}
    # our own integral of p dV into the gas during charging (model energy)
    iA = np.where(phase == 0)[0]
    W = Y[:, o["E_acc"]]
    c["E_rec_model_kJ"] = float(W[iA[-1]] - W[iA[0]]) / 1e3
    dl = Y[:, o["dl"]]
    iB = np.where(phase == 2)[0]
    c["reached_bottom"] = bool(dl[iB].max() < 1e-3)
    c["reached_top"] = bool(dl.max() > p[wl.SPEC.index("cyl.stroke")] - 1e-3)
    iso, adi = storage_bounds_kJ(pre, vol, p[wl.SPEC.index("relief.p_crack")] / 1e5)
    g = p[wl.SPEC.index("env.g")]
    th_lo, th_hi = wl.theta_limits(p)
    _, M1, _ = wl.mass_terms(p)
    pe = g * M1 * (math.sin(th_hi) - math.sin(th_lo)) / 1e3
    c.update({"precharge_bar": pre, "volume_L": vol, "bound_kJ": iso, "bound_adiabatic_kJ": adi,
              "released_pe_kJ": pe,
              "within_bound": bool(c["E_rec_kJ"] <= iso + 1e-9 and c["E_rec_model_kJ"] <= iso + 1e-9),
              "within_pe": bool(c["E_rec_model_kJ"] <= pe + 1e-9)})
    return c


def _baseline_supply(p, dt):
    """Supply energy of the same lift without ERS [J] (and the trace for checks)."""
    U, phase = figure_11_cycle(PUMP_CMD, RATE, ers=False)
    n_sub = max(1, int(round(1.0 / (RATE * dt))))
    x = wl.init(p)
    Y = np.zeros((len(U), wl.N_OUT))
    wl.simulate(x, U, p, 1.0 / (RATE * n_sub), n_sub, Y)
    o = {n: i for i, n in enumerate(wl.OUTPUTS)}
    iC = np.where(phase == 3)[0]
    iD = np.where(phase == 4)[0]
    dl = Y[:, o["dl"]]
    top = float(np.max(dl[iD]))
    k_top = int(iD[dl[iD] >= top - 1e-3][0])
    E = float(np.sum(Y[iC[0]:k_top + 1, o["p1"]] * Y[iC[0]:k_top + 1, o["Q_pump"]]) / RATE / ETA_C)
    iB = np.where(phase == 2)[0]
    if dl[iB].max() > 1e-3 or top < p[wl.SPEC.index("cyl.stroke")] - 1e-3:
        raise HilError("sweep: baseline cycle: the boom did not reach the bottom and the top; lengthen the phases")
    return E


def sweep_vector(profile) -> np.ndarray:
    p = profile.param_vector({"load.m": LOAD_KG})
    p[wl.SPEC.index("init.x0")] = p[wl.SPEC.index("cyl.stroke")]      # start at the top
    return p


def run_sweep(profile, jobs: int | None = None, progress=print, scheduler: str | None = None) -> dict:
    """The cases of the study: on a fork pool of ``jobs`` processes (default), or on Dask
    with ``scheduler`` ("local": a LocalCluster of ``jobs`` workers; else a scheduler's
    address), the engine of hil calibrate's fleet runs (hil.analysis.fleet)."""
    p = sweep_vector(profile)
    dt = profile.dt
    E_base = _baseline_supply(p, dt)
    cases = [(pre, vol, p, dt, E_base) for pre in PRECHARGE_BAR for vol in VOLUME_L]
    jobs = jobs or min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()

    def done(k, r):
        progress(f"sweep: case {k + 1}/{len(cases)} p0 = {r['precharge_bar']:.0f} bar, "
                 f"V0 = {r['volume_L']:g} L: E_rec = {r['E_rec_kJ']:.2f} kJ")
    if scheduler:
        res = dask_map(_run_case, [(c,) for c in cases], scheduler=scheduler, workers=jobs,
                       on_result=done)
    elif jobs > 1:
        ctx = mp.get_context("fork")
        with ctx.Pool(jobs) as pool:
            res = []
            for k, r in enumerate(pool.imap(_run_case, cases)):
                res.append(r)
                progress(f"sweep: case {k + 1}/{len(cases)} p0 = {r['precharge_bar']:.0f} bar, "
                         f"V0 = {r['volume_L']:g} L: E_rec = {r['E_rec_kJ']:.2f} kJ")
    else:
        res = [_run_case(c) for c in cases]
    wall = time.perf_counter() - t0
    return {"cases": res, "wall_s": wall, "E_supply_without_ers_kJ": E_base / 1e3}


def _ours_optimum(cases, crit):
    out = {}
    for vol in VOLUME_L:
        cs = [c for c in cases if c["volume_L"] == vol]
        best = max(cs, key=lambda c: c[crit])
        worst = min(cs, key=lambda c: c[crit])
        out[f"{vol:g}L"] = {"best_precharge_bar": best["precharge_bar"], "max": best[crit],
                            "min": worst[crit], "min_precharge_bar": worst["precharge_bar"]}
    allb = max(cases, key=lambda c: c[crit])
    allw = min(cases, key=lambda c: c[crit])
    out["overall"] = {"max": allb[crit], "at": [allb["precharge_bar"], allb["volume_L"]],
                      "min": allw[crit], "min_at": [allw["precharge_bar"], allw["volume_L"]]}
    return out


def audit(cases, p_relief_bar=250.0):
    flags = []
    by = {(c["precharge_bar"], c["volume_L"]): c for c in cases}
    for crit, pre, vol, val, what in PAPER_FIGURES:
        c = by[(pre, vol)]
        iso, adi = storage_bounds_kJ(pre, vol, p_relief_bar)
        entry = {"criterion": crit, "precharge_bar": pre, "volume_L": vol, "paper": val, "what": what,
                 "ours": c[crit]}
        if crit == "E_rec_kJ":
            entry.update({"bound_kJ": iso, "released_pe_kJ": c["released_pe_kJ"],
                          "breaks_storage_bound": bool(val > iso), "breaks_pe_bound": bool(val > c["released_pe_kJ"])})
        elif crit == "E_8h_MJ":
            n_paper = 697.7e3 / 524.74         # the paper's own cycles per shift
            entry.update({"bound_MJ_at_paper_cycles": iso * n_paper / 1e3,
                          "pe_MJ_at_paper_cycles": c["released_pe_kJ"] * n_paper / 1e3,
                          "breaks_storage_bound": bool(val > iso * n_paper / 1e3),
                          "breaks_pe_bound": bool(val > c["released_pe_kJ"] * n_paper / 1e3)})
        elif crit in ("eta_uoe", "soc_mean", "i_uoe", "saving"):
            entry.update({"breaks_storage_bound": bool(not (0.0 <= val <= 1.0)), "breaks_pe_bound": False})
        flags.append(entry)
    ours = {"all_within_storage_bound": all(c["within_bound"] for c in cases),
            "all_cycles_complete": all(c["reached_bottom"] and c["reached_top"] for c in cases),
            "all_within_released_pe": all(c["within_pe"] for c in cases)}
    return {"paper_figures": flags, "ours": ours}


def plot(cases, path):
    import matplotlib          # heavy: imported only when the figure is drawn
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    titles = {"E_rec_kJ": "(a) recovered energy [kJ]", "eta_uoe": "(b) efficiency eta_UOE [-]",
              "soc_mean": "(c) mean SOC [-]", "i_uoe": "(d) i_UOE [-]", "E_8h_MJ": "(e) E_8h [MJ]",
              "saving": "(f) saving [-]"}
    fig, axs = plt.subplots(2, 3, figsize=(13, 7))
    for ax, crit in zip(axs.ravel(), CRITERIA):
        for vol in VOLUME_L:
            cs = sorted([c for c in cases if c["volume_L"] == vol], key=lambda c: c["precharge_bar"])
            ax.plot([c["precharge_bar"] for c in cs], [c[crit] for c in cs], "o-", label=f"{vol:g} L")
        ax.set_title(titles[crit])
        ax.set_xlabel("pre-charge [bar]")
        ax.grid(True, alpha=0.3)
    axs[0, 0].legend()
    fig.suptitle("Accumulator study (Rudzki 2025 Table 9 / Figure 12), our plant: 1400 kg, 34 L/min")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def accumulator_study(profile, jobs: int | None = None, progress=print,
                      scheduler: str | None = None) -> dict:
    """The 25 cases, the optimum per volume, the paper's figures and the energy audit
    (sweep.json's content) for a wheel_loader profile."""
    if profile.model.name != "wheel_loader":
        raise HilError(f"{profile.path}: rig: the accumulator sweep needs the wheel_loader rig, "
                       f"got '{profile.model.name}'")
    t0 = time.perf_counter()
    res = run_sweep(profile, jobs, progress, scheduler)
    cases = res["cases"]
    keys = ("precharge_bar", "volume_L", "E_rec_kJ", "eta_uoe", "soc_mean", "i_uoe", "E_8h_MJ", "saving",
            "bound_kJ", "released_pe_kJ")
    doc = {
        "cases": [{**{k: c[k] for k in keys}, **{k: v for k, v in c.items() if k not in keys}} for c in cases],
        "conditions": {"load_kg": LOAD_KG, "pump_L_min": PUMP_CMD * 64.0, "eta_c": ETA_C, "n_formula": N_PAPER,
                       "profile": str(profile.path), "dt_s": profile.dt},
        "paper_optimum_precharge_bar": PAPER_OPTIMUM_BAR,
        "ours_optimum": {c: _ours_optimum(cases, c) for c in CRITERIA},
        "paper_reported": [dict(zip(("criterion", "precharge_bar", "volume_L", "value", "what"), f)) for f in PAPER_FIGURES],
        "audit": audit(cases, profile.values["relief.p_crack"] / 1e5),
        "E_supply_without_ers_kJ": res["E_supply_without_ers_kJ"],
        "cases_wall_s": res["wall_s"],
    }
    doc["wall_s"] = time.perf_counter() - t0
    return doc


def write_study(doc: dict, out: Path) -> None:
    """``out/sweep.json`` and the six criteria's figure ``out/sweep.png``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(doc, indent=2))
    plot(doc["cases"], out / "sweep.png")
