"""Channel entries from YAML: the real profiles build; broken entries are refused in one line."""

import math

import pytest
import yaml

from drivers import AnalogChannel, ChannelConfigError, build_channel
from hil.config.channels import (SENSORS_FILE, build_channels, build_channels_from_raw, load_types)
from hil.profiles import PROFILE_DIR, ProfileError

FORKLIFT = ["speed", "torque", "p_pump", "p_cyl", "x_fork", "p_el"]
WHEEL_LOADER = ["p1", "p2", "p3", "p4", "dl", "p_acc"]


def raw_of(name):
    path = PROFILE_DIR / f"{name}.yaml"
    return yaml.safe_load(path.read_text()), path


@pytest.mark.parametrize("profile,names", [("forklift", FORKLIFT),
                                           ("wheel_loader", WHEEL_LOADER)])
def test_real_profiles_build_their_channels(profile, names):
    raw, path = raw_of(profile)
    chans = build_channels_from_raw(raw, path)
    assert list(chans) == names
    for ch in chans.values():
        assert isinstance(ch, AnalogChannel)
        assert ch.encoding in ("counts", "volts") and ch.counts_max >= 4095
        lo = ch.eng_min + 0.1 * (ch.eng_max - ch.eng_min)
        assert ch.from_counts(ch.to_counts(lo, 1e-3)) == pytest.approx(lo, abs=2 * ch.accuracy)
    pressures = [c for c in chans.values() if c.unit == "Pa"]
    positions = [c for c in chans.values() if c.unit == "m"]
    assert pressures and all(c.sensor == "kobold_sen8600" for c in pressures)
    assert positions and all(c.sensor == "kuebler_d8" for c in positions)


def test_forklift_stroke_fits_the_draw_wire_through_the_declared_ratio():
    raw, path = raw_of("forklift")
    x = build_channels_from_raw(raw, path)["x_fork"]
    assert x.ratio == 0.5 and x.eng_max >= 1.82        # Minav 2011: 1.82 m stroke


@pytest.mark.parametrize("profile,names", [("forklift", FORKLIFT),
                                           ("wheel_loader", WHEEL_LOADER)])
def test_build_channels_from_a_loaded_profile(profile, names):
    from hil.profiles import load_profile
    prof = load_profile(profile)
    assert list(build_channels(prof)) == names


# ---------------------------------------------------------------- broken entries
GOOD = {"sensor": "kobold_sen8600", "adc": "ds1103_adc16", "unit": "Pa"}


def write_profile(tmp_path, channels, **extra):
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump({"name": "t", "rig": "forklift", "channels": channels,
                                 **extra}))
    return p


def refused(path, **kw):
    with pytest.raises(ProfileError) as e:
        build_channels_from_raw(yaml.safe_load(path.read_text()), path, **kw)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("entry,key,problem", [
    ({**GOOD, "range": {"min": 600, "max": 0, "unit": "bar"}}, "channels.p.range",
     "range inverted"),
    ({**GOOD, "sensor": "kobold_sen9999"}, "channels.p.sensor", "unknown sensor 'kobold_sen9999'"),
    ({k: v for k, v in GOOD.items() if k != "unit"}, "channels.p.unit", "missing"),
    ({**GOOD, "accuracy": {"value": 3}}, "channels.p.accuracy.unit", "missing"),
    ({**GOOD, "unit": "bar"}, "channels.p.unit", "not SI"),
    ({**GOOD, "unit": "m"}, "channels.p.unit", "does not match the sensor range"),
    ({**GOOD, "adc": "nope"}, "channels.p.adc", "unknown ADC 'nope'"),
    ({**GOOD, "encodin": "counts"}, "channels.p.encodin", "unknown key"),
    ({**GOOD, "encoding": "mV"}, "channels.p.encoding", "not counts or volts"),
    ({**GOOD, "adc": "converter_word16"}, "channels.p.adc", "ADC 'converter_word16' reads -"),
    ({**GOOD, "response_time": {"value": 1, "unit": "ms", "definition": "t99"}},
     "channels.p.response_time.definition", "unknown"),
    ({**GOOD, "ratio": {"value": -2, "unit": "-"}}, "channels.p.ratio", "must be > 0"),
    ({**GOOD, "calibration": {"points": [{"volts": 1, "value": 0, "unit": "bar"}]}},
     "channels.p.calibration.points", "expected two points"),
    ({**GOOD, "faults": [{"kind": "melt"}]}, "channels.p.faults[0].kind", "unknown"),
    # a misspelt key of a sub-entry used to be dropped for the default without a word
    ({**GOOD, "range": {"min": 0, "max": 600, "unit": "bar", "sourse": "t"}},
     "channels.p.range.sourse", "unknown key (known: min, max, unit, source)"),
    ({**GOOD, "stuck": {"samples": 50, "tolerence": {"value": 1, "unit": "mV"}}},
     "channels.p.stuck.tolerence", "unknown key (known: samples, tolerance, source)"),
    ({**GOOD, "error_model": {"bias_fraction": 0.5, "noise_fractoin": 0.1}},
     "channels.p.error_model.noise_fractoin", "unknown key"),
    ({**GOOD, "calibration": {"ofset": {"value": 0.1, "unit": "V"}}},
     "channels.p.calibration.ofset", "unknown key (offset, gain, points, source)"),
    ({**GOOD, "response_time": {"value": 1, "unit": "ms", "defintion": "t90"}},
     "channels.p.response_time.defintion", "unknown key"),
    ({**GOOD, "faults": [{"kind": "offset", "valeu": 3}]}, "channels.p.faults[0].valeu",
     "unknown key"),
])
def test_broken_channel_entry_is_refused_naming_file_and_key(tmp_path, entry, key, problem):
    path = write_profile(tmp_path, {"p": entry})
    msg = refused(path)
    assert msg.startswith(f"{path}: {key}: "), msg
    assert problem in msg, msg


def test_broken_sensor_type_names_the_types_file(tmp_path):
    sensors, adcs = load_types(SENSORS_FILE)
    bad = dict(sensors["kuebler_d8"], range={"min": 1450, "max": 0, "unit": "mm"})
    tfile = tmp_path / "sensors.yaml"
    tfile.write_text(yaml.safe_dump({"sensors": {**sensors, "kuebler_d8": bad}, "adcs": adcs}))
    path = write_profile(tmp_path, {"x": {"sensor": "kuebler_d8", "adc": "ds1103_adc16",
                                          "unit": "m"}})
    msg = refused(path, sensors_path=tfile)
    assert msg.startswith(f"{tfile}: sensors.kuebler_d8.range: range inverted"), msg


def test_profile_local_sensor_type_is_used_and_blamed_on_the_profile(tmp_path):
    long_d8 = {"range": {"min": 0, "max": 2000, "unit": "mm"}, "output": {"min": 0, "max": 10,
               "unit": "V"}, "supply": {"value": 12, "unit": "V"},
               "accuracy": {"value": 0.2, "unit": "mm"}, "response_time": "none",
               "error_model": {"bias_fraction": 0.5, "noise_fraction": 0.1},
               "stuck": {"samples": 20, "tolerance": {"value": 0, "unit": "V"}}}
    ch_entry = {"x": {"sensor": "d8_2000", "adc": "ds1103_adc16", "unit": "m"}}
    path = write_profile(tmp_path, ch_entry, sensors={"d8_2000": long_d8})
    ch = build_channels_from_raw(yaml.safe_load(path.read_text()), path)["x"]
    assert ch.eng_max == pytest.approx(2.0) and ch.stuck_samples == 20
    broken = dict(long_d8, accuracy={"value": 0.2, "unit": "bar"})
    path = write_profile(tmp_path, ch_entry, sensors={"d8_2000": broken})
    msg = refused(path)
    assert msg.startswith(f"{path}: sensors.d8_2000.accuracy.unit: "), msg


def test_faults_from_the_profile_are_inserted_with_events(tmp_path):
    entry = {**GOOD, "faults": [{"kind": "offset", "value": {"value": 5, "unit": "bar"}},
                                {"kind": "open_wire"}]}
    path = write_profile(tmp_path, {"p": entry})
    ch = build_channels_from_raw(yaml.safe_load(path.read_text()), path)["p"]
    assert ch.faults == {"offset": 5e5, "open_wire": None}
    assert [e["kind"] for e in ch.events] == ["offset", "open_wire"]
    assert math.isnan(ch.from_counts(ch.to_counts(1e6, 1e-3))) and ch.last_code == "open_wire"


def test_drivers_alone_raise_channel_config_error_with_the_key():
    sensors, adcs = load_types(SENSORS_FILE)
    with pytest.raises(ChannelConfigError) as e:
        build_channel("p", {"sensor": "kobold_sen8600", "adc": "ds1103_adc16"}, sensors, adcs)
    assert e.value.key == "channels.p.unit" and e.value.problem == "missing"
    # without a units table drivers accept SI only, and say so
    with pytest.raises(ChannelConfigError, match="only SI units"):
        build_channel("p", GOOD, sensors, adcs)


def test_drivers_import_nothing_but_numpy_and_drivers():
    import ast
    from pathlib import Path
    import drivers
    for f in Path(drivers.__file__).parent.glob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for n in names:
                top = n.split(".")[0]
                assert top in ("numpy", "drivers", "math", "zlib", "collections", "typing",
                               "__future__"), f"{f.name} imports {n}"
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "open":
                pytest.fail(f"{f.name} opens a file")


def test_every_type_in_sensors_yaml_builds_and_cites_its_source():
    import hil.config.units as units
    sensors, adcs = load_types(SENSORS_FILE)
    si = {"Pa": "Pa", "m": "m", "rad/s": "rad/s", "N*m": "N*m", "W": "W"}
    for name, s in sensors.items():
        unit = units.dimension(s["range"]["unit"])
        adc = "converter_word16" if s["output"]["unit"] == "-" else "ds1103_adc16"
        ch = build_channel(name, {"sensor": name, "adc": adc, "unit": si[unit]}, sensors,
                           adcs, units)
        assert ch.eng_max > ch.eng_min
        for field in ("range", "output", "accuracy", "error_model", "stuck"):
            assert "source" in s[field], f"sensors.{name}.{field} has no source"
    for name, a in adcs.items():
        assert "source" in a["range"], f"adcs.{name}.range has no source"


def test_broken_adc_type_in_the_profile_is_blamed_on_the_profile(tmp_path):
    path = write_profile(tmp_path, {"p": {**GOOD, "adc": "my_adc"}},
                         adcs={"my_adc": {"bits": 0, "range": {"min": -10, "max": 10,
                                                               "unit": "V"}}})
    msg = refused(path)
    assert msg.startswith(f"{path}: adcs.my_adc.bits: "), msg
