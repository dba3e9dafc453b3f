"""What each component needs from a profile: its parameters, declared once (name, SI unit,
description, bounds), as a Hopsan component declares them in ``configure()``.

A rig's spec assembles its table from these declarations and the effects'
(``plant.effects``); the equations live in the component modules (``plant.hydraulics``,
``plant.electric``, ``plant.boom``), which are compiled by numba. This module imports
neither numba nor those modules, so a rig's spec is read without compiling anything.

Each function returns a list of :class:`plant.params.Param`; ``prefix`` is the dotted group
the rig gives the component (``line.L2``, ``cyl``, ...). Cylinder friction has one set of
names in every rig (``cyl.b``, ``cyl.Fc``, ``cyl.Fs``, ``cyl.vs``, ``cyl.v_eps``), the same
names the ``cylinder_friction`` effect uses for its extra friction.
"""

from __future__ import annotations

from plant.params import Param

_POS = dict(positive=True)


def environment() -> list[Param]:
    return [Param("env.g", "m/s^2", "gravitational acceleration", **_POS)]


def solver() -> list[Param]:
    return [Param("solver.dt", "s", "integration step (fixed plant step)", **_POS)]


# ----------------------------------------------------------------------------- fluid
def oil_rudzki(prefix: str = "fluid") -> list[Param]:
    """plant.hydraulics.fluid: density, viscosity and elasticity of the oil (Rudzki 2025)."""
    return [
        Param(f"{prefix}.rho", "kg/m^3", "oil density", **_POS),
        Param(f"{prefix}.nu", "m^2/s", "kinematic viscosity", **_POS),
        Param(f"{prefix}.Ec", "Pa", "oil elasticity modulus with some air (eq 17)", **_POS),
        Param(f"{prefix}.p_min", "Pa", "cavitation clamp (gauge)", min=-1.0e5, max=0.0),
    ]


def oil_bulk(prefix: str = "fluid") -> list[Param]:
    """plant.hydraulics.chamber's oil: a constant bulk modulus (Minav 2011)."""
    return [
        Param(f"{prefix}.Be", "Pa", "bulk modulus", **_POS),
        Param(f"{prefix}.p_min", "Pa", "cavitation pressure (gauge)", min=-1.01325e5, max=0.0),
    ]


# ----------------------------------------------------------------------------- hydraulics
def relief(prefix: str = "relief", what: str = "relief") -> list[Param]:
    """plant.hydraulics.relief: cracking pressure, override gradient, full-open flow."""
    return [
        Param(f"{prefix}.p_crack", "Pa", f"{what} cracking pressure", **_POS),
        Param(f"{prefix}.k_open", "m^3/(s*Pa)", f"{what} override gradient (flow above cracking)", **_POS),
        Param(f"{prefix}.Q_max", "m^3/s", f"{what} full-open flow", **_POS),
    ]


def hose(prefix: str, what: str) -> list[Param]:
    """plant.hydraulics.line: one hose, length and bore."""
    return [
        Param(f"{prefix}.L", "m", f"hose {what} length", **_POS),
        Param(f"{prefix}.D", "m", f"hose {what} bore", **_POS),
    ]


def hose_wall(prefix: str = "line") -> list[Param]:
    return [Param(f"{prefix}.eps", "m", "hose wall absolute roughness", min=0.0)]


def orifice_model(prefix: str = "orifice") -> list[Param]:
    """plant.hydraulics.orifice: the laminar/turbulent transition of eq (12)-(13)."""
    return [Param(f"{prefix}.Re_T", "-", "laminar/turbulent transition Reynolds number of orifices", **_POS)]


def fitting(prefix: str = "fitting") -> list[Param]:
    return [
        Param(f"{prefix}.D", "m", "equivalent bore of the cylinder-port fittings", **_POS),
        Param(f"{prefix}.Cd", "-", "discharge coefficient of the fittings", **_POS),
    ]


def spool_valve(prefix: str = "valve") -> list[Param]:
    """plant.hydraulics.valve: the open-centre 4/3 section's lands and inlet volume."""
    return [
        Param(f"{prefix}.Cd", "-", "discharge coefficient of the spool lands", **_POS),
        Param(f"{prefix}.a_PA", "m^2", "P->A land area at u = 1", **_POS),
        Param(f"{prefix}.a_BT", "m^2", "B->T land area at u = 1", **_POS),
        Param(f"{prefix}.a_PB", "m^2", "P->B land area at u = -1", **_POS),
        Param(f"{prefix}.a_AT", "m^2", "A->T land area at u = -1", **_POS),
        Param(f"{prefix}.a_byp", "m^2", "open-centre gallery area at u = 0", **_POS),
        Param(f"{prefix}.u_c", "-", "|u| at which the open-centre gallery is closed", min=0.01, max=1.0),
        Param(f"{prefix}.A_leak", "m^2", "leakage area of a closed land (stability guard)", **_POS),
        Param(f"{prefix}.V_in", "m^3", "oil volume of pump, valve inlet and gallery (node p_v, plus L1)", **_POS),
    ]


def makeup_check(prefix: str = "makeup") -> list[Param]:
    return [
        Param(f"{prefix}.p_crack", "Pa", "anti-cavitation check cracking pressure", min=0.0),
        Param(f"{prefix}.A", "m^2", "anti-cavitation check area", **_POS),
    ]


def ers_section(prefix: str = "ers") -> list[Param]:
    return [
        Param(f"{prefix}.A", "m^2", "ERS directional section area when open", **_POS),
        Param(f"{prefix}.Cd", "-", "ERS section discharge coefficient", **_POS),
    ]


def port_relief(prefix: str = "port_relief") -> list[Param]:
    return [Param(f"{prefix}.p_crack", "Pa", "cylinder-port shock (relief) valves, cap and rod ends", **_POS)]


def accumulator(prefix: str = "acc") -> list[Param]:
    """plant.hydraulics.accumulator: gas-loaded, polytropic (and adiabatic with heat exchange)."""
    return [
        Param(f"{prefix}.p0", "Pa", "accumulator gas pre-charge pressure", **_POS),
        Param(f"{prefix}.V0", "m^3", "accumulator nominal (gas) volume", **_POS),
        Param(f"{prefix}.kappa", "-", "polytropic exponent of the gas (nominal model)", min=1.0, max=1.67),
        Param(f"{prefix}.gamma", "-", "adiabatic exponent of the gas (accumulator_heat effect)", min=1.0, max=1.67),
        Param(f"{prefix}.T0", "K", "gas and wall temperature", **_POS),
        Param(f"{prefix}.V_port", "m^3", "oil volume of the accumulator port and ERS line", **_POS),
        Param(f"{prefix}.vmin_frac", "-", "smallest gas volume as a fraction of V0 (bladder limit)", min=0.01, max=0.9),
    ]


def cylinder_friction(prefix: str = "cyl", stribeck: bool = True, of: str = "") -> list[Param]:
    """Nominal cylinder friction, one set of names for every rig: viscous b, Coulomb Fc,
    (with ``stribeck``) the static excess Fs and its velocity vs, and the regularisation of
    sign(v). ``of`` completes the descriptions (e.g. " of one cylinder")."""
    out = [Param(f"{prefix}.b", "N*s/m", f"nominal viscous friction{of}", min=0.0),
           Param(f"{prefix}.Fc", "N", f"nominal Coulomb friction{of}", min=0.0)]
    if stribeck:
        out += [Param(f"{prefix}.Fs", "N", f"nominal static (Stribeck) excess friction{of}", min=0.0),
                Param(f"{prefix}.vs", "m/s", "Stribeck velocity of the nominal friction", **_POS)]
    out.append(Param(f"{prefix}.v_eps", "m/s", "regularisation velocity of sign(v) (numerical)", **_POS))
    return out


def cylinder_double(prefix: str = "cyl") -> list[Param]:
    """plant.hydraulics.cylinder_double: n parallel double-acting cylinders."""
    return [
        Param(f"{prefix}.n", "-", "number of lift cylinders in parallel", min=1.0, max=4.0),
        Param(f"{prefix}.D", "m", "piston diameter", **_POS),
        Param(f"{prefix}.d", "m", "rod diameter", **_POS),
        Param(f"{prefix}.stroke", "m", "stroke", **_POS),
        Param(f"{prefix}.V0_cap", "m^3", "dead volume of one cap-end chamber", **_POS),
        Param(f"{prefix}.V0_rod", "m^3", "dead volume of one rod-end chamber", **_POS),
    ] + cylinder_friction(prefix, stribeck=False, of=" of one cylinder") + [
        Param(f"{prefix}.leak_K", "m^3/(s*Pa)", "nominal piston leakage cap->rod (all cylinders)", min=0.0),
    ]


def cylinder_single(prefix: str = "cyl") -> list[Param]:
    """plant.hydraulics.cylinder_single with plant.hydraulics.chamber (Minav 2011 eqs 9-13)."""
    return [
        Param(f"{prefix}.A", "m^2", "piston area Sp", **_POS),
        Param(f"{prefix}.V0", "m^3", "dead volume", **_POS),
        Param(f"{prefix}.V_min", "m^3", "minimum chamber volume (guard)", **_POS),
        Param(f"{prefix}.L", "m", "stroke (piston length Lcyl)", **_POS),
    ] + cylinder_friction(prefix, stribeck=True)


def poppet(prefix: str = "valve") -> list[Param]:
    """plant.hydraulics.poppet: the normally closed on/off poppet."""
    return [
        Param(f"{prefix}.Q_nom", "m^3/s", "rated flow of the open poppet at valve.dp_nom", **_POS),
        Param(f"{prefix}.dp_nom", "Pa", "pressure drop at the rated flow", **_POS),
        Param(f"{prefix}.p_lam", "Pa", "laminar transition pressure drop (regularisation)", **_POS),
        Param(f"{prefix}.tau", "s", "opening/closing time constant", **_POS),
    ]


def gear_pump(prefix: str = "pump") -> list[Param]:
    """plant.hydraulics.pump: the internal gear machine (Minav 2011 eqs 14-17)."""
    return [
        Param(f"{prefix}.Vth", "m^3/rev", "displacement per revolution", **_POS),
        Param(f"{prefix}.eta_vol", "-", "volumetric efficiency", min=0.5, max=1.0),
        Param(f"{prefix}.Jp", "kg*m^2", "pump inertia", **_POS),
        Param(f"{prefix}.Tv", "N*m*s/rad", "viscous friction coefficient", min=0.0),
        Param(f"{prefix}.Tco", "N*m", "Coulomb friction torque", min=0.0),
        Param(f"{prefix}.Tso", "N*m", "static (Stribeck) friction torque", min=0.0),
        Param(f"{prefix}.Cs", "rad/s", "Stribeck speed", **_POS),
        Param(f"{prefix}.w_eps", "rad/s", "regularisation speed of sgn(Omega) (numerical)", **_POS),
    ]


# ----------------------------------------------------------------------------- electric
def pmsm(prefix: str = "pmsm") -> list[Param]:
    """plant.electric.pmsm: dq model (Minav 2011 eqs 2-8)."""
    return [
        Param(f"{prefix}.p", "-", "pole pairs", min=1.0, max=50.0),
        Param(f"{prefix}.Rs", "ohm", "stator resistance", **_POS),
        Param(f"{prefix}.Lsd", "H", "d-axis stator inductance", **_POS),
        Param(f"{prefix}.Lsq", "H", "q-axis stator inductance", **_POS),
        Param(f"{prefix}.Ke", "Wb", "voltage constant (read as psi_PM: phase-peak V per electrical rad/s)", **_POS),
        Param(f"{prefix}.Jm", "kg*m^2", "rotor inertia", **_POS),
    ]


def converter(prefix: str = "conv", pid: str = "pid") -> list[Param]:
    """plant.electric.converter: the ACSM1 emulation and its speed PID (sec. III.4)."""
    return [
        Param(f"{prefix}.Vdc", "V", "DC-link voltage", **_POS),
        Param(f"{prefix}.T_mod", "s", "modulation (and control) period, a multiple of solver.dt", **_POS),
        Param(f"{prefix}.k_db", "-", "deadbeat fraction of the flux error removed per period", min=0.01, max=1.0),
        Param(f"{prefix}.tau_obs", "s", "flux estimator's current-model correction time constant", **_POS),
        Param(f"{prefix}.T_max", "N*m", "torque limit of the speed loop", **_POS),
        Param(f"{prefix}.U_loss", "V", "equivalent device forward drop of the lumped converter loss", min=0.0),
        Param(f"{pid}.Kp", "N*m*s/rad", "speed PID proportional gain", min=0.0),
        Param(f"{pid}.Ki", "N*m/rad", "speed PID integral gain", min=0.0),
        Param(f"{pid}.Kd", "N*m*s^2/rad", "speed PID derivative gain", min=0.0),
    ]


# ----------------------------------------------------------------------------- mechanics
def boom_attachment(prefix: str = "boom") -> list[Param]:
    """plant.boom: the attachment reduced to the boom angle."""
    return [
        Param(f"{prefix}.a", "m", "boom pivot to cylinder base pivot", **_POS),
        Param(f"{prefix}.rc", "m", "boom pivot to cylinder rod eye", **_POS),
        Param(f"{prefix}.phi_off", "rad", "angle BOC minus boom angle", **_POS),
        Param(f"{prefix}.l_min", "m", "cylinder pin-to-pin length, retracted", **_POS),
        Param(f"{prefix}.m", "kg", "attachment mass (both halves, Table 6 x 2)", **_POS),
        Param(f"{prefix}.r_cg", "m", "radius of the attachment centre of gravity from the boom pivot (M1 = m r_cg)", **_POS),
        Param(f"{prefix}.J", "kg*m^2", "attachment inertia about the boom pivot", **_POS),
    ]
