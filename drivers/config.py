"""Build an :class:`~drivers.channel.AnalogChannel` from plain dicts (the profile's data).

drivers/ reads no file: the hil side loads ``profiles/sensors.yaml`` and the profile and hands
the dicts here. Layout (see ``profiles/sensors.yaml`` for the real entries)::

    sensors:                                 # sensor types
      kobold_sen8600:
        range: {min: 0, max: 600, unit: bar}
        output: {min: 0, max: 10, unit: V}
        supply: {value: 12, unit: V}         # or none (a digital signal: no wire)
        accuracy: {value: 3, unit: bar}
        response_time: {value: 1, unit: ms, definition: tau}   # tau | t63 | t90 | t10_90
        error_model: {bias_fraction: 0.6, noise_fraction: 0.08}
        stuck: {samples: 50, tolerance: {value: 0, unit: V}}     # stuck detection
        source: "..."
    adcs:                                    # digitisers (DAQ input, sensor node, fieldbus)
      ds1103_adc16:
        bits: 16
        range: {min: -10, max: 10, unit: V}
        noise: {value: 0.3, unit: mV}        # input noise, 1 sigma (or none)
        open_wire: {volts: {value: -1, unit: V}, margin: {value: 0.5, unit: V}}
                   # what an open input reads, and how far below the output minimum a
                   # reading is an open wire (margin none: not detectable); or none
        source: "..."
    channels:                                # in the rig profile
      p_cyl:
        sensor: kobold_sen8600               # a key of sensors
        adc: ds1103_adc16                    # a key of adcs
        unit: Pa                             # SI unit of the channel (required)
        display_unit: bar                    # for people and --fault values (optional)
        encoding: counts                     # counts | volts, what goes on CAN
        ratio: {value: 0.5, unit: "-", source: "..."}   # sensor input per channel unit
        calibration: {offset: {value: 0, unit: V}, gain: {value: 1, unit: "-"}, source: ...}
                     # or {points: [{volts: .., value: .., unit: ..}, {..}], source: ...}
        seed: 7
        faults: [{kind: offset, value: {value: 5, unit: bar}}]   # inserted at start
        # any sensor field (range, output, supply, accuracy, response_time, error_model,
        # stuck) may be overridden here for this channel

Every problem raises :class:`ChannelConfigError` with the dotted key (``channels.p_cyl.unit``,
``sensors.kuebler_d8.range``); the hil side puts the file name in front.
"""

from __future__ import annotations

import math
from typing import Any

from drivers.channel import AnalogChannel
from drivers.faults import FAULT_KINDS

SENSOR_FIELDS = ("range", "output", "supply", "accuracy", "response_time", "error_model",
                 "stuck")
SENSOR_KEYS = set(SENSOR_FIELDS) | {"description", "source", "notes"}
CHANNEL_KEYS = set(SENSOR_FIELDS) | {
    "sensor", "adc", "unit", "display_unit", "encoding", "ratio", "calibration", "stuck",
    "seed", "faults", "description", "source"}
RESPONSE_DEFINITIONS = {            # tau = response_time / factor, first-order step response
    "tau": 1.0, "t63": 1.0,
    "t90": math.log(10.0),          # 0 -> 90 %: t = tau ln 10
    "t10_90": math.log(9.0),        # 10 -> 90 %: t = tau ln 9
}


class ChannelConfigError(ValueError):
    """A broken channel, sensor or ADC entry: ``key`` (dotted) and ``problem``."""

    def __init__(self, key: str, problem: str):
        super().__init__(f"{key}: {problem}")
        self.key, self.problem = key, problem


class _SIOnly:
    """Default unit handling without hil: SI units only, plus '-'."""

    _SI = {"Pa", "m", "V", "s", "-", "rad/s", "N*m", "W", "A", "N", "m/s"}

    @classmethod
    def dimension(cls, unit: str) -> str:
        if unit not in cls._SI:
            raise ValueError(f"unknown unit '{unit}' (without a units table only SI units)")
        return unit

    @classmethod
    def to_si(cls, value, unit: str):
        cls.dimension(unit)
        return value


def _num(x: Any, key: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise ChannelConfigError(key, f"{x!r} is not a finite number")
    return float(x)


def _mapping(x: Any, key: str, what: str, keys: tuple[str, ...] | None = None) -> dict:
    """``x`` as a mapping; with ``keys``, a key beyond them is refused (a misspelt one
    would otherwise fall back to a default without a word)."""
    if not isinstance(x, dict):
        raise ChannelConfigError(key, f"expected {what}, got {x!r}")
    if keys is not None:
        for k in x:
            if k not in keys:
                raise ChannelConfigError(f"{key}.{k}", f"unknown key (known: {', '.join(keys)})")
    return x


def _unit_of(d: dict, key: str, units) -> tuple[str, str]:
    if "unit" not in d:
        raise ChannelConfigError(f"{key}.unit", "missing")
    unit = str(d["unit"])
    try:
        return unit, units.dimension(unit)
    except ValueError as e:
        raise ChannelConfigError(f"{key}.unit", str(e)) from None


def _quantity(d: Any, key: str, units, dim: str | None = None,
              extra: tuple[str, ...] = ()) -> tuple[float, str]:
    """A ``{value, unit}`` leaf -> (SI value, SI dimension); ``dim`` checks the dimension.

    The units table's ``si_value(leaf, dim)`` reads it when it has one (the hil side passes
    hil.config.units, the one reader of every profile quantity; its errors carry ``sub``,
    the part of the leaf at fault, and ``problem``); without one, SI units only."""
    read = getattr(units, "si_value", None)
    if read is None:
        return _si_only_quantity(d, key, units, dim)
    try:
        # ``extra``: keys of the leaf beyond value, unit, source (the reader refuses others)
        return read(d, dim, extra=extra) if extra else read(d, dim)
    except ValueError as e:
        raise ChannelConfigError(key + getattr(e, "sub", ""),
                                 getattr(e, "problem", str(e))) from None


def _si_only_quantity(d: Any, key: str, units, dim: str | None) -> tuple[float, str]:
    d = _mapping(d, key, "{value, unit}")
    if "value" not in d:
        raise ChannelConfigError(f"{key}.value", "missing")
    unit, got = _unit_of(d, key, units)
    if dim is not None and got != dim:
        raise ChannelConfigError(f"{key}.unit", f"'{unit}' is {got}, expected a unit of {dim}")
    return float(units.to_si(_num(d["value"], f"{key}.value"), unit)), got


def _span(d: Any, key: str, units, dim: str | None = None) -> tuple[float, float, str]:
    """A ``{min, max, unit}`` leaf -> (SI min, SI max, dimension), refusing an inverted one."""
    d = _mapping(d, key, "{min, max, unit}", ("min", "max", "unit", "source"))
    for k in ("min", "max"):
        if k not in d:
            raise ChannelConfigError(f"{key}.{k}", "missing")
    unit, got = _unit_of(d, key, units)
    if dim is not None and got != dim:
        raise ChannelConfigError(f"{key}.unit", f"'{unit}' is {got}, expected a unit of {dim}")
    lo = float(units.to_si(_num(d["min"], f"{key}.min"), unit))
    hi = float(units.to_si(_num(d["max"], f"{key}.max"), unit))
    if not hi > lo:
        raise ChannelConfigError(key, f"range inverted or empty: min {d['min']} >= max "
                                      f"{d['max']} {unit}")
    return lo, hi, got


def _none(x: Any) -> bool:
    return x is None or x == "none"


def adc_spec(name: str, d: Any, units=_SIOnly) -> dict:
    """Validate one ``adcs.NAME`` entry; SI numbers out."""
    key = f"adcs.{name}"
    d = _mapping(d, key, "an ADC entry {bits, range, open_wire}",
                 ("bits", "range", "noise", "open_wire", "description", "source"))
    if "bits" not in d:
        raise ChannelConfigError(f"{key}.bits", "missing")
    bits = d["bits"]
    if isinstance(bits, bool) or not isinstance(bits, int) or not 1 <= bits <= 32:
        raise ChannelConfigError(f"{key}.bits", f"{bits!r} is not an integer 1..32")
    if "range" not in d:
        raise ChannelConfigError(f"{key}.range", "missing")
    lo, hi, dim = _span(d["range"], f"{key}.range", units)
    out = {"bits": bits, "min": lo, "max": hi, "dim": dim, "noise": 0.0,
           "open_wire_volts": None, "open_wire_margin": None}
    if not _none(d.get("noise")):
        out["noise"], _ = _quantity(d["noise"], f"{key}.noise", units, dim)
        if out["noise"] < 0.0:
            raise ChannelConfigError(f"{key}.noise", "must be >= 0")
    ow = d.get("open_wire")
    if not _none(ow):
        ow = _mapping(ow, f"{key}.open_wire", "{volts, margin} or none",
                      ("volts", "margin", "source"))
        for k in ("volts", "margin"):
            if k not in ow:
                raise ChannelConfigError(f"{key}.open_wire.{k}", "missing (margin may be none:"
                                                                 " open wire not detectable)")
        out["open_wire_volts"], _ = _quantity(ow["volts"], f"{key}.open_wire.volts", units, dim)
        if not _none(ow["margin"]):
            out["open_wire_margin"], _ = _quantity(ow["margin"], f"{key}.open_wire.margin",
                                                   units, dim)
            if out["open_wire_margin"] <= 0.0:
                raise ChannelConfigError(f"{key}.open_wire.margin", "must be > 0")
        if not lo <= out["open_wire_volts"] < hi:
            raise ChannelConfigError(f"{key}.open_wire.volts",
                                     "outside the ADC range: an open wire could not be seen")
    return out


class _Merged:
    """A sensor type with a channel's overrides; remembers where each field came from."""

    def __init__(self, sensor_name: str, sensor: dict, ch_key: str, entry: dict):
        self.sensor, self.entry = sensor, entry
        self.s_key, self.c_key = f"sensors.{sensor_name}", ch_key

    def get(self, field: str, default: Any = KeyError) -> tuple[Any, str]:
        if field in self.entry:
            return self.entry[field], f"{self.c_key}.{field}"
        if field in self.sensor:
            return self.sensor[field], f"{self.s_key}.{field}"
        if default is KeyError:
            raise ChannelConfigError(f"{self.c_key}.{field}",
                                     f"missing (neither the channel nor {self.s_key} gives it)")
        return default, f"{self.c_key}.{field}"


def build_channel(name: str, entry: Any, sensors: dict, adcs: dict, units=_SIOnly,
                  apply_faults: bool = True) -> AnalogChannel:
    """One channel from its profile entry and the sensor and ADC type tables (raw dicts).

    ``units`` converts ``{value, unit}`` leaves: anything with ``dimension(unit)`` and
    ``to_si(value, unit)`` raising ValueError on a bad unit, and optionally
    ``si_value(leaf, dim)``, the reader of a whole leaf (the hil side passes
    ``hil.config.units``, whose ``si_value`` reads every profile quantity).
    ``apply_faults``: insert the entry's ``faults`` list (events recorded).
    """
    key = f"channels.{name}"
    entry = _mapping(entry, key, "a channel entry {sensor, adc, unit, ...}")
    for k in entry:
        if k not in CHANNEL_KEYS:
            raise ChannelConfigError(f"{key}.{k}", f"unknown key (known: "
                                                   f"{', '.join(sorted(CHANNEL_KEYS))})")
    for k in ("sensor", "adc", "unit"):
        if k not in entry:
            raise ChannelConfigError(f"{key}.{k}", "missing")
    sname, aname = str(entry["sensor"]), str(entry["adc"])
    if sname not in sensors:
        raise ChannelConfigError(f"{key}.sensor", f"unknown sensor '{sname}' (known: "
                                                  f"{', '.join(sorted(sensors)) or 'none'})")
    if aname not in adcs:
        raise ChannelConfigError(f"{key}.adc", f"unknown ADC '{aname}' (known: "
                                               f"{', '.join(sorted(adcs)) or 'none'})")
    sensor = _mapping(sensors[sname], f"sensors.{sname}", "a sensor entry")
    for k in sensor:
        if k not in SENSOR_KEYS:
            raise ChannelConfigError(f"sensors.{sname}.{k}", f"unknown key (known: "
                                                           f"{', '.join(sorted(SENSOR_KEYS))})")
    adc = adc_spec(aname, adcs[aname], units)
    m = _Merged(sname, sensor, key, entry)

    unit = str(entry["unit"])
    try:
        udim = units.dimension(unit)
    except ValueError as e:
        raise ChannelConfigError(f"{key}.unit", str(e)) from None
    if udim != unit:
        raise ChannelConfigError(f"{key}.unit", f"'{unit}' is not SI (use {udim})")
    display_unit = str(entry.get("display_unit", unit))
    try:
        ddim = units.dimension(display_unit)
    except ValueError as e:
        raise ChannelConfigError(f"{key}.display_unit", str(e)) from None
    if ddim != unit:
        raise ChannelConfigError(f"{key}.display_unit", f"'{display_unit}' is {ddim}, "
                                                        f"the channel is {unit}")

    # ratio: sensor input per channel unit (a pulley, a lever); channel range = sensor / ratio
    ratio = 1.0
    if "ratio" in entry:
        ratio, _ = _quantity(entry["ratio"], f"{key}.ratio", units, "-")
        if ratio <= 0.0:
            raise ChannelConfigError(f"{key}.ratio", "must be > 0")

    rng_raw, rng_key = m.get("range")
    lo, hi, rdim = _span(rng_raw, rng_key, units)
    if rdim != unit:
        raise ChannelConfigError(f"{key}.unit", f"'{unit}' does not match the sensor range "
                                                f"({rng_key} is {rdim})")
    out_raw, out_key = m.get("output")
    out_lo, out_hi, odim = _span(out_raw, out_key, units)
    if odim != adc["dim"]:
        raise ChannelConfigError(f"{key}.adc", f"ADC '{aname}' reads {adc['dim']}, the "
                                               f"sensor's output ({out_key}) is {odim}")
    if out_lo < adc["min"] or out_hi > adc["max"]:
        raise ChannelConfigError(f"{key}.adc", f"ADC '{aname}' range {adc['min']:g}.."
                                               f"{adc['max']:g} does not cover the output "
                                               f"{out_lo:g}..{out_hi:g} {odim}")
    if adc["open_wire_margin"] is not None and \
            adc["open_wire_volts"] >= out_lo - adc["open_wire_margin"]:
        raise ChannelConfigError(f"{key}.adc", f"ADC '{aname}' open-wire reading "
                                               f"{adc['open_wire_volts']:g} {odim} is not below "
                                               f"the threshold {out_lo - adc['open_wire_margin']:g}")
    sup_raw, sup_key = m.get("supply", None)
    supply = None if _none(sup_raw) else _quantity(sup_raw, sup_key, units, odim)[0]
    acc_raw, acc_key = m.get("accuracy")
    accuracy, _ = _quantity(acc_raw, acc_key, units, unit)
    if accuracy < 0.0:
        raise ChannelConfigError(acc_key, "must be >= 0")
    tau = 0.0
    rt_raw, rt_key = m.get("response_time", None)
    if not _none(rt_raw):
        t, _ = _quantity(rt_raw, rt_key, units, "s", extra=("definition",))
        definition = str(_mapping(rt_raw, rt_key, "{value, unit, definition}")
                         .get("definition", "tau"))
        if definition not in RESPONSE_DEFINITIONS:
            raise ChannelConfigError(f"{rt_key}.definition", f"'{definition}' unknown (one of "
                                     f"{', '.join(RESPONSE_DEFINITIONS)})")
        if t < 0.0:
            raise ChannelConfigError(rt_key, "must be >= 0")
        tau = t / RESPONSE_DEFINITIONS[definition]
    em_raw, em_key = m.get("error_model")
    em = _mapping(em_raw, em_key, "{bias_fraction, noise_fraction}",
                  ("bias_fraction", "noise_fraction", "source"))
    for k in ("bias_fraction", "noise_fraction"):
        if k not in em:
            raise ChannelConfigError(f"{em_key}.{k}", "missing")
    bias_f = _num(em["bias_fraction"], f"{em_key}.bias_fraction")
    noise_f = _num(em["noise_fraction"], f"{em_key}.noise_fraction")
    if not 0.0 <= bias_f <= 1.0:
        raise ChannelConfigError(f"{em_key}.bias_fraction", "must be within 0..1")
    if noise_f < 0.0:
        raise ChannelConfigError(f"{em_key}.noise_fraction", "must be >= 0")

    # two-point calibration: value = ideal_inverse(gain * v + offset)
    k = (out_hi - out_lo) / ((hi - lo) / ratio)
    cal_offset, cal_gain = 0.0, 1.0
    if "calibration" in entry:
        ck = f"{key}.calibration"
        cal = _mapping(entry["calibration"], ck, "{offset, gain} or {points}")
        for ckey in cal:
            if ckey not in ("offset", "gain", "points", "source"):
                raise ChannelConfigError(f"{ck}.{ckey}", "unknown key (offset, gain, points, "
                                                         "source)")
        if "points" in cal:
            pts = cal["points"]
            if not isinstance(pts, list) or len(pts) != 2:
                raise ChannelConfigError(f"{ck}.points", "expected two points "
                                                         "[{volts, value, unit}, {...}]")
            vv, xx = [], []
            for i, p in enumerate(pts):
                pk = f"{ck}.points[{i}]"
                p = _mapping(p, pk, "{volts, value, unit}")
                for pkey in p:
                    if pkey not in ("volts", "value", "unit", "source"):
                        raise ChannelConfigError(f"{pk}.{pkey}", "unknown key (volts, value, "
                                                                 "unit, source)")
                if "volts" not in p:
                    raise ChannelConfigError(f"{pk}.volts", "missing")
                vv.append(_num(p["volts"], f"{pk}.volts"))
                xx.append(_quantity(p, pk, units, unit, extra=("volts",))[0])
            if vv[0] == vv[1] or xx[0] == xx[1]:
                raise ChannelConfigError(f"{ck}.points", "the two points must differ")
            # ideal volts of the reference values, then v_ideal = gain * v + offset
            vi = [out_lo + (x - lo / ratio) * k for x in xx]
            cal_gain = (vi[1] - vi[0]) / (vv[1] - vv[0])
            cal_offset = vi[0] - cal_gain * vv[0]
        else:
            if "offset" in cal:
                cal_offset, _ = _quantity(cal["offset"], f"{ck}.offset", units, odim)
            if "gain" in cal:
                cal_gain, _ = _quantity(cal["gain"], f"{ck}.gain", units, "-")
        if cal_gain <= 0.0:
            raise ChannelConfigError(ck, f"gain {cal_gain:g} must be > 0")

    encoding = str(entry.get("encoding", "counts"))
    if encoding not in ("counts", "volts"):
        raise ChannelConfigError(f"{key}.encoding", f"'{encoding}' is not counts or volts")
    st_raw, st_key = m.get("stuck")
    st = _mapping(st_raw, st_key, "{samples, tolerance}", ("samples", "tolerance", "source"))
    for k in ("samples", "tolerance"):
        if k not in st:
            raise ChannelConfigError(f"{st_key}.{k}", "missing")
    stuck_n = st["samples"]
    if isinstance(stuck_n, bool) or not isinstance(stuck_n, int) or stuck_n < 2:
        raise ChannelConfigError(f"{st_key}.samples", f"{stuck_n!r} is not an integer >= 2")
    stuck_tol, _ = _quantity(st["tolerance"], f"{st_key}.tolerance", units, odim)
    if stuck_tol < 0.0:
        raise ChannelConfigError(f"{st_key}.tolerance", "must be >= 0")
    seed = entry.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ChannelConfigError(f"{key}.seed", f"{seed!r} is not an integer >= 0")

    ch = AnalogChannel(
        name, unit, lo / ratio, hi / ratio, out_min=out_lo, out_max=out_hi, out_unit=odim,
        supply=supply, adc_bits=adc["bits"], adc_min=adc["min"], adc_max=adc["max"],
        adc_noise=adc["noise"],
        accuracy=accuracy / ratio, bias_fraction=bias_f, noise_fraction=noise_f, tau=tau,
        cal_offset=cal_offset, cal_gain=cal_gain, encoding=encoding,
        open_wire_volts=adc["open_wire_volts"], open_wire_margin=adc["open_wire_margin"],
        stuck_samples=stuck_n, stuck_tolerance=stuck_tol, seed=seed,
        display_unit=display_unit, sensor=sname, adc=aname,
        description=str(entry.get("description", "")))
    ch.ratio = ratio

    if apply_faults and entry.get("faults"):
        fl = entry["faults"]
        if not isinstance(fl, list):
            raise ChannelConfigError(f"{key}.faults", "expected a list of {kind, value}")
        for i, fd in enumerate(fl):
            fk = f"{key}.faults[{i}]"
            fd = _mapping(fd, fk, "{kind, value}", ("kind", "value", "source"))
            kind = fd.get("kind")
            if kind not in FAULT_KINDS:
                raise ChannelConfigError(f"{fk}.kind", f"{kind!r} unknown (kinds: "
                                                       f"{', '.join(FAULT_KINDS)})")
            value = None
            if not _none(fd.get("value")):
                want = {"gain": "-", "delay": "s"}.get(kind, unit)
                value, _ = _quantity(fd["value"], f"{fk}.value", units, want)
            try:
                ch.insert_fault(kind, value)
            except ValueError as e:
                raise ChannelConfigError(fk, str(e)) from None
    return ch


def build_channels(entries: Any, sensors: dict, adcs: dict, units=_SIOnly) -> dict:
    """All channels of a ``channels:`` mapping, in order."""
    entries = _mapping(entries, "channels", "a mapping of channel name -> entry")
    return {str(n): build_channel(str(n), e, sensors, adcs, units) for n, e in entries.items()}
