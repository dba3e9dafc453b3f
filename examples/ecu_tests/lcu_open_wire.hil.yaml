# The LCU (lcu/lcu.py, its own contract lcu/lcu.dbc) as the ECU under test, started by the
# bench as a command: an open wire on the fork position mid-lift. The LCU sets its DTC,
# commands zero speed with the valve closed and stays in its fault state.
# hil test examples/ecu_tests/lcu_open_wire.hil.yaml
# (--hil-ecu-arg=--no-open-wire-detection turns its detection off: the scenario fails)
name: LCU open wire on the fork position sets its DTC and stops the pump
profile: lcu/lcu.yaml
ecu_cmd: "{python} lcu/lcu.py --interface {bus} --channel {channel} --port {port} --target 0.3"
duration: 1.6
steps:
  - {at: 1.0, fault: {channel: x_fork, kind: open_wire}}
  # lifting before the fault (the scenario tests something)
  - expect: {signal: x_fork, band: [0.03, 0.29], from: 0.95, to: 1.0}
  - expect: {signal: ecu.LCU_LiftCmd.LcuState, band: [1, 1], from: 0.5, to: 1.0}
  # the LCU's speed command is 0 within 100 ms of the fault and stays there, the valve closed
  - expect: {signal: cmd.speed_ref, equals: 0, after: 1.0, within: 0.1}
  - expect: {signal: cmd.speed_ref, band: [0, 0], from: 1.1, to: 1.6}
  - expect: {signal: cmd.valve_open, band: [0, 0], from: 1.1, to: 1.6}
  # its diagnosis frame names the open wire (0xC10113 ForkPosOpenWire), its state is Fault
  - expect: {signal: ecu.LCU_Diag.LcuActiveDtc, equals: 12648723, after: 1.0, within: 0.15}
  - expect: {signal: ecu.LCU_LiftCmd.LcuState, band: [15, 15], from: 1.1, to: 1.6}
