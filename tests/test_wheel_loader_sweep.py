"""The accumulator sweep's criteria (a)-(f) on a trace computed by hand, and one real case."""

import math

import numpy as np
import pytest

from hil.analysis import sweep
from plant.rigs import wheel_loader as wl

O = {n: i for i, n in enumerate(wl.OUTPUTS)}


def test_criteria_on_a_case_computed_by_hand():
    rate = 10.0
    n = 60
    t = (np.arange(n) + 1) / rate
    phase = np.repeat([0, 1, 2, 3, 4], [10, 10, 10, 10, 20])
    Y = np.zeros((n, wl.N_OUT))
    V0, p0, kap = 1.0, 40.0, 1.3                 # L, bar
    pa = np.full(n, 100.0)
    pa[:10] = np.linspace(40.0, 100.0, 10)        # A: charge 40 -> 100 bar
    pa[30:40] = np.linspace(100.0, 70.0, 10)      # C: discharge 100 -> 70 bar
    pa[40:] = 70.0
    Vg_full = V0 * (p0 / 100.0) ** (1 / kap)      # gas volume after charging [L]
    Vs = np.where(pa > p0, V0 - V0 * (p0 / pa) ** (1 / kap), 0.0)
    Y[:, O["p_acc"]] = pa * 1e5
    Y[:, O["V_acc"]] = Vs * 1e-3
    h = np.zeros(n)
    h[:10] = 2.0
    h[10:20] = np.linspace(2.0, 0.0, 10)
    h[30:40] = np.linspace(0.0, 0.5, 10)          # lifted 0.5 m on stored energy
    h[40:45] = np.linspace(0.5, 2.0, 5)
    h[45:] = 2.0
    Y[:, O["h_load"]] = h
    Y[:, O["dl"]] = np.where(np.arange(n) >= 45, 0.7, 0.3)
    Y[:, O["p1"]] = 100e5
    Y[:, O["Q_pump"]] = 1e-3
    E_base = 40_000.0
    c = sweep.criteria(t, Y, phase, wl.OUTPUTS, V0, p0, E_base)
    # (a) by hand: 0.1 * p2 V2/(n-1) * (1 - (p1/p2)^((n-1)/n)), n = 1.4
    E_rec = 0.1 * 100.0 * Vg_full / 0.4 * (1 - (40.0 / 100.0) ** (0.4 / 1.4))
    assert c["E_rec_kJ"] == pytest.approx(E_rec, rel=1e-9)
    # (b) released from 100 to 70 bar from the same gas volume
    E_rel = 0.1 * 100.0 * Vg_full / 0.4 * (1 - (70.0 / 100.0) ** (0.4 / 1.4))
    assert c["eta_uoe"] == pytest.approx(E_rel / E_rec, rel=1e-9)
    # (c) SOC with p_min = 40, p_max = 100
    assert c["soc_mean"] == pytest.approx(np.sum((pa - 40.0) / 60.0) / n, rel=1e-12)
    # (d) 0.5 m of 2.0 m
    assert c["i_uoe"] == pytest.approx(0.25, rel=1e-12)
    # (e) top reached at row 45: t_cycle = 4.6 s
    assert c["t_cycle_s"] == pytest.approx(4.6, rel=1e-12)
    assert c["E_8h_MJ"] == pytest.approx(E_rec * 8 * 3600 / 4.6 / 1000, rel=1e-9)
    # (f) supply from the start of C (row 30) to the top (row 45): 16 rows of 100 bar * 1 L/s
    E_sup = 16 * 100e5 * 1e-3 * 0.1 / 0.9
    assert c["saving"] == pytest.approx(1 - E_sup / E_base, rel=1e-9)


def test_one_sweep_case_respects_the_bounds():
    from hil.profiles import load_profile
    prof = load_profile("wheel_loader")
    p = sweep.sweep_vector(prof)
    E_base = sweep._baseline_supply(p, prof.dt)
    c = sweep._run_case((60.0, 2.0, p, prof.dt, E_base))
    assert 0.0 < c["E_rec_kJ"] <= c["bound_kJ"]
    assert c["E_rec_model_kJ"] <= c["bound_kJ"]
    assert c["E_rec_model_kJ"] <= c["released_pe_kJ"]
    assert 0.0 <= c["soc_mean"] <= 1.0
    assert 0.0 < c["i_uoe"] < 1.0
    assert 0.0 < c["eta_uoe"] <= 1.0 + 1e-9
    assert c["saving"] > 0.0
    # the paper's 524.74 kJ for this case breaks both bounds
    assert 524.74 > c["bound_kJ"] and 524.74 > c["released_pe_kJ"]
