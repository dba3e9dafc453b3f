"""Units accepted at the edges (profiles, session CSV, reports) and their SI conversion.

Inside the plant everything is SI. A unit here maps to (dimension, factor, offset) so that
``si = value * factor + offset``. The dimension string is the SI unit the value becomes; a
profile parameter declared by the plant with SI unit ``Pa`` accepts any unit whose dimension
is ``Pa`` (bar, kPa, MPa, Pa) and refuses the rest.

:func:`si_value` is the one reader of a quantity leaf (``{value, unit[, source]}`` or a bare
number); hil.config.quantity puts the file and place in front of its problems, and
drivers/config.py gets it with this module as its units table.
"""

from __future__ import annotations

import math
from typing import Any, Callable

# unit -> (SI dimension, factor, offset)
UNITS: dict[str, tuple[str, float, float]] = {
    # time
    "s": ("s", 1.0, 0.0),
    "ms": ("s", 1e-3, 0.0),
    "us": ("s", 1e-6, 0.0),
    "h": ("s", 3600.0, 0.0),
    "Hz": ("1/s", 1.0, 0.0),
    "1/s": ("1/s", 1.0, 0.0),
    # pressure
    "Pa": ("Pa", 1.0, 0.0),
    "kPa": ("Pa", 1e3, 0.0),
    "MPa": ("Pa", 1e6, 0.0),
    "bar": ("Pa", 1e5, 0.0),
    # electric
    "V": ("V", 1.0, 0.0),
    "mV": ("V", 1e-3, 0.0),
    "A": ("A", 1.0, 0.0),
    "mA": ("A", 1e-3, 0.0),
    "ohm": ("ohm", 1.0, 0.0),
    "H": ("H", 1.0, 0.0),
    "mH": ("H", 1e-3, 0.0),
    "Wb": ("Wb", 1.0, 0.0),
    "V*s/rad": ("Wb", 1.0, 0.0),
    "F": ("F", 1.0, 0.0),
    # length, area, volume
    "m": ("m", 1.0, 0.0),
    "mm": ("m", 1e-3, 0.0),
    "cm": ("m", 1e-2, 0.0),
    "um": ("m", 1e-6, 0.0),
    "m^2": ("m^2", 1.0, 0.0),
    "cm^2": ("m^2", 1e-4, 0.0),
    "mm^2": ("m^2", 1e-6, 0.0),
    "m^3": ("m^3", 1.0, 0.0),
    "L": ("m^3", 1e-3, 0.0),
    "dm^3": ("m^3", 1e-3, 0.0),
    "cm^3": ("m^3", 1e-6, 0.0),
    "m^3/rev": ("m^3/rev", 1.0, 0.0),
    "cm^3/rev": ("m^3/rev", 1e-6, 0.0),
    # speed, flow
    "m/s": ("m/s", 1.0, 0.0),
    "mm/s": ("m/s", 1e-3, 0.0),
    "m/s^2": ("m/s^2", 1.0, 0.0),
    "rad/s": ("rad/s", 1.0, 0.0),
    "rpm": ("rad/s", 2.0 * math.pi / 60.0, 0.0),
    "rad": ("rad", 1.0, 0.0),
    "deg": ("rad", math.pi / 180.0, 0.0),
    "deg/s": ("rad/s", math.pi / 180.0, 0.0),
    "m^3/s": ("m^3/s", 1.0, 0.0),
    "L/min": ("m^3/s", 1e-3 / 60.0, 0.0),
    "m^3/(s*Pa)": ("m^3/(s*Pa)", 1.0, 0.0),
    "(L/min)/bar": ("m^3/(s*Pa)", 1e-3 / 60.0 / 1e5, 0.0),
    # mechanics
    "kg": ("kg", 1.0, 0.0),
    "t": ("kg", 1e3, 0.0),
    "kg*m^2": ("kg*m^2", 1.0, 0.0),
    "N": ("N", 1.0, 0.0),
    "kN": ("N", 1e3, 0.0),
    "N*m": ("N*m", 1.0, 0.0),
    "N/m": ("N/m", 1.0, 0.0),
    "kN/m": ("N/m", 1e3, 0.0),
    "N*s/m": ("N*s/m", 1.0, 0.0),
    "kN*s/m": ("N*s/m", 1e3, 0.0),
    "N*m*s/rad": ("N*m*s/rad", 1.0, 0.0),
    "N*m/rad": ("N*m/rad", 1.0, 0.0),             # speed-loop integral gain (forklift)
    "N*m*s^2/rad": ("N*m*s^2/rad", 1.0, 0.0),     # speed-loop derivative gain (forklift)
    # power, energy
    "W": ("W", 1.0, 0.0),
    "kW": ("W", 1e3, 0.0),
    "J": ("J", 1.0, 0.0),
    "kJ": ("J", 1e3, 0.0),
    "MJ": ("J", 1e6, 0.0),
    # fluid
    "kg/m^3": ("kg/m^3", 1.0, 0.0),
    "m^2/s": ("m^2/s", 1.0, 0.0),
    "mm^2/s": ("m^2/s", 1e-6, 0.0),
    "cSt": ("m^2/s", 1e-6, 0.0),
    "Pa*s": ("Pa*s", 1.0, 0.0),
    "1/Pa": ("1/Pa", 1.0, 0.0),
    "1/bar": ("1/Pa", 1e-5, 0.0),
    # temperature
    "K": ("K", 1.0, 0.0),
    "degC": ("K", 1.0, 273.15),
    "1/K": ("1/K", 1.0, 0.0),
    "K/s": ("K/s", 1.0, 0.0),
    # dimensionless
    "-": ("-", 1.0, 0.0),
    "%": ("-", 1e-2, 0.0),
    "counts": ("counts", 1.0, 0.0),
    "bit": ("bit", 1.0, 0.0),
}

# The units a session CSV column may carry (hil.io.session_csv reads them).
SESSION_UNITS = (
    "s", "ms", "bar", "Pa", "kPa", "MPa", "V", "mm", "m", "m/s", "mm/s", "rpm", "rad/s",
    "N*m", "N", "A", "W", "kW", "L/min", "-", "%",
)


class UnitError(ValueError):
    """A unit that is unknown, or of the wrong dimension."""


class QuantityError(ValueError):
    """A bad leaf: ``sub`` is the key of it at fault ('.value', '.unit', '.source'; '' for
    the leaf itself), so the error names the exact place."""

    def __init__(self, sub: str, problem: str):
        super().__init__(problem)
        self.sub, self.problem = sub, problem


def is_number(x: Any) -> bool:
    """An int or float that is not a bool."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


LEAF_KEYS = ("value", "unit", "source")    # a quantity's keys (si_value's ``extra``: more)


def si_value(leaf: Any, dim: str | None = None, *, bare: str | None = None,
             need_source: bool = False, check: Callable[[float], str | None] | None = None,
             extra: tuple[str, ...] = ()) -> tuple[float, str]:
    """(SI value, SI dimension) of one leaf; raises :class:`QuantityError`.

    ``dim``: the SI dimension the unit must have (None: any known unit). ``bare``: the unit
    a bare number is taken in (None: a bare number is refused). ``need_source``: the leaf
    must say where its value comes from. A key beyond value, unit, source and ``extra`` is
    refused (a misspelt ``sourse:`` would otherwise be dropped without a word). ``check``: a bounds check on the SI value
    returning a problem or None (e.g. :meth:`plant.params.Param.check`)."""
    if is_number(leaf) and bare is not None:
        value, unit = leaf, bare
    elif isinstance(leaf, dict):
        for k in ("value", "unit") + (("source",) if need_source else ()):
            if k not in leaf:
                raise QuantityError(f".{k}", "missing")
        for k in leaf:
            if k not in LEAF_KEYS + extra:
                raise QuantityError(f".{k}", "unknown key (a quantity is "
                                    f"{{{', '.join(LEAF_KEYS + extra)}}})")
        value, unit = leaf["value"], leaf["unit"]
    else:
        form = "{value, unit, source}" if need_source else "{value, unit}"
        if bare is not None:
            form += " or a number"
        raise QuantityError("", f"expected {form}, got {leaf!r}")
    if not is_number(value) or not math.isfinite(value):
        raise QuantityError(".value" if isinstance(leaf, dict) else "",
                            f"{value!r} is not a finite number")
    unit = str(unit)
    if unit not in UNITS:
        raise QuantityError(".unit" if isinstance(leaf, dict) else "", f"unknown unit '{unit}'")
    got, factor, offset = UNITS[unit]
    if dim is not None and got != dim:
        raise QuantityError(".unit" if isinstance(leaf, dict) else "",
                            f"'{unit}' is {got}, expected a unit of {dim}")
    si = float(value) * factor + offset
    if check is not None:
        problem = check(si)
        if problem:
            raise QuantityError("", problem)
    return si, got


def dimension(unit: str) -> str:
    try:
        return UNITS[unit][0]
    except KeyError:
        raise UnitError(f"unknown unit '{unit}'") from None


def to_si(value, unit: str):
    """Convert ``value`` given in ``unit`` to SI (works on floats and numpy arrays)."""
    try:
        _, factor, offset = UNITS[unit]
    except KeyError:
        raise UnitError(f"unknown unit '{unit}'") from None
    return value * factor + offset


def from_si(value, unit: str):
    """Convert an SI ``value`` to ``unit``."""
    try:
        _, factor, offset = UNITS[unit]
    except KeyError:
        raise UnitError(f"unknown unit '{unit}'") from None
    return (value - offset) / factor


def convert(value, unit: str, expected_si: str):
    """Convert to SI, refusing a unit whose dimension is not ``expected_si``."""
    dim = dimension(unit)
    if dim != expected_si:
        raise UnitError(f"unit '{unit}' is {dim}, expected a unit of {expected_si}")
    return to_si(value, unit)
