# The forklift rig behind the lift control unit's own contract (lcu.dbc, written by the LCU's
# team, not derived from the bench's): its names and ids, Motorola signals, AUTOSAR E2E
# profile 5 on its command, a multiplexed status frame, frames at 10, 20, 50 and 100 ms and
# its diagnosis frame. The rig, its parameters, channels and bridge settings are the
# forklift profile's (base:); this file adds only the mapping. The LCU reads the two
# transducers' output voltages and does its own scaling and open-wire detection (lcu.py).
name: lcu
base: forklift
description: Pump-controlled forklift lift (Minav 2011) on the LCU's lift interface DBC

contract:
  file: lcu.dbc
  bench_node: RIG
  frames:
    LCU_LiftCmd:                   # LCU -> rig, 20 ms
      direction: command
      e2e: profile5
      data_id: 0x0A51
      signals:
        LcuCmd_Crc: {role: crc}
        LcuCmd_Cnt: {role: counter}
        LcuPumpSpeed: {input: speed_ref}            # 0.5 rpm per bit -> rad/s
        LcuValve: {input: valve_open}               # choice Closed/Open
    RIG_Sensors:                   # rig -> LCU, 10 ms: the transducers' volts and the tick
      direction: sensor
      signals:
        RigForkPos_mV: {channel: x_fork, as: volts}
        RigCylPress_mV: {channel: p_cyl, as: volts}
        RigTick: {role: tick}
        RigState: {role: state}
