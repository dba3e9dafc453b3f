"""Per-channel sensor effects applied to the measured output series: ``sensor_lag`` and
``sensor_offset`` of the effect catalogue (plant/effects.py).

They act on what a transducer reports, not on the physics, so they are applied after the
plant has produced its channel series (one row per output sample), in this order:

    sensor_lag    tau * dy/dt = y_true - y                 (first order, per channel)
                  discretised exactly for a zero-order-held input over one sample dt:
                  y[k] = y[k-1] + a * (y_true[k] - y[k-1]),  a = 1 - exp(-dt/tau)
                  with y[0] = y_true[0] (the sensor starts settled)
    sensor_offset y = gain * y_lagged + offset              (per channel)

Parameters are ``effects.sensor_lag.on``, ``effects.sensor_lag.<channel>.tau``,
``effects.sensor_offset.on``, ``effects.sensor_offset.<channel>.offset`` and
``effects.sensor_offset.<channel>.gain`` (SI units of the channel). Off means identity, bit
for bit: with the flag 0 the series is returned unchanged, and a channel whose tau is 0 (or
whose gain is 1 and offset 0) is copied, not recomputed.

Where they live. A rig may declare them in its own ParamTable (``effect_params(("sensor_lag",
"sensor_offset"), channels)``); then :func:`sensor_vector` takes them from the rig's vector.
A rig that does not declare them gets them from :func:`sensor_table`, a small ParamTable of
its own built from the same catalogue declarations; calibration keeps that vector beside the
rig's. Either way the compiled kernel is the same (``plant.sensor_kernels.apply_sensor_effects``).

This module is declarations only (no numba), so a profile loads without a compiler; the
compiled kernels are in ``plant/sensor_kernels.py``.
"""

from __future__ import annotations


import numpy as np

from plant.effects import CATALOGUE
from plant.params import ParamTable

SENSOR_EFFECTS = ("sensor_lag", "sensor_offset")


def sensor_table(channels: tuple[str, ...]) -> ParamTable:
    """The per-channel sensor effect parameters for ``channels``, as a ParamTable
    (flag of each effect first, then its per-channel parameters, catalogue order)."""
    params = []
    for name in SENSOR_EFFECTS:
        params.extend(CATALOGUE[name].declare(tuple(channels)))
    return ParamTable(params)


def rig_declares_sensor_effects(table: ParamTable, channels: tuple[str, ...]) -> bool:
    """True when the rig's own table holds every sensor-effect parameter for ``channels``."""
    return all(n in table for n in sensor_table(channels).names)


def sensor_vector(values: dict[str, float], channels: tuple[str, ...]) -> np.ndarray:
    """Pack the kernel's arrays into one flat vector:
    [lag_on, off_on, tau_0..tau_{m-1}, offset_0..offset_{m-1}, gain_0..gain_{m-1}].

    ``values``: dotted name -> SI value (missing = catalogue default, i.e. off)."""
    tab = sensor_table(channels)
    full = tab.as_dict(tab.vector({k: v for k, v in values.items() if k in tab}))
    m = len(channels)
    v = np.empty(2 + 3 * m)
    v[0] = full["effects.sensor_lag.on"]
    v[1] = full["effects.sensor_offset.on"]
    for i, c in enumerate(channels):
        v[2 + i] = full[f"effects.sensor_lag.{c}.tau"]
        v[2 + m + i] = full[f"effects.sensor_offset.{c}.offset"]
        v[2 + 2 * m + i] = full[f"effects.sensor_offset.{c}.gain"]
    return v
