"""The electro-hydraulic forklift lift of Minav 2011: PMSM + converter + internal gear pump +
poppet valve + relief valve + single-acting cylinder + lifted mass: the compiled step. The
names, parameters and channels are the numba-free spec ``plant.rigs.forklift_spec``;
``MODEL`` is ``plant.rigs.get_rig("forklift")``.

Circuit (paper Fig. 1): PMSM (plant.electric.pmsm) driven by the converter emulation
(plant.electric.converter: speed PID above a DTC-like torque loop) turns the hydraulic machine
(plant.hydraulics.pump) on the same shaft (Jeq = Jm + Jp, eq 8). The machine's outlet is a
small line volume (pressure ``p_pump``) that connects through the normally closed poppet
(plant.hydraulics.poppet) to the cylinder chamber (``p_cyl``, plant.hydraulics.chamber,
plant.hydraulics.cylinder_single); the relief valve (plant.hydraulics.relief) drains the
line to the tank. Pressures are gauge, the tank is at 0 (the paper's p_rtn: atmosphere).

Inputs: ``speed_ref`` [rad/s] (the drive's speed reference), ``valve_open`` [-] (0/1).
Channels: speed [rad/s], torque [N*m] (at the motor-pump coupling), p_pump [Pa], p_cyl [Pa],
x_fork [m] (piston = fork travel, see the profile's note on the lifted mass), p_el [W]
(electric power at the converter's DC link, negative when regenerating).

One step of ``dt`` (fixed cost, no iteration):

1. at the modulation instants (every ``conv.T_mod``; T_mod must be a multiple of dt): speed
   PID -> T*, torque/flux errors -> stator voltage, held until the next instant;
2. dq currents by the trapezoidal rule with the held voltage; Te (eq 7) on the mean currents;
   flux estimator;
3. shaft: Jeq*dOmega/dt = Te - Tp,th(p_pump) - Tf,p(Omega) (eqs 8, 15-17), explicit;
4. piston: semi-implicit Euler of eq (11) with the end stops;
5. line and cylinder pressures: linearly implicit Euler of eq (9) for both volumes together
   (the valve, relief and leakage flows linearised about the start of the step: one 2x2
   solve), then the cavitation clamp. This keeps the stiff valve/relief coupling of a small
   line volume stable at steps far above its time constant.

Effect ``viscosity_drift`` (the oil warming over a session, plant.hydraulics.fluid: nu(t) =
nu0*(1 + (r - 1)*(1 - exp(-t/tau)))): the model has no explicit viscosity, but its leakages
are laminar gap flows, Q = K*dp with K proportional to 1/mu (Hagen-Poiseuille), so the
pump's volumetric loss (1 - eta_vol)*|Q_th| and the pump_leakage and cylinder_leakage
effects scale with nu0/nu(t). The viscous friction terms (pump.Tv, cyl.b) are calibrated
lumps (Tv on Table I's shaft energy) that also hold non-viscous losses, and are left as
they are, as the wheel loader's viscosity acts on its hoses and lands only.

Energy ledger (outputs E_*, J, cumulative): electric in (E_el), shaft (E_shaft: into the
pump at the coupling, pump inertia excluded), hydraulic at the pump outlet (E_hyd), losses:
copper, converter, pump friction, pump volumetric (leakage, incl. the pump_leakage effect),
valve throttling, relief, cylinder friction (incl. the cylinder_friction effect), cylinder
leakage, end-stop impacts, the drive's no-load losses (the no_load_loss effect, drawn at the
DC link with the converter loss); stored: potential (m*g*x), kinetic (shaft + load), compression
(booked as int p*(V/Be)*dp, the linear-bulk-modulus model's work of compression) and
magnetic. ``plant.ledger.closure`` with ``LEDGER`` checks the balance.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant.electric import converter, pmsm
from plant import learned
from plant.hydraulics import chamber, cylinder_single, fluid, poppet, pump, relief
from plant.jit import key_cache_on_layout
from plant.rig import indices
from plant.rigs import get_rig
# the spec's names, re-exported for the callers (F.OUTPUTS, F.LEDGER, ...)
from plant.rigs.forklift_spec import (CHANNEL_UNITS, CHANNELS, EFFECTS, INPUTS, INTERNAL,
                                      LEARNED_SITES, LEARNED_SIGNALS, LEDGER, OUTPUTS, PARAMS,
                                      SPEC, STATES)

key_cache_on_layout(__name__, SPEC.layout_key())

_I = PARAMS.index
P_G = _I("env.g")
P_NP, P_RS, P_LD, P_LQ, P_KE, P_JM = (_I(f"pmsm.{k}") for k in ("p", "Rs", "Lsd", "Lsq", "Ke", "Jm"))
P_VDC, P_TMOD, P_KDB, P_TOBS, P_TMAX, P_ULOSS = (
    _I(f"conv.{k}") for k in ("Vdc", "T_mod", "k_db", "tau_obs", "T_max", "U_loss"))
P_KP, P_KI, P_KD = (_I(f"pid.{k}") for k in ("Kp", "Ki", "Kd"))
P_VTH, P_ETA, P_JP, P_TV, P_TCO, P_TSO, P_PCS, P_WEPS = (
    _I(f"pump.{k}") for k in ("Vth", "eta_vol", "Jp", "Tv", "Tco", "Tso", "Cs", "w_eps"))
P_BE = _I("fluid.Be"); P_PMIN = _I("fluid.p_min"); P_VL = _I("line.V")
P_VQN, P_VDP, P_VPL, P_VTAU = (_I(f"valve.{k}") for k in ("Q_nom", "dp_nom", "p_lam", "tau"))
P_RPC, P_RK, P_RQ = (_I(f"relief.{k}") for k in ("p_crack", "k_open", "Q_max"))
P_A, P_V0, P_VMIN, P_L = (_I(f"cyl.{k}") for k in ("A", "V0", "V_min", "L"))
P_CB, P_CFC, P_CFS, P_CVS, P_CVE = (_I(f"cyl.{k}") for k in ("b", "Fc", "Fs", "vs", "v_eps"))
P_MPAY, P_MTARE, P_MPIS, P_MEXTRA = (_I(f"load.{k}") for k in ("payload", "tare", "piston", "extra"))
P_X0 = _I("init.x0")
P_CF_ON, P_CF_FC, P_CF_FS, P_CF_VS, P_CF_B, P_CF_VE = (
    _I(f"effects.cylinder_friction.{k}") for k in ("on", "Fc", "Fs", "vs", "b", "v_eps"))
P_PL_ON = _I("effects.pump_leakage.on"); P_PL_K = _I("effects.pump_leakage.K")
P_CL_ON = _I("effects.cylinder_leakage.on"); P_CL_K = _I("effects.cylinder_leakage.K")
P_FC_ON = _I("effects.fluid_compliance.on"); P_FC_E = _I("effects.fluid_compliance.E_extra")
P_NL_ON, P_NL_P, P_NL_N, P_NL_W = (
    _I(f"effects.no_load_loss.{k}") for k in ("on", "P_ref", "n", "w_ref"))
P_VS_ON, P_VS_R, P_VS_TAU = (_I(f"effects.viscosity_drift.{k}") for k in ("on", "r", "tau"))

U_WREF, U_VALVE = indices(INPUTS, "speed_ref", "valve_open")
P_LRN = _I("learned.0.on")
L_PEL, L_TQ, L_QLINE, L_QCYL, L_F = indices(LEARNED_SITES, "p_el", "torque", "flow_line",
                                            "flow_cyl", "force")
L_SENSOR = indices(LEARNED_SITES, *(f"sensor.{c}" for c in CHANNELS))
N_SIG = len(LEARNED_SIGNALS)

N_STATES = len(STATES)
(S_ID, S_IQ, S_OM, S_PP, S_PC, S_X, S_V, S_VS, S_PSD, S_PSQ, S_UD, S_UQ, S_TREF, S_INT,
 S_EPREV, S_TMOD, S_T) = indices(
    STATES, "isd", "isq", "omega", "p_pump", "p_cyl", "x", "v", "valve_s", "psi_d_est",
    "psi_q_est", "usd", "usq", "T_ref", "pid_int", "pid_err", "t_mod", "t")
(S_EEL, S_ESH, S_EHY, S_ECU, S_ECV, S_EPF, S_EPV, S_ETH, S_ERL, S_ECF, S_ECL, S_EST,
 S_ECP, S_ENL) = indices(
    STATES, "E_el", "E_shaft", "E_hyd", "E_cu", "E_conv", "E_pump_fric", "E_pump_vol",
    "E_throttle", "E_relief", "E_cyl_fric", "E_cyl_leak", "E_stop", "E_comp", "E_no_load")
S_ATE, S_ATQ, S_APEL, S_AQP, S_AQV, S_AQR, S_ATEST = indices(
    STATES, "a_Te", "a_torque", "a_p_el", "a_Q_pump", "a_Q_valve", "a_Q_relief", "a_T_est")

N_OUT = len(OUTPUTS)
(O_SPEED, O_TORQUE, O_PP, O_PC, O_X, O_PEL) = indices(OUTPUTS, *CHANNELS)
(O_V, O_TE, O_TREF, O_TEST, O_ID, O_IQ, O_UD, O_UQ, O_QP, O_QV, O_QR, O_VS, O_T) = indices(
    OUTPUTS, *INTERNAL)
(O_E_EL, O_E_SH, O_E_HY, O_E_CU, O_E_CV, O_E_PF, O_E_PV, O_E_TH, O_E_RL, O_E_CF, O_E_CL,
 O_E_ST, O_E_NL, O_E_POT, O_E_KIN, O_E_COMP, O_E_MAG) = indices(OUTPUTS, *LEDGER.names)


@njit(cache=True)
def lifted_mass(p):
    """Equivalent lifted mass at the piston [kg] = payload + tare + piston + extra (eq 12)."""
    return p[P_MPAY] + p[P_MTARE] + p[P_MPIS] + p[P_MEXTRA]


@njit(cache=True)
def init(p):
    """Initial state: at rest at x0, valve closed, line at 0; if x0 > 0 the cylinder holds the
    load (p_cyl = m*g/A, static equilibrium), otherwise the load rests on the bottom stop."""
    x = np.zeros(N_STATES)
    x0 = p[P_X0]
    x[S_X] = x0
    if x0 > 0.0:
        x[S_PC] = lifted_mass(p) * p[P_G] / p[P_A]
    x[S_PSD] = pmsm.psi_pm_from_ke(p[P_KE])
    x[S_TMOD] = p[P_TMOD]          # first step is a modulation instant
    return x


@njit(cache=True)
def _bulk(p):
    Be = p[P_BE]
    if p[P_FC_ON] > 0.5:
        Be = chamber.series_bulk_modulus(Be, p[P_FC_E])
    return Be


@njit(cache=True)
def _signals(x, sig):
    """The learned terms' signals (LEARNED_SIGNALS order) from the state."""
    sig[0] = x[S_OM]; sig[1] = x[S_ATQ]; sig[2] = x[S_PP]; sig[3] = x[S_PC]
    sig[4] = x[S_X]; sig[5] = x[S_V]; sig[6] = x[S_ID] * x[S_ID] + x[S_IQ] * x[S_IQ]
    sig[7] = 1.0


@njit(cache=True)
def _advance(x, u, p, dt):
    """One plant step (see the module docstring)."""
    npp = p[P_NP]; Rs = p[P_RS]; Lsd = p[P_LD]; Lsq = p[P_LQ]
    psi = pmsm.psi_pm_from_ke(p[P_KE])
    Tmod = p[P_TMOD]
    om0 = x[S_OM]
    wm = npp * om0
    lrn = learned.any_on(p, P_LRN)
    sig = np.empty(N_SIG)
    if lrn:
        _signals(x, sig)
    tl = x[S_T]

    # 1. converter: modulation instant
    if x[S_TMOD] >= Tmod - 0.5 * dt:
        x[S_TMOD] -= Tmod
        if x[S_TMOD] > 0.5 * dt or x[S_TMOD] < -0.5 * dt:
            x[S_TMOD] = 0.0
        err = u[U_WREF] - om0
        tref, integ = converter.speed_pid(err, x[S_INT], x[S_EPREV], p[P_KP], p[P_KI],
                                          p[P_KD], p[P_TMAX], Tmod)
        x[S_INT] = integ
        x[S_EPREV] = err
        x[S_TREF] = tref
        ud, uq = converter.dtc_voltage(tref, x[S_PSD], x[S_PSQ], x[S_ID], x[S_IQ], wm, npp,
                                       Rs, Lsq, psi, p[P_KDB], Tmod, p[P_VDC])
        x[S_UD] = ud
        x[S_UQ] = uq
    x[S_TMOD] += dt
    ud = x[S_UD]
    uq = x[S_UQ]

    # 2. PMSM currents (trapezoidal), torque on the mean currents, estimator
    id0 = x[S_ID]; iq0 = x[S_IQ]
    id1, iq1 = pmsm.current_step(id0, iq0, ud, uq, wm, Rs, Lsd, Lsq, psi, dt)
    idm = 0.5 * (id0 + id1); iqm = 0.5 * (iq0 + iq1)
    Te = pmsm.torque(npp, psi, Lsd, Lsq, idm, iqm)
    P_cu = pmsm.copper_loss(Rs, idm, iqm)
    P_conv = converter.loss(p[P_ULOSS], idm, iqm)
    P_el = 1.5 * (ud * idm + uq * iqm) + P_conv
    P_nl = 0.0
    if p[P_NL_ON] > 0.5:
        P_nl = converter.no_load_loss(om0, p[P_NL_P], p[P_NL_W], p[P_NL_N])
        P_el += P_nl
    if lrn:
        P_el += learned.at_site(p, P_LRN, L_PEL, sig, tl)
    psd, psq = converter.flux_estimator_step(x[S_PSD], x[S_PSQ], ud, uq, idm, iqm, wm, Rs,
                                             Lsd, Lsq, psi, p[P_TOBS], dt)
    x[S_ID] = id1; x[S_IQ] = iq1; x[S_PSD] = psd; x[S_PSQ] = psq
    x[S_ATEST] = converter.torque_estimate(npp, psd, psq, id1, iq1)

    # 3. shaft (motor + pump, rigid coupling)
    P0 = x[S_PP]; C0 = x[S_PC]
    Vth = p[P_VTH]
    Tpth = pump.theoretical_torque(P0, Vth)
    Tfp = pump.friction_torque(om0, p[P_TV], p[P_TCO], p[P_TSO], p[P_PCS], p[P_WEPS])
    Tl = learned.at_site(p, P_LRN, L_TQ, sig, tl) if lrn else 0.0
    Jeq = p[P_JM] + p[P_JP]
    om1 = om0 + dt * (Te - Tpth - Tfp - Tl) / Jeq
    omb = 0.5 * (om0 + om1)
    x[S_OM] = om1
    x[S_ATQ] = Tpth + Tfp + Tl + p[P_JP] * (om1 - om0) / dt

    # 4. pump flows; with viscosity_drift every laminar leakage (the pump's volumetric loss
    # and the leakage effects) scales as nu0/nu(t) (gap flow, Hagen-Poiseuille)
    q_th, q_out, q_leak = pump.flows(omb, P0, Vth, p[P_ETA])
    k_nu = 1.0
    if p[P_VS_ON] > 0.5:
        k_nu = 1.0 / fluid.viscosity(1.0, x[S_T], p[P_VS_ON], p[P_VS_R], p[P_VS_TAU])
        q_leak *= k_nu
        q_out = q_th - q_leak

    # 5. piston (semi-implicit Euler) with end stops
    m = lifted_mass(p)
    A = p[P_A]
    v0 = x[S_V]; xp0 = x[S_X]
    Ff = cylinder_single.friction(v0, p[P_CB], p[P_CFC], p[P_CFS], p[P_CVS], p[P_CVE])
    if p[P_CF_ON] > 0.5:
        vs = p[P_CF_VS]
        Ff += p[P_CF_B] * v0 + math.tanh(v0 / p[P_CF_VE]) * (
            p[P_CF_FC] + p[P_CF_FS] * math.exp(-(v0 / vs) * (v0 / vs)))
    W = m * p[P_G]
    Fnet = C0 * A - Ff - W
    if lrn:
        Fnet += learned.at_site(p, P_LRN, L_F, sig, tl)
    v1 = v0 + dt * Fnet / m
    xp1, v1, hit = cylinder_single.end_stops(xp0 + v1 * dt, v1, p[P_L])
    dx = xp1 - xp0
    x[S_X] = xp1; x[S_V] = v1
    if hit > 0.5:
        x[S_EST] += Fnet * dx - 0.5 * m * (v1 * v1 - v0 * v0)

    # 6. line and cylinder pressures: linearly implicit Euler, one 2x2 solve
    Be = _bulk(p)
    VP = p[P_VL]
    VC = chamber.volume(p[P_V0], A, xp1, p[P_VMIN])
    kP = dt * Be / VP
    kC = dt * Be / VC
    s1 = poppet.opening_step(x[S_VS], u[U_VALVE], p[P_VTAU], dt)
    x[S_VS] = s1
    dp0 = P0 - C0
    qv0, gv = poppet.flow_and_conductance(s1, dp0, p[P_VQN], p[P_VDP], p[P_VPL])
    qr0 = relief.flow(P0, p[P_RPC], p[P_RK], p[P_RQ])
    gr = p[P_RK] if (qr0 > 0.0 and qr0 < p[P_RQ]) else 0.0
    Klp = p[P_PL_K] * k_nu if p[P_PL_ON] > 0.5 else 0.0
    Klc = p[P_CL_K] * k_nu if p[P_CL_ON] > 0.5 else 0.0
    a11 = 1.0 + kP * (gv + gr + Klp)
    a12 = -kP * gv
    b1 = P0 + kP * (q_out - qv0 + gv * dp0 - qr0 + gr * P0)
    a21 = -kC * gv
    a22 = 1.0 + kC * (gv + Klc)
    b2 = C0 + kC * (qv0 - gv * dp0 - A * dx / dt)
    if lrn:
        b1 += kP * learned.at_site(p, P_LRN, L_QLINE, sig, tl)
        b2 += kC * learned.at_site(p, P_LRN, L_QCYL, sig, tl)
    det = a11 * a22 - a12 * a21
    P1 = (b1 * a22 - a12 * b2) / det
    C1 = (a11 * b2 - a21 * b1) / det
    pmin = p[P_PMIN]
    P1 = chamber.clamp_cavitation(P1, pmin)
    C1 = chamber.clamp_cavitation(C1, pmin)
    qv = qv0 + gv * ((P1 - C1) - dp0)
    qr = qr0 + gr * (P1 - P0)
    x[S_PP] = P1; x[S_PC] = C1
    Pm = 0.5 * (P0 + P1); Cm = 0.5 * (C0 + C1)

    # 7. ledger
    x[S_EEL] += P_el * dt
    x[S_ECU] += P_cu * dt
    x[S_ECV] += P_conv * dt
    x[S_ENL] += P_nl * dt
    x[S_ESH] += (Tpth + Tfp) * omb * dt
    x[S_EPF] += Tfp * omb * dt
    x[S_EHY] += q_out * P0 * dt
    x[S_EPV] += (q_leak * P0 + Klp * P1 * Pm) * dt
    x[S_ETH] += qv * (Pm - Cm) * dt
    x[S_ERL] += qr * Pm * dt
    x[S_ECL] += Klc * C1 * Cm * dt
    x[S_ECF] += Ff * dx
    x[S_ECP] += Pm * (VP / Be) * (P1 - P0) + Cm * (VC / Be) * (C1 - C0)
    x[S_ATE] = Te; x[S_APEL] = P_el; x[S_AQP] = q_out; x[S_AQV] = qv; x[S_AQR] = qr
    x[S_T] += dt


@njit(cache=True)
def write_outputs(x, p, y):
    """Outputs (OUTPUTS order) from the state vector."""
    y[O_SPEED] = x[S_OM]; y[O_TORQUE] = x[S_ATQ]; y[O_PP] = x[S_PP]; y[O_PC] = x[S_PC]
    y[O_X] = x[S_X]; y[O_PEL] = x[S_APEL]
    y[O_V] = x[S_V]; y[O_TE] = x[S_ATE]; y[O_TREF] = x[S_TREF]; y[O_TEST] = x[S_ATEST]
    y[O_ID] = x[S_ID]; y[O_IQ] = x[S_IQ]; y[O_UD] = x[S_UD]; y[O_UQ] = x[S_UQ]
    y[O_QP] = x[S_AQP]; y[O_QV] = x[S_AQV]; y[O_QR] = x[S_AQR]; y[O_VS] = x[S_VS]; y[O_T] = x[S_T]
    if learned.any_on(p, P_LRN):      # a sensor's learned reading law, on the true values
        sig = np.zeros(N_SIG)
        _signals(x, sig)
        for j in range(len(L_SENSOR)):
            y[j] += learned.at_site(p, P_LRN, L_SENSOR[j], sig, x[S_T])
    # ledger: E_el, E_shaft, E_hyd, losses ..., stored
    y[O_E_EL] = x[S_EEL]; y[O_E_SH] = x[S_ESH]; y[O_E_HY] = x[S_EHY]
    y[O_E_CU] = x[S_ECU]; y[O_E_CV] = x[S_ECV]; y[O_E_PF] = x[S_EPF]; y[O_E_PV] = x[S_EPV]
    y[O_E_TH] = x[S_ETH]; y[O_E_RL] = x[S_ERL]; y[O_E_CF] = x[S_ECF]; y[O_E_CL] = x[S_ECL]
    y[O_E_ST] = x[S_EST]; y[O_E_NL] = x[S_ENL]
    m = lifted_mass(p)
    y[O_E_POT] = m * p[P_G] * x[S_X]
    y[O_E_KIN] = 0.5 * (p[P_JM] + p[P_JP]) * x[S_OM] ** 2 + 0.5 * m * x[S_V] ** 2
    y[O_E_COMP] = x[S_ECP]
    y[O_E_MAG] = pmsm.magnetic_energy(p[P_LD], p[P_LQ], x[S_ID], x[S_IQ])


@njit(cache=True)
def step(x, u, p, dt, y):
    """Advance ``x`` in place by ``dt`` under inputs ``u``; write the outputs ``y``."""
    _advance(x, u, p, dt)
    write_outputs(x, p, y)


@njit(cache=True)
def simulate(x, U, p, dt, n_sub, Y):
    """For each row k of U: n_sub steps with inputs U[k], then the outputs into Y[k].

    The converter's own figures, ``torque`` and ``p_el``, are the means over the row's n_sub
    steps (the output period), as a converter reports them. A point sample at the period's
    end would read a fixed phase of what happens within it: the voltage is held over each
    125 us modulation period, and on a speed ramp every held step of the reference kicks
    the torque, which has decayed by the period's end (Kp/Jeq ~ 1800 1/s): the lift ramp's
    power read that way is 7 % low at 500 Hz rows (2 ms), while the energy ledger E_el, the
    integral of the same power, is not. The states (speed, pressures, position) are the
    values at the period's end."""
    for k in range(U.shape[0]):
        u = U[k]
        s_tq = 0.0
        s_pel = 0.0
        for _ in range(n_sub):
            _advance(x, u, p, dt)
            s_tq += x[S_ATQ]
            s_pel += x[S_APEL]
        write_outputs(x, p, Y[k])
        Y[k, O_TORQUE] = s_tq / n_sub
        Y[k, O_PEL] = s_pel / n_sub


def initial_outputs(p: np.ndarray, u=None) -> np.ndarray:
    """The output row of the initial state (for ledger closure from t = 0); the outputs do
    not read the inputs, ``u`` is accepted for the one signature of every rig."""
    x = init(p)
    y = np.zeros(N_OUT)
    write_outputs(x, p, y)
    return y


MODEL = get_rig("forklift")
