"""FMI plants (docs/fmu.md): an FMU named by a profile as its plant, stepped by FMPy.

- :mod:`hil.fmu.description`: an .fmu's modelDescription read by FMPy, its variables and
  their units in SI, every problem of the file one line (``hil fmu info``);
- :mod:`hil.fmu.mapping`: the profile's ``plant: {fmu: ...}`` section checked against the
  modelDescription: the FMU's inputs bound to the plant inputs the contract's commands set,
  its outputs to transducer channels and plant outputs, its parameters to ``params:``;
  the result is an :class:`FmuModel`, a rig model the bench uses as it uses a rig's;
- :mod:`hil.fmu.plant`: :class:`FmuPlant`, the running instance (FMI 2.0 or 3.0
  co-simulation), with the cost of every cycle's doStep booked;
- :mod:`hil.fmu.export`: the forklift rig as an FMI 2.0 co-simulation FMU (pythonfmu).

FMPy is the extra ``fmu`` (``pip install '.[fmu]'``); without it a profile with an FMU
plant says so in one line.
"""
