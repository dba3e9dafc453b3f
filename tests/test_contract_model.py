"""The contract's signal model (hil.contract.model): a signal's kind is a SignalKind, read
from the profile's words and compared as members; a signal definition is built by keyword
only, so a field can never land in its neighbour's place."""

import dataclasses

import pytest

from hil.profiles import load_profile
from hil.contract.dbc import contract_for
from hil.contract.model import E2E_KINDS, SENSOR_KINDS, SignalDef, SignalKind

FIELDS = dict(name="Speed", kind=SignalKind.INPUT, ref="speed_ref", start=16, length=16,
              signed=False, scale=0.5, offset=0.0, minimum=0.0, maximum=400.0, unit="rad/s")


def test_a_signal_definition_is_built_by_keyword_only():
    sd = SignalDef(**FIELDS)
    assert (sd.start, sd.length, sd.scale, sd.minimum, sd.maximum) == (16, 16, 0.5, 0.0, 400.0)
    assert sd.raw_limits() == (0, 65535)
    # start and length swapped, scale and offset swapped: not possible by position
    with pytest.raises(TypeError):
        SignalDef(*FIELDS.values())
    with pytest.raises(TypeError):
        SignalDef("Speed", kind=SignalKind.INPUT, **{k: v for k, v in FIELDS.items()
                                                     if k not in ("name", "kind")})
    assert all(f.kw_only for f in dataclasses.fields(SignalDef))


def test_every_field_of_a_signal_definition_is_described():
    doc = SignalDef.__doc__
    missing = [f.name for f in dataclasses.fields(SignalDef) if f"``{f.name}``" not in doc]
    assert not missing, missing


def test_a_kind_reads_from_its_word_and_compares_as_a_member():
    assert SignalKind("tick") is SignalKind.TICK
    assert SignalKind.TICK == "tick" and f"{SignalKind.TICK}" == "tick"
    assert {"tick": 1}[SignalKind.TICK] == 1
    with pytest.raises(ValueError):
        SignalKind("tik")
    assert set(SENSOR_KINDS) == {"output", "channel", "tick", "state"}
    assert set(E2E_KINDS) == {"crc", "counter"}


@pytest.mark.parametrize("name", ["forklift", "forklift_ecu", "wheel_loader_j1939"])
def test_the_built_contracts_carry_kinds_not_words(name):
    """Our own contract (bridge.frames) and an ECU's (contract:) alike: every signal's kind
    is a member, and each frame has what its direction needs (the tick on a sensor frame;
    the E2E pair of an ``ours`` command frame)."""
    c = contract_for(load_profile(name), warn=None)
    kinds = [s.kind for f in c.frames for s in f.signals]
    assert kinds and all(type(k) is SignalKind for k in kinds), kinds
    assert any(f.by_kind(SignalKind.TICK) for f in c.sensors)
    for f in c.commands:
        assert not any(s.kind in SENSOR_KINDS for s in f.signals), f.name
        assert f.by_kind(SignalKind.INPUT), f.name
        if f.e2e_scheme.name == "ours":
            assert {s.kind for s in f.signals} >= set(E2E_KINDS), f.name
