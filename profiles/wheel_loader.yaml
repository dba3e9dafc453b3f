# Wheel loader boom with energy recovery (Rudzki 2025, Terex TL70s). Every parameter once: value, unit, source.
# Sections are owned by their modules: params/solver/effects (plant), sensors/channels
# (drivers), bridge/dbc (hil bridge), logging (hil io).
name: wheel_loader
rig: wheel_loader
description: Valve-controlled boom lift of the Terex TL70s with accumulator energy recovery
citations:
  rudzki2025: "C. Rudzki et al., Experiment Driven Co-Simulation Model of Wheel Loader Attachment Hydraulics System, Energies 18(15):4208, 2025"
  kobold: "Kobold SEN-8600 datasheet via Rudzki 2025 Table 2"
  kuebler: "Kuebler D8 draw-wire datasheet via Rudzki 2025 Table 2"

# --- plant parameters (owner: wheel loader plant) ---
params:
  env:
    g: {value: 9.81, unit: m/s^2, source: "Rudzki 2025 sec. 2.2"}
  fluid:
    rho: {value: 870, unit: kg/m^3, source: "assumed: mineral hydraulic oil (ISO VG 32-46) at about 40 C; the paper gives no density"}
    nu: {value: 30, unit: mm^2/s, source: "Rudzki 2025 sec. 2.3 (constant temperature)"}
    Ec: {value: 1600, unit: MPa, source: "Rudzki 2025 eq (17), oil with some air"}
    p_min: {value: -0.9, unit: bar, source: "assumed: cavitation at about 0.1 bar absolute (stability guard)"}
  pump:
    Q_max: {value: 64, unit: L/min, source: "Rudzki 2025 Table 1; the tests ran at pump_cmd = 34/64 (Table 4 S4 flows 33.95-34.18 L/min, Table 9 34 dm3/min)"}
  relief:
    p_crack: {value: 250, unit: bar, source: "Rudzki 2025 Table 1 (max working pressure = relief setting)"}
    k_open: {value: 6.4, unit: (L/min)/bar, source: "assumed: full pump flow at 10 bar override"}
    Q_max: {value: 80, unit: L/min, source: "assumed: relief rated above the pump flow"}
  line:
    L1: {L: {value: 8.0, unit: m, source: "calibrated: Table 4 (all 12 cases), weighted least squares of the steady state with the other 19 parameters (hil/analysis/tables_wheel_loader.py); at the upper bound 8 m of the range allowed: the constant part of dp1 wants more"},
         D: {value: 12.7, unit: mm, source: "assumed: 1/2 in hose, typical for a 64 L/min compact loader"}}
    L2: {L: {value: 8.0, unit: m, source: "calibrated: Table 4 dp2 (all 12 cases), least squares (tables_wheel_loader.py); at the upper bound of the range allowed (0.3-8 m): dp2 is nearly linear in Q (laminar), an 8.5 mm hose of 8 m (or 1/4 in of about 3 m) gives it"},
         D: {value: 8.458, unit: mm, source: "calibrated: Table 4 dp2 (all 12 cases), least squares (tables_wheel_loader.py)"}}
    L3: {L: {value: 2.0, unit: m, source: "assumed (rod side, no measurement of its drop)"},
         D: {value: 12.7, unit: mm, source: "assumed: 1/2 in hose"}}
    L4: {L: {value: 1.5, unit: m, source: "assumed: valve to tank"},
         D: {value: 19.0, unit: mm, source: "assumed: 3/4 in return hose"}}
    eps: {value: 0.0015, unit: mm, source: "assumed: smooth hose bore (drawn-tube roughness)"}
  orifice:
    Re_T: {value: 100, unit: "-", source: "Rudzki 2025 sec. 2.3 (Re_T = 100)"}
  fitting:
    D: {value: 40.0, unit: mm, source: "calibrated: Table 4 dp2 (all 12 cases), least squares (tables_wheel_loader.py); went to the upper bound 40 mm, i.e. the data want no turbulent (Q^2) fitting loss between p2 and p3"}
    Cd: {value: 0.7, unit: "-", source: "assumed: sharp-edged restriction"}
  valve:
    Cd: {value: 0.7, unit: "-", source: "assumed: spool land discharge coefficient (the areas below absorb Cd)"}
    a_PA: {value: 11.09, unit: mm^2, source: "calibrated: Table 4 dp1 (all 12 cases), least squares with the openings S1..S4 (tables_wheel_loader.py)"}
    a_BT: {value: 11.09, unit: mm^2, source: "assumed equal to a_PA (symmetric spool)"}
    a_PB: {value: 11.09, unit: mm^2, source: "assumed equal to a_PA (symmetric spool)"}
    a_AT: {value: 2.348, unit: mm^2, source: "calibrated: Table 4 v2/Q2 (all 12 cases), least squares (tables_wheel_loader.py)"}
    a_byp: {value: 60, unit: mm^2, source: "assumed: open-centre gallery passing 34 L/min at about 5 bar in neutral"}
    u_c: {value: 0.05, unit: "-", source: "assumed: the gallery closes within the first 5 % of spool travel (Table 4's load-independent lift flows say the tests ran with it closed)"}
    A_leak: {value: 0.001, unit: mm^2, source: "assumed: closed-land leakage area (stability guard, about 0.01 L/min at 200 bar)"}
    V_in: {value: 0.3, unit: L, source: "assumed: pump outlet, valve inlet and gallery volume"}
  makeup:
    p_crack: {value: 0.3, unit: bar, source: "assumed: anti-cavitation check valve"}
    A: {value: 20, unit: mm^2, source: "assumed: anti-cavitation check valve"}
  ers:
    A: {value: 11, unit: mm^2, source: "assumed: the ERS section the size of the main section (its P->A land, 11.09 mm^2 calibrated); no value in the paper"}
    Cd: {value: 0.7, unit: "-", source: "assumed"}
  port_relief:
    p_crack: {value: 250, unit: bar, source: "assumed: cylinder-port shock valves at the main relief setting (Table 1, 250 bar)"}
  acc:
    p0: {value: 60, unit: bar, source: "Rudzki 2025 Table 9 (the best case; the sweep sets 20..100 bar)"}
    V0: {value: 2.0, unit: L, source: "Rudzki 2025 Table 9 (the best case; the sweep sets 0.5..2 L)"}
    kappa: {value: 1.3, unit: "-", source: "Rudzki 2025 eq (18), kappa = 1.3"}
    gamma: {value: 1.4, unit: "-", source: "nitrogen, adiabatic (the paper's n = 1.4 of criterion (a)); used by accumulator_heat"}
    T0: {value: 40, unit: degC, source: "assumed: oil and wall temperature"}
    V_port: {value: 0.1, unit: L, source: "assumed: accumulator port and ERS line"}
    vmin_frac: {value: 0.1, unit: "-", source: "assumed: bladder limit (stability guard)"}
  cyl:
    n: {value: 2, unit: "-", source: "Rudzki 2025 sec. 2.1, two lift cylinders in parallel"}
    D: {value: 60.44, unit: mm, source: "calibrated: Table 4 v and Q (all 12 cases; Q/v = 2 A_cap), least squares with the rest (tables_wheel_loader.py)"}
    d: {value: 35, unit: mm, source: "assumed: rod of a 60 mm lift cylinder"}
    stroke: {value: 0.70, unit: m, source: "assumed: compact-loader lift cylinder (Figure 4's lift of about 10 s at the middle openings); Kuebler range 0-1450 mm"}
    V0_cap: {value: 0.05, unit: L, source: "assumed dead volume"}
    V0_rod: {value: 0.05, unit: L, source: "assumed dead volume"}
    b: {value: 2000, unit: N*s/m, source: "assumed: seal viscous friction"}
    Fc: {value: 300, unit: N, source: "assumed: seal Coulomb friction (eta_mh about 0.99 at 100 bar)"}
    v_eps: {value: 1, unit: mm/s, source: "numerical regularisation of sign(v)"}
    leak_K: {value: 0, unit: m^3/(s*Pa), source: "nominal: none (cylinder_leakage effect adds it)"}
  boom:
    a: {value: 1.2, unit: m, source: "assumed (Figure 6 not in text): boom pivot to cylinder base; chosen so that F_load rises about x1.7 from bottom to top (sec. 2.1: 72 -> 120 bar during a lift) and 45.1 kN at ground level needs about 250 bar (Table 1)"}
    rc: {value: 0.8, unit: m, source: "assumed (Figure 6 not in text): boom pivot to rod eye, as boom.a"}
    phi_off: {value: 93.056, unit: deg, source: "assumed: boom angle -30 deg at the retracted stop"}
    l_min: {value: 1.10, unit: m, source: "assumed: retracted pin-to-pin length (stroke + 0.4 m)"}
    m: {value: 1068.34, unit: kg, source: "Rudzki 2025 Table 6, sum of the 7 bodies x 2 halves"}
    r_cg: {value: 1.38845, unit: m, source: "Table 6: sum(m_i r_i)/sum(m_i) with assumed centre-of-mass radii r = 0.6, 0.6, 1.0, 1.4, 1.4, 1.2, 2.1 m (bodies 1..7)"}
    J: {value: 2536.69, unit: kg*m^2, source: "Table 6: 2 * sum(Iz_i + m_i r_i^2), radii as boom.M1 (Iz taken as the lateral axis)"}
  load:
    m: {value: 1400, unit: kg, source: "Rudzki 2025 Table 9 study load (Tables 4/5 set G1..G3, see tables_wheel_loader.py)"}
    R: {value: 2.3, unit: m, source: "assumed: load centre of gravity 0.2 m ahead of the bucket pin (2.1 m)"}
  base:
    m_b: {value: 1000, unit: kg, source: "assumed: body mass moving with the front tyres under the attachment"}
  init:
    x0: {value: 0.35, unit: m, source: "mid stroke"}
solver:
  dt: {value: 0.2, unit: ms, source: "convergence test: bench/bench_wheel_loader.py convergence() - Figure 11 cycle at 1400 kg (phase-end dl, p_acc, E_pump, max p3) and a Table 5 step lowering (T, zeta of p3): largest difference 0.092 % (zeta) against a run at 0.02 ms; 0.25 ms gave 0.114 %"}

# --- effects (owner: plant / calibration) ---
effects:
  cylinder_friction:
    b: {value: 2459, unit: N*s/m, source: "calibrated: Table 5 G2 zeta = 0.13 (only that number) with a constant viscous friction, brentq as E_extra (the first Table 5 model; hil tables now calibrates the pressure_friction variant, see docs/analysis.md; kept as the profile's nominal model)"}
  pump_leakage: none
  cylinder_leakage: none
  fluid_compliance:
    E_extra: {value: 88.8, unit: MPa, source: "calibrated: Table 5 G2 period T = 0.40 s (only that number), brentq on the damped-sine fit of the simulated p3 step lowering (tables_wheel_loader.py; 88.1 MPa with the pressure-friction damping of the current Table 5); hose flexibility, as the paper tuned it"}
  valve_deadband: none
  base_compliance: none      # tested in Table 5's period study with k = 400 kN/m, c = 10 kN*s/m (assumed, TYRE_K/TYRE_C in hil/analysis/tables_wheel_loader.py), see docs/analysis.md
  viscosity_drift: none
  accumulator_heat: none
  pressure_friction: none   # Table 5's damping model (hil tables sets form: cap_only, nominal: replaced, cylinder_friction off, and calibrates v_ref = 1.18 m/s on G2's zeta); not the profile's nominal model, see docs/analysis.md

# --- command defaults (owner: wheel loader plant) ---
# A session (CSV or CAN trace) without a column for one of these commands runs with it held
# at this value (hil.io.session_csv.command_defaults); a wheel-loader session commands
# valve_cmd and ers_cmd only, the pump ran at a fixed flow (Rudzki et al. 2025).
defaults:
  pump_cmd: {value: 0.53125, unit: "-", source: "Rudzki 2025: the Table 4 S4, Table 5 and Table 9 tests ran the pump at 34 L/min = 34/64 of pump.Q_max"}

# --- transducer channels (owner: drivers) ---
# Sensor and ADC types: profiles/sensors.yaml (drivers/config.py: layout). Values in SI
# (unit); display_unit is for people and bare --fault values. List: docs/drivers.md.
# p1..p4 and dl as in Rudzki 2025 Table 2 / Figure 2 (sensors on one of the two parallel lift
# cylinders); p_acc (accumulator) is ours, on the same transmitter type. The paper does not
# name its DAQ: a generic 16-bit +-10 V input (sensors.yaml: daq_16bit_pm10v).
channels:
  p1:
    description: "pump outlet pressure (Rudzki 2025: p1)"
    sensor: kobold_sen8600
    adc: daq_16bit_pm10v
    unit: Pa
    display_unit: bar
    encoding: counts
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of the test sensors in Rudzki 2025"}
  p2:
    description: "directional valve outlet towards the cap end (Rudzki 2025: p2)"
    sensor: kobold_sen8600
    adc: daq_16bit_pm10v
    unit: Pa
    display_unit: bar
    encoding: counts
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of the test sensors in Rudzki 2025"}
  p3:
    description: "cap-end chamber inlet pressure (Rudzki 2025: p3)"
    sensor: kobold_sen8600
    adc: daq_16bit_pm10v
    unit: Pa
    display_unit: bar
    encoding: counts
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of the test sensors in Rudzki 2025"}
  p4:
    description: "rod-end chamber inlet pressure (Rudzki 2025: p4)"
    sensor: kobold_sen8600
    adc: daq_16bit_pm10v
    unit: Pa
    display_unit: bar
    encoding: counts
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of the test sensors in Rudzki 2025"}
  dl:
    description: "lift cylinder length change, draw wire on the cylinder (Rudzki 2025: dl)"
    sensor: kuebler_d8
    adc: daq_16bit_pm10v
    unit: m
    display_unit: mm
    encoding: counts
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of the test encoder in Rudzki 2025"}
  p_acc:
    description: accumulator pressure at its oil port (ours; not measured in Rudzki 2025)
    sensor: kobold_sen8600
    adc: daq_16bit_pm10v
    unit: Pa
    display_unit: bar
    encoding: counts
    calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: "nominal: no two-point record of the accumulator transmitter (our addition)"}


# --- CAN bridge (owner: hil bridge) ---
bridge:
  period: {value: 1, unit: ms, source: "issue 5: default cycle 1 ms"}
  watchdog_cycles: 50          # no valid command for this many cycles -> safe state (50 ms)
  resume_frames: 2             # consecutive valid commands needed to leave the safe state
  counter_max_delta: 1         # alive counter must advance by exactly 1 (mod 16)
  bitrate: 1000000             # bit/s of the CAN bus the frame set is checked against
  receive_buffer: 4194304      # bytes; SO_RCVBUFFORCE on the bus socket, see forklift.yaml
  # host-only UDP multicast (IPv6 group, hop limit 0), see profiles/forklift.yaml
  bus: {interface: udp_multicast, channel: "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", port: 43114, hop_limit: 0}
  lockstep_timeout: {value: 0.2, unit: s, source: "chosen: --fast waits this long for the ECU per cycle"}
  spin: {value: 500, unit: us, source: "measured: as profiles/forklift.yaml"}
  bus_io: thread
  # plant parameters a running bench may change (hil ctl set, hil.runtime.control): the
  # load, the accumulator pre-charge (set before the first cycle it sets the initial gas
  # state too) and the relief setting
  tunable: [load.m, acc.p0, relief.p_crack]
  # The DBC contract (hil/dbc.py); channel signals carry the channel's counts or volts.
  frames:
    WL_Cmd:                    # ECU -> bench
      id: 0x110
      direction: command
      cycle_ms: 1
      dlc: 6
      signals:
        ers_cmd: {start: 12, length: 1, input: ers_cmd, min: 0, max: 1, unit: "-"}
        valve_cmd: {start: 16, length: 16, signed: true, scale: 3.0518509475997192e-05, input: valve_cmd, min: -1, max: 1, unit: "-"}   # 1/32767
        pump_cmd: {start: 32, length: 16, scale: 1.5259021896696422e-05, input: pump_cmd, min: 0, max: 1, unit: "-"}                    # 1/65535
    WL_Press:                  # bench -> ECU: the four Kobold SEN-8600
      id: 0x210
      direction: sensor
      cycle_ms: 1
      signals:
        p1: {start: 0, length: 16, channel: p1}
        p2: {start: 16, length: 16, channel: p2}
        p3: {start: 32, length: 16, channel: p3}
        p4: {start: 48, length: 16, channel: p4}
    WL_Boom:                   # bench -> ECU: draw wire, accumulator; sent last in the cycle
      id: 0x211
      direction: sensor
      cycle_ms: 1
      signals:
        dl: {start: 0, length: 16, channel: dl}
        p_acc: {start: 16, length: 16, channel: p_acc}
        bench_state: {start: 32, length: 2, role: state}     # 0 running, 1 safe state (watchdog)
        tick: {start: 48, length: 16, role: tick}
  controller:                  # the reference controller (hil controller)
    cycle: S4
    position: dl
    # Rudzki 2025 Table 3: openings S1..S4 of the directional valve (flow rates A..D). The
    # paper gives no spool positions; these are the starting values of the Table 4 fit in
    # hil/analysis/tables_wheel_loader.py (spool opening, pump setting as a fraction of 64 L/min).
    openings:
      S1: {valve: 0.5, pump: 0.0406}
      S2: {valve: 0.5, pump: 0.0656}
      S3: {valve: 0.5, pump: 0.1953}
      S4: {valve: 1.0, pump: 0.5391}
    top: {value: 0.65, unit: m, source: "chosen: 50 mm below the 0.70 m stroke"}
    bottom: {value: 0.05, unit: m, source: "chosen: 50 mm above the retracted stop"}
    tolerance: {value: 5, unit: mm, source: "chosen"}
    fault_debounce: {value: 5, unit: ms, source: "chosen: a transducer channel reading a fault (open wire, short) for 5 cycles stops the machine; one bad sample is not a fault, and 5 ms leaves most of a 100 ms reaction budget"}
    hold: {value: 2, unit: s, source: "chosen"}
    idle: {value: 0.5, unit: s, source: "chosen"}
    max_move_time: {value: 60, unit: s, source: "chosen: a move that takes longer is ended"}
    still_speed: {value: 2, unit: mm/s, source: "chosen: the boom counts as stopped below this (ERS charging/discharging ends)"}

# --- logging (owner: hil io) ---
logging:                       # read by hil.io.mcap_log (McapLogger)
  state_rate: {value: 1000, unit: Hz, source: "chosen: every 1 ms cycle, so that a logged run is a full-rate session and replays to the plant exactly (at 100 Hz the replay sees the 1 kHz commands only every 10 ms: fit 95-99 % on the demo instead of > 99.9 %)"}
  chunk_seconds: {value: 1, unit: s, source: "issue 7: a crash loses at most about 1 s"}
