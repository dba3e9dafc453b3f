# The candidate terms of hil.analysis.laws, per kind of law: data, not code.
#
# A term is c * f(s) [* s_b] [* drift(t)]; s and s_b are signals of the rig's learned-term
# slots (plant.learned_spec: RigSpec.learned_signals), f a form of plant.learned_spec.FORMS,
# each term's unit the signal's (the coefficient's unit is the site's over the term's).
# `reading` is the physical reading the report gives with the term's sign (+ / -): what such
# a term is on a machine. A sensor's offset is a free column of every regression. The drifts (each term times t, times 1 - exp(-t/tau)) are tried
# on the terms the static regression keeps.
#
# `rigs`: which kinds a channel's residual is traced to (by the channel's unit), and the
# rig's site of each kind; `sensor` maps a channel to the signal of its own value.

kinds:
  electric_power:
    unit: W
    terms:
      - {s: i2, reading: "an I^2 R loss in the drive's current path (cable, contacts, a warmer winding)"}
      - {s: speed, form: "|s|^n", n: 1, reading: "a loss proportional to speed (iron hysteresis)"}
      - {s: speed, form: "s^2", reading: "a loss with the speed squared (eddy currents)"}
      - {s: speed, form: "|s|^n", n: 3, reading: "a loss with the speed cubed (windage, a fan)"}
      - {s: speed, b: torque, reading: "a share of the shaft power (an efficiency the model lacks)"}
      - {s: one, reading: "a constant draw (auxiliaries, the converter's standby)"}
  torque:
    unit: N*m
    terms:
      - {s: speed, reading: "a viscous drag on the shaft"}
      - {s: speed, form: "sign(s)", eps: 1.0, reading: "a Coulomb drag on the shaft (seals, bearings)"}
      - {s: p_pump, reading: "a torque with the pump pressure (a displacement or mechanical-efficiency error)"}
      - {s: p_pump, form: "sign(s)", b: speed, eps: 1.0e5, reading: "a pressure-dependent drag"}
      - {s: speed, form: "s|s|", reading: "churning losses (speed squared)"}
      - {s: one, reading: "a constant load torque"}
  flow:
    unit: m^3/s
    terms:
      - {s: PRESSURE, reading: "a laminar leak (gap flow, Q = K p)"}
      - {s: PRESSURE, form: "sqrt(|s|)sign(s)", reading: "a turbulent leak (an orifice, Q = Cq sqrt(p))"}
      - {s: PRESSURE, form: "|s|^n", n: 1.5, reading: "a leak opening with the pressure"}
      - {s: v, reading: "a flow with the piston speed (an area error)"}
      - {s: v, form: "sign(s)", eps: 1.0e-3, reading: "a flow with the direction of motion (a check valve)"}
      - {s: x, reading: "a flow with the position"}
      - {s: one, reading: "a constant flow"}
  force:
    unit: N
    terms:
      - {s: v, reading: "a viscous force on the piston"}
      - {s: v, form: "sign(s)", eps: 1.0e-3, reading: "a Coulomb friction"}
      - {s: v, form: "s|s|", reading: "a drag with the speed squared (flow forces, port losses)"}
      - {s: x, reading: "a spring force with the position (a hose or cable reel, a mast stage)"}
      - {s: PRESSURE, form: "sign(s)", b: v, eps: 1.0, reading: "a friction with the pressure and the speed"}
      - {s: one, reading: "a constant force (a mass the model lacks)"}
  sensor:
    unit: SI
    terms:
      - {s: SELF, form: "s^2", reading: "a quadratic nonlinearity of the transducer"}
      - {s: SELF, form: "|s|^n", n: 3, reading: "a cubic nonlinearity of the transducer"}
      - {s: SELF, form: "|s|^n", n: 0.5, reading: "a square-root nonlinearity of the transducer"}
      - {s: SELF, reading: "a gain error"}

rigs:
  forklift:
    # the kinds a residual on a channel of this unit is traced to, and each kind's sites
    by_unit:
      W: [electric_power]          # the converter's own figures: a law on them acts at its site
      N*m: [torque]
      rad/s: [torque, sensor]
      Pa: [flow, force, sensor]
      m: [flow, force, sensor]
    sites:
      electric_power: [p_el]
      torque: [torque]
      flow: [flow_line, flow_cyl]
      force: [force]
    # PRESSURE in a site's terms: the pressure that drives it there
    pressure: {flow_line: p_pump, flow_cyl: p_cyl, force: p_cyl}
    sensor: {speed: speed, torque: torque, p_pump: p_pump, p_cyl: p_cyl, x_fork: x}
  wheel_loader:
    by_unit:
      Pa: [sensor]
      m: [sensor]
    sites: {}
    pressure: {}
    sensor: {p1: p1, p2: p2, p3: p3, p4: p4, dl: dl, p_acc: p_acc}
