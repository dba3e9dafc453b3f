"""The spec of the electro-hydraulic forklift lift (Minav 2011): names, parameters,
channels, effects, and the checks of ``validate``. Imports no numba; the compiled step is
``plant.rigs.forklift`` (its docstring describes the circuit and the step).

The parameter table is assembled from the components' declarations (``plant.components``)
and the supported effects' (``plant.effects``); the order is free: the step's index
constants are derived from the names and numba's cache is keyed on this layout.
"""

from __future__ import annotations

from plant import components as C
from plant.effects import effect_params
from plant.learned_spec import declare as learned_params
from plant.ledger import LedgerLayout
from plant.params import Param, ParamTable
from plant.rig import RigModel, RigSpec

EFFECTS = ("cylinder_friction", "pump_leakage", "cylinder_leakage", "fluid_compliance",
           "no_load_loss", "viscosity_drift")
CHANNELS = ("speed", "torque", "p_pump", "p_cyl", "x_fork", "p_el")

# learned terms (plant.learned_spec): where a law found by calibration acts, and the
# variables it may be written in. p_el: W drawn at the DC link; torque: N*m of load on the
# shaft at the coupling; flow_line / flow_cyl: m^3/s into the pump line / the cylinder
# chamber; force: N on the piston along its travel (up); sensor.C: added to channel C's
# reading (its SI unit). Signals: speed [rad/s], torque at the coupling [N*m], the two
# pressures [Pa], piston position [m] and velocity [m/s], i2 = isd^2 + isq^2 [A^2], one.
LEARNED_SITES = ("p_el", "torque", "flow_line", "flow_cyl", "force") + tuple(
    f"sensor.{c}" for c in CHANNELS)
LEARNED_SIGNALS = ("speed", "torque", "p_pump", "p_cyl", "x", "v", "i2", "one")

PARAMS = ParamTable(
    C.environment()
    + C.pmsm("pmsm")
    + C.converter("conv", pid="pid")
    + C.gear_pump("pump")
    + C.oil_bulk("fluid")
    + [Param("line.V", "m^3", "volume between pump and poppet (pump chamber + hose)", positive=True)]
    + C.poppet("valve")
    + C.relief("relief")
    + C.cylinder_single("cyl")
    # the payload's upper bound is chosen, not physical: room for overload tests (5 t puts
    # ~250 bar on the cylinder, over the 200 bar relief) and a refusal of a mistyped figure
    # (99999 kg would put the poppet-held cylinder at thousands of bar)
    + [Param("load.payload", "kg", "payload m", min=0.0, max=10000.0),
       Param("load.tare", "kg", "tare of the moving fork system", min=0.0),
       Param("load.piston", "kg", "piston mass mp", min=0.0),
       Param("load.extra", "kg", "further lifted equivalent mass at the piston (see profile)", min=0.0),
       Param("init.x0", "m", "initial piston position (at rest; pressure in equilibrium if > 0)",
             min=0.0, default=0.0)]
    + C.solver()
    + effect_params(EFFECTS)
    + learned_params(LEARNED_SITES, LEARNED_SIGNALS))

INPUTS = ("speed_ref", "valve_open")
STATES = (
    "isd", "isq", "omega", "p_pump", "p_cyl", "x", "v", "valve_s",
    "psi_d_est", "psi_q_est", "usd", "usq", "T_ref", "pid_int", "pid_err", "t_mod", "t",
    # ledger accumulators [J]
    "E_el", "E_shaft", "E_hyd", "E_cu", "E_conv", "E_pump_fric", "E_pump_vol", "E_throttle",
    "E_relief", "E_cyl_fric", "E_cyl_leak", "E_stop", "E_comp", "E_no_load",
    # signals of the last step, kept for the outputs
    "a_Te", "a_torque", "a_p_el", "a_Q_pump", "a_Q_valve", "a_Q_relief", "a_T_est",
)
CHANNEL_UNITS = {"speed": "rad/s", "torque": "N*m", "p_pump": "Pa", "p_cyl": "Pa",
                 "x_fork": "m", "p_el": "W"}
INTERNAL = ("v_fork", "Te", "T_ref", "T_est", "isd", "isq", "usd", "usq", "Q_pump", "Q_valve",
            "Q_relief", "valve_s", "t")
LEDGER = LedgerLayout(
    inputs=("E_el",),
    flows=("E_shaft", "E_hyd"),
    losses=("E_cu", "E_conv", "E_pump_fric", "E_pump_vol", "E_throttle", "E_relief",
            "E_cyl_fric", "E_cyl_leak", "E_stop", "E_no_load"),
    stored=("E_pot", "E_kin", "E_comp", "E_mag"),
)
OUTPUTS = CHANNELS + INTERNAL + LEDGER.names


def _step_divides_modulation(spec: RigSpec, p, dt: float) -> str | None:
    """A step that does not divide the modulation period would update the converter every
    ceil(T_mod/dt) steps: a different drive."""
    T_mod = float(p[spec.index("conv.T_mod")])
    n = round(T_mod / dt)
    if n < 1 or abs(n * dt - T_mod) > 1e-9 * T_mod:
        return f"solver.dt = {dt:g} s must divide conv.T_mod = {T_mod:g} s"
    return None


SPEC = RigSpec(
    name="forklift",
    params=PARAMS,
    states=STATES,
    inputs=INPUTS,
    outputs=OUTPUTS,
    channels=CHANNELS,
    channel_units=CHANNEL_UNITS,
    effects=EFFECTS,
    safe_inputs=(0.0, 0.0),
    module="plant.rigs.forklift",
    checks=(_step_divides_modulation,),
    learned_sites=LEARNED_SITES,
    learned_signals=LEARNED_SIGNALS,
)

# the model: this spec, the compiled step (plant.rigs.forklift) imported on first use
MODEL = RigModel(SPEC)
