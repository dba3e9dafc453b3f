# Calibration over XCP as a scenario (docs/diagnostics.md, XCP): the approach loop's gain Kp
# downloaded into the reference controller before the lift; the position error measured in
# the ECU every 10 ms. With Kp = 4 1/s the fork comes into the 5 mm band at 20 mm/s and stops
# at its edge, 4 to 5 mm short of the target (then swings a few mm on the oil column, away
# from the target); with the default gains it comes in at ~50 mm/s and coasts to ~2 mm
# short (examples/ecu_tests/test_calibration.py), closer than the last expectation allows.
name: Kp calibrated over XCP stops the lift at the band's edge
profile: forklift
mode: fast
ecu: reference
ecu_args: ["--target", "0.5", "--hold", "1.0"]
duration: 3.6
steps:
  - {at: 0.0, xcp: {download: {Kp: 4.0}}}
  - {at: 0.0, xcp: {measure: [PosError, PidInt], rate: 0.01}}
  # the lift under way: the ECU sees the distance to go shrink
  - expect: {signal: xcp.PosError, band: [0.2, 0.45], from: 1.2, to: 1.4}
  # into the band, as the ECU saw it ...
  - expect: {signal: xcp.PosError, reach: 0.005, tol: 0.001, by: 3.4}
  # ... and never closer to the target than 4 mm
  - expect: {signal: xcp.PosError, band: [0.004, 0.6], from: 0.0, to: 3.6}
