# The open-wire test as a scenario (hil test examples/ecu_tests/open_wire.hil.yaml): the
# same check as test_forklift.py's, for people who do not write Python.
name: open wire on p_cyl stops the pump
description: >-
  Mid-lift the cylinder pressure transducer's wire opens; the ECU detects the failed input
  and commands the pump speed to 0 within 100 ms, and keeps it there.
profile: forklift
mode: fast
ecu: reference
duration: 3.5
steps:
  - {at: 3.0, fault: {channel: p_cyl, kind: open_wire}}
  # the ECU's speed command is 0 within 100 ms of the fault and stays there
  - expect: {signal: cmd.speed_ref, equals: 0, after: 3.0, within: 0.1}
  - expect: {signal: cmd.speed_ref, band: [0, 0], from: 3.1, to: 3.5}
  - expect: {signal: cmd.valve_open, band: [0, 0], from: 3.1, to: 3.5}
  # the lift was running before it (the test tests something)
  - expect: {signal: x_fork, band: [0.3, 1.0], from: 2.9, to: 3.5}
