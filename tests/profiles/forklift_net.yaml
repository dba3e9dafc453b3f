# The forklift lift on a machine bus with other nodes (forklift_net.dbc, for the tests of
# hil.runtime.netfaults and hil.runtime.restbus): the bench's two sensor frames are
# E2E-protected (so their CRC and alive counter can be corrupted on purpose), and a display
# and an engine controller send frames of their own, which the bench's restbus sends.
name: forklift_net
base: forklift
description: Pump-controlled forklift lift (Minav 2011) among a display and an engine controller

contract:
  file: forklift_net.dbc
  bench_node: HIL
  frames:
    LIFT_CMD:                      # VCU -> bench, 10 ms
      direction: command
      e2e: ours
      signals:
        Cmd_Crc: {role: crc}
        Cmd_Ctr: {role: counter}
        PumpSpdReq: {input: speed_ref}
        LiftValve: {input: valve_open}
    HIL_LIFT:                      # bench -> VCU, 10 ms, with the tick
      direction: sensor
      e2e: ours
      signals:
        Lift_Crc: {role: crc}
        Lift_Ctr: {role: counter}
        ForkPos: {channel: x_fork, as: value}
        CylPress: {channel: p_cyl, as: value}
        HilTick: {role: tick}
    HIL_DRIVE:                     # bench -> VCU, 10 ms
      direction: sensor
      e2e: profile5
      data_id: 0x3A1
      signals:
        Drv_Crc: {role: crc}
        Drv_Ctr: {role: counter}
        MotSpd: {channel: speed, as: value}
        PumpPress: {channel: p_pump, as: value}
        HilState: {role: state}
    DSP_STATUS:                    # the display's, sent by the restbus with its E2E
      direction: restbus
      e2e: ours
      signals:
        Dsp_Crc: {role: crc}
        Dsp_Ctr: {role: counter}
    ENG_DATA:                      # the engine controller's, AUTOSAR profile 2
      direction: restbus
      e2e: profile2
      data_id: 0x42
      signals:
        Eng_Crc: {role: crc}
        Eng_Ctr: {role: counter}
