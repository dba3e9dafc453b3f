# The diagnostic description of the forklift's reference controller (the ECU stand-in):
# what it answers over UDS (ISO 14229-1) on ISO-TP (docs/diagnostics.md). Read by
# hil.contract.diagnostics, served by hil.ecu.uds_server, decoded by hil.contract.uds.
# An ECU team's own description goes in the same shape.
software_version: "HIL-REF-CTL forklift 0.1.0"

timing:
  p2: {value: 50, unit: ms, source: "ISO 14229-2 default P2server_max: 50 ms"}
  p2_star: {value: 5000, unit: ms, source: "ISO 14229-2 default P2*server_max: 5000 ms"}
  s3: {value: 5, unit: s, source: "ISO 14229-2 S3server: 5 s without a request ends a non-default session"}
  clear: {value: 120, unit: ms, source: "chosen: erasing the fault memory takes longer than P2, as an ECU's NVM write does, so 0x14 is answered 0x78 response pending first"}

debounce:
  fail: {value: 5, unit: ms, source: "chosen: the controller's own fault_debounce (5 samples at 1 kHz): one bad sample is not a failed test"}
  pass: {value: 5, unit: ms, source: "chosen: as fail"}
  confirm: {value: 100, unit: ms, source: "chosen: a failed test held this long confirms the DTC; within the 0.5 s an ECU test allows, long enough that a glitch stays pending"}
  stale_cycles: 3            # a sensor frame missing for more than 3 of its cycle times is stale

dids:
  # the ECU's own (ISO 14229-1 Annex C identifiers)
  software_version: {id: 0xF195, source: software_version, type: ascii, length: 26}
  active_session: {id: 0xF186, source: session, type: uint8}
  # this stand-in's state
  ecu_state: {id: 0x0100, source: state, type: ascii, length: 16}
  ecu_fault: {id: 0x0101, source: fault, type: ascii, length: 24}
  # its targets (bridge.controller keys), SI
  target_height: {id: 0x0110, source: target.target_height, type: float32, unit: m}
  bottom_height: {id: 0x0111, source: target.bottom_height, type: float32, unit: m}
  hold: {id: 0x0112, source: target.hold, type: float32, unit: s}
  speed_max: {id: 0x0113, source: target.speed_max, type: float32, unit: rad/s}
  tolerance: {id: 0x0114, source: target.tolerance, type: float32, unit: m}
  # the transducer channels as the ECU decoded them, SI (NaN: the channel reads a fault)
  speed: {id: 0x0200, source: channel.speed, type: float32, unit: rad/s}
  torque: {id: 0x0201, source: channel.torque, type: float32, unit: N*m}
  p_pump: {id: 0x0202, source: channel.p_pump, type: float32, unit: Pa}
  p_cyl: {id: 0x0203, source: channel.p_cyl, type: float32, unit: Pa}
  x_fork: {id: 0x0204, source: channel.x_fork, type: float32, unit: m}
  p_el: {id: 0x0205, source: channel.p_el, type: float32, unit: W}
  # what each input read (ADC counts), in the extended session only
  speed_raw: {id: 0x0300, source: raw.speed, type: float32, unit: count, session: extended}
  torque_raw: {id: 0x0301, source: raw.torque, type: float32, unit: count, session: extended}
  p_pump_raw: {id: 0x0302, source: raw.p_pump, type: float32, unit: count, session: extended}
  p_cyl_raw: {id: 0x0303, source: raw.p_cyl, type: float32, unit: count, session: extended}
  x_fork_raw: {id: 0x0304, source: raw.x_fork, type: float32, unit: count, session: extended}
  p_el_raw: {id: 0x0305, source: raw.p_el, type: float32, unit: count, session: extended}

# DTC numbers: a 2-byte code per channel (P1A10..P1A60, manufacturer range of ISO 15031-6)
# and a failure type byte per fault class (ISO 15031-6 / SAE J2012 FTBs): 0x13 circuit open,
# 0x12 circuit short to battery, 0x1C circuit voltage out of range, 0x87 missing message.
# The converter's digital words (speed, torque, p_el) have no wire to open or short.
dtcs:
  P_PUMP_OPEN_WIRE: {number: 0x1A1013, channel: p_pump, fault: open_wire}
  P_PUMP_SHORT: {number: 0x1A1012, channel: p_pump, fault: short}
  P_PUMP_OUT_OF_RANGE: {number: 0x1A101C, channel: p_pump, fault: out_of_range}
  P_PUMP_STALE: {number: 0x1A1087, channel: p_pump, fault: stale}
  P_CYL_OPEN_WIRE: {number: 0x1A2013, channel: p_cyl, fault: open_wire}
  P_CYL_SHORT: {number: 0x1A2012, channel: p_cyl, fault: short}
  P_CYL_OUT_OF_RANGE: {number: 0x1A201C, channel: p_cyl, fault: out_of_range}
  P_CYL_STALE: {number: 0x1A2087, channel: p_cyl, fault: stale}
  X_FORK_OPEN_WIRE: {number: 0x1A3013, channel: x_fork, fault: open_wire}
  X_FORK_SHORT: {number: 0x1A3012, channel: x_fork, fault: short}
  X_FORK_OUT_OF_RANGE: {number: 0x1A301C, channel: x_fork, fault: out_of_range}
  X_FORK_STALE: {number: 0x1A3087, channel: x_fork, fault: stale}
  SPEED_OUT_OF_RANGE: {number: 0x1A401C, channel: speed, fault: out_of_range}
  SPEED_STALE: {number: 0x1A4087, channel: speed, fault: stale}
  TORQUE_OUT_OF_RANGE: {number: 0x1A501C, channel: torque, fault: out_of_range}
  TORQUE_STALE: {number: 0x1A5087, channel: torque, fault: stale}
  P_EL_OUT_OF_RANGE: {number: 0x1A601C, channel: p_el, fault: out_of_range}
  P_EL_STALE: {number: 0x1A6087, channel: p_el, fault: stale}
