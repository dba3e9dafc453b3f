# The forklift lift on a CAN FD contract (forklift_fd.dbc): a 12-byte command under AUTOSAR
# E2E profile 5 and one 64-byte status frame of IEEE floats, both with the bit-rate switch.
# The rig and its settings are the forklift profile's (base:).
name: forklift_fd
base: forklift
description: Pump-controlled forklift lift (Minav 2011) on a CAN FD lift interface

contract:
  file: forklift_fd.dbc
  bench_node: HIL
  data_bitrate: 2000000          # bit/s of the FD data phase (bit-rate switch), for the bus load
  frames:
    LIFT_CTRL_FD:
      direction: command
      e2e: profile5
      data_id: 0x0C1
      signals:
        LiftFd_Crc: {role: crc}
        LiftFd_Ctr: {role: counter}
        PumpMotSpdReq: {input: speed_ref}        # float, rpm
        LiftValveReq: {input: valve_open}
    HIL_SENS_FD:
      direction: sensor
      signals:
        ForkPos: {channel: x_fork, as: value}
        CylPress: {channel: p_cyl, as: value}
        PumpPress: {channel: p_pump, as: value}
        MotSpd: {channel: speed, as: value}
        MotTrq: {channel: torque, as: value}
        ElPower: {channel: p_el, as: value}
        ForkPos_cnt: {channel: x_fork, as: counts}
        CylPress_cnt: {channel: p_cyl, as: counts}
        HilState: {role: state}
        HilTick: {role: tick}
