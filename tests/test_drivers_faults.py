"""Fault insertion (each kind's effect and event) and input fault detection (each code)."""

import math

import numpy as np
import pytest

import hil.config.units as units
from drivers import FAULT_KINDS, Fault, build_channel, moving
from hil.config.channels import SENSORS_FILE, apply_faults, load_types, parse_fault
from hil.errors import HilError

SENSORS, ADCS = load_types(SENSORS_FILE)
DT = 1e-3


def make(sensor="kobold_sen8600", adc="ds1103_adc16", unit="Pa", name="p_cyl", **over):
    entry = {"sensor": sensor, "adc": adc, "unit": unit, "display_unit": "bar"
             if unit == "Pa" else unit, **over}
    return build_channel(name, entry, SENSORS, ADCS, units)


def record(ch, x):
    """Counts of a run, back to volts: what a DAQ record of the ECU's input looks like."""
    return ch.counts_to_volts_array([ch.to_counts(v, DT) for v in x])


def ramp(n=400, lo=50e5, hi=350e5):
    return np.linspace(lo, hi, n)


# ---------------------------------------------------------------- events
def test_insert_and_clear_are_events_for_the_logger():
    ch = make()
    ev = ch.insert_fault("offset", 5e5)
    assert ev == {"event": "fault_inserted", "channel": "p_cyl", "kind": "offset", "value": 5e5}
    ev2 = ch.clear_fault("offset")
    assert ev2 == {"event": "fault_removed", "channel": "p_cyl", "kind": "offset", "value": 5e5}
    assert ch.events == [ev, ev2]
    assert ch.faults == {}
    with pytest.raises(ValueError, match="not active"):
        ch.clear_fault("offset")
    with pytest.raises(ValueError, match="unknown fault kind"):
        ch.insert_fault("melt")
    with pytest.raises(ValueError, match="needs a finite value"):
        ch.insert_fault("gain")
    with pytest.raises(ValueError, match="takes no value"):
        ch.insert_fault("short", 1.0)
    assert set(FAULT_KINDS) == {"stuck", "offset", "gain", "noise", "open_wire", "short",
                                "delay"}


def test_fault_off_gives_the_nominal_signal_bit_for_bit():
    a, b = make(), make()
    x = ramp()
    ra = [a.to_counts(v, DT) for v in x]
    b.insert_fault("offset", 20e5)
    b.clear_fault("offset")
    assert [b.to_counts(v, DT) for v in x] == ra


# ---------------------------------------------------------------- effects and codes
def test_offset_shifts_the_reading_and_a_large_one_reads_over_range():
    nominal, faulted = make(), make()
    faulted.insert_fault("offset", 20e5)
    x = np.full(500, 200e5)
    d = faulted.from_volts_array(record(faulted, x)) - nominal.from_volts_array(
        record(nominal, x))
    assert np.mean(d) == pytest.approx(20e5, abs=0.02e5)
    assert nominal.detect(record(nominal, x)) == faulted.detect(record(faulted, x)) == []
    big = make()
    big.insert_fault("offset", 500e5)
    assert [f.code for f in big.detect(record(big, x))] == ["over_range"]


def test_gain_scales_the_reading_and_saturation_is_flagged():
    nominal, faulted = make(), make()
    faulted.insert_fault("gain", 1.05)
    x = np.full(500, 200e5)
    r = faulted.from_volts_array(record(faulted, x)) / nominal.from_volts_array(
        record(nominal, x))
    assert np.mean(r) == pytest.approx(1.05, abs=1e-3)
    faulted.reset()
    v = record(faulted, np.full(100, 590e5))          # 1.05 * 590 bar > 600 bar
    assert faulted.detect(v) == [Fault("over_range", 0, 100)]
    assert np.all(np.isnan(faulted.from_volts_array(v)))


def test_noise_adds_the_declared_sigma():
    nominal, faulted = make(), make()
    sigma = 2e5
    faulted.insert_fault("noise", sigma)
    x = np.full(20000, 300e5)
    s0 = nominal.from_volts_array(record(nominal, x)).std()
    s1 = faulted.from_volts_array(record(faulted, x)).std()
    assert math.sqrt(s1 ** 2 - s0 ** 2) == pytest.approx(sigma, rel=0.03)


def test_delay_shifts_the_signal_by_the_declared_time():
    ch = make(accuracy={"value": 0, "unit": "bar"}, response_time="none")
    delay = 0.025
    ch.insert_fault("delay", delay)
    x = ramp(200)
    y = ch.from_volts_array(ch.to_volts_array(x, DT))
    k = int(round(delay / DT))
    np.testing.assert_allclose(y[k:], x[:-k], rtol=1e-12)
    assert np.all(y[:k] == y[0])                       # before any history: held
    ch.clear_fault("delay")
    assert ch.from_volts(ch.to_volts(123e5, DT)) == pytest.approx(123e5)


def test_stuck_holds_the_output_and_is_detected_while_others_move():
    ch = make()
    x = ramp(300)
    v1 = record(ch, x[:100])
    held = ch.to_volts(x[100], DT)                   # the sensor's output when inserted
    ch.insert_fault("stuck")
    assert all(ch.to_volts(xi, DT) == held for xi in x[100:150])
    v2 = record(ch, x[150:])                         # through the DAQ: held + its noise
    assert np.max(np.abs(v2 - held)) <= 3 * ch.adc_noise + ch.volts_per_count
    v = np.concatenate((v1, v2))
    others = np.ones(v.size, dtype=bool)
    faults = ch.detect(v, others_moving=others)
    assert len(faults) == 1 and faults[0].code == "stuck"
    assert faults[0].i_start in (99, 100) and faults[0].i_end == 250
    values, _ = ch.inverse(v, others_moving=others)
    assert np.all(np.isnan(values[100:])) and not np.any(np.isnan(values[:99]))
    # the same flat run while nothing else moves is not called stuck
    assert ch.detect(v, others_moving=np.zeros(v.size, dtype=bool)) == []
    # stuck at a given value
    ch.clear_fault("stuck")
    ch.insert_fault("stuck", 100e5)
    assert ch.from_volts(ch.to_volts(400e5, DT)) == pytest.approx(100e5)


@pytest.mark.parametrize("sensor,unit,x", [("kobold_sen8600", "Pa", 150e5),
                                           ("kuebler_d8", "m", 0.4)])
def test_a_live_sensor_at_constant_value_is_not_stuck(sensor, unit, x):
    for seed in range(5):
        ch = make(sensor, unit=unit, seed=seed)
        v = record(ch, np.full(5000, x))
        assert ch.detect(v, others_moving=np.ones(v.size, dtype=bool)) == []


def test_a_frozen_record_is_stuck_on_every_sensor_type():
    for sensor, unit, adc in [("kobold_sen8600", "Pa", "ds1103_adc16"),
                              ("kuebler_d8", "m", "daq_16bit_pm10v"),
                              ("converter_torque", "N*m", "converter_word16")]:
        ch = make(sensor, adc, unit)
        v = ch.to_volts_array(np.linspace(0.1, 0.5, 200) * ch.eng_max, DT)
        v[120:] = v[119]                      # e.g. a sensor node that stopped updating
        assert ch.detect(v) == [Fault("stuck", 119, 200)], sensor


def test_open_wire_reads_the_bias_and_is_detected():
    ch = make()
    x = ramp(300)
    before = record(ch, x[:100])
    ch.insert_fault("open_wire")
    during = record(ch, x[100:200])
    ch.clear_fault("open_wire")
    after = record(ch, x[200:])
    v = np.concatenate((before, during, after))
    assert np.all(np.abs(v[100:200] + 1.0) <= 3 * ch.adc_noise + ch.volts_per_count)
    assert ch.detect(v) == [Fault("open_wire", 100, 200)]
    assert math.isnan(ch.from_volts(v[150])) and ch.last_code == "open_wire"
    assert not math.isnan(ch.from_volts(v[250])) and ch.last_code is None


def test_short_reads_the_supply_saturates_the_adc_and_is_over_range():
    ch = make()
    ch.insert_fault("short")
    assert ch.to_volts(100e5, DT) == 12.0                 # short to the 12 V supply
    assert ch.to_counts(100e5, DT) == ch.counts_max       # the +-10 V ADC saturates
    assert math.isnan(ch.from_counts(ch.counts_max)) and ch.last_code == "over_range"
    v = record(ch, ramp(50))
    assert ch.detect(v) == [Fault("over_range", 0, 50)]


def test_nan_code_and_priority():
    ch = make()
    v = record(ch, ramp(100))
    v[10:15] = np.nan
    v[40:45] = -2.0
    v[70:72] = 10.0
    assert ch.detect(v) == [Fault("nan", 10, 15), Fault("open_wire", 40, 45),
                            Fault("over_range", 70, 72)]
    x = ch.from_volts_array(v)
    assert np.isnan(x[10:15]).all() and np.isnan(x[40:45]).all() and np.isnan(x[70:72]).all()
    assert np.isfinite(np.delete(x, np.r_[10:15, 40:45, 70:72])).all()


def test_digital_converter_signal_has_no_wire_and_flags_both_ends():
    sp = make("converter_speed", "converter_word16", "rad/s", name="speed")
    with pytest.raises(ValueError, match="no wire"):
        sp.insert_fault("open_wire")
    with pytest.raises(ValueError, match="no supply"):
        sp.insert_fault("short")
    v = sp.to_volts_array(np.array([0.0, 300.0, -600.0, 600.0]), 1.0)   # settled each step
    codes = [sp.classify(x) for x in v]
    assert codes == [None, None, "over_range", "over_range"]


def test_moving_helper_builds_others_moving():
    a = np.array([1.0, 1.0, 2.0, 2.0, 2.0])
    b = np.array([0.0, 0.0, 0.0, 0.0, 5.0])
    np.testing.assert_array_equal(moving([a, b]), [False, False, True, False, True])


# ---------------------------------------------------------------- command line strings
@pytest.fixture
def chans():
    return {"p_cyl": make(), "x_fork": make("kuebler_d8", unit="m", name="x_fork",
                                            display_unit="mm"),
            "speed": make("converter_speed", "converter_word16", "rad/s", name="speed",
                          display_unit="rpm")}


def test_parse_fault_strings(chans):
    assert parse_fault("p_cyl:offset=5", chans) == ("p_cyl", "offset", 5e5, False)   # bar
    assert parse_fault("p_cyl:offset=-0.5MPa", chans) == ("p_cyl", "offset", -5e5, False)
    assert parse_fault("x_fork:noise=2", chans)[2] == pytest.approx(2e-3)          # mm
    assert parse_fault("x_fork:delay=20ms", chans)[2] == pytest.approx(0.02)
    assert parse_fault("x_fork:delay=0.1", chans)[2] == pytest.approx(0.1)         # s
    assert parse_fault("p_cyl:gain=1.05", chans)[2] == pytest.approx(1.05)
    assert parse_fault("speed:stuck=1500", chans)[2] == pytest.approx(1500 * math.pi / 30)
    assert parse_fault("p_cyl:open_wire", chans) == ("p_cyl", "open_wire", None, False)
    assert parse_fault("p_cyl:offset=off", chans) == ("p_cyl", "offset", None, True)


@pytest.mark.parametrize("text,problem", [
    ("p_cyl", "expected CH:KIND"),
    ("p_xx:offset=1", "unknown channel 'p_xx'"),
    ("p_cyl:melt", "unknown fault kind 'melt'"),
    ("p_cyl:offset=abc", "not a number"),
    ("p_cyl:offset=5mm", "expected a unit of Pa"),
    ("speed:open_wire", "no wire"),
    ("p_cyl:gain", "needs a finite value"),
])
def test_bad_fault_strings_are_one_line(chans, text, problem):
    with pytest.raises(HilError) as e:
        apply_faults(chans, [text])
    msg = str(e.value)
    assert msg.startswith(f"--fault: {text}: ") and problem in msg and "\n" not in msg


def test_apply_faults_inserts_and_removes(chans):
    evs = apply_faults(chans, ["p_cyl:offset=5", "x_fork:open_wire", "p_cyl:offset=off"])
    assert [(e["event"], e["channel"], e["kind"]) for e in evs] == [
        ("fault_inserted", "p_cyl", "offset"), ("fault_inserted", "x_fork", "open_wire"),
        ("fault_removed", "p_cyl", "offset")]
    assert chans["x_fork"].faults == {"open_wire": None} and chans["p_cyl"].faults == {}
