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
from plant.learned_spec import DRIFTS, FORMS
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
             conditions=None, outside=None) -> dict:
    """Write a session; return the secret (overrides) for the test's own assertions.

    commands: input name -> array (SI) at ``fs``; overrides: parameter -> SI value (the
    effect under test); disturb(t, Y_channels) -> Y_channels: a disturbance outside the
    catalogue applied to the true channel values; fine: plant steps per profile step;
    outside: an :class:`Outside` effect (beyond the catalogue: its plant terms join the
    overrides, its channel laws act on the true values before the transducers)."""
    if outside is not None:
        overrides = {**(overrides or {}), **outside.plant(profile.model)}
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
    if outside is not None:
        full = np.empty_like(Y)
        full[1:] = Y[:-1]
        full[0] = Y[0]
        true = outside.reading(t, model, full, channels, true)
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
    return {"overrides": {k: v for k, v in (overrides or {}).items() if not k.startswith("learned.")},
            "path": str(out_path)}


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


# --------------------------------------------------------------------------------------------
# effects outside the catalogue (hil.analysis.laws must find their law)

class Outside:
    """An effect the catalogue does not have. ``plant(model)``: parameter overrides that
    put its law inside the plant's step (a flow or force balance, through the rig's
    learned-term slots: the generator's own plant run at half the step); ``reading``: a
    law on the true channel values, written here in numpy from the plant's outputs (an
    electric loss on the currents, a transducer's nonlinearity)."""

    name = "outside"
    truth: dict = {}

    def plant(self, model) -> dict:
        return {}

    def reading(self, t, model, Y, channels, true):
        return true


def _slot(model, j, site, s, form="s", c=0.0, n=1.0, b=None, drift="none", tau=1.0, eps=1e-3):
    sig = model.learned_signals
    return {f"learned.{j}.on": 1.0, f"learned.{j}.site": float(model.learned_sites.index(site)),
            f"learned.{j}.a": float(sig.index(s)), f"learned.{j}.form": float(FORMS.index(form)),
            f"learned.{j}.n": n, f"learned.{j}.eps": eps,
            f"learned.{j}.b": float(sig.index(b)) if b else -1.0,
            f"learned.{j}.drift": float(DRIFTS.index(drift)), f"learned.{j}.tau": tau,
            f"learned.{j}.c": c}


class CableLoss(Outside):
    """An electrical loss: a resistance R in the motor cable, P = 1.5 R (isd^2 + isq^2) drawn
    at the DC link beside the converter's (the drive's current control holds the currents)."""

    name = "cable_loss"

    def __init__(self, R=0.03):
        self.R = R
        self.truth = {("p_el", "i2"): 1.5 * R}

    def plant(self, model):
        # in the step (the power's mean over each output period, as the converter reports
        # it): the currents ripple within a period, so a sample of them would not do
        return _slot(model, 0, "p_el", "i2", "s", c=1.5 * self.R)


class OrificeLeak(Outside):
    """A flow: a worn fitting leaking from the pump line to the tank through an orifice,
    Q = Cq sqrt(p_pump) (turbulent: the catalogue's leakages are laminar, Q = K dp)."""

    name = "orifice_leak"

    def __init__(self, Cq=2.0e-8):
        self.Cq = Cq
        self.truth = {("flow_line", "sqrt(|p_pump|)*sign(p_pump)"): -Cq}

    def plant(self, model):
        return _slot(model, 0, "flow_line", "p_pump", "sqrt(|s|)sign(s)", c=-self.Cq)


class SealInterspace(Outside):
    """A flow: the interspace of a tandem rod seal that fills as the rod extends and is
    emptied as it retracts, taken from the cap chamber, Q = -a_s v (a flow with the piston
    speed, not with a pressure: no catalogue leakage has this law)."""

    name = "seal_interspace"

    def __init__(self, a_s=6e-6):
        self.a_s = a_s
        self.truth = {("flow_cyl", "v"): -a_s}

    def plant(self, model):
        return _slot(model, 0, "flow_cyl", "v", "s", c=-self.a_s)


class HoseReel(Outside):
    """A force: a hose reel's spring on the mast, F = -k x against the lift."""

    name = "hose_reel"

    def __init__(self, k=4000.0):
        self.k = k
        self.truth = {("force", "x"): -k}

    def plant(self, model):
        return _slot(model, 0, "force", "x", "s", c=-self.k)


class TransducerNonlinearity(Outside):
    """A sensor law: a pressure transducer reading p + a p^2 (a nonlinearity beyond the
    catalogue's gain and offset)."""

    name = "transducer_nonlinearity"

    def __init__(self, channel="p_cyl", a=4e-9):
        self.channel, self.a = channel, a
        self.truth = {(f"sensor.{channel}", f"{self._var()}^2"): a}

    def _var(self):
        return {"x_fork": "x"}.get(self.channel, self.channel)

    def reading(self, t, model, Y, channels, true):
        true = true.copy()
        j = channels.index(self.channel)
        true[:, j] += self.a * true[:, j] ** 2
        return true


class WindingWarming(Outside):
    """One that changes over time: the motor's windings warming from the session's start,
    their resistance rising by dR with the thermal time constant tau, an extra copper loss
    P = 1.5 dR (1 - exp(-t/tau)) (isd^2 + isq^2) (the model's Rs is the cold one)."""

    name = "winding_warming"

    def __init__(self, dR=0.12, tau=5.5):
        self.dR, self.tau = dR, tau
        self.truth = {("p_el", "i2*(1-exp(-t))"): 1.5 * dR, "tau": tau}

    def plant(self, model):
        return _slot(model, 0, "p_el", "i2", "s", c=1.5 * self.dR, drift="1-exp(-t/tau)",
                     tau=self.tau)
