# Electro-hydraulic forklift lift (Minav 2011). Every parameter once: value, unit, source.
# Sections are owned by their modules: params/solver/effects (plant), sensors/channels
# (drivers), bridge/dbc (hil bridge), logging (hil io).
name: forklift
rig: forklift
description: Pump-controlled forklift lift, internal gear pump + 4.5 kW PMSM (CFM90M)
citations:
  minav2011: "T. A. Minav et al., Modelling of an electro-hydraulic forklift in Matlab Simulink, IREMOS 4(2), 2011"
  kobold: "Kobold SEN-8600 datasheet via Rudzki 2025 Table 2"
  kuebler: "Kuebler D8 draw-wire datasheet via Rudzki 2025 Table 2"

# --- plant parameters (owner: forklift plant) ---
# Lifted mass: Table I's potential energy 50800 J over 1.7 m means a weight of 29.9 kN at the
# piston (an equivalent mass of 3047 kg), while payload + tare + piston is only 1670 kg
# (Minav et al. 2011: payload 920 kg, Table I; tare of the moving fork system 700 kg, sec. II;
# piston 50 kg, eq (12)). The paper does not say what the rest is (a mast's own moving
# sections, a chain ratio: 2:1 would give 2*(920+700)+50 = 3290 kg and 54.9 kJ, 8 % too much,
# so we do not adopt it). We keep the stated masses and add the unexplained part as load.extra,
# computed from Table I's potential-energy and height rows: m_eq = 50800/(9.80665*1.7) = 3047.1 kg.
# The paper's own simulation lifts 1.67 m for 51000 J, i.e. it too used ~3100 kg.
params:
  env:
    g: {value: 9.80665, unit: m/s^2, source: "standard gravity"}
  pmsm:        # CFM90M, 4.5 kW; the CFM112M set is under variants.cfm112m below
    p: {value: 3, unit: "-", source: "minav2011 eq (6): p = 3"}
    Rs: {value: 0.54, unit: ohm, source: "minav2011 sec. III.1, CFM90M at rated point"}
    Lsd: {value: 0.57, unit: mH, source: "minav2011 sec. III.1, CFM90M"}
    Lsq: {value: 0.57, unit: mH, source: "minav2011 sec. III.1, CFM90M"}
    Ke: {value: 0.22, unit: V*s/rad, source: "minav2011 sec. III.1 (both machines); read as psi_PM, phase peak per electrical rad/s (README: eq 7)"}
    Jm: {value: 22.3e-4, unit: kg*m^2, source: "minav2011 sec. III.1, CFM90M"}
  conv:
    Vdc: {value: 540, unit: V, source: "assumed: 400 V mains rectified (ACSM1-04); not in the paper"}
    T_mod: {value: 125, unit: us, source: "assumed: 8 kHz modulation/control update of the ACSM1 vector modulator; not in the paper"}
    k_db: {value: 0.5, unit: "-", source: "chosen: deadbeat fraction, torque 10-90 % rise ~0.6 ms (tests/test_forklift_control.py)"}
    tau_obs: {value: 50, unit: ms, source: "chosen: flux estimator drift correction, slow against T_mod"}
    T_max: {value: 45, unit: N*m, source: "assumed: ~3x the CFM90M rated torque 14.3 N*m (4.5 kW at 3000 rpm); not in the paper"}
    U_loss: {value: 11.767, unit: V, source: "calibrated: against Table I row motor (electric) energy 80300 J, secant rule in hil.analysis.tables_forklift.calibrate (hil tables --calibrate); lumps converter and the unmodelled motor iron/mechanical losses"}
  pid:
    Kp: {value: 6, unit: N*m*s/rad, source: "minav2011 sec. III.4 (Ziegler-Nichols), read in SI: N*m per rad/s"}
    Ki: {value: 5, unit: N*m/rad, source: "minav2011 sec. III.4, read in SI"}
    Kd: {value: 0, unit: N*m*s^2/rad, source: "minav2011 sec. III.4"}
  pump:        # internal gear machine; the axial piston machine has no numbers in the paper
    Vth: {value: 13.3, unit: cm^3/rev, source: "minav2011 eq (16)"}
    eta_vol: {value: 0.95, unit: "-", source: "minav2011 sec. III.3"}
    Jp: {value: 1.1e-3, unit: kg*m^2, source: "minav2011 eq (15)"}
    Tv: {value: 0.017265, unit: N*m*s/rad, source: "calibrated: against Table I row shaft energy 68900 J, secant rule, hil tables --calibrate; the paper's own adjusted value is 0.018 (eq 17)"}
    Tco: {value: 0, unit: N*m, source: "minav2011 eq (17)"}
    Tso: {value: 0.002, unit: N*m, source: "minav2011 eq (17)"}
    Cs: {value: 1, unit: rad/s, source: "minav2011 eq (17)"}
    w_eps: {value: 0.1, unit: rad/s, source: "numerical: regularisation of sgn(Omega)"}
  fluid:
    Be: {value: 1400, unit: MPa, source: "minav2011 eq (9)"}
    p_min: {value: -0.9, unit: bar, source: "assumed: cavitation at ~0.1 bar absolute"}
  line:
    V: {value: 0.3, unit: L, source: "assumed: pump chamber + hose to the poppet; not in the paper"}
  valve:
    Q_nom: {value: 40, unit: L/min, source: "assumed: rating point of the poppet (the lift flow is 37.9 L/min)"}
    dp_nom: {value: 2.3478, unit: bar, source: "calibrated: against Table I row hydraulic energy 53800 J (valve throttling = E_hyd - E_pot - cylinder friction), secant rule, hil tables --calibrate"}
    p_lam: {value: 0.05, unit: bar, source: "numerical: laminar regularisation of the orifice law"}
    tau: {value: 30, unit: ms, source: "assumed: solenoid poppet switching time"}
  relief:
    p_crack: {value: 200, unit: bar, source: "assumed: safety setting; not in the paper"}
    k_open: {value: 4.0, unit: (L/min)/bar, source: "assumed: 40 L/min at 10 bar override"}
    Q_max: {value: 60, unit: L/min, source: "assumed: full opening"}
  cyl:
    A: {value: 0.0028, unit: m^2, source: "minav2011 eq (10): Sp"}
    V0: {value: 0.5, unit: L, source: "assumed: dead volume (the paper names V0 but gives no value)"}
    V_min: {value: 0.05, unit: L, source: "numerical guard: minimum chamber volume"}
    L: {value: 1.82, unit: m, source: "minav2011 sec. III.2: Lcyl"}
    b: {value: 5500, unit: N*s/m, source: "minav2011 eq (13): sigma; replaces the generic damping 5000 N*s/m (see plant/hydraulics/cylinder_single.py)"}
    Fc: {value: 0.01, unit: N, source: "minav2011 eq (13): Fco"}
    Fs: {value: 0.001, unit: N, source: "minav2011 eq (13): Fso"}
    vs: {value: 1, unit: m/s, source: "minav2011 eq (13): Cs"}
    v_eps: {value: 1.0e-4, unit: m/s, source: "numerical: regularisation of sgn(v)"}
  load:
    payload: {value: 920, unit: kg, source: "minav2011 Table I"}
    tare: {value: 700, unit: kg, source: "minav2011 sec. II: tare of the moving fork system"}
    piston: {value: 50, unit: kg, source: "minav2011 eq (12): mp"}
    extra: {value: 1377.15, unit: kg, source: "calibrated: against Table I rows 'potential energy' 50800 J and 'height' 1.7 m, m_eq = 50800 J/(g*1.7 m) = 3047.15 kg minus payload+tare+piston (see the note above params)"}
  init:
    x0: {value: 0, unit: m, source: "minav2011 sec. III.2: initial position 0"}

# The 10 kW machine (CFM112M): apply with Profile.with_conditions(variants.cfm112m) or as a
# session sidecar's conditions (hil.analysis.tables_forklift.variant()).
variants:
  cfm112m:
    pmsm.Rs: {value: 0.193, unit: ohm, source: "minav2011 sec. III.1, CFM112M"}
    pmsm.Lsd: {value: 0.31, unit: mH, source: "minav2011 sec. III.1, CFM112M"}
    pmsm.Lsq: {value: 0.31, unit: mH, source: "minav2011 sec. III.1, CFM112M"}
    pmsm.Jm: {value: 88.2e-4, unit: kg*m^2, source: "minav2011 sec. III.1, CFM112M"}
    conv.T_max: {value: 95, unit: N*m, source: "assumed: ~3x the rated torque of 10 kW at 3000 rpm"}

solver:
  dt: {value: 31.25, unit: us, source: "convergence test: bench/convergence_forklift.py (hil.analysis.convergence): Table I lift results and channel traces within 0.1 % of a run at dt/10; 31.25 us deviates 0.012 % (torque trace). With the converter's channels as period means every T_mod/n passes, T_mod = 125 us itself with 0.05 %; T_mod/4 is kept because the tables' and tests' nominal figures are computed at it"}

# --- effects (owner: plant / calibration) ---
effects:
  cylinder_friction: none
  pump_leakage: none
  cylinder_leakage: none
  fluid_compliance: none
  no_load_loss: none
  viscosity_drift: none     # oil warming: the laminar leakages (pump volumetric loss, leakage effects) grow as nu0/nu(t) (plant/rigs/forklift.py)

# --- transducer channels (owner: drivers) ---
# Sensor and ADC types: profiles/sensors.yaml (drivers/config.py: layout). Values in SI
# (unit); display_unit is for people and bare --fault values. List: docs/drivers.md.
# The forklift paper names no transducers: pressures use the Kobold SEN-8600 and the fork
# position the Kuebler D8 of Rudzki 2025 Table 2, digitised by the rig's dSPACE DS1103.
# speed, torque and p_el are the ABB ACSM1 converter's own numbers (no transducer): digital
# channels over the same type, 16-bit words (sensors.yaml: converter_*).
channels:
  speed:
    description: PMSM shaft speed, the converter's estimate
    sensor: converter_speed
    adc: converter_word16
    unit: rad/s
    display_unit: rpm
    encoding: counts
  torque:
    description: PMSM shaft torque, the converter's estimate
    sensor: converter_torque
    adc: converter_word16
    unit: N*m
    display_unit: N*m
    encoding: counts
  p_pump:
    description: pump outlet pressure
    sensor: kobold_sen8600
    adc: ds1103_adc16
    unit: Pa
    display_unit: bar
    encoding: counts
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of this rig's transmitter yet"}
  p_cyl:
    description: lift cylinder pressure
    sensor: kobold_sen8600
    adc: ds1103_adc16
    unit: Pa
    display_unit: bar
    encoding: counts
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of this rig's transmitter yet"}
  x_fork:
    description: lift cylinder position (0..1.82 m stroke, Minav 2011), draw wire over a 2:1 pulley
    sensor: kuebler_d8
    adc: ds1103_adc16
    unit: m
    display_unit: mm
    encoding: counts
    ratio: {value: 0.5, unit: "-", source: "chosen: the 1.82 m stroke exceeds the D8's 1450 mm, so the wire runs over a 2:1 deflection pulley (wire travel = half the stroke, 0..0.91 m); channel range 0..2.9 m, accuracy 0.2 mm"}
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of this rig's encoder yet"}
  p_el:
    description: electric input power of the drive, the converter's figure (negative when regenerating)
    sensor: converter_power
    adc: converter_word16
    unit: W
    display_unit: W
    encoding: counts


# --- CAN bridge (owner: hil bridge) ---
bridge:
  period: {value: 1, unit: ms, source: "issue 5: default cycle 1 ms"}
  watchdog_cycles: 50          # no valid command for this many cycles -> safe state (50 ms)
  resume_frames: 2             # consecutive valid commands needed to leave the safe state
  counter_max_delta: 1         # alive counter must advance by exactly 1 (mod 16)
  bitrate: 1000000             # bit/s of the CAN bus the frame set is checked against
  receive_buffer: 4194304      # bytes; SO_RCVBUFFORCE on the bus socket (raw CAN has no flow
  # control: with the kernel's default ~212 KB a receiver the scheduler holds off drops frames)
  # default bus: python-can's UDP multicast on this host only (IPv6 group, hop limit 0: the
  # kernel loops frames back to local sockets and never puts them on a wire; 4 us per send
  # instead of 12-40 us with hop limit 1). A real bus: --bus socketcan --channel can0.
  bus: {interface: udp_multicast, channel: "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", port: 43113, hop_limit: 0}
  lockstep_timeout: {value: 0.2, unit: s, source: "chosen: --fast waits this long for the ECU per cycle"}
  spin: {value: 500, unit: us, source: "measured: time.sleep overshoots by p50 40-50 us, p99 150-190 us under SCHED_FIFO here, and by 300-500 us in some 1 of 1000 cycles; sleep until 500 us before a deadline, then spin (at most half the period with bus_io thread); lateness p99.9 0.35-0.45 ms with 500 us against 1.2-6.8 ms with 300 us (docs/runtime.md, docs/benchmarks.md)"}
  bus_io: thread               # bus I/O in hil.runtime.busio's receive and transmit threads between cycles ("cycle": in the cycle)
  # plant parameters a running bench may change (hil ctl set, hil.runtime.control): the
  # payload and the relief setting, what a test varies between or within runs
  tunable: [load.payload, relief.p_crack]
  # The DBC contract (hil/dbc.py). Sensor signals with `channel:` carry the channel's counts
  # or volts as its `encoding` says (hil.config.channels), so the ECU does its own scaling;
  # `output:` would carry a plant output in SI with the given scale. Command frames get
  # CRC-8/SAE-J1850 (byte 0) and a 4-bit alive counter (byte 1, bits 0-3) added.
  frames:
    FL_Cmd:                    # ECU -> bench
      id: 0x100
      direction: command
      cycle_ms: 1
      dlc: 4
      signals:
        valve_open: {start: 12, length: 1, input: valve_open, min: 0, max: 1, unit: "-"}
        speed_ref: {start: 16, length: 16, signed: true, scale: 0.02, input: speed_ref, min: -471, max: 471, unit: rad/s}
    FL_Drive:                  # bench -> ECU: the frequency converter's own signals (16-bit words)
      id: 0x201
      direction: sensor
      cycle_ms: 1
      signals:
        speed: {start: 0, length: 16, channel: speed}
        torque: {start: 16, length: 16, channel: torque}
        p_el: {start: 32, length: 16, channel: p_el}
        bench_state: {start: 48, length: 2, role: state}     # 0 running, 1 safe state (watchdog)
    FL_Sensors:                # bench -> ECU: the transducers; sent last in the cycle
      id: 0x200
      direction: sensor
      cycle_ms: 1
      signals:
        p_pump: {start: 0, length: 16, channel: p_pump}
        p_cyl: {start: 16, length: 16, channel: p_cyl}
        x_fork: {start: 32, length: 16, channel: x_fork}
        tick: {start: 48, length: 16, role: tick}
  controller:                  # the reference controller (hil controller), the dSPACE role
    cycle: lift_hold_lower
    target_height: {value: 1.5, unit: m, source: "chosen: below the 1.7 m of Minav 2011 Table I, leaves room to decelerate"}
    bottom_height: {value: 0.02, unit: m, source: "chosen: stop 20 mm above the end stop"}
    speed_max: {value: 3000, unit: rpm, source: "Minav 2011 Table I: lifting at 3000 rpm"}
    ramp_time: {value: 1, unit: s, source: "chosen: 0 to speed_max in 1 s (Minav 2011 sec. IV: the reference has acceleration, constant speed and deceleration parts; the ramp time is not given)"}
    speed_min: {value: 150, unit: rpm, source: "chosen: creep speed for the last millimetres"}
    tolerance: {value: 5, unit: mm, source: "chosen: position band that ends a move"}
    fault_debounce: {value: 5, unit: ms, source: "chosen: a transducer channel reading a fault (open wire, short) for 5 cycles stops the machine; one bad sample is not a fault, and 5 ms leaves most of a 100 ms reaction budget"}
    settle: {value: 0.2, unit: s, source: "chosen: speed 0 with the valve open before the poppet closes"}
    hold: {value: 2, unit: s, source: "chosen: hold time at height with the poppet closed"}
    idle: {value: 0.2, unit: s, source: "chosen: wait before the lift starts"}

# --- diagnostics (owner: hil.ecu's UDS server, hil.contract.uds): UDS over ISO-TP ---
# docs/diagnostics.md. The ids are ISO 15765-4's first ECU: physical 0x7E0 / 0x7E8,
# functional 0x7DF; the DIDs and DTCs are in the description beside this file.
diagnostics:
  description: forklift_diag.yaml
  request_id: 0x7E0
  response_id: 0x7E8
  functional_id: 0x7DF
  block_size: 0                # the ECU receives a request's consecutive frames without blocks
  stmin: {value: 0, unit: ms, source: "chosen: the stand-in takes frames as fast as they come"}

# --- xcp (owner: hil.ecu's XCP slave, hil.contract.xcp): XCP on CAN ---
# docs/diagnostics.md. The reference controller is an XCP slave on these ids and writes its
# A2L (its variables, their addresses) from the same table it serves.
xcp:
  cmd_id: 0x6E0                # master -> slave (chosen: free in the forklift's contracts)
  res_id: 0x6E1                # slave -> master: answers and DAQ frames

# --- logging (owner: hil io) ---
logging:                       # read by hil.io.mcap_log (McapLogger)
  state_rate: {value: 1000, unit: Hz, source: "chosen: every 1 ms cycle, so that a logged run is a full-rate session and replays to the plant exactly (at 100 Hz the replay sees the 1 kHz commands only every 10 ms: fit 95-99 % on the demo instead of > 99.9 %)"}
  chunk_seconds: {value: 1, unit: s, source: "issue 7: a crash loses at most about 1 s"}
