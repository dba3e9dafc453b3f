"""Synthetic rig sessions: a recording made by the plant, for the calibration tests and the
calibration benchmark, kept apart from the calibration so it cannot leak the answer.

:func:`generate` runs the plant with a secret set of parameter overrides (an effect switched
on, or none) and optional disturbances outside the catalogue, at a finer step than the
profile's (other numerics than the calibration's replay), maps every measured channel through
its transducer driver (drivers.channel.AnalogChannel: response, bias, noise, saturation, ADC
quantisation) and back, and writes ``NAME.csv`` + ``NAME.yaml`` exactly as a rig recording
(:func:`hil.io.session_csv.write_csv`).

The sidecar holds only what a test engineer would write (profile name, description); the
overrides are returned to the caller and never written. hil.analysis.calibrate reads the
files only and never imports this module.

:func:`forklift_commands` is the forklift command cycle these sessions are made with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drivers.channel import AnalogChannel
from hil.analysis.cycles import forklift_lift_cycle
from hil.config.channels import build_channels
from hil.errors import HilError
from hil.io.session import Session
from hil.io.session_csv import write_csv
from plant import sensor_effects as se
from plant import sensor_kernels as sk

INPUT_UNITS = {"speed_ref": "rad/s", "valve_open": "-", "valve_cmd": "-", "ers_cmd": "-",
               "pump_cmd": "-"}


def default_channel(name: str, unit: str, seed: int):
    """A driver channel for a rig whose profile has no ``channels:`` section (test rig):
    Kobold SEN-8600-like pressure, Kuebler D8-like position, a drive's scaled speed."""
    if unit == "Pa":
        return AnalogChannel(name, unit, 0.0, 600e5, accuracy=3e5, tau=1e-3, seed=seed)
    if unit == "m":
        return AnalogChannel(name, unit, 0.0, 1.45, accuracy=1e-4, seed=seed)
    if unit == "rad/s":
        return AnalogChannel(name, unit, -500.0, 500.0, out_min=-1.0, out_max=1.0, out_unit="-",
                             accuracy=0.5, seed=seed)
    return AnalogChannel(name, unit, -1e4, 1e4, accuracy=1.0, seed=seed)


def driver_channels(profile, channels, seed):
    """``{channel: AnalogChannel}``: the profile's own transducers where it declares them,
    :func:`default_channel` for the rest; each reseeded from ``seed``."""
    try:
        chans = build_channels(profile)
    except HilError:            # a profile without a usable channels: section (a test rig)
        chans = {}
    out = {}
    for i, c in enumerate(channels):
        ch = chans.get(c) if isinstance(chans, dict) else None
        if ch is None:
            ch = default_channel(c, profile.model.channel_units.get(c, "-"), seed + i)
        else:
            ch.reset(seed + 101 * i)
        out[c] = ch
    return out


def generate(profile, commands: dict, fs: float, out_path, *, overrides=None, disturb=None,
             seed: int = 1, fine: int = 2, channels=None, description="generated session",
             conditions=None) -> dict:
    """Write a session; return the secret (overrides) for the test's own assertions.

    commands: input name -> array (SI) at ``fs``; overrides: parameter -> SI value (the
    effect under test); disturb(t, Y_channels) -> Y_channels: a disturbance outside the
    catalogue applied to the true channel values; fine: plant steps per profile step."""
    model = profile.model
    names = list(model.inputs)
    U = np.column_stack([np.asarray(commands[u], dtype=float) for u in names])
    n = U.shape[0]
    t = np.arange(n) / fs
    prof = profile.with_conditions(conditions, "gen") if conditions else profile
    p = prof.param_vector(overrides)
    dt_s = 1.0 / fs
    n_sub = max(1, int(round(dt_s / prof.dt))) * fine
    dt = dt_s / n_sub
    x = model.init(p)
    Y = np.zeros((n, len(model.outputs)))
    model.simulate(x, np.ascontiguousarray(U), p, dt, n_sub, Y)
    channels = list(channels or model.channels)
    idx = [model.output_index(c) for c in channels]
    true = np.empty((n, len(channels)))
    true[1:] = Y[:-1][:, idx]
    true[0] = Y[0][idx]
    if disturb is not None:
        true = disturb(t, channels, true)
    # sensor-side effects of the secret (per-channel, catalogue), as a real sensor would
    if overrides:
        if not se.rig_declares_sensor_effects(model.params, tuple(model.channels)):
            s = se.sensor_vector(dict(overrides), tuple(channels))
            if s[0] > 0.5 or s[1] > 0.5:
                true = sk.apply_sensor_effects(np.ascontiguousarray(true), dt_s, s)
    drv = driver_channels(prof, channels, seed)
    meas = np.empty_like(true)
    for j, c in enumerate(channels):
        ch = drv[c]
        counts = ch.to_counts_array(true[:, j], dt_s)
        meas[:, j] = ch.from_counts_array(counts)
    units = {u: INPUT_UNITS.get(u, "-") for u in names}
    units.update({c: model.channel_units.get(c, "-") for c in channels})
    sess = Session(name=Path(out_path).stem, t=t,
                   commands={u: U[:, j] for j, u in enumerate(names)},
                   measurements={c: meas[:, j] for j, c in enumerate(channels)},
                   profile=profile.name, conditions=dict(conditions or {}),
                   description=description, units=units)
    write_csv(sess, out_path, profile)
    return {"overrides": dict(overrides or {}), "path": str(out_path)}


def forklift_commands(row_dt: float = 2e-3, scale: float = 1.0) -> dict:
    """Two lift-lower cycles of the forklift at different speeds (about 13.8 s at ``scale`` 1):
    lift at 2500 rpm, lower at 2000 rpm, lift at 1800 rpm, lower at 2600 rpm (speeds times
    ``scale``, constant-speed phases divided by it). Returns ``{input: array}`` (SI)."""
    parts = []
    for up, dn in ((2500, 2000), (1800, 2600)):
        parts.append(forklift_lift_cycle(speed_rpm=up * scale, t_acc=0.5, t_const=2.0 / scale, t_dec=0.5,
                                         row_dt=row_dt)[1])
        parts.append(forklift_lift_cycle(speed_rpm=dn * scale, t_acc=0.5, t_const=1.5 / scale, t_dec=0.5,
                                         row_dt=row_dt, lower=True)[1])
    U = np.vstack(parts)
    return {"speed_ref": U[:, 0], "valve_open": U[:, 1]}
