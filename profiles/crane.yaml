# crane-fmu's MobileCrane.fmu (FMI 2.0 co-simulation, built with PythonFMU by another team,
# the PyPI package crane-fmu) as the bench's plant: a pedestal, a luffing boom, a wire. The
# ECU commands the boom's luffing and slewing rates and the wire's rate; the boom tip and
# the load come back through transducer channels onto CAN and into the MCAP log.
#
# The FMU declares its angles in radian and its rates in radian/second but computes in
# degrees (its start boom angle is 90, the boom horizontal; a rate of 10 turns it by 10 in
# a second): the mapping says so (unit: deg/s), so the bus carries rad/s as for any plant.
# Its positions (boom.end, wire.end) declare no unit (pint's dimensionless); they are
# metres (the boom's 8 m length, the pedestal's 3 m height).
#
# It is a Python model inside an FMU: ~0.8 ms a 1 ms doStep on the bench's machine, more
# under load (docs/benchmarks.md). `hil run --profile crane` says before the run when that
# is too slow for the period, and which --scale fits.
name: crane
description: crane-fmu MobileCrane.fmu (pedestal, luffing boom, wire), FMI 2.0 co-simulation
citations:
  crane_fmu: "crane-fmu 0.2 (PyPI): MobileCrane.fmu, a basic crane model published as FMU (PythonFMU), SEACo project"

plant:
  fmu: {package: crane-fmu, file: MobileCrane.fmu}
  step: {value: 1, unit: ms, source: "chosen: one doStep per 1 ms bench cycle"}
  inputs:
    luff_rate: {fmu: "der(boom.boom[1])", unit: deg/s}       # + lowers the boom towards horizontal
    slew_rate: {fmu: "der(pedestal.boom[2])", unit: deg/s}
    wire_rate: "der(wire.boom[0])"
  outputs:
    boom_z: {fmu: "boom.end[2]", unit: m}       # boom tip height
    boom_r: {fmu: "boom.end[0]", unit: m}       # boom tip, horizontal (x)
    load_z: {fmu: "wire.end[2]", unit: m}       # the load's height
    moment: "torque[1]"                          # the pedestal's tilting moment
    force_z: "force[2]"                          # the pedestal's vertical force
  safe: {luff_rate: {value: 0, unit: rad/s}, slew_rate: {value: 0, unit: rad/s}, wire_rate: {value: 0, unit: m/s}}

# the FMU's own parameters at their start values (the masses: fixed in the FMU, min = max)
params:
  boom:
    mass: {value: 1000, unit: kg, source: "crane-fmu MobileCrane.fmu start value"}

sensors:
  laser_60m:
    description: laser distance sensor for the boom tip and the load, 0-60 m, 0-10 V
    range: {min: 0, max: 60, unit: m, source: "chosen: covers the boom's 8-50 m and the pedestal's 3 m"}
    output: {min: 0, max: 10, unit: V, source: "chosen: 0-10 V output, as the rigs' transducers"}
    supply: {value: 24, unit: V, source: "chosen"}
    accuracy: {value: 10, unit: mm, source: "chosen: a common figure for an industrial laser distance sensor; no crane sensor is named by crane-fmu"}
    response_time: none
    error_model: {bias_fraction: 0.6, noise_fraction: 0.08, source: "chosen: as the rigs' transducers (static error within +-60 %, noise sigma 8 % of the bound)"}
    stuck: {samples: 50, tolerance: {value: 0, unit: V}, source: "chosen: exactly unchanged for 50 samples (a crane at rest and a frozen sensor look alike through noise otherwise)"}
  moment_word:
    description: the pedestal's tilting moment from a load-moment indicator, as a fieldbus word
    range: {min: -1000000, max: 1000000, unit: N*m, source: "chosen: +-1 MN*m; the model's moments are 100-200 kN*m"}
    output: {min: -1, max: 1, unit: "-", source: "chosen: signed fraction of full scale"}
    supply: none
    accuracy: {value: 1000, unit: N*m, source: "chosen: 0.1 % of full scale"}
    response_time: none
    error_model: {bias_fraction: 0.2, noise_fraction: 0.25, source: "chosen: as the converter's digital signals"}
    stuck: {samples: 50, tolerance: {value: 0, unit: "-"}, source: "chosen: exactly unchanged for 50 samples"}

channels:
  boom_z:
    description: boom tip height
    sensor: laser_60m
    adc: ds1103_adc16
    unit: m
    display_unit: m
    encoding: counts
  load_z:
    description: the load's height
    sensor: laser_60m
    adc: ds1103_adc16
    unit: m
    display_unit: m
    encoding: counts
  moment:
    description: the pedestal's tilting moment
    sensor: moment_word
    adc: converter_word16
    unit: N*m
    display_unit: N*m
    encoding: counts

bridge:
  period: {value: 1, unit: ms, source: "issue 5: default cycle 1 ms"}
  watchdog_cycles: 50
  resume_frames: 2
  counter_max_delta: 1
  bitrate: 500000
  receive_buffer: 4194304
  bus: {interface: udp_multicast, channel: "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", port: 43115, hop_limit: 0}
  lockstep_timeout: {value: 0.2, unit: s, source: "chosen: --fast waits this long for the ECU per cycle"}
  spin: {value: 500, unit: us, source: "as profiles/forklift.yaml"}
  bus_io: thread
  frames:
    CR_Cmd:                    # ECU -> bench, every 10 ms (its watchdog: 50 of its cycles)
      id: 0x300
      direction: command
      cycle_ms: 10
      dlc: 8
      signals:
        luff_rate: {start: 16, length: 16, signed: true, scale: 0.0001, input: luff_rate, min: -0.5, max: 0.5, unit: rad/s}
        slew_rate: {start: 32, length: 16, signed: true, scale: 0.0001, input: slew_rate, min: -0.5, max: 0.5, unit: rad/s}
        wire_rate: {start: 48, length: 16, signed: true, scale: 0.001, input: wire_rate, min: -2, max: 2, unit: m/s}
    CR_Sensors:                # bench -> ECU, every 10 ms
      id: 0x310
      direction: sensor
      cycle_ms: 10
      signals:
        boom_z: {start: 0, length: 16, channel: boom_z}
        load_z: {start: 16, length: 16, channel: load_z}
        moment: {start: 32, length: 16, channel: moment}
        bench_state: {start: 48, length: 2, role: state}
        tick: {start: 50, length: 14, role: tick}

logging:
  state_rate: {value: 100, unit: Hz, source: "chosen: the frames' 10 ms"}
  chunk_seconds: {value: 1, unit: s, source: "issue 7: a crash loses at most about 1 s"}
