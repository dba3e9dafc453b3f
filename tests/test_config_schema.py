"""The checked profile sections (hil.config.schema) and the one quantity reader: every bad
value fails when the profile loads, as one line naming the file and the dotted place; a value
in another unit lands in SI; YAML exponent numbers without a dot are numbers."""

import copy
import math

import pytest
import yaml

from hil.profiles import PROFILE_DIR, ProfileError, load_profile
from hil.config.quantity import quantity
from hil.config.schema import BridgeSection, LoggingSection
from hil.config.yamlfile import parse_yaml, read_yaml
from hil.errors import HilError


@pytest.fixture(scope="module")
def raws():
    return {n: read_yaml(PROFILE_DIR / f"{n}.yaml") for n in ("forklift", "wheel_loader")}


def _write(tmp_path, raw, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def _edit(raws, rig, edit):
    raw = copy.deepcopy(raws[rig])
    edit(raw)
    return raw


def _refused(tmp_path, raw) -> str:
    p = _write(tmp_path, raw)
    with pytest.raises(ProfileError) as e:
        load_profile(p)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: "), msg
    return msg[len(f"{p}: "):]


# ------------------------------------------------------------------ shipped profiles
def test_shipped_profiles_load_with_their_sections_in_si():
    fl = load_profile("forklift")
    assert fl.bridge.period_s == 1e-3 and fl.bridge.spin_s == pytest.approx(500e-6)
    assert fl.bridge.watchdog_cycles == 50 and fl.bridge.bitrate == 1_000_000
    assert fl.bridge.bus["interface"] == "udp_multicast" and set(fl.bridge.frames) == \
        {"FL_Cmd", "FL_Drive", "FL_Sensors"}
    assert fl.controller is fl.bridge.controller
    assert fl.controller.speed_max == pytest.approx(3000 * 2 * math.pi / 60)   # 3000 rpm
    assert fl.controller.tolerance == pytest.approx(0.005)                      # 5 mm
    assert fl.controller.top is None                                            # a WL key
    assert fl.logging == LoggingSection(state_rate_hz=1000.0, chunk_s=1.0)
    assert fl.solver.dt_s == pytest.approx(31.25e-6) == fl.dt
    assert fl.variants["cfm112m"]["pmsm.Lsd"] == pytest.approx(0.31e-3)        # 0.31 mH
    wl = load_profile("wheel_loader")
    assert wl.defaults == {"pump_cmd": pytest.approx(34 / 64)}
    assert wl.controller.still_speed == pytest.approx(0.002)                   # 2 mm/s
    assert wl.controller.openings["S3"] == {"valve": 0.5, "pump": 0.1953}
    assert wl.sensor_effects == {} and wl.variants == {}


def test_a_variant_applies_its_si_values(raws):
    fl = load_profile("forklift")
    v = fl.variant("cfm112m")
    assert v.values["pmsm.Rs"] == 0.193 and fl.values["pmsm.Rs"] == 0.54
    assert v.values["pmsm.Jm"] == 0.00882 and "variants.cfm112m" in v.sources["pmsm.Jm"]
    with pytest.raises(ProfileError, match=r"variants\.cfm999: no such variant \(have cfm112m\)"):
        fl.variant("cfm999")


# ------------------------------------------------------------------ units into SI
def test_a_value_in_another_unit_lands_in_si(tmp_path, raws):
    from hil.runtime.spec import RunSpec

    def edit(r):
        r["bridge"]["period"] = {"value": 1000, "unit": "us", "source": "t"}
        r["bridge"]["lockstep_timeout"] = {"value": 150, "unit": "ms", "source": "t"}
        r["bridge"]["controller"]["hold"] = {"value": 1500, "unit": "ms", "source": "t"}
        r["bridge"]["controller"]["speed_max"] = {"value": 100, "unit": "rad/s", "source": "t"}
        r["logging"]["chunk_seconds"] = {"value": 250, "unit": "ms", "source": "t"}
        r["logging"]["state_rate"] = 500                    # a bare number: SI (Hz)
        r["bridge"]["controller"]["idle"] = 0.25            # a bare number: SI (s)
    prof = load_profile(_write(tmp_path, _edit(raws, "forklift", edit)))
    assert prof.bridge.period_s == pytest.approx(1e-3)
    cfg = RunSpec.from_section(prof.bridge)
    assert cfg.period_ns == 1_000_000                       # 1000 us == 1 ms exactly
    assert cfg.lockstep_timeout_s == pytest.approx(0.15)
    assert cfg.lockstep_idle_s == pytest.approx(0.015)
    assert prof.controller.hold == pytest.approx(1.5)
    assert prof.controller.speed_max == 100.0 and prof.controller.idle == 0.25
    assert prof.logging.chunk_s == pytest.approx(0.25) and prof.logging.state_rate_hz == 500.0


def test_a_raw_bridge_mapping_gets_the_section_defaults():
    b = BridgeSection.parse({"spin": {"value": 0.3, "unit": "ms"}}, "x.yaml")
    assert b.spin_s == pytest.approx(300e-6)
    assert (b.period_s, b.watchdog_cycles, b.resume_frames, b.counter_max_delta, b.bitrate,
            b.bus_io, b.frames) == (1e-3, 50, 2, 1, 500000, "thread", None)
    assert b.controller.hold is None


# ------------------------------------------------------------------ bad values, per section
def _set(path, value):
    def edit(r):
        node = r
        for k in path[:-1]:
            node = node.setdefault(k, {})
        node[path[-1]] = value
    return edit


def _drop(path):
    def edit(r):
        node = r
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
    return edit


BAD = [
    # bridge:
    ("forklift", _set(["bridge", "period"], {"value": 1, "unit": "bar", "source": "t"}),
     "bridge.period.unit: 'bar' is Pa, expected a unit of s"),
    ("forklift", _set(["bridge", "period"], {"value": 0, "unit": "ms", "source": "t"}),
     "bridge.period: 0 s must be > 0"),
    ("forklift", _set(["bridge", "spin"], {"value": "fast", "unit": "us"}),
     "bridge.spin.value: 'fast' is not a finite number"),
    ("forklift", _set(["bridge", "lockstep_timeout"], 0.2),
     "bridge.lockstep_timeout: expected {value, unit}, got 0.2"),
    ("forklift", _set(["bridge", "watchdog_cycles"], 0),
     "bridge.watchdog_cycles: 0 must be an integer 1..10000000 (cycles)"),
    ("forklift", _set(["bridge", "counter_max_delta"], 16),
     "bridge.counter_max_delta: 16 must be an integer 1..15"),
    ("forklift", _set(["bridge", "bitrate"], "1M"),
     "bridge.bitrate: '1M' must be an integer 1..100000000 (bit/s)"),
    ("forklift", _set(["bridge", "receive_buffer"], -1),
     "bridge.receive_buffer: -1 must be an integer"),
    ("forklift", _set(["bridge", "bus_io"], "interrupt"),
     "bridge.bus_io: 'interrupt' must be 'thread' or 'cycle'"),
    ("forklift", _set(["bridge", "perod"], {"value": 1, "unit": "ms"}),
     "bridge.perod: unknown key (did you mean 'period'?)"),
    ("forklift", _set(["bridge", "frames"], ["FL_Cmd"]),
     "bridge.frames: expected a mapping of frame name -> spec"),
    ("forklift", _set(["bridge", "frames", "FL_Cmd"], 256),
     "bridge.frames.FL_Cmd: expected a frame spec"),
    ("forklift", _set(["bridge", "bus"], "vcan0"),
     "bridge.bus: expected a mapping {interface, channel, options...}"),
    # bridge.controller:
    ("forklift", _set(["bridge", "controller", "hold"], {"value": 2, "unit": "m"}),
     "bridge.controller.hold.unit: 'm' is m, expected a unit of s"),
    ("forklift", _set(["bridge", "controller", "holdd"], {"value": 2, "unit": "s"}),
     "bridge.controller.holdd: unknown key (did you mean 'hold'?)"),
    ("forklift", _set(["bridge", "controller", "speed_max"], {"value": -5, "unit": "rpm"}),
     "bridge.controller.speed_max: -0.523599 rad/s must be > 0"),
    ("forklift", _set(["bridge", "controller", "cycle"], 3),
     "bridge.controller.cycle: 3 must be a name"),
    ("wheel_loader", _set(["bridge", "controller", "openings", "S1", "valve"], 1.5),
     "bridge.controller.openings.S1.valve: 1.5 is outside 0..1"),
    ("wheel_loader", _set(["bridge", "controller", "openings", "S1", "pmp"], 0.5),
     "bridge.controller.openings.S1.pmp: unknown key (did you mean 'pump'?)"),
    # logging:
    ("forklift", _set(["logging", "state_rate"], {"value": -5, "unit": "Hz"}),
     "logging.state_rate: -5 1/s must be > 0"),
    ("forklift", _set(["logging", "state_rate"], {"value": 5, "unit": "ms"}),
     "logging.state_rate.unit: 'ms' is s, expected a unit of 1/s"),
    ("forklift", _set(["logging", "chunk_second"], 1),
     "logging.chunk_second: unknown key (did you mean 'chunk_seconds'?)"),
    ("forklift", _set(["logging", "chunk_seconds"], "1 s"),
     "logging.chunk_seconds: expected {value, unit} or a number, got '1 s'"),
    ("forklift", _set(["logging"], [1000, 1]), "logging: expected a mapping"),
    # solver:
    ("forklift", _set(["solver", "dt"], {"value": 20, "unit": "um", "source": "t"}),
     "solver.dt.unit: 'um' is m, expected a unit of s"),
    ("forklift", _set(["solver", "dtt"], {"value": 20, "unit": "us", "source": "t"}),
     "solver.dtt: unknown key (did you mean 'dt'?)"),
    ("forklift", _drop(["solver", "dt", "source"]), "solver.dt.source: missing"),
    # defaults:
    ("wheel_loader", _set(["defaults", "pump_speed"], {"value": 1, "unit": "-", "source": "t"}),
     "defaults.pump_speed: not a command of rig 'wheel_loader' (did you mean 'pump_cmd'?)"),
    ("wheel_loader", _set(["defaults", "pump_cmd"], {"value": 1, "unit": "bar", "source": "t"}),
     "defaults.pump_cmd.unit: 'bar' is Pa, expected a unit of -"),
    ("wheel_loader", _set(["defaults"], [0.5]), "defaults: expected a mapping"),
    # variants:
    ("forklift", _set(["variants", "cfm112m", "pmsm.Rss"], {"value": 1, "unit": "ohm"}),
     "variants.cfm112m.pmsm.Rss: unknown key (did you mean 'pmsm.Rs'?)"),
    ("forklift", _set(["variants", "cfm112m", "pmsm.Rs"], {"value": 1, "unit": "bar"}),
     "variants.cfm112m.pmsm.Rs.unit: 'bar' is Pa, expected a unit of ohm"),
    ("forklift", _set(["variants", "cfm112m", "pmsm.Rs"], {"value": -1, "unit": "ohm"}),
     "variants.cfm112m.pmsm.Rs: value -1 ohm must be > 0"),
    ("forklift", _set(["variants", "big"], 3), "variants.big: expected a mapping"),
    # sensor_effects (the wheel loader does not declare its own):
    ("wheel_loader", _set(["sensor_effects"], {"sensor_ofset": "none"}),
     "sensor_effects.sensor_ofset: unknown key (did you mean 'sensor_offset'?)"),
    ("wheel_loader", _set(["sensor_effects"], {"sensor_offset": {"p9": {"offset": {
        "value": 1, "unit": "bar", "source": "t"}}}}),
     "sensor_effects.sensor_offset.p9.offset: unknown parameter"),
    ("wheel_loader", _set(["sensor_effects"], {"sensor_offset": {"p1": {"offset": {
        "value": 1, "unit": "mm", "source": "t"}}}}),
     "sensor_effects.sensor_offset.p1.offset.unit: 'mm' is m, expected a unit of Pa"),
    ("wheel_loader", _set(["sensor_effects"], {"sensor_lag": {"p1": {"tau": {
        "value": 1, "unit": "ms"}}}}),
     "sensor_effects.sensor_lag.p1.tau.source: missing"),
    # channels: (the accuracy; the rest of an entry is the drivers')
    ("forklift", _set(["channels", "x_fork", "accuracy"], {"value": 0.1, "unit": "bar"}),
     "channels.x_fork.accuracy.unit: 'bar' is Pa, expected a unit of m"),
    ("forklift", _set(["channels", "x_fork", "accuracy"], {"value": 0, "unit": "mm"}),
     "channels.x_fork.accuracy: 0 must be > 0"),
    # params and the top level:
    ("forklift", _set(["params", "pmsm", "Rs", "tunable"], "yes"),
     "params.pmsm.Rs.tunable: 'yes' must be true or false"),
    ("forklift", _set(["params", "pmsm", "Rs", "bounds"], [1.0, 0.1]),
     "params.pmsm.Rs.bounds: [1.0, 0.1] must be [min, max] with min < max"),
    ("forklift", _set(["params", "pmsm", "Rss"], {"value": 1, "unit": "ohm", "source": "t"}),
     "params.pmsm.Rss: unknown parameter of rig 'forklift' (did you mean 'pmsm.Rs'?)"),
    ("forklift", _set(["bridgee"], {}), "bridgee: unknown key (did you mean 'bridge'?)"),
    # every key of every section (a misspelt one used to be dropped without a word):
    # bridge.frames, checked by the schema (hil.config.schema.FrameSpec) as every section
    ("forklift", _set(["bridge", "frames", "FL_Cmd", "signals", "speed_ref", "scael"], 0.02),
     "bridge.frames.FL_Cmd.signals.speed_ref.scael: unknown key (did you mean 'scale'?)"),
    ("forklift", _set(["bridge", "frames", "FL_Cmd", "cycle_sm"], 1),
     "bridge.frames.FL_Cmd.cycle_sm: unknown key (did you mean 'cycle_ms'?)"),
    ("forklift", _set(["bridge", "frames", "FL_Cmd", "dlc"], 9),
     "bridge.frames.FL_Cmd.dlc: 9 must be an integer 1..8 (bytes)"),
    ("forklift", _drop(["bridge", "frames", "FL_Sensors", "signals", "tick", "length"]),
     "bridge.frames.FL_Sensors.signals.tick.length: missing (bits)"),
    ("forklift", _set(["bridge", "frames", "FL_Sensors", "signals", "tick", "channel"], "p_cyl"),
     "bridge.frames.FL_Sensors.signals.tick: give exactly one of input, output, channel, role"),
    ("forklift", _set(["bridge", "frames", "FL_Sensors", "signals", "tick", "role"], "tik"),
     "bridge.frames.FL_Sensors.signals.tick.role: 'tik' must be 'tick' or 'state'"),
    # a quantity's keys, a channel's calibration
    ("forklift", _set(["params", "pmsm", "Rs", "sourse"], "t"),
     "params.pmsm.Rs.sourse: unknown key (a quantity is {value, unit, source, tunable, bounds})"),
    ("forklift", _set(["channels", "p_cyl", "calibration", "gian"], {"value": 1, "unit": "-"}),
     "channels.p_cyl.calibration.gian: unknown key (offset, gain, points, source)"),
]


@pytest.mark.parametrize("rig, edit, expected", BAD,
                         ids=[f"{i:02d}-{b[2].split(':')[0]}" for i, b in enumerate(BAD)])
def test_a_bad_value_fails_at_load_naming_file_and_place(tmp_path, raws, rig, edit, expected):
    msg = _refused(tmp_path, _edit(raws, rig, edit))
    assert msg.startswith(expected), msg


def test_the_controller_section_is_checked_at_load(tmp_path, raws):
    """The ECU side (hil controller) loads the same checked profile (with the rig's
    numba-free spec, tests/test_rig_contract.py): its bridge.controller section fails at
    load, not when the cycle first reads it."""
    raw = _edit(raws, "forklift", _set(["bridge", "controller", "idle"], {"value": -1,
                                                                          "unit": "s"}))
    p = _write(tmp_path, raw)
    with pytest.raises(ProfileError, match=rf"^{p}: bridge\.controller\.idle: -1 s must be >= 0 s$"):
        load_profile(p)
    ok = load_profile("wheel_loader")
    assert ok.bridge.controller.top == pytest.approx(0.65)


def test_tunable_bounds_are_read_in_the_leaf_unit(tmp_path, raws):
    from hil.analysis.calibrate import tunables

    def edit(r):
        r["params"]["pmsm"]["Lsd"].update(tunable=True, bounds=[0.2, 0.6])     # mH
    prof = load_profile(_write(tmp_path, _edit(raws, "forklift", edit)))
    assert prof.tunables == {"pmsm.Lsd": (pytest.approx(0.2e-3), pytest.approx(0.6e-3))}
    (fp,) = tunables(prof)
    assert (fp.name, fp.lo, fp.hi) == ("pmsm.Lsd", pytest.approx(0.2e-3), pytest.approx(0.6e-3))


def test_sensor_effects_reach_the_values_through_calibrate(tmp_path, raws):
    from hil.analysis.calibrate import read_sensor_effects
    raw = _edit(raws, "wheel_loader", _set(["sensor_effects"], {
        "sensor_offset": {"p3": {"offset": {"value": 2, "unit": "bar", "source": "t"}}},
        "sensor_lag": "none"}))
    prof = load_profile(_write(tmp_path, raw))
    assert prof.sensor_effects == {"effects.sensor_offset.on": 1.0,
                                   "effects.sensor_offset.p3.offset": 2e5}
    got = read_sensor_effects(prof)
    assert got.values["effects.sensor_offset.p3.offset"] == 2e5
    assert "effects.sensor_offset.p3.offset" not in prof.values      # the original untouched


def test_channel_accuracy_in_si_for_the_fit(tmp_path, raws):
    raw = _edit(raws, "forklift", _set(["channels", "x_fork", "accuracy"],
                                       {"value": 0.5, "unit": "mm"}))
    prof = load_profile(_write(tmp_path, raw))
    assert prof.channel_accuracy["x_fork"] == pytest.approx(5e-4)
    assert "x_fork" not in load_profile("forklift").channel_accuracy   # the sensor type's


# ------------------------------------------------------------------ YAML numbers
def test_yaml_exponents_without_dot_or_sign_are_numbers():
    doc = parse_yaml("a: 1e308\nb: 9.2e2\nc: -2E-5\nd: .5e3\ne: 1.5e3\nf: 1e\ng: 12\nh: 1.0e-12\n")
    assert doc == {"a": 1e308, "b": 920.0, "c": -2e-5, "d": 500.0, "e": 1500.0, "f": "1e",
                   "g": 12, "h": 1e-12}
    assert isinstance(doc["g"], int) and isinstance(doc["b"], float)
    assert quantity(parse_yaml("{value: 9.2e2, unit: kg}"), "f", "p", "kg") == 920.0


def test_a_profile_may_write_9_2e2(tmp_path):
    text = (PROFILE_DIR / "forklift.yaml").read_text()
    old = "payload: {value: 920, unit: kg,"
    assert old in text
    p = tmp_path / "fl.yaml"
    p.write_text(text.replace(old, "payload: {value: 9.2e2, unit: kg,"))
    assert load_profile(p).values["load.payload"] == 920.0


def test_quantity_reader_one_line_errors():
    with pytest.raises(HilError, match=r"^f\.yaml: a\.b\.unit: unknown unit 'furlong'$"):
        quantity({"value": 1, "unit": "furlong"}, "f.yaml", "a.b")
    with pytest.raises(HilError, match=r"^f\.yaml: a\.b\.value: nan is not a finite number$"):
        quantity({"value": float("nan"), "unit": "m"}, "f.yaml", "a.b")
    with pytest.raises(HilError, match=r"^f\.yaml: a\.b\.value: True is not a finite number$"):
        quantity({"value": True, "unit": "m"}, "f.yaml", "a.b")
    with pytest.raises(HilError, match=r"^f\.yaml: a\.b: expected \{value, unit\}, got 3$"):
        quantity(3, "f.yaml", "a.b", "m")
    assert quantity(3, "f.yaml", "a.b", "m", bare="mm") == pytest.approx(3e-3)
    assert quantity({"value": 20, "unit": "degC"}, "f", "t", "K") == pytest.approx(293.15)


@pytest.mark.parametrize("rig, edit, place", [
    ("forklift", lambda r: r["channels"]["p_cyl"].__setitem__("sensor", "nosuch"), "channels.p_cyl"),
    ("forklift", lambda r: r["channels"]["x_fork"].__setitem__("encoding", "hex"), "channels.x_fork"),
    ("wheel_loader", lambda r: r["channels"]["p3"].__setitem__("adc", "nosuch"), "channels.p3"),
])
def test_a_broken_transducer_channel_fails_at_load(tmp_path, raws, edit, rig, place):
    """The channels: section is built by the drivers when the profile loads (not first when
    the bridge or a session needs it): a channel naming no sensor type, an unknown encoding
    or ADC is one line naming the channel."""
    msg = _refused(tmp_path, _edit(raws, rig, edit))
    assert place in msg


def test_an_accuracy_only_channels_section_loads(tmp_path, raws):
    """A rig with no transducer models gives each channel's accuracy only: it loads, and the
    accuracy lands in SI."""
    raw = copy.deepcopy(raws["forklift"])
    raw["channels"] = {"p_cyl": {"accuracy": {"value": 3, "unit": "bar"}}}
    raw.get("bridge", {}).pop("frames", None)
    prof = load_profile(_write(tmp_path, raw))
    assert prof.channel_accuracy["p_cyl"] == pytest.approx(3e5)


@pytest.mark.parametrize("edit, expected", [
    (lambda d: d.update(request_id=0x800), "diagnostics.request_id: 2048 must be an integer 0..2047"),
    (lambda d: d.update(response_id=0x7E0), "diagnostics.response_id: 0x7E0 is also the request_id"),
    (lambda d: d.pop("description"), "diagnostics.description: missing"),
    (lambda d: d.update(stmin={"value": 200, "unit": "ms"}), "diagnostics.stmin: "),
    (lambda d: d.update(reqest_id=1), "diagnostics.reqest_id: unknown key (did you mean 'request_id'?)"),
])
def test_the_diagnostics_section_is_checked_at_load(tmp_path, raws, edit, expected):
    """``diagnostics:`` (UDS ids, docs/diagnostics.md): a bad id, two equal ids, no
    description, an STmin ISO-TP cannot carry, a misspelt key."""
    raw = copy.deepcopy(raws["forklift"])
    edit(raw["diagnostics"])
    msg = _refused(tmp_path, raw)
    assert msg.startswith(expected), msg
    ok = load_profile("forklift").diagnostics
    assert (ok.request_id, ok.response_id, ok.functional_id) == (0x7E0, 0x7E8, 0x7DF)
    assert load_profile("wheel_loader").diagnostics is None
