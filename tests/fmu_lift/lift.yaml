# The lab's lift FMU (lift.c, built by tests/fmu_helpers.py) on the forklift's bench: the
# forklift profile's frames, channels, controller and logging (base), the FMU as the plant.
# Its parameters are the forklift rig's (profiles/forklift.yaml); the lift has no motor
# and no converter: the pump turns at the commanded speed.
name: lift_fmu
base: forklift
description: a lab's lift (C, FMI 2.0 co-simulation) on the forklift's bench
plant:
  fmu: lift.fmu
  step: {value: 1, unit: ms, source: "chosen: one doStep per 1 ms bench cycle (the FMU steps 2 us inside)"}
  inputs:
    speed_ref: pump.n_ref          # rad/s on the bus, rpm in the FMU
    valve_open: valve.cmd
  outputs:
    speed: pump.n
    torque: pump.torque
    p_pump: line.p                 # bar in the FMU, Pa for the channel
    p_cyl: cyl.p
    x_fork: cyl.x
    p_el: pump.P_shaft             # no motor: the shaft power stands for the drive's
    v_fork: cyl.v
    E_shaft: E_shaft
    E_hyd: E_hyd
    E_pot: E_pot
params:
  pump:
    Vth: {value: 13.3, unit: cm^3/rev, source: "minav2011 eq (16), as profiles/forklift.yaml"}
    eta_vol: {value: 0.95, unit: "-", source: "minav2011 sec. III.3"}
  line:
    V: {value: 0.3, unit: L, source: "as profiles/forklift.yaml"}
  fluid:
    Be: {value: 1400, unit: MPa, source: "minav2011 eq (9)"}
  valve:
    Q_nom: {value: 6.666666666666667e-4, unit: m^3/s, source: "40 L/min, as profiles/forklift.yaml"}
    dp_nom: {value: 2.3478, unit: bar, source: "as profiles/forklift.yaml (calibrated there)"}
    tau: {value: 30, unit: ms, source: "as profiles/forklift.yaml"}
  relief:
    p_crack: {value: 200, unit: bar, source: "as profiles/forklift.yaml"}
  cyl:
    A: {value: 0.0028, unit: m^2, source: "minav2011 eq (10)"}
    L: {value: 1.82, unit: m, source: "minav2011 sec. III.2"}
    b: {value: 5500, unit: N*s/m, source: "minav2011 eq (13)"}
  load:
    payload: {value: 920, unit: kg, source: "minav2011 Table I"}
    rest: {value: 2127.15, unit: kg, source: "tare 700 + piston 50 + extra 1377.15, as profiles/forklift.yaml"}
