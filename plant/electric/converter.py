"""Frequency converter emulation: speed PID above a DTC-like torque loop (ABB ACSM1, Minav 2011).

The ACSM1 runs an enhanced direct torque control in which a vector modulator at a fixed
switching frequency replaces the optimal switching table (paper sec. II). We emulate its
average behaviour, updated once per modulation period ``T_mod`` (a multiple of the plant
step) and held in between:

1. Flux and torque estimation from voltages and currents (voltage model, rotor frame, with a
   slow current-model correction against drift, time constant ``tau_obs``):

       d(psi_d)/dt = ud - Rs*id + wm*psi_q + (Lsd*id + psi_PM - psi_d)/tau_obs
       d(psi_q)/dt = uq - Rs*iq - wm*psi_d + (Lsq*iq - psi_q)/tau_obs
       T_est = 1.5*p*(psi_d*iq - psi_q*id)

   (integrated every plant step with the voltage actually applied, trapezoidal rule).

2. Speed loop, eq. of sec. III.4: T* = Kp*e + Ki*integral(e) + Kd*de/dt, e = Omega* - Omega,
   Kp = 6, Ki = 5, Kd = 0; |T*| <= T_max; anti-windup by conditional integration (the
   integral is frozen while the output is saturated and the error pushes further into it).

3. Torque and flux errors -> stator voltage vector (deadbeat DTC-SVM). For a non-salient
   PMSM the torque is carried by psi_q (Te = 1.5*p*psi_PM*psi_q/Lsq at id = 0), so

       e_T = T* - T_est            ->  d_psi_q = e_T*Lsq/(1.5*p*psi_PM)
       e_psi = psi* - |psi_est|    ->  d_psi_d = e_psi (flux along the d axis),
                                       psi* = sqrt(psi_PM^2 + psi_q*^2)  (id = 0)
       u = Rs*i + J*wm*psi_est + k_db*d_psi/T_mod

   i.e. the voltage that removes the fraction k_db of the flux error within one modulation
   period, plus the resistive drop and the back-EMF.

4. DC-link limit: the vector modulator's linear range is |u| <= Vdc/sqrt(3) (space vector
   modulation, phase peak); a longer vector is shortened, keeping its direction.

Converter losses (conduction + switching, lumped): P_conv = (6/pi)*U_loss*|i_s|, the
conduction loss of a three-phase bridge with a device forward drop U_loss at phase-current
peak |i_s| (each phase carries on average (2/pi)*|i_s|, three phases). Booked also when
regenerating (the loss is positive either way).

No-load losses (the ``no_load_loss`` effect, off by default): the drive also dissipates power
that does not follow the current: the motor's iron losses (hysteresis ~ Omega, eddy currents
~ Omega^2) and windage (~ Omega^3), the converter's switching of the ripple current at its
fixed modulation frequency and its auxiliaries (control, fan; ~ constant). They are lumped
as P_nl = P_ref*(|Omega|/w_ref)^n and drawn at the DC link, like the conduction loss: the
speed loop holds the speed, so the extra stator current an iron-loss torque would need
changes the copper loss only to second order. Positive pumping and regenerating.
"""

import math

from numba import njit


@njit(cache=True)
def speed_pid(err, integ, err_prev, Kp, Ki, Kd, T_max, Ts):
    """Speed PID with torque limit and anti-windup by conditional integration.

    Returns (T_ref, integ_new). Kd acts on the error difference over the sample time Ts."""
    integ_try = integ + err * Ts
    t_unsat = Kp * err + Ki * integ_try + Kd * (err - err_prev) / Ts
    if t_unsat > T_max:
        t_ref = T_max
        if err > 0.0:          # would wind up further: freeze the integral
            integ_try = integ
    elif t_unsat < -T_max:
        t_ref = -T_max
        if err < 0.0:
            integ_try = integ
    else:
        t_ref = t_unsat
    return t_ref, integ_try


@njit(cache=True)
def flux_estimator_step(psd, psq, ud, uq, isd, isq, wm, Rs, Lsd, Lsq, psi_pm, tau_obs, dt):
    """One step of the voltage-model flux estimator with current-model correction.

    The equations are linear in psi for given u, i, wm: trapezoidal rule (one 2x2 solve), so
    that the rotation wm*psi neither grows nor decays numerically (an explicit Euler step
    would grow by sqrt(1 + (wm*dt)^2) per step)."""
    h = 0.5 * dt
    g = h / tau_obs
    bd = ud - Rs * isd + (Lsd * isd + psi_pm) / tau_obs
    bq = uq - Rs * isq + (Lsq * isq) / tau_obs
    a = 1.0 + g
    b = -h * wm
    c = h * wm
    r1 = psd * (1.0 - g) + h * wm * psq + dt * bd
    r2 = psq * (1.0 - g) - h * wm * psd + dt * bq
    det = a * a - b * c
    return (r1 * a - b * r2) / det, (a * r2 - c * r1) / det


@njit(cache=True)
def torque_estimate(p, psd, psq, isd, isq):
    """T_est = 1.5*p*(psi_d*iq - psi_q*id) from the estimated flux and the measured currents."""
    return 1.5 * p * (psd * isq - psq * isd)


@njit(cache=True)
def dtc_voltage(t_ref, psd, psq, isd, isq, wm, p, Rs, Lsq, psi_pm, k_db, T_mod, Vdc):
    """Torque and flux errors -> the stator voltage vector (ud, uq), DC-link limited."""
    t_est = 1.5 * p * (psd * isq - psq * isd)
    dpsq = (t_ref - t_est) * Lsq / (1.5 * p * psi_pm)
    psq_ref = psq + dpsq
    psi_ref = math.sqrt(psi_pm * psi_pm + psq_ref * psq_ref)
    psi_abs = math.sqrt(psd * psd + psq * psq)
    dpsd = psi_ref - psi_abs
    ud = Rs * isd - wm * psq + k_db * dpsd / T_mod
    uq = Rs * isq + wm * psd + k_db * dpsq / T_mod
    u_max = Vdc / math.sqrt(3.0)
    u_abs = math.sqrt(ud * ud + uq * uq)
    if u_abs > u_max:
        s = u_max / u_abs
        ud *= s
        uq *= s
    return ud, uq


@njit(cache=True)
def loss(U_loss, isd, isq):
    """Converter loss [W] = (6/pi)*U_loss*|i_s| (three-phase bridge, forward drop U_loss)."""
    return 6.0 / math.pi * U_loss * math.sqrt(isd * isd + isq * isq)


@njit(cache=True)
def no_load_loss(omega, P_ref, w_ref, n):
    """No-load loss of motor and converter [W] = P_ref*(|omega|/w_ref)^n (>= 0 either way)."""
    return P_ref * (abs(omega) / w_ref) ** n
