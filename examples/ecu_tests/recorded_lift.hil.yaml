# Recorded commands as the stimulus: recorded_lift.csv holds the commands of a lift to 0.5 m
# and its hold, as the reference controller sent them on a lockstep bench (sampled every
# 10 ms; its sidecar recorded_lift.yaml says how it was made). The reference controller
# plays them from t = 0 as its own command frames, open loop, instead of its own cycle: the
# bench must reproduce the recorded lift (the recording's fork is at 481 mm at 3.0 s, stops
# at 496-498 mm at 3.2 s and ends at 494 mm once the poppet has closed).
name: a recorded lift played as the ECU's commands reproduces the lift
description: >-
  The commands of a recorded lift to 0.5 m, played open loop as the ECU's own frames,
  lift the fork as in the recording.
profile: forklift
mode: fast
ecu: reference
duration: 3.6
steps:
  - {at: 0.0, play: {session: recorded_lift.csv}}
  # the recording's own time line: 0.2 s idle, then the pump runs and the fork rises
  - expect: {signal: cmd.speed_ref, band: [0, 0], from: 0.0, to: 0.19}
  - expect: {signal: cmd.speed_ref, above: 300, after: 0.2, within: 1.5}
  # the ECU sends the recording's commands: its 3000 rpm (314.159 rad/s) from 1.2 to 2.3 s
  - expect: {signal: cmd.speed_ref, band: [314.15, 314.17], from: 1.25, to: 2.3}
  # on the recording's path: at 3.0 s within 5 mm of its 481 mm (the 10 ms samples, held
  # between samples, put the fork up to 1.1 mm off the recording's), ...
  - expect: {signal: x_fork, band: [0.476, 0.486], from: 3.0, to: 3.0}
  # ... then the stop within 10 mm of its 494 mm by 3.3 s and the hold there (the stop and
  # the sag before the poppet closes come out a few mm apart)
  - expect: {signal: x_fork, reach: 0.494, tol: 0.010, by: 3.3}
  - expect: {signal: x_fork, band: [0.484, 0.504], from: 3.3, to: 3.6}
