"""The one reader of a profile quantity: a ``{value, unit, source}`` leaf (or a bare number
where the section allows one) to an SI float, with the one-line error
``FILE: dotted.place: problem``.

Every section of a profile and the session sidecar's ``conditions:`` are read by
:func:`quantity`; the channel entries by the same :func:`hil.config.units.si_value` it wraps,
which drivers/config.py receives with the units table (drivers import nothing of hil).

Accepted forms of a leaf::

    {value: 1, unit: ms, source: "..."}   # the normal form; source required where asked
    {value: 1, unit: ms}                  # sidecar conditions, channel entries
    0.5                                   # a bare number, only where the caller names the
                                          # unit it is taken in (``bare``), e.g. '-' or SI

The value must be a finite number (YAML ``1e308`` and ``9.2e2`` are numbers here: see
hil.config.yamlfile). The unit must be one of hil.config.units and, when ``dim`` is given,
of that SI dimension.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from hil.config.units import QuantityError, is_number, si_value
from hil.errors import HilError

__all__ = ["QuantityError", "bounds", "is_number", "quantity", "si_value"]


def quantity(leaf: Any, file: str, place: str, dim: str | None = None, *,
             bare: str | None = None, need_source: bool = False,
             check: Callable[[float], str | None] | None = None,
             error: type[HilError] = HilError, extra: tuple[str, ...] = ()) -> float:
    """SI value of the leaf at ``place`` (dotted) of ``file``; a bad one raises ``error``
    with the line ``FILE: PLACE: PROBLEM``. Arguments as :func:`si_value`."""
    try:
        return si_value(leaf, dim, bare=bare, need_source=need_source, check=check,
                        extra=extra)[0]
    except QuantityError as e:
        raise error(f"{file}: {place}{e.sub}: {e.problem}") from None


def bounds(lo: float = -math.inf, hi: float = math.inf, unit: str = "",
           positive: bool = False) -> Callable[[float], str | None]:
    """A check for :func:`si_value`: ``lo <= v <= hi`` (and ``v > 0`` with ``positive``);
    ``unit`` (SI) is only for the message."""
    u = "" if unit in ("", "-") else f" {unit}"

    def check(v: float) -> str | None:
        if positive and not v > 0:
            return f"{v:g}{u} must be > 0"
        if lo <= v <= hi:
            return None
        if hi == math.inf:
            return f"{v:g}{u} must be >= {lo:g}{u}"
        if lo == -math.inf:
            return f"{v:g}{u} must be <= {hi:g}{u}"
        return f"{v:g}{u} is outside {lo:g}..{hi:g}{u}"
    return check
