profile: forklift
conditions: {}
description: 'a lift to 0.5 m and its hold: the reference controller''s commands (hil
  controller --target 0.5 --hold 1.0) on a lockstep bench, every 10 ms'
