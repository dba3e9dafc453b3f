# Fault in, diagnosis out, as a scenario (docs/diagnostics.md): an open wire on p_cyl, the
# ECU's DTC failed within 50 ms and confirmed within 0.5 s over UDS; then the wire mended
# and the DTCs cleared (the clear itself is checked in test_diagnostics.py).
name: open wire on p_cyl confirms its DTC
profile: forklift
mode: fast
ecu: reference
duration: 2.2
steps:
  - {at: 1.0, fault: {channel: p_cyl, kind: open_wire}}
  - expect: {dtc: P_CYL_OPEN_WIRE, status: failed, after: 1.0, within: 0.05}
  - expect: {dtc: P_CYL_OPEN_WIRE, status: confirmed, after: 1.0, within: 0.5}
  - {at: 1.6, clear: {channel: p_cyl}}
  - {at: 1.7, uds: {clear_dtc: all}}
  # the lift was running before it (the test tests something)
  - expect: {signal: x_fork, band: [0.05, 1.0], from: 0.9, to: 1.0}
