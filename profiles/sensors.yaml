# Sensor and digitiser types for the transducer channels (owner: drivers, issue 4).
# Data over ONE generic channel type (drivers.channel.AnalogChannel): a rig profile's
# `channels:` entries name a sensor and an ADC from here, and may override any sensor field.
# A rig profile may also define its own `sensors:` / `adcs:` sections (same shape), which
# add to or replace the types here. Read by hil/channels.py; layout: drivers/config.py.
#
# Values that are not from a datasheet say "chosen:" and why.

citations:
  rudzki2025: "C. Rudzki et al., Experiment Driven Co-Simulation Model of Wheel Loader Attachment Hydraulics System, Energies 18(15):4208, 2025, Table 2 (sensors used in the identification tests)"
  minav2011: "T. A. Minav et al., Modelling of an electro-hydraulic forklift in Matlab Simulink, IREMOS 4(2), 2011, sec. II (dSPACE DS1103, ABB ACSM1 frequency converter)"

sensors:
  kobold_sen8600:
    description: Kobold SEN-8600 pressure transmitter, 0-600 bar, 0-10 V
    range: {min: 0, max: 600, unit: bar, source: "Rudzki 2025 Table 2: measuring range 0-600 bar"}
    output: {min: 0, max: 10, unit: V, source: "Rudzki 2025 Table 2: output voltage 0-10 V"}
    supply: {value: 12, unit: V, source: "Rudzki 2025 Table 2: supply voltage 12 V"}
    accuracy: {value: 3, unit: bar, source: "Rudzki 2025 Table 2: measurement accuracy 3 bar"}
    response_time:
      value: 1
      unit: ms
      definition: tau
      source: "Rudzki 2025 Table 2: response time 1 ms; the table does not define it, read as the first-order time constant (chosen: the slowest reading of the figure)"
    error_model:
      bias_fraction: 0.6
      noise_fraction: 0.08
      source: "chosen: the 3 bar bound split into a per-sensor static error (uniform within +-60 % of it, drawn per seed) and white noise (sigma 8 %, truncated at the remaining 40 % = 5 sigma), so |error| <= 3 bar always"
    stuck: {samples: 50, tolerance: {value: 2.5, unit: mV}, source: "chosen: 50 samples (50 ms at 1 kHz) whose sample-to-sample change stays within 2.5 mV while other channels move: above the DAQ noise spread (0.3 mV rms truncated at 3 sigma, steps up to 1.8 mV + 1 LSB), far below this transmitter's own noise (0.24 bar = 4 mV rms), so a live transmitter is never called stuck and a frozen one is"}
    notes: "max. oil temperature 100 degC (Rudzki 2025 Table 2), not modelled"

  kuebler_d8:
    description: Kuebler D8 draw-wire encoder, 0-1450 mm, 0-10 V
    range: {min: 0, max: 1450, unit: mm, source: "Rudzki 2025 Table 2: measuring range 0-1450 mm"}
    output: {min: 0, max: 10, unit: V, source: "Rudzki 2025 Table 2: output voltage 0-10 V"}
    supply: {value: 12, unit: V, source: "Rudzki 2025 Table 2: supply voltage 12 V"}
    accuracy: {value: 0.1, unit: mm, source: "Rudzki 2025 Table 2: measurement accuracy 0.1 mm"}
    response_time: none      # not given in Rudzki 2025 Table 2: no lag modelled (chosen)
    error_model:
      bias_fraction: 0.6
      noise_fraction: 0.08
      source: "chosen: same split as kobold_sen8600 (static error within +-60 %, noise sigma 8 % of the 0.1 mm bound)"
    stuck: {samples: 50, tolerance: {value: 0, unit: V}, source: "chosen: exactly unchanged for 50 samples. The D8's noise (8 um = 0.06 mV rms) is below the DAQ's, so a draw wire at rest and a frozen one look alike through a noisy DAQ: only an exactly constant record (a frozen node, a held value) is called stuck"}

  # The forklift's speed, torque and electric power are not transducers on the real rig: the
  # ABB ACSM1 frequency converter (Minav 2011) estimates them inside its DTC control and
  # hands them on as scaled numbers. They are modelled as digital signals over the same
  # channel type: output -1..1 = the signed full scale of the range, digitised as a 16-bit
  # word (adcs.converter_word16); no supply and no wire, so open_wire and short do not apply.
  # Ranges, accuracies and response times are chosen, not datasheet figures.
  converter_speed:
    description: shaft speed estimate of the frequency converter (digital, no transducer)
    range: {min: -4500, max: 4500, unit: rpm, source: "chosen: covers the command range +-471 rad/s (profile bridge.frames.FL_Cmd.speed_ref) and 3000 rpm lifting (Minav 2011 Table I)"}
    output: {min: -1, max: 1, unit: "-", source: "chosen: signed fraction of full scale"}
    supply: none
    accuracy: {value: 5, unit: rpm, source: "chosen: about 0.1 % of full scale for a speed estimate; no ACSM1 figure in the papers"}
    response_time: {value: 1, unit: ms, definition: tau, source: "chosen: converter signal filter of the order of its 1 ms update; not given in Minav 2011"}
    error_model: {bias_fraction: 0.2, noise_fraction: 0.25, source: "chosen: an estimate is mostly noise, little static error"}
    stuck: {samples: 50, tolerance: {value: 0, unit: "-"}, source: "chosen: exactly unchanged for 50 samples; a fieldbus word has no input noise and the estimate's own noise spans many counts"}

  converter_torque:
    description: shaft torque estimate of the frequency converter (digital, no transducer)
    range: {min: -60, max: 60, unit: N*m, source: "chosen: above the pump torque at 280 bar, Vth p / (2 pi) = 13.3e-6 * 280e5 / (2 pi) = 59 N*m (Minav 2011 Vth)"}
    output: {min: -1, max: 1, unit: "-", source: "chosen: signed fraction of full scale"}
    supply: none
    accuracy: {value: 0.5, unit: N*m, source: "chosen: about 3.5 % of the CFM90M rated torque (4.5 kW at 3000 rpm = 14.3 N*m); no ACSM1 figure in the papers"}
    response_time: {value: 1, unit: ms, definition: tau, source: "chosen: as converter_speed"}
    error_model: {bias_fraction: 0.5, noise_fraction: 0.15, source: "chosen: a torque estimate has a flux-model bias and noise"}
    stuck: {samples: 50, tolerance: {value: 0, unit: "-"}, source: "chosen: exactly unchanged for 50 samples; a fieldbus word has no input noise and the estimate's own noise spans many counts"}

  converter_power:
    description: electric input power of the drive as the converter computes it (digital)
    range: {min: -20, max: 20, unit: kW, source: "chosen: twice the 10 kW machine Minav 2011 also tested; negative when regenerating"}
    output: {min: -1, max: 1, unit: "-", source: "chosen: signed fraction of full scale"}
    supply: none
    accuracy: {value: 50, unit: W, source: "chosen: about 1 % of the 4.5 kW rating; no ACSM1 figure in the papers"}
    response_time: {value: 1, unit: ms, definition: tau, source: "chosen: as converter_speed"}
    error_model: {bias_fraction: 0.5, noise_fraction: 0.15, source: "chosen: as converter_torque"}
    stuck: {samples: 50, tolerance: {value: 0, unit: "-"}, source: "chosen: exactly unchanged for 50 samples; a fieldbus word has no input noise and the estimate's own noise spans many counts"}

adcs:
  ds1103_adc16:
    description: dSPACE DS1103 multiplexed A/D input (the forklift rig's controller board)
    bits: 16
    range: {min: -10, max: 10, unit: V, source: "dSPACE DS1103 PPC board (Minav 2011 sec. II): multiplexed A/D channels, 16 bit, +-10 V input range (dSPACE hardware data; not in the paper)"}
    noise: {value: 0.3, unit: mV, source: "chosen: about 1 LSB rms input noise, usual for a 16-bit +-10 V input; not a DS1103 figure. Without it a D8 at rest (noise below 1 LSB) would repeat its code and look stuck"}
    open_wire:
      volts: {value: -1, unit: V}
      margin: {value: 0.5, unit: V}
      source: "chosen: a bias network at the input pulls an open wire to -1 V; readings below -0.5 V (output minimum 0 V minus 0.5 V) are an open wire. A 0-10 V sensor has no live zero, so without a bias an open wire would read as 0 bar"

  daq_16bit_pm10v:
    description: generic 16-bit +-10 V DAQ input (the wheel-loader tests' DAQ is not named in Rudzki 2025)
    bits: 16
    range: {min: -10, max: 10, unit: V, source: "chosen: a common DAQ input; 16 bit so that quantisation (0.31 mV = 0.044 mm on the D8) stays below the D8's 0.1 mm accuracy"}
    noise: {value: 0.3, unit: mV, source: "chosen: as ds1103_adc16, about 1 LSB rms"}
    open_wire:
      volts: {value: -1, unit: V}
      margin: {value: 0.5, unit: V}
      source: "chosen: as ds1103_adc16"

  daq_12bit_0_10v:
    description: generic 12-bit 0-10 V input (a low-cost sensor node); not used by the rig profiles
    bits: 12
    range: {min: 0, max: 10, unit: V, source: "chosen: 2.44 mV per count (0.15 bar on the SEN-8600, 0.35 mm on the D8: coarser than the D8's accuracy)"}
    noise: {value: 1.2, unit: mV, source: "chosen: about 0.5 LSB rms"}
    open_wire:
      volts: {value: 0, unit: V}
      margin: none
      source: "chosen: an open input floats to 0 V, which a unipolar 0-10 V input cannot tell from a 0 reading: open wire NOT detectable on this input"

  converter_word16:
    description: a converter signal as a 16-bit word on its fieldbus (offset binary over the full scale)
    bits: 16
    range: {min: -1, max: 1, unit: "-", source: "chosen: 16-bit word over the signed full scale (0.003 % of full scale per count)"}
    noise: none              # a number on a fieldbus: no input noise
    open_wire: none
