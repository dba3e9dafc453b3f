"""Gas-loaded hydraulic accumulator (Rudzki 2025, sec. 3, eq 18: p V^kappa = const).

State: the stored oil volume Vs [m^3] (0 = empty, gas at its pre-charge) and, with the
``accumulator_heat`` effect, the gas temperature T [K].

Nominal (polytropic, kappa = 1.3 as the paper's model):

    V_gas = V0 - Vs,     p = p0 * (V0 / V_gas)^kappa                         Vs >= 0

Empty accumulator (Vs < 0): the gas bladder rests on the poppet, the port holds only oil, and
the node is the port volume V_port: p = p0 + Vs * Be / V_port (continuous at Vs = 0).

Effect ``accumulator_heat`` (heat exchange with the wall, thermal time constant tau): the gas
is an ideal gas compressed adiabatically (gamma) and relaxing to the wall temperature T0,

    dT/dt = -(gamma - 1) * T / V_gas * dV_gas/dt + (T0 - T)/tau,    p = p0 * (V0/V_gas) * T/T0

(tau -> 0 is isothermal, tau -> infinity adiabatic). The wall is at T0 unless the effect's
``dT`` and ``warm`` say otherwise: T_wall = T0 + dT + warm*t, a warm accumulator or one
warming over the session (the machine's oil and the sun heat its shell); the gas follows the
wall with tau, so a held charge's pressure rises with it (p ~ T), and the heat the wall gives
to the gas is booked as a negative E_heat (the wall is then an input).

Limits ("the usual limits"): the gas volume never falls below V0 * vmin_frac (the bladder's
minimum, a stability guard: p stays finite); a pressure above the accumulator's rated
pressure is reported by the rig, not clipped (the relief valve protects the circuit).

Stored gas energy (polytropic, nominal): E = (p V_gas - p0 V0)/(kappa - 1).
"""


from numba import njit


@njit(cache=True)
def gas_volume(Vs, V0, vmin_frac):
    Vg = V0 - (Vs if Vs > 0.0 else 0.0)
    Vmin = V0 * vmin_frac
    return Vg if Vg > Vmin else Vmin


@njit(cache=True)
def pressure(Vs, T, p0, V0, kappa, T0, heat_on, Be, V_port, vmin_frac):
    """Pressure at the oil port [Pa]."""
    if Vs < 0.0:
        return p0 + Vs * Be / V_port
    Vg = gas_volume(Vs, V0, vmin_frac)
    if heat_on > 0.5:
        return p0 * (V0 / Vg) * (T / T0)
    return p0 * (V0 / Vg) ** kappa


@njit(cache=True)
def compliance(Vs, p, kappa_eff, V0, Be, V_port, vmin_frac):
    """dVs/dp [m^3/Pa]: V_gas/(kappa p) with gas, V_port/Be when empty (kappa_eff = gamma
    when the heat effect is on, the fast response being adiabatic)."""
    if Vs < 0.0:
        return V_port / Be
    Vg = gas_volume(Vs, V0, vmin_frac)
    return Vg / (kappa_eff * p)


@njit(cache=True)
def temperature_rate(T, Vg, dVg_dt, gamma, T0, tau):
    """dT/dt of the gas with wall heat exchange (accumulator_heat effect)."""
    return -(gamma - 1.0) * T / Vg * dVg_dt + (T0 - T) / tau


@njit(cache=True)
def stored_energy(Vs, p0, V0, kappa, vmin_frac):
    """Polytropic energy stored in the gas relative to the pre-charge state [J]."""
    if Vs <= 0.0:
        return 0.0
    Vg = gas_volume(Vs, V0, vmin_frac)
    p = p0 * (V0 / Vg) ** kappa
    return (p * Vg - p0 * V0) / (kappa - 1.0)


@njit(cache=True)
def polytropic_work_kJ(p_low_bar, p_high_bar, V_high_dm3, n):
    """The paper's criterion (a): E = (1/10) p2 V2/(n-1) * (1 - (p1/p2)^((n-1)/n)) [kJ]
    (p in bar, V in dm^3; the extracted text prints the bracket with the opposite sign)."""
    if p_high_bar <= p_low_bar:
        return 0.0
    return 0.1 * p_high_bar * V_high_dm3 / (n - 1.0) * (1.0 - (p_low_bar / p_high_bar) ** ((n - 1.0) / n))
