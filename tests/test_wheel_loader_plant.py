"""Wheel-loader plant: relief, end stops, accumulator in the circuit, ledger, steady state,
effects off = nominal bit for bit."""

import numpy as np
import pytest

from hil.analysis.cycles_wheel_loader import figure_11_cycle
from hil.profiles import load_profile
from plant.effects import CATALOGUE
from plant.ledger import closure
from plant.rigs import wheel_loader as wl

O = {n: i for i, n in enumerate(wl.OUTPUTS)}


@pytest.fixture(scope="module")
def prof():
    return load_profile("wheel_loader")


def _run(p, U, dt):
    x = wl.init(p)
    Y = np.zeros((len(U), wl.N_OUT))
    n_sub = max(1, int(round(1e-3 / dt)))
    wl.simulate(x, U, p, 1e-3 / n_sub, n_sub, Y)
    return x, Y


def test_relief_caps_pressure_and_stroke_end_holds(prof):
    p = prof.param_vector({"load.m": 1400.0})
    n = 12000
    U = np.zeros((n, 3))
    U[:, 0] = 1.0
    U[:, 2] = 1.0                     # full 64 L/min into the lift until the top stop
    x, Y = _run(p, U, prof.dt)
    stroke = prof.values["cyl.stroke"]
    dl = Y[:, O["dl"]]
    assert dl.max() <= stroke + 1e-12
    top = np.where(dl >= stroke - 1e-9)[0]
    assert len(top) > 2000                       # it reached the stop and stayed there
    assert np.all(dl[top[0]:] >= stroke - 1e-6)  # the stop holds while the pump pushes
    p_crack = prof.values["relief.p_crack"]
    Qp = prof.values["pump.Q_max"]
    bound = p_crack + Qp / prof.values["relief.k_open"]       # full flow over the relief
    assert Y[top[0] + 500:, O["p_v"]].max() <= bound * 1.001
    assert Y[top[0] + 500:, O["p_v"]].max() > p_crack          # the relief is what caps it
    assert Y[top[0] + 500:, O["p3"]].max() <= bound * 1.001   # the port shock valve caps the cap end
    assert Y[-1, O["Q_relief"]] > 0.3 * Qp
    # lowering to the bottom stop holds too
    U2 = np.zeros((12000, 3))         # 0.70 m at 60-90 mm/s, then 2 s or more on the stop
    U2[:, 0] = -1.0
    U2[:, 2] = 34 / 64
    Y2 = np.zeros((len(U2), wl.N_OUT))
    wl.simulate(x, U2, p, prof.dt, int(round(1e-3 / prof.dt)), Y2)
    assert Y2[:, O["dl"]].min() >= -1e-12
    assert np.all(Y2[-2000:, O["dl"]] <= 1e-6)


def _cycle(prof, **over):
    vals = {"load.m": 1400.0}
    vals.update(over)
    p = prof.param_vector(vals)
    p[wl.SPEC.index("init.x0")] = p[wl.SPEC.index("cyl.stroke")]
    U, phase = figure_11_cycle(34 / 64, 1000.0)
    x, Y = _run(p, U, prof.dt)
    return p, U, phase, Y


def test_accumulator_follows_polytropic_law_in_circuit(prof):
    p, U, phase, Y = _cycle(prof)
    p0, V0, kap = p[wl.SPEC.index("acc.p0")], p[wl.SPEC.index("acc.V0")], p[wl.SPEC.index("acc.kappa")]
    Vs = Y[:, O["V_acc"]]
    k = Vs > 1e-6
    assert k.sum() > 1000                       # it was charged
    inv = Y[k, O["p_acc"]] * (V0 - Vs[k]) ** kap
    assert np.max(np.abs(inv / (p0 * V0 ** kap) - 1.0)) < 1e-9
    assert Y[:, O["p_acc"]].max() > 1.5 * p0


def test_ledger_closes_over_full_ers_cycle(prof):
    p, U, phase, Y = _cycle(prof)
    y0 = wl.initial_outputs(p, U[0])
    c = closure(wl.LEDGER, wl.OUTPUTS, y0, Y[-1])
    assert c["inputs"] > 10e3
    assert abs(c["relative"]) < 0.01, c
    # every loss is non-negative
    for n in wl.LEDGER.losses:
        assert Y[-1, O[n]] >= -1e-6 * c["inputs"], n
    # the accumulator stored and released energy over the cycle
    assert Y[:, O["E_acc"]].max() > 1e3


def test_ledger_closes_with_effects_on(prof):
    over = {"effects.accumulator_heat.on": 1.0, "effects.accumulator_heat.tau": 5.0,
            "effects.cylinder_friction.on": 1.0, "effects.cylinder_friction.Fc": 500.0,
            "effects.cylinder_leakage.on": 1.0, "effects.cylinder_leakage.K": 1e-12,
            "effects.pump_leakage.on": 1.0, "effects.pump_leakage.K": 2e-12}
    p, U, phase, Y = _cycle(prof, **over)
    c = closure(wl.LEDGER, wl.OUTPUTS, wl.initial_outputs(p, U[0]), Y[-1])
    assert abs(c["relative"]) < 0.01, c
    assert Y[-1, O["E_leak"]] > 0 and Y[-1, O["E_heat"]] != 0.0


def test_effects_off_is_nominal_bit_for_bit(prof):
    U, _ = figure_11_cycle(34 / 64, 1000.0, t_charge=1.0, t_drop=1.0, t_store=0.2, t_discharge=0.5, t_lift=1.0)
    p = prof.param_vector({"load.m": 800.0})
    for name in wl.PARAMS.names:          # the nominal model: every effect flag off
        if name.startswith("effects.") and name.endswith(".on"):
            p[wl.SPEC.index(name)] = 0.0
    _, Y0 = _run(p, U, prof.dt)
    q = p.copy()
    options = {f"effects.{e}.{o.name}": o for e in wl.EFFECTS for o in CATALOGUE[e].options}
    for name in wl.PARAMS.names:          # change every effect parameter and option, flags off
        i = wl.SPEC.index(name)
        if name in options:
            q[i] = len(options[name].choices) - 1          # another choice than the default
        elif name.startswith("effects.") and not name.endswith(".on"):
            q[i] = q[i] * 1.7 + 0.3
    assert options and all(q[wl.SPEC.index(n)] != p[wl.SPEC.index(n)] for n in options)
    _, Y1 = _run(q, U, prof.dt)
    assert np.array_equal(Y0, Y1)
    assert len(wl.init(p)) == len(wl.STATES) and "y_base" in wl.STATES   # base state always there


@pytest.mark.parametrize("u,c", [(0.6, 0.2), (1.0, 34 / 64), (-0.5, 34 / 64), (-1.0, 0.2)])
def test_dynamic_plant_settles_to_steady_state(prof, u, c):
    """The dynamic plant at constant commands settles to steady_state at the same position.
    steady_state has no compressibility, so the check runs with the paper's Ec (the
    fluid_compliance effect off). With the profile's calibrated extra compliance the dynamic
    lift is about 4 % slower than the steady state at mid stroke: the flow that compresses the
    oil while the load pressure rises along the stroke (docs/plant.md)."""
    soft, tol = 0.0, 0.01
    p = prof.param_vector({"load.m": 500.0})
    p[wl.SPEC.index("effects.base_compliance.on")] = 0.0
    p[wl.SPEC.index("effects.fluid_compliance.on")] = soft
    stroke = p[wl.SPEC.index("cyl.stroke")]
    p[wl.SPEC.index("init.x0")] = 0.05 * stroke if u > 0 else 0.95 * stroke
    n = 14000
    U = np.zeros((n, 3))
    U[:, 0] = u
    U[:, 2] = c
    _, Y = _run(p, U, prof.dt)
    k = int(np.argmin(np.abs(Y[:, O["dl"]] - (0.7 if u > 0 else 0.3) * stroke)))
    assert 200 < k < n - 10
    out = np.zeros(7)
    wl.steady_state(p, u, c, Y[k, O["dl"]], out)
    assert Y[k, O["v_cyl"]] == pytest.approx(out[4], rel=tol)
    assert Y[k, O["p3"]] == pytest.approx(out[2], rel=0.02)
    tdp = 0.02 if not soft else 0.04
    assert Y[k, O["p2"]] - Y[k, O["p3"]] == pytest.approx(out[1] - out[2], rel=tdp, abs=0.3e5)
    if u > 0:       # Table 4's dp1 is a lifting quantity
        assert Y[k, O["p1"]] - Y[k, O["p2"]] == pytest.approx(out[0] - out[1], rel=tdp, abs=0.3e5)
    else:           # lowering: the rod end is fed by the pump side
        assert Y[k, O["p4"]] == pytest.approx(out[3], rel=0.05, abs=1e5)


def test_random_commands_stay_finite_and_bounded(prof):
    """What an ECU under test may send: commands jumping every 50-500 ms, ERS toggling,
    pump on and off. The plant stays finite, pressures stay between the cavitation clamp and
    the relief settings (plus the relief override), the stroke within its stops."""
    rng = np.random.default_rng(7)
    rows = []
    while len(rows) < 20000:
        n = int(rng.integers(50, 500))
        u = (rng.uniform(-1, 1), float(rng.integers(0, 2)), rng.choice([0.0, 0.3, 0.531, 1.0]))
        rows.extend([u] * n)
    U = np.array(rows[:20000])
    p = prof.param_vector({"load.m": 1400.0, "effects.base_compliance.on": 1.0,
                           "effects.base_compliance.k": 4e5, "effects.base_compliance.c": 1e4})
    x, Y = _run(p, U, prof.dt)
    assert np.all(np.isfinite(Y))
    top = prof.values["relief.p_crack"] + prof.values["pump.Q_max"] / prof.values["relief.k_open"]
    for ch in ("p1", "p3", "p4", "p_acc"):
        assert Y[:, O[ch]].max() < 1.05 * top, ch
        assert Y[:, O[ch]].min() >= prof.values["fluid.p_min"] - 1.0, ch
    assert Y[:, O["dl"]].min() >= -1e-12 and Y[:, O["dl"]].max() <= prof.values["cyl.stroke"] + 1e-12
    c = closure(wl.LEDGER, wl.OUTPUTS, wl.initial_outputs(p, U[0]), Y[-1])
    assert abs(c["relative"]) < 0.02, c


def test_a_warming_accumulator_wall_heats_the_held_charge(prof):
    """accumulator_heat with the wall at T0 + dT + warm*t: the gas follows the wall with its
    time constant (here 0.2 s, against a wall warming 2 K/s: a lag of 0.4 K), so a charge
    held while the ERS section is closed (phase B) sits at the wall's temperature, and its
    pressure follows the gas law at that temperature. dT = warm = 0 is the plain effect. The ledger still closes: the wall's heat into the gas is a negative
    E_heat. Kills: the wall's temperature not reaching the gas law (T_gas at T0), a rate
    applied with the wrong sign or time base (off by degrees), the heat left out of the
    ledger (closure off by the heat, about 1 %)."""
    heat = {"effects.accumulator_heat.on": 1.0, "effects.accumulator_heat.tau": 0.2}
    p0, U, phase, Yc = _cycle(prof, **heat)
    pz, _, _, Yz = _cycle(prof, **heat, **{"effects.accumulator_heat.dT": 0.0,
                                           "effects.accumulator_heat.warm": 0.0})
    assert np.array_equal(Yc, Yz)
    warm = 2.0
    pw, _, _, Yw = _cycle(prof, **heat, **{"effects.accumulator_heat.dT": 5.0,
                                           "effects.accumulator_heat.warm": warm})
    T0 = pw[wl.SPEC.index("acc.T0")]
    from hil.analysis.cycles_wheel_loader import PHASES
    kB = np.flatnonzero(phase == PHASES.index("B"))
    k = kB[-1]                                 # the end of the store
    t = (k + 1) * 1e-3                         # rows at 1 kHz (_run)
    T_wall = T0 + 5.0 + warm * t
    assert abs(Yw[k, O["T_gas"]] - T_wall) < 1.0, (Yw[k, O["T_gas"]], T_wall)
    assert abs(Yc[k, O["T_gas"]] - T0) < 0.1
    # the held charge's pressure by the gas law at the gas's temperature (p V_gas / T the
    # pre-charge's p0 V0 / T0; the charged volumes differ, the warm gas took less oil), and
    # above the cold wall's
    p_0, V0 = pw[wl.SPEC.index("acc.p0")], pw[wl.SPEC.index("acc.V0")]
    pv_T = Yw[k, O["p_acc"]] * (V0 - Yw[k, O["V_acc"]]) / Yw[k, O["T_gas"]]
    assert pv_T == pytest.approx(p_0 * V0 / T0, rel=1e-6)
    assert Yw[k, O["p_acc"]] > 1.05 * Yc[k, O["p_acc"]]
    c = closure(wl.LEDGER, wl.OUTPUTS, wl.initial_outputs(pw, U[0]), Yw[-1])
    assert abs(c["relative"]) < 0.01, c
    assert Yw[-1, O["E_heat"]] < Yc[-1, O["E_heat"]]
