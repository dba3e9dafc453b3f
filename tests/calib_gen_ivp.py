"""A second, independent generator of forklift sessions: other numerics, other laws.

hil.analysis.synthetic makes sessions with the plant itself (plant/rigs/forklift.py at half
its step), so a calibration tested only on those is tested against a copy of its own model.
This module writes the same kind of session (CSV + sidecar, through the transducer drivers)
from a model written apart from the plant:

numerics
    one continuous ODE, ``scipy.integrate.solve_ivp`` (LSODA, variable step, rtol 1e-7),
    integrated from command change to command change (the commands are held per sample,
    as the rig's recorder holds them); outputs read from the solver's state at the sample
    instants.
converter and power
    no dq currents and no modulation: an ideal speed PI (continuous, conditional
    integration, torque limit) above a first-order torque loop (tau_T, the DTC's 10-90 %
    rise of about 0.6 ms); current from the torque, i = T/(1.5 p psi_PM) (id = 0);
    electric power = T*omega + copper loss 1.5 Rs i^2 + a converter loss of a forward drop
    (80 % of the profile's lumped U_loss) plus an equivalent on-resistance carrying the
    other 20 % at the lift current (23 A). The converter reports torque and power as their
    means over the output period (two quadrature states, differenced at the samples), as a
    converter does: every held step of a speed ramp kicks the torque, which has decayed by
    the period's end, so a point sample there reads the ramp's power some 7 % low.
hydraulics
    orifice regularised as Q = kv*dp/(dp^2 + p_t^2)^(1/4) (the plant: dp/sqrt(|dp|+p_lam)),
    sign laws regularised by tanh / arctan instead of the plant's tanh at other widths,
    end stop as a stiff spring-damper contact (the plant clamps position and velocity).
hidden effects (the secret), each with its own law, parameterised so that the catalogue's
    parameter is the one a test checks:
    - ``cylinder_friction``: b*v + Fc*(2/pi)*arctan(v/v_a) + Fs*exp(-|v|/vs) * same sign
      (the catalogue: tanh sign and a Gaussian Stribeck term);
    - ``pump_leakage``: K*p_ref*(p/p_ref)^1.15 with p_ref = 100 bar (laminar K*p only at
      p_ref; the catalogue: K*p);
    - ``cylinder_leakage``: the same power law on the cylinder pressure;
    - ``fluid_compliance``: entrained air whose modulus grows with pressure,
      E(p) = E_extra*sqrt((p + 1 bar)/(101 bar)) in series with the oil (the catalogue: a
      constant E_extra);
    - ``sensor_offset`` / ``sensor_lag``: gain, offset and a first-order lag applied to the
      true value before the transducer (exact discretisation of the lag on the sample grid);
    - ``viscosity_drift``: the pump's and the cylinder's leakage growing in time as the oil
      warms, K(t) = K*(1 + r*(1 - exp(-t/tau))), with ``vol`` = 1 also the pump's own
      volumetric loss by the same factor (the catalogue's law is nu0/nu(t) with
      nu/nu0 = 1 + (r - 1)(1 - exp(-t/tau)): another shape), and ``K`` an extra cylinder
      leakage that the warming opens from zero.

The nominal parameters are read from the profile (load_profile), so the model is the same
machine; only the way it is written and solved differs. The secret never reaches the files.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from hil.analysis.synthetic import INPUT_UNITS, driver_channels
from hil.io.session import Session
from hil.io.session_csv import write_csv

CHANNELS = ("speed", "torque", "p_pump", "p_cyl", "x_fork", "p_el")
P_REF = 100e5            # Pa, reference pressure of the power-law leakages and the air modulus
LEAK_EXP = 1.15          # exponent of the power-law leakage (laminar: 1)
TAU_T = 0.27e-3          # s, torque loop (DTC 10-90 % rise ~0.6 ms = 2.2 tau)
I_REF = 23.0             # A, lift current at which the converter loss law matches the profile's
K_STOP = 2e9             # N/m, end-stop contact stiffness
C_STOP = 2e5             # N*s/m, end-stop contact damping


class ForkliftIVP:
    """The forklift lift as one ODE; parameters from a forklift profile's values (SI)."""

    def __init__(self, values: dict, secret: dict | None = None):
        v = values
        self.g = v["env.g"]
        self.np_ = v["pmsm.p"]
        self.Rs = v["pmsm.Rs"]
        self.psi = v["pmsm.Ke"]
        self.J = v["pmsm.Jm"] + v["pump.Jp"]
        self.Jm = v["pmsm.Jm"]
        self.Tmax = v["conv.T_max"]
        u_loss = v["conv.U_loss"]
        self.u_fwd = 0.8 * u_loss
        # equivalent on-resistance carrying the other 20 % of the lumped loss at I_REF
        self.r_on = 0.2 * (6.0 / math.pi) * u_loss * I_REF / (1.5 * I_REF ** 2)
        self.Kp, self.Ki = v["pid.Kp"], v["pid.Ki"]
        self.Vth = v["pump.Vth"]
        self.eta = v["pump.eta_vol"]
        self.Tv, self.Tco, self.Tso, self.Cs = v["pump.Tv"], v["pump.Tco"], v["pump.Tso"], v["pump.Cs"]
        self.Be = v["fluid.Be"]
        self.VL = v["line.V"]
        self.kv = v["valve.Q_nom"] / math.sqrt(v["valve.dp_nom"])
        self.p_t = v["valve.p_lam"]
        self.tau_v = v["valve.tau"]
        self.p_crack, self.k_rel, self.q_rel = v["relief.p_crack"], v["relief.k_open"], v["relief.Q_max"]
        self.A, self.V0, self.L = v["cyl.A"], v["cyl.V0"], v["cyl.L"]
        self.sigma, self.Fco = v["cyl.b"], v["cyl.Fc"]
        self.m = v["load.payload"] + v["load.tare"] + v["load.piston"] + v["load.extra"]
        s = dict(secret or {})
        on = lambda e: s.get(f"effects.{e}.on", 0.0) > 0.5          # noqa: E731
        self.cf = on("cylinder_friction")
        self.cf_Fc = s.get("effects.cylinder_friction.Fc", 0.0)
        self.cf_Fs = s.get("effects.cylinder_friction.Fs", 0.0)
        self.cf_vs = s.get("effects.cylinder_friction.vs", 0.01)
        self.cf_b = s.get("effects.cylinder_friction.b", 0.0)
        self.K_pl = s.get("effects.pump_leakage.K", 0.0) if on("pump_leakage") else 0.0
        self.K_cl = s.get("effects.cylinder_leakage.K", 0.0) if on("cylinder_leakage") else 0.0
        self.E_air = s.get("effects.fluid_compliance.E_extra", 0.0) if on("fluid_compliance") else 0.0
        self.vd = on("viscosity_drift")
        self.vd_r = s.get("effects.viscosity_drift.r", 0.0)
        self.vd_tau = s.get("effects.viscosity_drift.tau", 1.0)
        self.vd_K = s.get("effects.viscosity_drift.K", 0.0)
        self.vd_vol = s.get("effects.viscosity_drift.vol", 0.0) > 0.5

    # state: omega, T_m, integ, p_pump, p_cyl, x, v, s_valve, int p_el dt, int T_m dt
    def _bulk(self, p):
        if self.E_air <= 0.0:
            return self.Be
        e_air = self.E_air * math.sqrt(max(p + 1e5, 1e3) / (P_REF + 1e5))
        return 1.0 / (1.0 / self.Be + 1.0 / e_air)

    def _leak(self, K, p):
        if K <= 0.0:
            return 0.0
        return K * P_REF * math.copysign(abs(p / P_REF) ** LEAK_EXP, p)

    def _friction(self, v):
        f = self.sigma * v + self.Fco * math.tanh(v / 1e-4)
        if self.cf:
            sgn = (2.0 / math.pi) * math.atan(v / 2e-4)
            f += self.cf_b * v + sgn * (self.cf_Fc + self.cf_Fs * math.exp(-abs(v) / self.cf_vs))
        return f

    def _torque_ref(self, w_ref, omega, integ):
        return self.Kp * (w_ref - omega) + self.Ki * integ

    def rhs(self, t, y, w_ref, valve_cmd):
        omega, Tm, integ, pp, pc, x, v, s = y[:8]
        err = w_ref - omega
        t_un = self._torque_ref(w_ref, omega, integ)
        d_int = err
        if t_un > self.Tmax:
            t_ref = self.Tmax
            if err > 0.0:
                d_int = 0.0
        elif t_un < -self.Tmax:
            t_ref = -self.Tmax
            if err < 0.0:
                d_int = 0.0
        else:
            t_ref = t_un
        dTm = (t_ref - Tm) / TAU_T
        Tp = self.Vth / (2.0 * math.pi) * pp
        Tf = self.Tv * omega + (2.0 / math.pi) * math.atan(omega / 0.05) * (
            self.Tco + self.Tso * math.exp(-abs(omega) / self.Cs))
        domega = (Tm - Tp - Tf) / self.J
        q_th = self.Vth * omega / (2.0 * math.pi)
        k_drift = 1.0
        if self.vd:
            k_drift = 1.0 + self.vd_r * (1.0 - math.exp(-t / self.vd_tau))
        q_vol = (1.0 - self.eta) * abs(q_th) * math.tanh(pp / 2e4)
        q_out = q_th - (q_vol * k_drift if self.vd_vol else q_vol)
        q_pl = self._leak(self.K_pl, pp) * k_drift
        q_cl = self._leak(self.K_cl, pc) * k_drift
        if self.vd and self.vd_K > 0.0:
            q_cl += self._leak(self.vd_K, pc) * (k_drift - 1.0)
        dp = pp - pc
        q_v = s * self.kv * dp / (dp * dp + self.p_t * self.p_t) ** 0.25
        q_r = min(self.k_rel * max(pp - self.p_crack, 0.0), self.q_rel)
        d_pp = self._bulk(pp) / self.VL * (q_out - q_v - q_r - q_pl)
        vol = self.V0 + self.A * max(x, 0.0)
        d_pc = self._bulk(pc) / vol * (q_v - self.A * v - q_cl)
        F = self.A * pc - self.m * self.g - self._friction(v)
        if x < 0.0:
            F += -K_STOP * x - C_STOP * v
        elif x > self.L:
            F += -K_STOP * (x - self.L) - C_STOP * v
        dv = F / self.m
        target = 1.0 if valve_cmd > 0.5 else 0.0
        ds = (target - s) / self.tau_v
        return [domega, dTm, d_int, d_pp, d_pc, v, dv, ds, self.p_el(Tm, omega), Tm]

    def p_el(self, Tm, omega):
        """Electric power [W] at torque Tm and speed omega."""
        i = Tm / (1.5 * self.np_ * self.psi)
        i_abs = math.sqrt(i * i + 1e-4)
        return Tm * omega + 1.5 * self.Rs * i * i + (6.0 / math.pi) * self.u_fwd * i_abs \
            + 1.5 * self.r_on * i * i

    def y0(self):
        # at rest on the bottom stop (contact compressed by the weight), line and chamber at 0
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, -self.m * self.g / K_STOP, 0.0, 0.0, 0.0, 0.0])

    def outputs(self, y, y_prev, dt):
        """Channel values (CHANNELS order) at a sample: states at the instant, the
        converter's torque (at the coupling) and power as means over the period since the
        previous sample (state y_prev)."""
        omega, Tm, integ, pp, pc, x, v, s, e_el, i_tm = y
        torque = (i_tm - y_prev[9]) / dt - self.Jm * (omega - y_prev[0]) / dt
        p_el = (e_el - y_prev[8]) / dt
        return [omega, torque, pp, pc, x, p_el]

    def run(self, U: np.ndarray, fs: float):
        """True channel values at the sample instants t_k = k/fs; command row k held over
        [t_k, t_{k+1})."""
        n = U.shape[0]
        dt = 1.0 / fs
        Y = np.empty((n, len(CHANNELS)))
        y = self.y0()
        Y[0] = [0.0, 0.0, y[3], y[4], y[5], self.p_el(0.0, 0.0)]
        k = 0
        while k < n - 1:
            j = k + 1
            while j < n - 1 and np.array_equal(U[j], U[k]):
                j += 1
            # rows k..j-1 hold U[k]; integrate from t_k to t_j, read every sample instant
            t_eval = np.arange(k + 1, j + 1) * dt
            sol = solve_ivp(self.rhs, (k * dt, j * dt), y, method="LSODA", t_eval=t_eval,
                            args=(U[k, 0], U[k, 1]), rtol=1e-7, atol=_ATOL, max_step=0.02)
            if not sol.success:
                raise RuntimeError(f"solve_ivp failed at t = {k * dt:.3f} s: {sol.message}")
            prev = y
            for i in range(sol.t.size):
                Y[k + 1 + i] = self.outputs(sol.y[:, i], prev, dt)
                prev = sol.y[:, i]
            y = sol.y[:, -1]
            k = j
        return Y


# absolute tolerances: omega rad/s, T N*m, integ rad, pressures Pa, x m, v m/s, s -
# int p_el dt J, int T dt N*m*s
_ATOL = np.array([1e-4, 1e-4, 1e-6, 1.0, 1.0, 1e-8, 1e-7, 1e-8, 1e-4, 1e-7])


def sensor_effects(Y: np.ndarray, fs: float, secret: dict) -> np.ndarray:
    """Per-channel gain, offset and first-order lag of the secret (keys
    ``effects.sensor_offset.CH.offset|gain``, ``effects.sensor_lag.CH.tau``)."""
    Y = Y.copy()
    for j, c in enumerate(CHANNELS):
        if secret.get("effects.sensor_lag.on", 0.0) > 0.5:
            tau = secret.get(f"effects.sensor_lag.{c}.tau", 0.0)
            if tau > 0.0:
                a = math.exp(-1.0 / (fs * tau))
                out = np.empty_like(Y[:, j])
                acc = Y[0, j]
                for k in range(Y.shape[0]):
                    acc = a * acc + (1.0 - a) * Y[k, j]
                    out[k] = acc
                Y[:, j] = out
        if secret.get("effects.sensor_offset.on", 0.0) > 0.5:
            g = secret.get(f"effects.sensor_offset.{c}.gain", 1.0)
            o = secret.get(f"effects.sensor_offset.{c}.offset", 0.0)
            Y[:, j] = g * Y[:, j] + o
    return Y


def generate(profile, commands: dict, fs: float, out_path, *, secret=None, seed: int = 1,
             description="independent-model session") -> dict:
    """Write ``out_path`` (CSV + sidecar) from the independent model; return the secret."""
    secret = dict(secret or {})
    model = profile.model
    U = np.column_stack([np.asarray(commands[u], dtype=float) for u in model.inputs])
    n = U.shape[0]
    t = np.arange(n) / fs
    true = ForkliftIVP(profile.values, secret).run(U, fs)
    true = sensor_effects(true, fs, secret)
    drv = driver_channels(profile, CHANNELS, seed)
    meas = np.empty_like(true)
    for j, c in enumerate(CHANNELS):
        ch = drv[c]
        meas[:, j] = ch.from_counts_array(ch.to_counts_array(true[:, j], 1.0 / fs))
    units = {u: INPUT_UNITS.get(u, "-") for u in model.inputs}
    units.update({c: model.channel_units.get(c, "-") for c in CHANNELS})
    sess = Session(name=Path(out_path).stem, t=t,
                   commands={u: U[:, j] for j, u in enumerate(model.inputs)},
                   measurements={c: meas[:, j] for j, c in enumerate(CHANNELS)},
                   profile=profile.name, description=description, units=units)
    write_csv(sess, out_path, profile)
    return {"secret": secret, "path": str(out_path), "true": true}
