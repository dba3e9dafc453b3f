"""A transducer channel whose plant value is NaN (a model that diverged, a failed output)
must reach the ECU as a reading its own range checks flag, never as a plausible value.

The bridge's NaN path: a channel with ``encoding: volts`` turns a NaN value into NaN volts
(drivers.channel.AnalogChannel.to_volts), and the bridge sends the signal's range maximum
(hil/runtime/bridge.py, _send_sensors), i.e. the sensor's saturated output: 10 V of the
0-10 V Kobold SEN-8600, which the channel's inverse calls ``over_range``. The range minimum,
0 V, would read as a valid 0 bar. The shipped profiles encode counts, where to_counts gives
count 0 for NaN and the bridge's NaN branch is never reached; so the volts case runs on a
copy of the forklift profile whose p_cyl channel is switched to volts, through the real
bridge cycle over a python-can virtual bus."""

from __future__ import annotations

import dataclasses

import math
import re
import uuid

import can
import numpy as np
import pytest

from hil.profiles import PROFILE_DIR, load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.contract.model import SignalKind
from hil.runtime.bridge import Bridge
from hil.runtime.spec import RunSpec
from hil.runtime.bus import BusConfig, ManagedBus
from plant.rig import Plant

CH = "p_cyl"


class _NanFrom(Plant):
    """The profile's plant, with the output ``name`` NaN from cycle ``k_nan`` on."""

    def __init__(self, model, p, dt, name, k_nan):
        super().__init__(model, p, dt)
        self._i = model.outputs.index(name)
        self._k_nan = k_nan
        self.calls = 0

    def advance(self, u, n_sub=1):
        y = super().advance(u, n_sub)
        self.calls += 1
        if self.calls > self._k_nan:
            y[self._i] = math.nan
        return y


def _profile(tmp_path, encoding):
    text = (PROFILE_DIR / "forklift.yaml").read_text()
    # the p_cyl channel's encoding line (the first 'encoding:' after '  p_cyl:' in channels)
    head, sep, tail = text.partition("\n  p_cyl:\n    description: lift cylinder pressure")
    assert sep, "the forklift profile's p_cyl channel moved"
    tail, n = re.subn(r"encoding: counts", f"encoding: {encoding}", tail, count=1)
    assert n == 1
    path = tmp_path / f"forklift_{encoding}.yaml"
    path.write_text(head + sep + tail)
    return load_profile(path)


def _received(tmp_path, encoding, n_cycles=6, k_nan=3):
    """(values of the p_cyl signal the peer decoded per sensor frame, the channel, bridge)."""
    prof = _profile(tmp_path, encoding)
    channels = profile_channels(prof)
    assert channels[CH].encoding == encoding
    c = contract_for(prof, channels=channels, warn=None)
    frame = next(f for f in c.sensors if any(s.kind == SignalKind.CHANNEL and s.ref == CH for s in f.signals))
    sig = next(s for s in frame.signals if s.kind == SignalKind.CHANNEL and s.ref == CH)
    chan = uuid.uuid4().hex
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    peer = can.Bus(interface="virtual", channel=chan)
    got = []
    try:
        p = prof.param_vector()
        plant = _NanFrom(prof.model, p, prof.dt, CH, k_nan)
        cfg = RunSpec.from_section(prof.bridge)
        br = Bridge(c, plant, dataclasses.replace(cfg, mode="fast", realtime_setup=False), bus, channels=channels)
        for _ in range(n_cycles):
            br.step_cycle()
            while (msg := peer.recv(0.0)) is not None:
                if msg.arbitration_id == frame.frame_id:
                    got.append(frame.message.decode(bytes(msg.data), decode_choices=False)[sig.name])
    finally:
        peer.shutdown()
        bus.close()
    return got, channels[CH], sig, br


def test_nan_volts_channel_is_sent_as_the_saturated_output_the_ecu_flags(tmp_path):
    got, ch, sig, br = _received(tmp_path, "volts")
    assert len(got) >= 5
    before, after = got[:2], got[-2:]
    for v in before:                               # the real reading: the tank-pressure line
        assert ch.out_min <= v < ch.over_range_at and ch.classify(v) is None
    for v in after:
        assert v == pytest.approx(sig.maximum, abs=1e-3)
        assert v == pytest.approx(ch.out_max, abs=1e-3)
        assert ch.classify(v) is not None          # over_range at the ECU, never a value
    assert br.sensor_clamped >= 2
    assert ch.classify(sig.minimum) is None        # why not the minimum: 0 V reads as 0 bar


def test_nan_counts_channel_arrives_as_a_fault_code_too(tmp_path):
    """The shipped encoding: NaN gives count 0, the ADC's lowest code, whose volts (the
    DS1103's -10 V) are below the transmitter's open-wire threshold."""
    got, ch, sig, br = _received(tmp_path, "counts")
    assert len(got) >= 5
    assert all(v > 0 for v in got[:2])
    assert got[-1] == 0
    v = float(ch.counts_to_volts_array(np.array([got[-1]]))[0])
    assert ch.classify(v) is not None
