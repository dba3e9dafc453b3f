# The diagnostic description of the wheel loader's reference controller on its J1939
# contract (wheel_loader_j1939.yaml): what it answers over UDS on ISO-TP and what it
# broadcasts in J1939's DM1 (SAE J1939-73), docs/diagnostics.md. Read by
# hil.contract.diagnostics, served by hil.ecu.uds_server and hil.ecu.dm_server, decoded by
# hil.contract.uds and hil.contract.dm.
software_version: "HIL-REF-CTL wheel loader 0.1.0"

timing:
  p2: {value: 50, unit: ms, source: "ISO 14229-2 default P2server_max: 50 ms"}
  p2_star: {value: 5000, unit: ms, source: "ISO 14229-2 default P2*server_max: 5000 ms"}
  s3: {value: 5, unit: s, source: "ISO 14229-2 S3server: 5 s without a request ends a non-default session"}

debounce:
  fail: {value: 20, unit: ms, source: "chosen: two of the 10 ms sensor frames: one bad frame is not a failed test"}
  pass: {value: 20, unit: ms, source: "chosen: as fail"}
  confirm: {value: 100, unit: ms, source: "chosen: as the forklift's (forklift_diag.yaml)"}
  stale_cycles: 3            # a sensor frame missing for more than 3 of its cycle times is stale

dids:
  software_version: {id: 0xF195, source: software_version, type: ascii, length: 30}
  active_session: {id: 0xF186, source: session, type: uint8}
  ecu_state: {id: 0x0100, source: state, type: ascii, length: 16}
  ecu_fault: {id: 0x0101, source: fault, type: ascii, length: 24}
  top: {id: 0x0110, source: target.top, type: float32, unit: m}
  bottom: {id: 0x0111, source: target.bottom, type: float32, unit: m}
  hold: {id: 0x0112, source: target.hold, type: float32, unit: s}
  # the channels as the ECU received them, SI
  p1: {id: 0x0200, source: channel.p1, type: float32, unit: Pa}
  p2: {id: 0x0201, source: channel.p2, type: float32, unit: Pa}
  p3: {id: 0x0202, source: channel.p3, type: float32, unit: Pa}
  p4: {id: 0x0203, source: channel.p4, type: float32, unit: Pa}
  dl: {id: 0x0204, source: channel.dl, type: float32, unit: m}
  p_acc: {id: 0x0205, source: channel.p_acc, type: float32, unit: Pa}

# The J1939 contract carries every channel as its value (BOOM_PRESS, BOOM_POS: kPa, 0.1 mm),
# as a sensor node would: the ECU sees no wire. It sees the value the contract gives a
# failed channel (the mapping's fail:, the signal's maximum: an open wire, a short or an
# over-range at the node) and a frame that stops coming. So two classes a channel:
#   signal_error -> FMI 19 "received network data in error" (J1939-73), UDS FTB 0x86
#                   "signal invalid" (SAE J2012)
#   stale        -> FMI 9 "abnormal update rate" (J1939-73), UDS FTB 0x87 "missing message"
# SPNs: chosen in J1939-71's proprietary range (520192..524287): the TL70s's own SPNs are
# not published. DTC numbers: a 2-byte manufacturer code per channel (P1B10..P1B60).
dtcs:
  P1_SIGNAL_ERROR: {number: 0x1B1086, channel: p1, fault: signal_error, spn: 520192, fmi: 19}
  P1_STALE: {number: 0x1B1087, channel: p1, fault: stale, spn: 520192, fmi: 9}
  P2_SIGNAL_ERROR: {number: 0x1B2086, channel: p2, fault: signal_error, spn: 520193, fmi: 19}
  P2_STALE: {number: 0x1B2087, channel: p2, fault: stale, spn: 520193, fmi: 9}
  P3_SIGNAL_ERROR: {number: 0x1B3086, channel: p3, fault: signal_error, spn: 520194, fmi: 19}
  P3_STALE: {number: 0x1B3087, channel: p3, fault: stale, spn: 520194, fmi: 9}
  P4_SIGNAL_ERROR: {number: 0x1B4086, channel: p4, fault: signal_error, spn: 520195, fmi: 19}
  P4_STALE: {number: 0x1B4087, channel: p4, fault: stale, spn: 520195, fmi: 9}
  DL_SIGNAL_ERROR: {number: 0x1B5086, channel: dl, fault: signal_error, spn: 520196, fmi: 19, lamp: red}
  DL_STALE: {number: 0x1B5087, channel: dl, fault: stale, spn: 520196, fmi: 9, lamp: red}
  P_ACC_SIGNAL_ERROR: {number: 0x1B6086, channel: p_acc, fault: signal_error, spn: 520197, fmi: 19}
  P_ACC_STALE: {number: 0x1B6087, channel: p_acc, fault: stale, spn: 520197, fmi: 9}
