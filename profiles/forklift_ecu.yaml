# The forklift lift behind the ECU team's own contract (forklift_ecu.dbc): the VCU's names,
# Motorola byte order, its scalings (rpm, 0.1 bar, mV, kW, 0.1 mm), a multiplexed status
# frame, 10 ms and 100 ms frames, one 29-bit frame, and the VCU's own diagnosis frame
# (VCU_LIFT_DIAG: its phase and active DTC), which the mapping does not bind: the bench
# decodes it as it comes (ecu.VCU_LIFT_DIAG.VcuActiveDtc). The rig, its parameters, channels
# and bridge settings are the forklift profile's (base:); this file adds only the mapping.
name: forklift_ecu
base: forklift
description: Pump-controlled forklift lift (Minav 2011) on the VCU team's lift interface DBC

contract:
  file: forklift_ecu.dbc
  bench_node: HIL
  # what the reference controller (the VCU stand-in) writes into the VCU's own signals,
  # by the DBC's value tables: its phase, its active DTC (<channel>_<fault>), its mode
  controller:
    VCU_LIFT_DIAG.VcuLiftPhase: phase
    VCU_LIFT_DIAG.VcuActiveDtc: dtc
    LIFT_CTRL_REQ.VcuMode: mode
  frames:
    LIFT_CTRL_REQ:                 # VCU -> bench, 10 ms
      direction: command
      e2e: ours                    # CRC-8/SAE-J1850 byte 0, alive counter byte 1 bits 0-3
      signals:
        LiftReq_Chk: {role: crc}
        LiftReq_Ctr: {role: counter}
        PumpMotSpdReq: {input: speed_ref}          # 0.25 rpm per bit -> rad/s
        LiftValveReq: {input: valve_open}          # choice Closed/Open
    HIL_LIFT_SENS:                 # bench -> VCU, 10 ms: the transducers and the tick
      direction: sensor
      signals:
        ForkPos: {channel: x_fork, as: value}      # measured position, 0.1 mm
        CylPress: {channel: p_cyl, as: value}      # measured pressure, 0.1 bar
        PumpPress_mV: {channel: p_pump, as: volts} # the transmitter's output, mV
        HilTick: {role: tick}
    HIL_DRIVE_STAT:                # bench -> VCU, 100 ms, multiplexed (page 0, page 1)
      direction: sensor
      signals:
        MotSpd: {channel: speed, as: value}        # rpm
        MotTrq: {channel: torque, as: value, unit: "N*m"}   # the DBC writes "Nm"
        ElPower: {channel: p_el, as: value}        # kW
        HilState: {role: state}
    HIL_PUMP_DIAG:                 # bench -> VCU, 100 ms, 29-bit id
      direction: sensor
      signals:
        PumpPress_cnt: {channel: p_pump, as: counts}
        CylPressF: {channel: p_cyl, as: value}     # IEEE float, bar
