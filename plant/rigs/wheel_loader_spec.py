"""The spec of the wheel-loader boom lift (Rudzki 2025): names, parameters, channels,
effects, and the checks of ``validate``. Imports no numba; the compiled step is
``plant.rigs.wheel_loader`` (its docstring describes the circuit and the step).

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
           "valve_deadband", "base_compliance", "viscosity_drift", "accumulator_heat",
           "pressure_friction")

_POS = dict(positive=True)

# learned terms (plant.learned_spec): on this rig a sensor's reading law only (sensor.C:
# added to channel C's reading, its SI unit), written in the channels' true values and
# the time; the flow and force balances have no slots here (hil.analysis.laws proposes
# such a law and reports it, it cannot be adopted on this rig)
LEARNED_SITES = tuple(f"sensor.{c}" for c in ("p1", "p2", "p3", "p4", "dl", "p_acc"))
LEARNED_SIGNALS = ("p1", "p2", "p3", "p4", "dl", "p_acc", "one")

PARAMS = ParamTable(
    C.environment()
    + C.oil_rudzki("fluid")
    + [Param("pump.Q_max", "m^3/s", "pump flow at pump_cmd = 1", **_POS)]
    + C.relief("relief")
    + C.hose("line.L1", "L1 (pump -> valve)") + C.hose("line.L2", "L2 (valve A -> cap ends)")
    + C.hose("line.L3", "L3 (valve B -> rod ends)") + C.hose("line.L4", "L4 (valve T -> tank)")
    + C.hose_wall("line")
    + C.orifice_model("orifice") + C.fitting("fitting")
    + C.spool_valve("valve") + C.makeup_check("makeup")
    + C.ers_section("ers") + C.port_relief("port_relief")
    + C.accumulator("acc")
    + C.cylinder_double("cyl")
    + C.boom_attachment("boom")
    + [Param("load.m", "kg", "mass in the bucket", min=0.0),
       Param("load.R", "m", "radius of the load's centre of gravity from the boom pivot", **_POS),
       Param("base.m_b", "kg", "machine body mass carried by the tyres under the attachment "
             "(base_compliance)", **_POS),
       Param("init.x0", "m", "initial cylinder extension", min=0.0)]
    + C.solver()
    + effect_params(EFFECTS)
    + learned_params(LEARNED_SITES, LEARNED_SIGNALS))

STATES = ("theta", "omega", "y_base", "v_base", "p_v", "p3", "p4", "V_acc", "T_gas",
          "Q_PA", "Q_AT", "Q_PB", "Q_BT", "t",
          "E_pump", "E_line", "E_orifice", "E_relief", "E_leak", "E_friction", "E_damping",
          "E_stop", "W_gas", "U_pot0", "W_dV")
INPUTS = ("valve_cmd", "ers_cmd", "pump_cmd")
CHANNELS = ("p1", "p2", "p3", "p4", "dl", "p_acc")
CHANNEL_UNITS = {"p1": "Pa", "p2": "Pa", "p3": "Pa", "p4": "Pa", "dl": "m", "p_acc": "Pa"}
INTERNAL = ("v_cyl", "theta", "y_base", "p_v", "Q_pump", "Q_cap", "Q_relief", "Q_ers",
            "V_acc", "T_gas", "F_load", "h_load")
LEDGER = LedgerLayout(
    inputs=("E_pump",),
    losses=("E_line", "E_orifice", "E_relief", "E_leak", "E_friction", "E_damping", "E_stop",
            "E_heat"),
    stored=("E_pot", "E_kin", "E_acc", "E_fluid"),
)
OUTPUTS = CHANNELS + INTERNAL + LEDGER.names

SPEC = RigSpec(
    name="wheel_loader",
    params=PARAMS,
    states=STATES,
    inputs=INPUTS,
    outputs=OUTPUTS,
    channels=CHANNELS,
    channel_units=CHANNEL_UNITS,
    effects=EFFECTS,
    safe_inputs=(0.0, 0.0, 0.0),
    module="plant.rigs.wheel_loader",
    learned_sites=LEARNED_SITES,
    learned_signals=LEARNED_SIGNALS,
)

# the model: this spec, the compiled step (plant.rigs.wheel_loader) imported on first use
MODEL = RigModel(SPEC)
