"""The generic channel's forward and inverse paths: round trip, accuracy, quantisation, lag.

Channels are built from the real ``profiles/sensors.yaml`` (the data the rig profiles use),
with an entry-level override where a test needs a noise-free sensor.
"""

import math

import numpy as np
import pytest

import hil.config.units as units
from drivers import AnalogChannel, build_channel
from hil.config.channels import SENSORS_FILE, load_types

SENSORS, ADCS = load_types(SENSORS_FILE)


def make(sensor="kobold_sen8600", adc="ds1103_adc16", unit="Pa", adcs=ADCS, **over):
    entry = {"sensor": sensor, "adc": adc, "unit": unit, **over}
    return build_channel("ch", entry, SENSORS, adcs, units)


def exact(sensor="kobold_sen8600", adc="ds1103_adc16", unit="Pa", **over):
    """The same sensor and ADC without accuracy error, lag and ADC noise: the transfer."""
    acc_unit = SENSORS[sensor]["accuracy"]["unit"]
    quiet = {**ADCS, adc: {**ADCS[adc], "noise": "none"}}
    return make(sensor, adc, unit, adcs=quiet, accuracy={"value": 0, "unit": acc_unit},
                response_time="none", **over)


# ---------------------------------------------------------------- datasheet numbers
def test_kobold_and_kuebler_are_data_over_one_type():
    p = make()
    x = make("kuebler_d8", unit="m")
    assert type(p) is type(x) is AnalogChannel
    assert (p.eng_min, p.eng_max) == (0.0, 600e5)           # 0-600 bar
    assert (x.eng_min, x.eng_max) == (0.0, pytest.approx(1.45))  # 0-1450 mm
    assert (p.out_min, p.out_max) == (x.out_min, x.out_max) == (0.0, 10.0)
    assert p.supply == x.supply == 12.0
    assert p.accuracy == pytest.approx(3e5)                  # 3 bar
    assert x.accuracy == pytest.approx(1e-4)                 # 0.1 mm
    assert p.tau == pytest.approx(1e-3)                      # 1 ms, read as tau
    assert x.tau == 0.0                                      # not given: no lag


# ---------------------------------------------------------------- round trip
@pytest.mark.parametrize("sensor,unit,adc", [
    ("kobold_sen8600", "Pa", "ds1103_adc16"),
    ("kuebler_d8", "m", "daq_16bit_pm10v"),
    ("kobold_sen8600", "Pa", "daq_12bit_0_10v"),
    ("converter_speed", "rad/s", "converter_word16"),
])
def test_value_volts_counts_value_round_trip_within_resolution(sensor, unit, adc):
    ch = exact(sensor, adc, unit)
    resolution = ch.volts_per_count / ch.volts_per_unit
    span = ch.eng_max - ch.eng_min
    # stay one count inside the ends: a reading at the clip is flagged over_range on purpose
    xs = np.linspace(ch.eng_min + 2 * resolution, ch.eng_max - 2 * resolution, 997)
    for x in xs:
        v = ch.to_volts(x, 1e-3)
        assert ch.from_volts(v) == pytest.approx(x, abs=1e-9 * span)
        back = ch.from_counts(ch.to_counts(x, 1e-3))
        assert abs(back - x) <= 0.5 * resolution * (1 + 1e-9)


def test_round_trip_with_two_point_calibration():
    # an individual transmitter: 0 bar reads 0.05 V, 500 bar reads 8.40 V
    cal = {"points": [{"volts": 0.05, "value": 0, "unit": "bar"},
                      {"volts": 8.40, "value": 500, "unit": "bar"}], "source": "test"}
    ch = exact(calibration=cal)
    assert ch.from_volts(0.05) == pytest.approx(0.0, abs=1e-6)
    assert ch.from_volts(8.40) == pytest.approx(500e5, rel=1e-12)
    # the forward path simulates this transmitter, so forward then inverse is the identity
    for x in (10e5, 123e5, 450e5):
        v = ch.to_volts(x, 1e-3)
        assert v != pytest.approx(x / 60e5)       # not the ideal 0-10 V line
        assert ch.from_volts(v) == pytest.approx(x, rel=1e-12)
    # offset/gain form gives the same inverse
    ch2 = exact(calibration={"offset": {"value": ch.cal_offset, "unit": "V"},
                             "gain": {"value": ch.cal_gain, "unit": "-"}})
    assert ch2.from_volts(3.3) == pytest.approx(ch.from_volts(3.3), rel=1e-12)


def test_ratio_maps_the_fork_stroke_onto_the_draw_wire():
    ch = exact("kuebler_d8", unit="m", ratio={"value": 0.5, "unit": "-"})
    assert ch.eng_max == pytest.approx(2.9)
    assert ch.to_volts(1.82, 1e-3) == pytest.approx(10.0 * 0.91 / 1.45)
    assert make("kuebler_d8", unit="m", ratio={"value": 0.5, "unit": "-"}).accuracy \
        == pytest.approx(2e-4)


# ---------------------------------------------------------------- accuracy model
@pytest.mark.parametrize("sensor,unit,x", [("kobold_sen8600", "Pa", 200e5),
                                           ("kuebler_d8", "m", 0.7)])
def test_accuracy_within_datasheet_and_statistics_as_declared(sensor, unit, x):
    ch = make(sensor, unit=unit, response_time="none")
    a = ch.accuracy
    em = SENSORS[sensor]["error_model"]
    assert ch.bias_bound == pytest.approx(em["bias_fraction"] * a)
    assert ch.noise_sigma == pytest.approx(em["noise_fraction"] * a)
    n_seeds, n = 200, 2000
    biases, stds = [], []
    worst = 0.0
    for seed in range(n_seeds):
        ch.reset(seed)
        err = ch.from_volts_array(ch.to_volts_array(np.full(n, x), 1e-3)) - x
        worst = max(worst, float(np.max(np.abs(err))))
        # per seed: the mean error is the drawn bias, the spread the declared sigma
        assert err.mean() == pytest.approx(ch.bias, abs=5 * ch.noise_sigma / math.sqrt(n))
        biases.append(ch.bias)
        stds.append(err.std())
    assert worst <= a * (1 + 1e-9)                       # never outside the datasheet figure
    assert np.mean(stds) == pytest.approx(ch.noise_sigma, rel=0.02)
    b = np.asarray(biases)
    assert np.all(np.abs(b) <= ch.bias_bound)
    # bias ~ U(-B, B): mean 0, std B/sqrt(3)
    assert abs(b.mean()) < 4 * ch.bias_bound / math.sqrt(3) / math.sqrt(n_seeds)
    assert b.std() == pytest.approx(ch.bias_bound / math.sqrt(3), rel=0.15)


def test_accuracy_with_adc_stays_within_datasheet_plus_half_count_plus_adc_noise():
    ch = make(response_time="none")
    assert ch.adc_noise == pytest.approx(0.3e-3)            # sensors.yaml: ds1103_adc16
    half = (0.5 * ch.volts_per_count + 3 * ch.adc_noise) / ch.volts_per_unit
    for seed in range(20):
        ch.reset(seed)
        x = np.linspace(10e5, 590e5, 500)
        counts = np.array([ch.to_counts(v, 1e-3) for v in x])
        err = ch.from_counts_array(counts) - x
        assert np.max(np.abs(err)) <= ch.accuracy + half


def test_seeded_and_reproducible():
    a, b = make(), make()
    ra = [a.to_counts(300e5, 1e-3) for _ in range(100)]
    rb = [b.to_counts(300e5, 1e-3) for _ in range(100)]
    assert ra == rb
    a.reset(seed=99)
    assert [a.to_counts(300e5, 1e-3) for _ in range(100)] != ra
    a.reset(seed=99)
    r1 = [a.to_counts(300e5, 1e-3) for _ in range(100)]
    a.reset(seed=99)
    assert [a.to_counts(300e5, 1e-3) for _ in range(100)] == r1


def test_array_path_equals_scalar_path():
    x = np.concatenate((np.linspace(0, 400e5, 3000), np.full(6000, 250e5)))
    a, b = make(), make()
    va = a.to_volts_array(x, 1e-3)
    vb = np.array([b.to_volts(xi, 1e-3) for xi in x])
    np.testing.assert_array_equal(va, vb)
    assert len(set(va[3000:].tolist())) > 100        # the noise is really there
    # and counts the same as the scalar to_counts
    c, d = make(), make()
    np.testing.assert_array_equal(c.to_counts_array(x[:500], 1e-3),
                                  [d.to_counts(xi, 1e-3) for xi in x[:500]])


# ---------------------------------------------------------------- quantisation
@pytest.mark.parametrize("adc", ["ds1103_adc16", "daq_16bit_pm10v", "daq_12bit_0_10v"])
def test_quantisation_step_is_range_over_2_to_the_bits(adc):
    ch = exact(adc=adc)
    spec = ADCS[adc]
    step = (spec["range"]["max"] - spec["range"]["min"]) / 2 ** spec["bits"]
    assert ch.volts_per_count == step
    assert ch.counts_max == 2 ** spec["bits"] - 1
    # a fine volts ramp: every level of the counts is one step apart in volts
    v = np.linspace(1.0, 1.0 + 50 * step, 5001)
    n = ch.volts_to_counts_array(v)
    assert set(np.diff(n).tolist()) <= {0, 1}
    levels = ch.counts_to_volts_array(np.unique(n))
    np.testing.assert_allclose(np.diff(levels), step, rtol=1e-9)
    assert np.max(np.abs(ch.counts_to_volts_array(n) - v)) <= 0.5 * step * (1 + 1e-9)


def test_saturation_at_sensor_and_adc_ends():
    ch = exact()
    assert ch.to_volts(700e5, 1e-3) == 10.0             # the sensor saturates at 10 V
    assert ch.to_volts(-50e5, 1e-3) == 0.0
    assert ch.to_counts(700e5, 1e-3) == ch.counts_max   # +10 V is the ADC's top code
    assert ch.to_counts(1e9, 1e-3) == ch.counts_max
    assert math.isnan(ch.from_counts(ch.counts_max)) and ch.last_code == "over_range"
    assert ch.from_counts(ch.to_counts(0.0, 1e-3)) == 0.0   # 0 bar is a good reading
    # with the ADC's noise a saturated sensor still reads as over range, never a number
    noisy = make(accuracy={"value": 0, "unit": "bar"})
    codes = {noisy.classify(noisy.counts_to_volts_array([noisy.to_counts(700e5, 1e-3)])[0])
             for _ in range(2000)}
    assert codes == {"over_range"}


# ---------------------------------------------------------------- response time
@pytest.mark.parametrize("dt", [1e-5, 1e-3])
def test_step_response_has_the_declared_time_constant(dt):
    ch = make(accuracy={"value": 0, "unit": "bar"})
    tau = 1e-3                                   # Rudzki 2025 Table 2: 1 ms
    assert ch.tau == pytest.approx(tau)
    ch.to_volts(0.0, dt)                         # settled at 0
    step = 300e5
    t, y = [], []
    for i in range(1, int(round(5 * tau / dt)) + 1):
        y.append(ch.from_volts(ch.to_volts(step, dt)) / step)
        t.append(i * dt)
    t, y = np.array(t), np.array(y)
    np.testing.assert_allclose(y, 1 - np.exp(-t / tau), atol=1e-9)
    if dt < tau / 10:                            # the 63.2 % crossing is at t = tau
        t63 = np.interp(1 - math.exp(-1), y, t)
        assert t63 == pytest.approx(tau, rel=0.01)


def test_response_time_definitions():
    base = {"value": 1, "unit": "ms"}
    assert make(response_time={**base, "definition": "tau"}).tau == pytest.approx(1e-3)
    assert make(response_time={**base, "definition": "t90"}).tau == \
        pytest.approx(1e-3 / math.log(10))
    assert make(response_time={**base, "definition": "t10_90"}).tau == \
        pytest.approx(1e-3 / math.log(9))


def test_nan_input_is_not_a_number_downstream():
    ch = make()
    ch.to_volts(100e5, 1e-3)
    assert math.isnan(ch.to_volts(math.nan, 1e-3))
    assert ch.nan_inputs == 1
    assert ch.to_counts(math.nan, 1e-3) == 0          # -10 V: reads back as open wire
    assert math.isnan(ch.from_counts(0)) and ch.last_code == "open_wire"
    assert ch.from_volts(ch.to_volts(100e5, 1e-3)) == pytest.approx(100e5, abs=3e5)


def test_counts_scaling_matches_from_counts():
    ch = exact(calibration={"offset": {"value": 0.02, "unit": "V"},
                            "gain": {"value": 1.01, "unit": "-"}})
    scale, offset = ch.counts_scaling()
    for n in (33000, 40000, 50000, 65000):        # 0..10 V on the +-10 V ADC
        assert offset + scale * n == pytest.approx(ch.from_counts(n), rel=1e-12, abs=1e-6)
