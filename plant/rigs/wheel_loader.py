"""The valve-controlled boom lift of the Terex TL70s wheel loader with the accumulator
energy-recovery system (ERS), after Rudzki 2025 (Figures 7, 8, 10): the compiled step.
The names, parameters and channels are the numba-free spec ``plant.rigs.wheel_loader_spec``;
``MODEL`` is ``plant.rigs.get_rig("wheel_loader")``.

Circuit (pressures gauge, tank at 0):

    pump (flow source, Q = pump_cmd * Q_max) --hose L1--> valve inlet node p_v
        p_v --relief (250 bar)--> T,   p_v --open-centre gallery--> T
        p_v --P->A land-- p2 --hose L2 + port fitting--> cap ends p3 (2 cylinders)
        p3  --fitting + L2 + A->T land + return hose L4--> T
        p_v --P->B land--> hose L3 + fitting --> rod ends p4
        p4  --fitting + L3 + B->T land + L4--> T
        p3  --ERS section (ers_cmd)--> accumulator p_acc;  p4 --ERS section--> T
        port shock valves p3 -> T, p4 -> T
        anti-cavitation make-up checks T -> p3 and T -> p4
    p1 = p_v + dp_L1(Q)  (pump outlet);  p2 = p3 + dp_fit + dp_L2 (valve A port)

Components: plant.hydraulics.{fluid, line, orifice, valve, accumulator, cylinder_double,
chamber, relief}; the attachment is plant.boom.

Inputs: ``valve_cmd`` [-] (-1..1, + lifts), ``ers_cmd`` [-] (0/1), ``pump_cmd`` [-] (pump
flow as a fraction of ``pump.Q_max`` = 64 L/min; the Table 4/5/9 tests used 34 L/min, i.e.
0.531). Channels: p1, p2, p3, p4 [Pa], dl [m] (cylinder length change from the retracted
stop, the Kuebler draw-wire), p_acc [Pa].

One step of dt (fixed cost, no iteration):

1. line flows with fluid inertia (hoses L2, L3, L4): I dQ/dt = dp - R(Q), R = hoses (friction
   factor, plant.hydraulics.line) + lands and fittings (eq 12-13); implicit in R (one Newton
   step, so a closing land is stable) and, through step 3, implicit in the end pressures;
2. attachment: semi-implicit Euler of plant.boom's equations (theta, and the base y when the
   base_compliance effect is on); end stops hold (inelastic, the kinetic energy is booked);
3. the four node pressures (p_v, p3, p4, p_acc) by a linearly implicit Euler step: the
   algebraic flows (gallery, relief, ERS section, make-up, leakages) and the line flows are
   linearised at the start of the step and one 4x4 system is solved; cavitation clamp;
4. accumulator: stored oil volume from the ERS flow, gas pressure from p V^kappa = const
   (or the gas temperature with accumulator_heat).

Energy ledger (J, cumulative): input E_pump (pump outlet, Q*p1); losses E_line (hoses),
E_orifice (valve lands, fittings, ERS section, make-up valves), E_relief (main and port
shock valves), E_leak (pump and cylinder leakage), E_friction (cylinder), E_damping (tyres),
E_stop (end stops), E_heat (gas heat to the wall); stored E_pot, E_kin, E_acc (gas), E_fluid
(oil compression and hose inertia). The compression is booked as the work p (V/Be) dp: the
state function V p^2/(2 Be) less int p^2/(2 Be) dV (state W_dV), which the cylinders' strokes
make 0.85 % of the input over the Figure 11 cycle. ``plant.ledger.closure`` with ``LEDGER``
closes to 1.1e-4 of the input there at the profile's step, the same at dt/4
(tests/test_pins_ledger.py says where the rest sits).

``steady_state``: the same component equations without inertia and compressibility, solved
by a fixed bisection, for Table 4 (hil/analysis/tables_wheel_loader.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant import boom, learned
from plant.hydraulics import accumulator, cylinder_double, fluid, line, orifice, relief, valve
from plant.jit import key_cache_on_layout
from plant.rig import indices
from plant.rigs import get_rig
# the spec's names, re-exported for the callers (wl.OUTPUTS, wl.LEDGER, ...)
from plant.rigs.wheel_loader_spec import (CHANNEL_UNITS, CHANNELS, EFFECTS, INPUTS, INTERNAL,
                                          LEDGER, OUTPUTS, PARAMS, SPEC, STATES)

key_cache_on_layout(__name__, SPEC.layout_key())

_I = PARAMS.index
P_G = _I("env.g")
P_RHO, P_NU, P_EC, P_PMIN = (_I(f"fluid.{k}") for k in ("rho", "nu", "Ec", "p_min"))
P_QMAX = _I("pump.Q_max")
P_RPC, P_RK, P_RQ = (_I(f"relief.{k}") for k in ("p_crack", "k_open", "Q_max"))
P_L1L, P_L1D, P_L2L, P_L2D, P_L3L, P_L3D, P_L4L, P_L4D = (
    _I(f"line.{h}.{k}") for h in ("L1", "L2", "L3", "L4") for k in ("L", "D"))
P_EPS = _I("line.eps")
P_RET = _I("orifice.Re_T"); P_FD = _I("fitting.D"); P_FCD = _I("fitting.Cd")
P_VCD, P_APA, P_ABT, P_APB, P_AAT, P_ABYP, P_UC, P_ALEAK, P_VIN = (
    _I(f"valve.{k}") for k in ("Cd", "a_PA", "a_BT", "a_PB", "a_AT", "a_byp", "u_c", "A_leak", "V_in"))
P_MUPC = _I("makeup.p_crack"); P_MUA = _I("makeup.A")
P_ERSA = _I("ers.A"); P_ERSCD = _I("ers.Cd"); P_PRPC = _I("port_relief.p_crack")
P_AP0, P_AV0, P_AK, P_AGAM, P_AT0, P_AVP, P_AVMIN = (
    _I(f"acc.{k}") for k in ("p0", "V0", "kappa", "gamma", "T0", "V_port", "vmin_frac"))
P_CN, P_CD, P_Cd, P_CS, P_CV0C, P_CV0R, P_CB, P_CFC, P_CVE, P_CLK = (
    _I(f"cyl.{k}") for k in ("n", "D", "d", "stroke", "V0_cap", "V0_rod", "b", "Fc", "v_eps", "leak_K"))
P_BA, P_BRC, P_BPHI, P_BLMIN, P_BM, P_BRCG, P_BJ = (
    _I(f"boom.{k}") for k in ("a", "rc", "phi_off", "l_min", "m", "r_cg", "J"))
P_LM = _I("load.m"); P_LR = _I("load.R"); P_MB = _I("base.m_b"); P_X0 = _I("init.x0")
E_CF, E_CF_FC, E_CF_FS, E_CF_VS, E_CF_B, E_CF_VE = (
    _I(f"effects.cylinder_friction.{k}") for k in ("on", "Fc", "Fs", "vs", "b", "v_eps"))
E_PL = _I("effects.pump_leakage.on"); E_PL_K = _I("effects.pump_leakage.K")
E_CL = _I("effects.cylinder_leakage.on"); E_CL_K = _I("effects.cylinder_leakage.K")
E_FC = _I("effects.fluid_compliance.on"); E_FC_E = _I("effects.fluid_compliance.E_extra")
E_VD = _I("effects.valve_deadband.on"); E_VD_D = _I("effects.valve_deadband.d")
E_BC, E_BC_K, E_BC_C = (_I(f"effects.base_compliance.{k}") for k in ("on", "k", "c"))
E_VS, E_VS_R, E_VS_TAU = (_I(f"effects.viscosity_drift.{k}") for k in ("on", "r", "tau"))
E_AH, E_AH_TAU, E_AH_DT, E_AH_WARM = (
    _I(f"effects.accumulator_heat.{k}") for k in ("on", "tau", "dT", "warm"))
E_PF, E_PF_VR, E_PF_FC, E_PF_VE, E_PF_FORM, E_PF_NOM = (
    _I(f"effects.pressure_friction.{k}") for k in ("on", "v_ref", "f_c", "v_eps", "form", "nominal"))
# option codes (integers the step compares with)
PF_CAP_ONLY = SPEC.option_code("pressure_friction", "form", "cap_only")
PF_REPLACED = SPEC.option_code("pressure_friction", "nominal", "replaced")

U_VALVE, U_ERS, U_PUMP = indices(INPUTS, "valve_cmd", "ers_cmd", "pump_cmd")

N_STATE = len(STATES)
(S_TH, S_OM, S_Y, S_VY, S_PV, S_P3, S_P4, S_VS, S_TG, S_QPA, S_QAT, S_QPB, S_QBT, S_T) = indices(
    STATES, "theta", "omega", "y_base", "v_base", "p_v", "p3", "p4", "V_acc", "T_gas",
    "Q_PA", "Q_AT", "Q_PB", "Q_BT", "t")
(S_EPUMP, S_ELINE, S_EORI, S_EREL, S_ELEAK, S_EFRIC, S_EDAMP, S_ESTOP, S_WGAS, S_U0,
 S_WDV) = indices(
    STATES, "E_pump", "E_line", "E_orifice", "E_relief", "E_leak", "E_friction", "E_damping",
    "E_stop", "W_gas", "U_pot0", "W_dV")

N_OUT = len(OUTPUTS)
O_P1, O_P2, O_P3, O_P4, O_DL, O_PACC = indices(OUTPUTS, *CHANNELS)
P_LRN = _I("learned.0.on")
O_V, O_TH, O_Y, O_PV, O_QP, O_QCAP, O_QREL, O_QERS, O_VACC, O_TG, O_FL, O_HL = indices(OUTPUTS, *INTERNAL)
(O_EPUMP, O_ELINE, O_EORI, O_EREL, O_ELEAK, O_EFRIC, O_EDAMP, O_ESTOP, O_EHEAT, O_EPOT, O_EKIN,
 O_EACC, O_EFLUID) = indices(OUTPUTS, "E_pump", "E_line", "E_orifice", "E_relief", "E_leak",
                             "E_friction", "E_damping", "E_stop", "E_heat", "E_pot", "E_kin",
                             "E_acc", "E_fluid")


# ----------------------------------------------------------------------------- helpers
@njit(cache=True)
def mass_terms(p):
    """(m_all, M1, J) of attachment + load (+ body when the base is compliant)."""
    mL = p[P_LM]
    R = p[P_LR]
    M1 = p[P_BM] * p[P_BRCG] + mL * R
    J = p[P_BJ] + mL * R * R
    m_all = p[P_BM] + mL + p[P_MB]
    return m_all, M1, J


@njit(cache=True)
def _pf_w_rod(p):
    """Weight of the rod chamber's pressure force in pressure_friction: 1 with the option
    form = both_chambers, 0 with form = cap_only."""
    return 0.0 if p[E_PF_FORM] == PF_CAP_ONLY else 1.0


@njit(cache=True)
def _nominal_friction(v, n, p):
    """The n cylinders' nominal friction [N] (plant.hydraulics.cylinder_double.friction), 0
    when pressure_friction is on with nominal = replaced."""
    if p[E_PF] > 0.5 and p[E_PF_NOM] == PF_REPLACED:
        return 0.0
    return n * cylinder_double.friction(v, p[P_CB], p[P_CFC], p[P_CVE])


@njit(cache=True)
def _friction(v, p3, p4, n, A_cap, A_rod, p):
    """Friction force [N] of the n cylinders at velocity v: nominal + cylinder_friction +
    pressure_friction, each effect only when its flag is on. pressure_friction: F = n (p3
    A_cap + w_rod p4 A_rod) (v/v_ref + f_c tanh(v/v_eps)), the seals pressed by the oil
    (cylinder_double.pressure_friction), w_rod from the option form."""
    Ff = _nominal_friction(v, n, p)
    if p[E_CF] > 0.5:
        Ff += n * cylinder_double.stribeck(v, p[E_CF_FC], p[E_CF_FS], p[E_CF_VS], p[E_CF_B], p[E_CF_VE])
    if p[E_PF] > 0.5:
        Ff += n * cylinder_double.pressure_friction(v, p3, p4, A_cap, A_rod, _pf_w_rod(p), p[E_PF_VR],
                                                    p[E_PF_FC], p[E_PF_VE])
    return Ff


@njit(cache=True)
def _pf_phi(v, p):
    """pressure_friction's force per unit pressure force, v/v_ref + f_c tanh(v/v_eps) (0 when
    off): with it the steady force balance n (p3 A_cap - p4 A_rod) - F_f = F_load gives
    p3 = (F_load + F_f0 + n p4 A_rod (1 + w_rod phi)) / (n A_cap (1 - phi))."""
    if p[E_PF] > 0.5:
        return v / p[E_PF_VR] + p[E_PF_FC] * math.tanh(v / p[E_PF_VE])
    return 0.0


@njit(cache=True)
def theta_limits(p):
    a, rc, ph = p[P_BA], p[P_BRC], p[P_BPHI]
    return boom.angle(p[P_BLMIN], a, rc, ph), boom.angle(p[P_BLMIN] + p[P_CS], a, rc, ph)


@njit(cache=True)
def _path_R(Q, A_land, Cd, Lh, Dh, L4, D4, use4, Dfit, Cdfit, rho, nu, eps, ReT):
    """Series loss of a valve path: land + hose (+ return hose L4) + port fitting [Pa]
    and its hose part (for the ledger)."""
    r_land = orifice.pressure_drop(Q, A_land, Cd, rho, nu, ReT)
    r_fit = orifice.pressure_drop(Q, 0.25 * math.pi * Dfit * Dfit, Cdfit, rho, nu, ReT)
    r_hose = line.pressure_drop(Q, Dh, Lh, nu, rho, eps)
    if use4:
        r_hose += line.pressure_drop(Q, D4, L4, nu, rho, eps)
    return r_land + r_fit + r_hose, r_hose


@njit(cache=True)
def _path_eval(Q, A_land, Cd, Lh, Dh, L4, D4, use4, Dfit, Cdfit, rho, nu, eps, ReT):
    """(loss R, its hose part, dR/dQ, d(hose part)/dQ) of a valve path at flow Q (hose slope
    from plant.hydraulics.line.drop_and_slope, the orifices' analytically)."""
    Afit = 0.25 * math.pi * Dfit * Dfit
    r_or = (orifice.pressure_drop(Q, A_land, Cd, rho, nu, ReT)
            + orifice.pressure_drop(Q, Afit, Cdfit, rho, nu, ReT))
    s_or = orifice.slope(Q, A_land, Cd, rho, nu, ReT) + orifice.slope(Q, Afit, Cdfit, rho, nu, ReT)
    h0, sh = line.drop_and_slope(Q, Dh, Lh, nu, rho, eps)
    if use4:
        h4, s4 = line.drop_and_slope(Q, D4, L4, nu, rho, eps)
        h0 += h4
        sh += s4
    return r_or + h0, h0, s_or + sh, sh


@njit(cache=True)
def _makeup(p, pT, pc, A, Cd, rho, nu, ReT):
    """Anti-cavitation check T -> chamber: (flow into the chamber, conductance)."""
    dp = pT - pc - p
    if dp <= 0.0:
        return 0.0, 0.0
    return orifice.flow(dp, A, Cd, rho, nu, ReT), orifice.conductance(dp, A, Cd, rho, nu, ReT)


@njit(cache=True)
def _relief(pv, p):
    q = relief.flow(pv, p[P_RPC], p[P_RK], p[P_RQ])
    g = p[P_RK] if (q > 0.0 and q < p[P_RQ]) else 0.0
    return q, g


@njit(cache=True)
def _port_relief(pc, p):
    q = relief.flow(pc, p[P_PRPC], p[P_RK], p[P_RQ])
    g = p[P_RK] if (q > 0.0 and q < p[P_RQ]) else 0.0
    return q, g


@njit(cache=True)
def init(p):
    x = np.zeros(N_STATE)
    a, rc, ph = p[P_BA], p[P_BRC], p[P_BPHI]
    n = p[P_CN]
    A_cap, A_rod = cylinder_double.areas(p[P_CD], p[P_Cd])
    x0 = min(max(p[P_X0], 0.0), p[P_CS])
    th = boom.angle(p[P_BLMIN] + x0, a, rc, ph)
    m_all, M1, J = mass_terms(p)
    h = boom.lever(th, a, rc, ph)
    x[S_TH] = th
    x[S_P3] = p[P_G] * M1 * math.cos(th) / (h * n * A_cap)   # static holding pressure, p4 = 0
    x[S_P4] = 0.0
    x[S_PV] = 0.0
    x[S_VS] = 0.0
    x[S_TG] = p[P_AT0]
    if p[E_BC] > 0.5:
        x[S_Y] = -p[P_G] * m_all / p[E_BC_K]
    x[S_U0] = boom.potential(th, x[S_Y], p[P_G], M1, m_all, p[E_BC_K], p[E_BC])
    return x


@njit(cache=True)
def _solve4(M, F, out):
    """Gaussian elimination without pivoting (M is diagonally dominant); fixed cost."""
    for k in range(4):
        piv = M[k, k]
        for i in range(k + 1, 4):
            f = M[i, k] / piv
            if f != 0.0:
                for j in range(k, 4):
                    M[i, j] -= f * M[k, j]
                F[i] -= f * F[k]
    for i in range(3, -1, -1):
        s = F[i]
        for j in range(i + 1, 4):
            s -= M[i, j] * out[j]
        out[i] = s / M[i, i]


@njit(cache=True)
def _advance(x, u, p, dt, M, F, dP):
    g = p[P_G]
    rho = p[P_RHO]
    nu = fluid.viscosity(p[P_NU], x[S_T], p[E_VS], p[E_VS_R], p[E_VS_TAU])
    Be = fluid.bulk_modulus(p[P_EC], p[E_FC], p[E_FC_E])
    ReT = p[P_RET]
    eps = p[P_EPS]
    a, rc, ph = p[P_BA], p[P_BRC], p[P_BPHI]
    n = p[P_CN]
    A_cap, A_rod = cylinder_double.areas(p[P_CD], p[P_Cd])
    m_all, M1, J = mass_terms(p)
    base_on = p[E_BC]
    kb = p[E_BC_K]
    cb = p[E_BC_C]

    # --- commands
    ucmd = valve.deadband(u[U_VALVE], p[E_VD], p[E_VD_D])
    ers = 1.0 if u[U_ERS] > 0.5 else 0.0
    pc = u[U_PUMP]
    if pc < 0.0:
        pc = 0.0
    elif pc > 1.0:
        pc = 1.0
    Qp = pc * p[P_QMAX]
    A_PA, A_BT, A_PB, A_AT, A_byp = valve.land_areas(
        ucmd, p[P_APA], p[P_ABT], p[P_APB], p[P_AAT], p[P_ABYP], p[P_UC], p[P_ALEAK])
    Cd = p[P_VCD]
    Dfit, Cdfit = p[P_FD], p[P_FCD]
    L2, D2, L3, D3, L4, D4 = p[P_L2L], p[P_L2D], p[P_L3L], p[P_L3D], p[P_L4L], p[P_L4D]

    pv, p3, p4 = x[S_PV], x[S_P3], x[S_P4]
    Vs = x[S_VS]
    heat_on = p[E_AH]
    pa = accumulator.pressure(Vs, x[S_TG], p[P_AP0], p[P_AV0], p[P_AK], p[P_AT0], heat_on,
                              Be, p[P_AVP], p[P_AVMIN])

    # --- 1. line flows: one implicit (Newton) step in their own loss; gamma = dQ+/d(dp)
    I2 = line.inertance(rho, L2, D2)
    I3 = line.inertance(rho, L3, D3)
    I4 = line.inertance(rho, L4, D4)
    Qs = (x[S_QPA], x[S_QAT], x[S_QPB], x[S_QBT])
    # PA: pv -> p3; AT: p3 -> T; PB: pv -> p4; BT: p4 -> T
    R, hPA0, Rs, shPA = _path_eval(Qs[0], A_PA, Cd, L2, D2, L4, D4, False, Dfit, Cdfit, rho, nu, eps, ReT)
    den = I2 + dt * Rs
    gPA = dt / den
    QPA = Qs[0] + dt * (pv - p3 - R) / den
    if QPA < 0.0:            # load-holding check valve of the section: no flow A -> P
        QPA = 0.0
        gPA = 0.0
    R, hAT0, Rs, shAT = _path_eval(Qs[1], A_AT, Cd, L2, D2, L4, D4, True, Dfit, Cdfit, rho, nu, eps, ReT)
    den = I2 + I4 + dt * Rs
    gAT = dt / den
    QAT = Qs[1] + dt * (p3 - R) / den
    R, hPB0, Rs, shPB = _path_eval(Qs[2], A_PB, Cd, L3, D3, L4, D4, False, Dfit, Cdfit, rho, nu, eps, ReT)
    den = I3 + dt * Rs
    gPB = dt / den
    QPB = Qs[2] + dt * (pv - p4 - R) / den
    if QPB < 0.0:            # load-holding check valve: no flow B -> P
        QPB = 0.0
        gPB = 0.0
    R, hBT0, Rs, shBT = _path_eval(Qs[3], A_BT, Cd, L3, D3, L4, D4, True, Dfit, Cdfit, rho, nu, eps, ReT)
    den = I3 + I4 + dt * Rs
    gBT = dt / den
    QBT = Qs[3] + dt * (p4 - R) / den

    # --- 2. attachment (semi-implicit Euler), end stops
    th, om, y, vy = x[S_TH], x[S_OM], x[S_Y], x[S_VY]
    h = boom.lever(th, a, rc, ph)
    v = h * om
    Ff = _friction(v, p3, p4, n, A_cap, A_rod, p)
    Fh = cylinder_double.force(p3, p4, n, A_cap, A_rod)
    thdd, ydd = boom.accelerations(th, om, vy, y, (Fh - Ff) * h, g, M1, J, m_all, base_on, kb, cb)
    om_n = om + dt * thdd
    vy_n = vy + dt * ydd
    th_n = th + dt * om_n
    y_n = y + dt * vy_n
    th_lo, th_hi = theta_limits(p)
    e_stop = 0.0
    if th_n <= th_lo or th_n >= th_hi:
        # inelastic stop: an impulse along theta only; with the compliant base the body takes
        # the momentum it implies (M dq' = [0, L]: m_all dvy + S dom = 0). Booked: the kinetic
        # energy of the relative motion the boom brought into this step,
        # (J - S^2/m_all) om^2 / 2 at the start of the step (what the forces add during a step
        # spent on the stop is no motion: the position is held).
        hit = (th_n <= th_lo and om_n < 0.0) or (th_n >= th_hi and om_n > 0.0)
        th_n = th_lo if th_n <= th_lo else th_hi
        if hit:
            S = M1 * math.cos(th_n)
            Jr = J - S * S / m_all if base_on > 0.5 else J
            into = (om < 0.0) if om_n < 0.0 else (om > 0.0)
            if into:
                e_stop = 0.5 * Jr * om * om
            if base_on > 0.5:
                vy_n += S * om_n / m_all
            om_n = 0.0
    h_n = boom.lever(th_n, a, rc, ph)
    v_n = h_n * om_n
    xcyl = boom.length(th_n, a, rc, ph) - p[P_BLMIN]
    # friction and damping power with the new velocities
    Ff_n = _friction(v_n, p3, p4, n, A_cap, A_rod, p)

    # --- 3. node pressures, linearly implicit: (C/dt + G) dP = F
    Vcap, Vrod = cylinder_double.volumes(xcyl, n, A_cap, A_rod, p[P_CV0C], p[P_CV0R], p[P_CS])
    # the chambers' volume change over the step, for the compression work (ledger)
    Vcap0, Vrod0 = cylinder_double.volumes(boom.length(th, a, rc, ph) - p[P_BLMIN], n, A_cap,
                                           A_rod, p[P_CV0C], p[P_CV0R], p[P_CS])
    Vcap += line.volume(L2, D2)
    Vrod += line.volume(L3, D3)
    Vcap0 += line.volume(L2, D2)
    Vrod0 += line.volume(L3, D3)
    Vv = p[P_VIN] + line.volume(p[P_L1L], p[P_L1D])
    Cv = Vv / Be
    C3 = Vcap / Be
    C4 = Vrod / Be
    kap_eff = p[P_AGAM] if heat_on > 0.5 else p[P_AK]
    Ca = accumulator.compliance(Vs, pa, kap_eff, p[P_AV0], Be, p[P_AVP], p[P_AVMIN])

    Qbyp = orifice.flow(pv, A_byp, Cd, rho, nu, ReT)
    gbyp = orifice.conductance(pv, A_byp, Cd, rho, nu, ReT)
    Qrel, grel = _relief(pv, p)
    Qpl = 0.0
    gpl = 0.0
    if p[E_PL] > 0.5:
        gpl = p[E_PL_K]
        Qpl = gpl * pv
    A_ers = p[P_ERSA] * ers + p[P_ALEAK]
    Qers = orifice.flow(p3 - pa, A_ers, p[P_ERSCD], rho, nu, ReT)
    gers = orifice.conductance(p3 - pa, A_ers, p[P_ERSCD], rho, nu, ReT)
    gcl = p[P_CLK] + (p[E_CL_K] if p[E_CL] > 0.5 else 0.0)
    Qcl = gcl * (p3 - p4)
    Qm3, gm3 = _makeup(p3, 0.0, p[P_MUPC], p[P_MUA], Cd, rho, nu, ReT)
    Qm4, gm4 = _makeup(p4, 0.0, p[P_MUPC], p[P_MUA], Cd, rho, nu, ReT)
    # ERS section, second work port: rod ends to tank while it is open (so the cylinders can
    # extend on the accumulator's flow with the main valve neutral)
    A_er = p[P_ERSA] * ers + p[P_ALEAK]
    Qer4 = orifice.flow(p4, A_er, p[P_ERSCD], rho, nu, ReT)
    ger4 = orifice.conductance(p4, A_er, p[P_ERSCD], rho, nu, ReT)
    # port shock valves (same characteristic as the main relief, own setting)
    Qpr3, gpr3 = _port_relief(p3, p)
    Qpr4, gpr4 = _port_relief(p4, p)

    F[0] = Qp - Qpl - QPA - QPB - Qbyp - Qrel
    F[1] = QPA - QAT - Qers - Qcl + Qm3 - Qpr3 - n * A_cap * v_n
    F[2] = QPB - QBT + Qcl + Qm4 - Qer4 - Qpr4 + n * A_rod * v_n
    F[3] = Qers
    for i in range(4):
        for j in range(4):
            M[i, j] = 0.0
    M[0, 0] = Cv / dt + gpl + gbyp + grel + gPA + gPB
    M[0, 1] = -gPA
    M[0, 2] = -gPB
    M[1, 1] = C3 / dt + gPA + gAT + gers + gcl + gm3 + gpr3
    M[1, 0] = -gPA
    M[1, 2] = -gcl
    M[1, 3] = -gers
    M[2, 2] = C4 / dt + gPB + gBT + gcl + gm4 + ger4 + gpr4
    M[2, 0] = -gPB
    M[2, 1] = -gcl
    M[3, 3] = Ca / dt + gers
    M[3, 1] = -gers
    _solve4(M, F, dP)
    d0, d1, d2, d3 = dP[0], dP[1], dP[2], dP[3]
    pv_n = pv + d0
    p3_n = p3 + d1
    p4_n = p4 + d2
    # flows at the end of the step (linearised), used for the accumulator and the ledger
    QPA += gPA * (d0 - d1)
    if QPA < 0.0:
        QPA = 0.0
    QAT += gAT * d1
    QPB += gPB * (d0 - d2)
    if QPB < 0.0:
        QPB = 0.0
    QBT += gBT * d2
    Qbyp += gbyp * d0
    Qrel += grel * d0
    Qpl += gpl * d0
    Qers += gers * (d1 - d3)
    Qcl += gcl * (d1 - d2)
    Qm3 -= gm3 * d1
    Qm4 -= gm4 * d2
    Qer4 += ger4 * d2
    Qpr3 += gpr3 * d1
    Qpr4 += gpr4 * d2
    pmin = p[P_PMIN]
    if p3_n < pmin:
        p3_n = pmin
    if p4_n < pmin:
        p4_n = pmin
    if pv_n < pmin:
        pv_n = pmin

    # --- 4. accumulator
    Vs_n = Vs + dt * Qers
    Tg = x[S_TG]
    if heat_on > 0.5:
        # the wall: at the pre-charge temperature T0, or warmer by dT and warming at ``warm``
        T_wall = p[P_AT0] + p[E_AH_DT] + p[E_AH_WARM] * x[S_T]
        if Vs_n > 0.0:
            Vg = accumulator.gas_volume(Vs, p[P_AV0], p[P_AVMIN])
            Tg = Tg + dt * accumulator.temperature_rate(Tg, Vg, -Qers, p[P_AGAM], T_wall, p[E_AH_TAU])
        else:
            Tg = Tg + dt * (T_wall - Tg) / p[E_AH_TAU]
    pa_n = accumulator.pressure(Vs_n, Tg, p[P_AP0], p[P_AV0], p[P_AK], p[P_AT0], heat_on, Be,
                                p[P_AVP], p[P_AVMIN])

    # --- ledger (rectangle rule on end-of-step flows; mid pressures)
    dp_L1 = line.pressure_drop(Qp - Qpl, p[P_L1D], p[P_L1L], nu, rho, eps)
    pvm = 0.5 * (pv + pv_n)
    p3m = 0.5 * (p3 + p3_n)
    p4m = 0.5 * (p4 + p4_n)
    pam = 0.5 * (pa + pa_n)
    x[S_EPUMP] += dt * Qp * (pvm + dp_L1)
    e_line = dt * (Qp - Qpl) * dp_L1
    # hose part of each path's loss at the end-of-step flow (linearised from the start)
    hPA = hPA0 + shPA * (QPA - Qs[0])
    hAT = hAT0 + shAT * (QAT - Qs[1])
    hPB = hPB0 + shPB * (QPB - Qs[2])
    hBT = hBT0 + shBT * (QBT - Qs[3])
    e_line += dt * (QPA * hPA + QAT * hAT + QPB * hPB + QBT * hBT)
    # the rest of each path's pressure difference is the land and fitting loss (the inertia
    # term's energy is in E_fluid)
    e_ori = dt * (QPA * (pvm - p3m - hPA) + QAT * (p3m - hAT) + QPB * (pvm - p4m - hPB)
                  + QBT * (p4m - hBT))
    e_ori += dt * (Qbyp * pvm + Qers * (p3m - pam) + Qm3 * (0.0 - p3m) + Qm4 * (0.0 - p4m))
    x[S_ELINE] += e_line
    e_ori += dt * Qer4 * p4m
    x[S_EREL] += dt * (Qrel * pvm + Qpr3 * p3m + Qpr4 * p4m)
    x[S_EORI] += e_ori
    x[S_ELEAK] += dt * (Qpl * (pvm + dp_L1) + Qcl * (p3m - p4m))
    x[S_EFRIC] += dt * Ff_n * v_n
    if base_on > 0.5:
        x[S_EDAMP] += dt * cb * vy_n * vy_n
    x[S_ESTOP] += e_stop
    x[S_WGAS] += dt * Qers * pam
    # oil compression: the step's work p_m (V_n/Be) dp differs from the change of the state
    # function V p^2/(2 Be) by p^2 dV/(2 Be) (start-of-step p) when a chamber's volume moves
    x[S_WDV] += (p3 * p3 * (Vcap - Vcap0) + p4 * p4 * (Vrod - Vrod0)) / (2.0 * Be)

    # --- store
    x[S_TH] = th_n
    x[S_OM] = om_n
    if base_on > 0.5:
        x[S_Y] = y_n
        x[S_VY] = vy_n
    x[S_PV] = pv_n
    x[S_P3] = p3_n
    x[S_P4] = p4_n
    x[S_VS] = Vs_n
    x[S_TG] = Tg
    x[S_QPA] = QPA
    x[S_QAT] = QAT
    x[S_QPB] = QPB
    x[S_QBT] = QBT
    x[S_T] += dt


@njit(cache=True)
def write_outputs(x, u, p, y):
    rho = p[P_RHO]
    nu = fluid.viscosity(p[P_NU], x[S_T], p[E_VS], p[E_VS_R], p[E_VS_TAU])
    Be = fluid.bulk_modulus(p[P_EC], p[E_FC], p[E_FC_E])
    ReT = p[P_RET]
    eps = p[P_EPS]
    a, rc, ph = p[P_BA], p[P_BRC], p[P_BPHI]
    n = p[P_CN]
    A_cap, A_rod = cylinder_double.areas(p[P_CD], p[P_Cd])
    m_all, M1, J = mass_terms(p)
    th, om = x[S_TH], x[S_OM]
    h = boom.lever(th, a, rc, ph)
    pc = min(max(u[U_PUMP], 0.0), 1.0)
    Qp = pc * p[P_QMAX]
    Qpl = p[E_PL_K] * x[S_PV] if p[E_PL] > 0.5 else 0.0
    pv = x[S_PV]
    p3 = x[S_P3]
    QL2 = x[S_QPA] - x[S_QAT]
    Dfit = p[P_FD]
    y[O_P1] = pv + line.pressure_drop(Qp - Qpl, p[P_L1D], p[P_L1L], nu, rho, eps)
    y[O_P2] = (p3 + line.pressure_drop(QL2, p[P_L2D], p[P_L2L], nu, rho, eps)
               + orifice.pressure_drop(QL2, 0.25 * math.pi * Dfit * Dfit, p[P_FCD], rho, nu, ReT))
    y[O_P3] = p3
    y[O_P4] = x[S_P4]
    l = boom.length(th, a, rc, ph)
    y[O_DL] = l - p[P_BLMIN]
    heat_on = p[E_AH]
    pa = accumulator.pressure(x[S_VS], x[S_TG], p[P_AP0], p[P_AV0], p[P_AK], p[P_AT0], heat_on,
                              Be, p[P_AVP], p[P_AVMIN])
    y[O_PACC] = pa
    y[O_V] = h * om
    y[O_TH] = th
    y[O_Y] = x[S_Y]
    y[O_PV] = pv
    y[O_QP] = Qp
    y[O_QCAP] = QL2
    y[O_QREL] = relief.flow(pv, p[P_RPC], p[P_RK], p[P_RQ])
    A_ers = p[P_ERSA] * (1.0 if u[U_ERS] > 0.5 else 0.0) + p[P_ALEAK]
    y[O_QERS] = orifice.flow(p3 - pa, A_ers, p[P_ERSCD], rho, nu, ReT)
    y[O_VACC] = x[S_VS]
    y[O_TG] = x[S_TG]
    y[O_FL] = p[P_G] * M1 * math.cos(th) / h
    y[O_HL] = p[P_LR] * math.sin(th)
    # ledger
    y[O_EPUMP] = x[S_EPUMP]
    y[O_ELINE] = x[S_ELINE]
    y[O_EORI] = x[S_EORI]
    y[O_EREL] = x[S_EREL]
    y[O_ELEAK] = x[S_ELEAK]
    y[O_EFRIC] = x[S_EFRIC]
    y[O_EDAMP] = x[S_EDAMP]
    y[O_ESTOP] = x[S_ESTOP]
    base_on = p[E_BC]
    y[O_EPOT] = boom.potential(th, x[S_Y], p[P_G], M1, m_all, p[E_BC_K], base_on) - x[S_U0]
    y[O_EKIN] = boom.kinetic(th, om, x[S_VY], M1, J, m_all, base_on)
    Vs = x[S_VS]
    if heat_on > 0.5:
        Vg = accumulator.gas_volume(Vs, p[P_AV0], p[P_AVMIN])
        U = (pa * Vg - p[P_AP0] * p[P_AV0]) / (p[P_AGAM] - 1.0) if Vs > 0.0 else 0.0
        y[O_EACC] = U
        y[O_EHEAT] = x[S_WGAS] - U
    else:
        y[O_EACC] = accumulator.stored_energy(Vs, p[P_AP0], p[P_AV0], p[P_AK], p[P_AVMIN])
        y[O_EHEAT] = 0.0
    xcyl = l - p[P_BLMIN]
    Vcap, Vrod = cylinder_double.volumes(xcyl, n, A_cap, A_rod, p[P_CV0C], p[P_CV0R], p[P_CS])
    Vcap += line.volume(p[P_L2L], p[P_L2D])
    Vrod += line.volume(p[P_L3L], p[P_L3D])
    Vv = p[P_VIN] + line.volume(p[P_L1L], p[P_L1D])
    E_f = 0.5 * (Vv * pv * pv + Vcap * p3 * p3 + Vrod * x[S_P4] * x[S_P4]) / Be - x[S_WDV]
    I2 = line.inertance(rho, p[P_L2L], p[P_L2D])
    I3 = line.inertance(rho, p[P_L3L], p[P_L3D])
    I4 = line.inertance(rho, p[P_L4L], p[P_L4D])
    E_f += 0.5 * (I2 * x[S_QPA] ** 2 + (I2 + I4) * x[S_QAT] ** 2 + I3 * x[S_QPB] ** 2
                  + (I3 + I4) * x[S_QBT] ** 2)
    y[O_EFLUID] = E_f
    if learned.any_on(p, P_LRN):      # a sensor's learned reading law, on the true values
        sig = np.empty(7)
        for j in range(6):
            sig[j] = y[j]
        sig[6] = 1.0
        for j in range(6):
            y[j] += learned.at_site(p, P_LRN, j, sig, x[S_T])


@njit(cache=True)
def step(x, u, p, dt, y):
    M = np.empty((4, 4))
    F = np.empty(4)
    dP = np.empty(4)
    _advance(x, u, p, dt, M, F, dP)
    write_outputs(x, u, p, y)


@njit(cache=True)
def simulate(x, U, p, dt, n_sub, Y):
    """For each row k of U: n_sub steps with inputs U[k], then the outputs into Y[k]."""
    M = np.empty((4, 4))
    F = np.empty(4)
    dP = np.empty(4)
    for k in range(U.shape[0]):
        u = U[k]
        for _ in range(n_sub):
            _advance(x, u, p, dt, M, F, dP)
        write_outputs(x, u, p, Y[k])


def initial_outputs(p: np.ndarray, u=None) -> np.ndarray:
    """The output row of the initial state (for ledger closure from t = 0) under the inputs
    ``u`` (default: the safe inputs)."""
    x = init(p)
    y = np.zeros(N_OUT)
    write_outputs(x, np.asarray(SPEC.safe_inputs if u is None else u, dtype=float), p, y)
    return y


# ----------------------------------------------------------------------------- steady state
@njit(cache=True)
def steady_state(p, u, pump_cmd, x_cyl, out):
    """Steady motion at cylinder extension x_cyl under constant commands, from the same
    component equations as the dynamic step (no inertia, no compressibility): the cylinder
    flow Q (total of the n cylinders) is found by a fixed 60-step bisection on the flow
    balance at the valve inlet. ``out`` = (p1, p2, p3, p4, v, Q_cap, p_v). u > 0 lifts
    (Q = P->A flow), u < 0 lowers (Q = A->T flow, returned negative). Effects: only the ones
    that act in steady state and are on in ``p`` (viscosity at t = 0, deadband, leakages,
    cylinder friction, pressure friction)."""
    g = p[P_G]
    rho = p[P_RHO]
    nu = p[P_NU]
    ReT = p[P_RET]
    eps = p[P_EPS]
    a, rc, ph = p[P_BA], p[P_BRC], p[P_BPHI]
    n = p[P_CN]
    A_cap, A_rod = cylinder_double.areas(p[P_CD], p[P_Cd])
    m_all, M1, J = mass_terms(p)
    th = boom.angle(p[P_BLMIN] + x_cyl, a, rc, ph)
    h = boom.lever(th, a, rc, ph)
    Fload = g * M1 * math.cos(th) / h
    uc = valve.deadband(u, p[E_VD], p[E_VD_D])
    A_PA, A_BT, A_PB, A_AT, A_byp = valve.land_areas(
        uc, p[P_APA], p[P_ABT], p[P_APB], p[P_AAT], p[P_ABYP], p[P_UC], p[P_ALEAK])
    Cd = p[P_VCD]
    Dfit, Cdfit = p[P_FD], p[P_FCD]
    L2, D2, L3, D3, L4, D4 = p[P_L2L], p[P_L2D], p[P_L3L], p[P_L3D], p[P_L4L], p[P_L4D]
    Qp = min(max(pump_cmd, 0.0), 1.0) * p[P_QMAX]
    Kpl = p[E_PL_K] if p[E_PL] > 0.5 else 0.0
    pmu = -p[P_MUPC]
    lo = 0.0
    hi = Qp * A_cap / A_rod * 1.5 + 1e-6 if u < 0.0 else Qp
    pv = 0.0
    p3 = 0.0
    p4 = 0.0
    v = 0.0
    for _ in range(60):
        Q = 0.5 * (lo + hi)
        if u >= 0.0:
            v = Q / (n * A_cap)
            Ff = _nominal_friction(v, n, p)
            if p[E_CF] > 0.5:
                Ff += n * cylinder_double.stribeck(v, p[E_CF_FC], p[E_CF_FS], p[E_CF_VS], p[E_CF_B], p[E_CF_VE])
            QB = n * A_rod * v
            p4, _ = _path_R(QB, A_BT, Cd, L3, D3, L4, D4, True, Dfit, Cdfit, rho, nu, eps, ReT)
            phi = _pf_phi(v, p)
            p3 = (Fload + Ff + p4 * n * A_rod * (1.0 + _pf_w_rod(p) * phi)) / (n * A_cap * (1.0 - phi))
            R, _ = _path_R(Q, A_PA, Cd, L2, D2, L4, D4, False, Dfit, Cdfit, rho, nu, eps, ReT)
            pv = p3 + R
            res = Qp - Kpl * pv - Q - orifice.flow(pv, A_byp, Cd, rho, nu, ReT) \
                - relief.flow(pv, p[P_RPC], p[P_RK], p[P_RQ])
            if res > 0.0:
                lo = Q
            else:
                hi = Q
        else:
            v = -Q / (n * A_cap)
            Ff = _nominal_friction(v, n, p)
            if p[E_CF] > 0.5:
                Ff += n * cylinder_double.stribeck(v, p[E_CF_FC], p[E_CF_FS], p[E_CF_VS], p[E_CF_B], p[E_CF_VE])
            Qr = n * A_rod * (-v)
            # the pump side: the rod-end demand Qr through P->B, the rest through the gallery
            qb = Qp - Kpl * 0.0 - Qr
            if qb > 0.0:
                pv = orifice.pressure_drop(qb, A_byp, Cd, rho, nu, ReT)
                if pv > p[P_RPC]:
                    pv = p[P_RPC]
                R, _ = _path_R(Qr, A_PB, Cd, L3, D3, L4, D4, False, Dfit, Cdfit, rho, nu, eps, ReT)
                p4 = pv - R
                if p4 < pmu:
                    p4 = pmu
            else:
                p4 = pmu
                pv = 0.0
            phi = _pf_phi(v, p)
            p3_req = (Fload + Ff + p4 * n * A_rod * (1.0 + _pf_w_rod(p) * phi)) / (n * A_cap * (1.0 - phi))
            p3, _ = _path_R(Q, A_AT, Cd, L2, D2, L4, D4, True, Dfit, Cdfit, rho, nu, eps, ReT)
            if p3 < p3_req:
                lo = Q
            else:
                hi = Q
    Qsgn = Q if u >= 0.0 else -Q
    Dfit2 = 0.25 * math.pi * Dfit * Dfit
    p2 = p3 + line.pressure_drop(Qsgn, D2, L2, nu, rho, eps) + orifice.pressure_drop(Qsgn, Dfit2, Cdfit, rho, nu, ReT)
    p1 = pv + line.pressure_drop(Qp - Kpl * pv, p[P_L1D], p[P_L1L], nu, rho, eps)
    out[0] = p1
    out[1] = p2
    out[2] = p3
    out[3] = p4
    out[4] = v
    out[5] = Qsgn
    out[6] = pv


MODEL = get_rig("wheel_loader")          # the spec module's model (one object)
