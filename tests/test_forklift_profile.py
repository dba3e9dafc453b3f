"""The forklift profile: complete, every value sourced; bad copies refused with one line."""

import re

import pytest

from hil.profiles import PROFILE_DIR, ProfileError, load_profile

SRC = PROFILE_DIR / "forklift.yaml"


def test_profile_loads_every_parameter_with_a_source():
    pr = load_profile("forklift")
    for p in pr.model.params:
        if p.name.startswith("effects.") or p.default is not None:
            continue
        assert p.name in pr.values and pr.sources[p.name].strip(), p.name
        if "calibrated" in pr.sources[p.name]:
            assert "against" in pr.sources[p.name], p.name
    assert pr.values["pmsm.Rs"] == 0.54 and pr.values["pmsm.p"] == 3
    assert pr.values["pump.Vth"] == pytest.approx(13.3e-6)


def _bad(tmp_path, old, new):
    text = SRC.read_text()
    assert old in text, old
    f = tmp_path / "forklift_bad.yaml"
    f.write_text(text.replace(old, new, 1))
    with pytest.raises(ProfileError) as e:
        load_profile(f)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(str(f) + ": ")
    return msg


def test_missing_parameter(tmp_path):
    msg = _bad(tmp_path, '    Rs: {value: 0.54, unit: ohm, source: "minav2011 sec. III.1, CFM90M at rated point"}\n', "")
    assert re.search(r": params\.pmsm\.Rs: missing required parameter", msg)


@pytest.mark.parametrize("old, new, expected", [
    ("Rs: {value: 0.54, unit: ohm,", "Rs: {value: 0.54, unit: furlong,",
     "params.pmsm.Rs.unit: unknown unit 'furlong'"),
    ("Rs: {value: 0.54, unit: ohm,", "Rs: {value: 0.54, unit: bar,",
     "params.pmsm.Rs.unit: 'bar' is Pa, expected a unit of ohm"),
    ("payload: {value: 920, unit: kg,", "payload: {value: -920, unit: kg,",
     "params.load.payload: value -920 kg is below the physical minimum 0"),
    ("A: {value: 0.0028, unit: m^2,", "A: {value: 0, unit: m^2,",
     "params.cyl.A: value 0 m^2 must be > 0"),
], ids=["unknown_unit", "wrong_dimension_unit", "negative_mass", "zero_area"])
def test_bad_value_or_unit(tmp_path, old, new, expected):
    assert expected in _bad(tmp_path, old, new)


def test_unknown_parameter_and_missing_source(tmp_path):
    msg = _bad(tmp_path, "    Jm: {value: 22.3e-4,", "    Jx: {value: 1, unit: kg, source: x}\n    Jm: {value: 22.3e-4,")
    assert "params.pmsm.Jx: unknown parameter of rig 'forklift'" in msg
    msg = _bad(tmp_path, 'Vth: {value: 13.3, unit: cm^3/rev, source: "minav2011 eq (16)"}',
               "Vth: {value: 13.3, unit: cm^3/rev}")
    assert "params.pump.Vth.source: missing" in msg


def test_the_10kw_variant_is_selectable():
    from hil.analysis.tables_forklift import variant
    pr = load_profile("forklift")
    p10 = variant(pr, "cfm112m")
    assert p10.values["pmsm.Rs"] == pytest.approx(0.193)
    assert p10.values["pmsm.Lsd"] == pytest.approx(0.31e-3)
    assert p10.values["pmsm.Jm"] == pytest.approx(88.2e-4)
    assert pr.values["pmsm.Rs"] == 0.54           # the base profile is untouched
