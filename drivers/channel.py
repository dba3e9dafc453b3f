"""The one generic analogue channel: engineering value <-> transducer volts <-> ADC counts.

A Kobold SEN-8600 pressure transmitter, a Kuebler D8 draw-wire encoder and a converter's
scaled drive signal are all this class with different numbers (``profiles/sensors.yaml``,
built by :func:`drivers.config.build_channel`).

Forward path (plant -> ECU), one sample, :meth:`AnalogChannel.to_volts`::

    y  += (1 - exp(-dt/tau)) * (x - y)            first-order response (tau = 0: none)
    xs  = y + b + clip(n, -(a - |b|max), ...)     accuracy: bias b ~ U(-f_b a, f_b a) drawn at
                                                  reset, noise n ~ N(0, (f_n a)^2) truncated
                                                  so that |b + n| <= a (a = accuracy)
    xs  = gain_fault * xs + offset_fault          inserted sensor faults (if any)
    v   = (out_min + (xs - eng_min) * k - cal_offset) / cal_gain     k = out span / eng span
    v   = clip(v, out_min, out_max)               the sensor saturates at its range ends
    v  -> wire faults: noise, delay, stuck, open_wire, short (in that order)

then :meth:`to_counts`: the ADC's input noise (Gaussian, truncated at 3 sigma), then
``n = clip(round((v - adc_min) / lsb), 0, 2^bits - 1)`` with
``lsb = (adc_max - adc_min) / 2^bits`` (offset binary from the ADC's minimum).

Inverse (a recording -> units), :meth:`from_volts`: the two-point calibration undoes the
individual sensor's deviation, ``x = eng_min + (cal_gain * v + cal_offset - out_min) / k``,
so forward then inverse is exact apart from accuracy and quantisation. A sample that is NaN,
below the open-wire threshold or at/over the range end gives NaN, and the code is in
:attr:`last_code` (arrays: :meth:`detect`, :meth:`inverse`).

Cost: the scalar path is plain float arithmetic (no numpy per sample); normal deviates are
drawn from a seeded ``numpy.random.Generator`` in blocks. The array path draws from the same
stream, so ``to_volts_array(xs, dt)`` equals ``[to_volts(x, dt) for x in xs]`` for one seed.
"""

from __future__ import annotations

import math
import zlib
from collections import deque

import numpy as np

from drivers import faults as _f
from drivers.faults import FAULT_KINDS, KINDS_WITH_VALUE, Fault

_BLOCK = 4096        # normal deviates drawn per refill
ADC_NOISE_CLIP = 3.0  # ADC input noise is truncated at this many sigma (a bounded error)


class _Stream:
    """Seeded standard-normal deviates, drawn in blocks; ``one()`` and ``many(n)`` read the
    same sequence, so the scalar and the array paths give the same numbers."""

    def __init__(self, seed):
        self._rng = np.random.default_rng(seed)
        self._buf: list[float] = []

    def one(self) -> float:
        buf = self._buf
        if not buf:
            buf.extend(self._rng.standard_normal(_BLOCK)[::-1].tolist())
        return buf.pop()

    def many(self, n: int) -> np.ndarray:
        take = min(n, len(self._buf))
        head = [self._buf.pop() for _ in range(take)]
        rest = self._rng.standard_normal(n - take) if n > take else np.empty(0)
        return np.concatenate((np.asarray(head, dtype=float), rest))

    def uniform(self, lo: float, hi: float) -> float:
        return float(self._rng.uniform(lo, hi))


class AnalogChannel:
    """One transducer channel. All values SI; ``out_unit`` is ``V`` for analogue signals.

    Parameters (all SI; see ``profiles/sensors.yaml`` for what each sensor type gives):
      name, unit: channel name and SI unit of the engineering value.
      eng_min, eng_max: engineering range mapped linearly onto out_min..out_max.
      out_min, out_max, out_unit: output span (0..10 V), or (-1..1, "-") for a scaled
        digital value (a converter's signal: full scale = +-1).
      supply: sensor supply [V] (a ``short`` fault drives the input to it); None: no wire.
      adc_bits, adc_min, adc_max: the digitiser (DAQ or sensor node).
      adc_noise: the digitiser's input noise [out_unit, 1 sigma], added in to_counts only,
        truncated at ADC_NOISE_CLIP sigma.
      accuracy: datasheet accuracy, SI, as a bound on |error|.
      bias_fraction, noise_fraction: split of the accuracy, see the module docstring.
      tau: first-order time constant [s].
      cal_offset [out_unit], cal_gain [-]: two-point calibration of this sensor.
      encoding: "counts" or "volts", what the bridge puts on CAN.
      open_wire_volts: what an open input reads (the DAQ's bias); None: no open-wire fault.
      open_wire_margin: a reading below out_min - margin is an open wire (None: never).
      stuck_samples, stuck_tolerance [out_unit]: stuck detection, N samples with |dv| <= tol.
      seed: default seed of the accuracy model (None: derived from the name).
    """

    def __init__(self, name: str, unit: str, eng_min: float, eng_max: float, *,
                 out_min: float = 0.0, out_max: float = 10.0, out_unit: str = "V",
                 supply: float | None = None,
                 adc_bits: int = 16, adc_min: float = -10.0, adc_max: float = 10.0,
                 adc_noise: float = 0.0,
                 accuracy: float = 0.0, bias_fraction: float = 0.6,
                 noise_fraction: float = 0.08, tau: float = 0.0,
                 cal_offset: float = 0.0, cal_gain: float = 1.0,
                 encoding: str = "counts",
                 open_wire_volts: float | None = None,
                 open_wire_margin: float | None = None,
                 stuck_samples: int = 50, stuck_tolerance: float = 0.0,
                 seed: int | None = None, display_unit: str | None = None,
                 sensor: str = "", adc: str = "", description: str = ""):
        if not eng_max > eng_min:
            raise ValueError(f"{name}: range inverted or empty ({eng_min}..{eng_max})")
        if not out_max > out_min:
            raise ValueError(f"{name}: output span inverted or empty ({out_min}..{out_max})")
        if not adc_max > adc_min or adc_bits < 1:
            raise ValueError(f"{name}: ADC range inverted or bits < 1")
        if encoding not in ("counts", "volts"):
            raise ValueError(f"{name}: encoding must be 'counts' or 'volts'")
        if not (0.0 <= bias_fraction <= 1.0 and noise_fraction >= 0.0 and accuracy >= 0.0
                and tau >= 0.0 and cal_gain > 0.0 and stuck_samples >= 2):
            raise ValueError(f"{name}: accuracy split, tau, cal_gain or stuck_samples invalid")
        self.name, self.unit = name, unit
        self.display_unit = display_unit or unit
        self.sensor, self.adc, self.description = sensor, adc, description
        self.ratio = 1.0        # sensor input per channel unit (set by drivers.config)
        self.eng_min, self.eng_max = float(eng_min), float(eng_max)
        self.out_min, self.out_max, self.out_unit = float(out_min), float(out_max), out_unit
        self.supply = None if supply is None else float(supply)
        self.adc_bits = int(adc_bits)
        self.adc_min, self.adc_max = float(adc_min), float(adc_max)
        self.counts_max = 2 ** self.adc_bits - 1
        self.adc_noise = float(adc_noise)
        self.volts_per_count = (self.adc_max - self.adc_min) / 2 ** self.adc_bits
        self.encoding = encoding
        self.accuracy = float(accuracy)
        self.bias_fraction, self.noise_fraction = float(bias_fraction), float(noise_fraction)
        self.bias_bound = self.bias_fraction * self.accuracy
        self.noise_sigma = self.noise_fraction * self.accuracy
        self.noise_bound = self.accuracy - self.bias_bound
        self.tau = float(tau)
        self.cal_offset, self.cal_gain = float(cal_offset), float(cal_gain)
        self.open_wire_volts = None if open_wire_volts is None else float(open_wire_volts)
        self.open_wire_below = (-math.inf if open_wire_margin is None
                                else self.out_min - float(open_wire_margin))
        # a reading within one ADC step (plus the ADC's noise bound) of the sensor's
        # saturation is "at the range end": the true value may be anywhere beyond it
        end = 1.01 * self.volts_per_count + ADC_NOISE_CLIP * self.adc_noise
        self.over_range_at = self.out_max - end
        self.under_range_at = self.out_min + end if self.eng_min < 0.0 else -math.inf
        self.stuck_samples, self.stuck_tolerance = int(stuck_samples), float(stuck_tolerance)
        self.seed = (zlib.crc32(name.encode()) if seed is None else int(seed))

        # linear maps, precomputed: v = _c0 + _c1 * x ; x = _i0 + _i1 * v
        k = (self.out_max - self.out_min) / (self.eng_max - self.eng_min)
        self.volts_per_unit = k
        self._c1 = k / self.cal_gain
        self._c0 = (self.out_min - self.eng_min * k - self.cal_offset) / self.cal_gain
        self._i1 = self.cal_gain / k
        self._i0 = self.eng_min + (self.cal_offset - self.out_min) / k
        self._inv_lsb = 1.0 / self.volts_per_count

        self.faults: dict[str, float | None] = {}     # active inserted faults
        self.events: list[dict] = []                   # insertions and removals, for the log
        self.last_code: str | None = None              # code of the last from_volts()
        self._sensor_fault = False
        self._wire_fault = False
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, seed: int | None = None) -> None:
        """Restart the signal state (lag, delay line, noise stream, bias) from ``seed``.

        ``seed=None`` uses the channel's configured seed. Inserted faults stay inserted.
        """
        if seed is not None:
            self.seed = int(seed)
        self._noise = _Stream(self.seed)                 # bias, then the sensor's noise
        self._fault_noise = _Stream([self.seed, 1])      # the "noise" fault
        self._adc_noise = _Stream([self.seed, 2])        # the ADC's input noise
        self.bias = self._noise.uniform(-self.bias_bound, self.bias_bound) \
            if self.bias_bound > 0.0 else 0.0
        self._y: float | None = None
        self._dt_last = -1.0
        self._alpha = 1.0
        self.t = 0.0
        self._last_v = math.nan
        self._delay_line: deque | None = None
        self._stuck_v: float | None = None
        self.nan_inputs = 0
        self._rearm_faults()

    # ------------------------------------------------------------------ forward
    def _alpha_for(self, dt: float) -> float:
        if dt != self._dt_last:
            self._dt_last = dt
            self._alpha = 1.0 if self.tau <= 0.0 else -math.expm1(-dt / self.tau)
        return self._alpha

    @property
    def last_volts(self) -> float:
        """The output the last sample gave (volts or mA, faults included; NaN before the
        first): what :meth:`to_counts` digitised."""
        return self._last_v

    def to_volts(self, value_si: float, dt: float) -> float:
        """Sensor output [out_unit] for the engineering value ``value_si``; ``dt`` [s] is the
        time since the previous sample (first sample after reset: the lag starts settled)."""
        self.t += dt
        x = float(value_si)
        if x != x:                                   # NaN in: NaN out, state untouched
            self.nan_inputs += 1
            v = math.nan
        else:
            y = self._y
            if y is None:
                y = x
            else:
                y += self._alpha_for(dt) * (x - y)
            self._y = y
            n = self.noise_sigma * self._noise.one() if self.noise_sigma > 0.0 else 0.0
            nb = self.noise_bound
            if n > nb:
                n = nb
            elif n < -nb:
                n = -nb
            xs = y + self.bias + n
            if self._sensor_fault:
                f = self.faults
                xs = f.get("gain", 1.0) * xs + f.get("offset", 0.0)
            v = self._c0 + self._c1 * xs
            if v > self.out_max:
                v = self.out_max
            elif v < self.out_min:
                v = self.out_min
        if self._wire_fault:
            v = self._wire(v)
        self._last_v = v
        return v

    def _wire(self, v: float) -> float:
        f = self.faults
        if "noise" in f:
            v += f["noise"] * self.volts_per_unit * self._fault_noise.one()
        if "delay" in f:
            line = self._delay_line
            line.append((self.t, v))
            t_out = self.t - f["delay"]
            while len(line) > 1 and line[1][0] <= t_out:
                line.popleft()
            v = line[0][1]
        if "stuck" in f:
            if self._stuck_v is None:
                self._stuck_v = v
            v = self._stuck_v
        if "open_wire" in f:
            v = self.open_wire_volts
        if "short" in f:
            v = self.supply
        return v

    def to_counts(self, value_si: float, dt: float) -> int:
        """ADC counts for ``value_si``: :meth:`to_volts`, quantised, saturated at the ADC.
        A NaN input gives count 0 (and counts in :attr:`nan_inputs`)."""
        v = self.to_volts(value_si, dt)
        if v != v:
            return 0
        s = self.adc_noise
        if s > 0.0:
            e = s * self._adc_noise.one()
            c = ADC_NOISE_CLIP * s
            v += c if e > c else (-c if e < -c else e)
        n = int((v - self.adc_min) * self._inv_lsb + 0.5)
        if n > self.counts_max:
            return self.counts_max
        if n < 0:
            return 0
        return n

    def to_volts_array(self, values, dt: float) -> np.ndarray:
        """Vectorised :meth:`to_volts` at a fixed step ``dt`` (same stream, same result)."""
        x = np.asarray(values, dtype=float).ravel()
        m = x.size
        nan = np.isnan(x)
        self.nan_inputs += int(nan.sum())
        y = np.empty(m)
        yy = self._y
        a = self._alpha_for(dt)
        for i, xi in enumerate(x.tolist()):          # the lag: a recursion, kept in floats
            if xi != xi:
                y[i] = math.nan
                continue
            yy = xi if yy is None else yy + a * (xi - yy)
            y[i] = yy
        self._y = yy
        good = ~nan
        n = np.zeros(m)
        if self.noise_sigma > 0.0:
            n[good] = np.clip(self.noise_sigma * self._noise.many(int(good.sum())),
                              -self.noise_bound, self.noise_bound)
        xs = y + self.bias + n
        if self._sensor_fault:
            xs = self.faults.get("gain", 1.0) * xs + self.faults.get("offset", 0.0)
        v = np.clip(self._c0 + self._c1 * xs, self.out_min, self.out_max)
        if self._wire_fault:
            out = np.empty(m)
            for i, vi in enumerate(v.tolist()):
                self.t += dt
                out[i] = self._wire(vi)
            v = out
        else:
            for _ in range(m):                       # same float accumulation as to_volts
                self.t += dt
        if m:
            self._last_v = float(v[-1])
        return v

    def to_counts_array(self, values, dt: float) -> np.ndarray:
        """Vectorised :meth:`to_counts` (ADC noise included, same stream)."""
        v = self.to_volts_array(values, dt)
        if self.adc_noise > 0.0:
            good = ~np.isnan(v)
            c = ADC_NOISE_CLIP * self.adc_noise
            v = v.copy()
            v[good] += np.clip(self.adc_noise * self._adc_noise.many(int(good.sum())), -c, c)
        return self.volts_to_counts_array(v)

    def volts_to_counts_array(self, volts) -> np.ndarray:
        """Quantise volts (no noise added): the ADC's transfer alone."""
        v = np.asarray(volts, dtype=float)
        n = np.floor((np.nan_to_num(v, nan=self.adc_min) - self.adc_min) * self._inv_lsb + 0.5)
        return np.clip(n, 0, self.counts_max).astype(np.int64)

    def counts_to_volts_array(self, counts) -> np.ndarray:
        return self.adc_min + np.asarray(counts, dtype=float) * self.volts_per_count

    # ------------------------------------------------------------------ inverse
    def classify(self, v: float) -> str | None:
        """The sample-local fault code of one reading, or None when it is good."""
        if v != v:
            return "nan"
        if v < self.open_wire_below:
            return "open_wire"
        if v >= self.over_range_at or v <= self.under_range_at:
            return "over_range"
        return None

    def from_volts(self, v: float) -> float:
        """Engineering value (SI) of a reading, calibration applied; NaN if the reading is
        faulted, with the code in :attr:`last_code`."""
        v = float(v)
        code = self.classify(v)
        self.last_code = code
        if code is not None:
            return math.nan
        return self._i0 + self._i1 * v

    def from_counts(self, n: int) -> float:
        return self.from_volts(self.adc_min + n * self.volts_per_count)

    def from_volts_array(self, volts) -> np.ndarray:
        """Vectorised :meth:`from_volts`: NaN where a sample-local code applies (stuck needs
        the whole record: use :meth:`inverse`)."""
        v = np.asarray(volts, dtype=float)
        x = self._i0 + self._i1 * v
        codes = _f.sample_codes(v, self.open_wire_below, self.over_range_at,
                                self.under_range_at)
        x[codes != 0] = math.nan
        return x

    def from_counts_array(self, counts) -> np.ndarray:
        return self.from_volts_array(self.counts_to_volts_array(counts))

    def detect(self, volts_array, others_moving=None) -> list[Fault]:
        """Input fault segments (codes nan, open_wire, over_range, stuck) of a volts record."""
        segs, _ = _f.detect(volts_array, self.open_wire_below, self.over_range_at,
                            self.under_range_at, self.stuck_samples, self.stuck_tolerance,
                            others_moving)
        return segs

    def inverse(self, volts_array, others_moving=None) -> tuple[np.ndarray, list[Fault]]:
        """Engineering values of a record with every faulted sample NaN, and the faults."""
        v = np.asarray(volts_array, dtype=float)
        segs, codes = _f.detect(v, self.open_wire_below, self.over_range_at,
                                self.under_range_at, self.stuck_samples, self.stuck_tolerance,
                                others_moving)
        x = self._i0 + self._i1 * v
        x[codes != 0] = math.nan
        return x, segs

    # ------------------------------------------------------------------ fault insertion
    def insert_fault(self, kind: str, value: float | None = None) -> dict:
        """Switch a fault on (replacing the value of the same kind if already on).

        Values are SI: stuck (value or None = hold), offset [unit], gain [-],
        noise [unit, 1 sigma], delay [s]; open_wire and short take none.
        """
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind '{kind}' (kinds: {', '.join(FAULT_KINDS)})")
        if kind in KINDS_WITH_VALUE:
            if value is None or not math.isfinite(float(value)):
                raise ValueError(f"fault '{kind}' needs a finite value")
            value = float(value)
            if kind in ("noise", "delay") and value < 0.0:
                raise ValueError(f"fault '{kind}' needs a value >= 0")
        elif kind == "stuck":
            value = None if value is None else float(value)
        elif value is not None:
            raise ValueError(f"fault '{kind}' takes no value")
        if kind == "open_wire" and self.open_wire_volts is None:
            raise ValueError(f"channel '{self.name}' has no wire to open (digital signal)")
        if kind == "short" and self.supply is None:
            raise ValueError(f"channel '{self.name}' has no supply to short to (digital signal)")
        self.faults[kind] = value
        self._arm(kind)
        self._update_flags()
        return self._event("fault_inserted", kind, value)

    def clear_fault(self, kind: str) -> dict:
        """Switch a fault off; refuses a kind that is not on."""
        if kind not in self.faults:
            raise ValueError(f"fault '{kind}' is not active on channel '{self.name}'")
        value = self.faults.pop(kind)
        if kind == "stuck":
            self._stuck_v = None
        if kind == "delay":
            self._delay_line = None
        self._update_flags()
        return self._event("fault_removed", kind, value)

    def clear_faults(self) -> list[dict]:
        return [self.clear_fault(k) for k in list(self.faults)]

    def _arm(self, kind: str) -> None:
        if kind == "stuck":
            v = self.faults["stuck"]
            self._stuck_v = None if v is None else \
                min(max(self._c0 + self._c1 * v, self.out_min), self.out_max)
            if v is None and self._last_v == self._last_v:
                self._stuck_v = self._last_v
        elif kind == "delay":
            self._delay_line = deque()
            if self._last_v == self._last_v:
                self._delay_line.append((self.t, self._last_v))

    def _rearm_faults(self) -> None:
        for kind in self.faults:
            self._arm(kind)

    def _update_flags(self) -> None:
        self._sensor_fault = "offset" in self.faults or "gain" in self.faults
        self._wire_fault = any(k in self.faults for k in
                               ("noise", "delay", "stuck", "open_wire", "short"))

    def _event(self, event: str, kind: str, value) -> dict:
        ev = {"event": event, "channel": self.name, "kind": kind, "value": value}
        self.events.append(ev)
        return ev

    def counts_scaling(self) -> tuple[float, float]:
        """(scale, offset) with ``value_si = offset + scale * counts`` (calibration applied,
        no fault check): what an ECU or a DBC needs to turn counts into units."""
        return self._i1 * self.volts_per_count, self._i0 + self._i1 * self.adc_min

    # ------------------------------------------------------------------ people
    def describe(self) -> dict:
        """The channel's settings in SI, for notes, logs and ``hil`` output."""
        return {"name": self.name, "unit": self.unit, "sensor": self.sensor, "adc": self.adc,
                "eng_min": self.eng_min, "eng_max": self.eng_max,
                "out_min": self.out_min, "out_max": self.out_max, "out_unit": self.out_unit,
                "supply": self.supply, "adc_bits": self.adc_bits, "adc_min": self.adc_min,
                "adc_noise": self.adc_noise,
                "adc_max": self.adc_max, "volts_per_count": self.volts_per_count,
                "resolution": self.volts_per_count / self.volts_per_unit,
                "accuracy": self.accuracy, "noise_sigma": self.noise_sigma,
                "bias_bound": self.bias_bound, "tau": self.tau,
                "cal_offset": self.cal_offset, "cal_gain": self.cal_gain,
                "ratio": self.ratio,
                "encoding": self.encoding, "open_wire_volts": self.open_wire_volts,
                "open_wire_below": self.open_wire_below, "stuck_samples": self.stuck_samples,
                "faults": dict(self.faults)}

    def __repr__(self) -> str:
        return (f"AnalogChannel({self.name!r}, {self.eng_min:g}..{self.eng_max:g} {self.unit}"
                f" -> {self.out_min:g}..{self.out_max:g} {self.out_unit}, "
                f"{self.adc_bits} bit, sensor={self.sensor!r})")
