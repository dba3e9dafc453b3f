"""Parameter declarations: each parameter once, with its SI unit, description and bounds.

The components declare *which* parameters they need (``plant.components``, with this
module's :class:`Param`), a rig's spec assembles them into a :class:`ParamTable`; the profile
gives their *values*, units and sources (``profiles/*.yaml``, read by ``hil.profiles``). The plant step receives
them as one flat float64 vector, in the order of the rig's :class:`ParamTable`, so that the
compiled step has no dictionaries and no globals that change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np


@dataclass(frozen=True)
class Param:
    """One declared parameter.

    name: dotted name as written in the profile, e.g. ``pmsm.Rs``.
    unit: the SI unit the plant uses (a dimension of ``hil.config.units``), e.g. ``ohm``, ``Pa``.
    description: what it is, for people.
    min, max: the physically admissible range (inclusive); a value outside is refused.
    positive: strictly greater than zero (masses, areas, volumes, inductances).
    default: used when a profile does not give the parameter; ``None`` means required.
    """

    name: str
    unit: str
    description: str
    min: float = -math.inf
    max: float = math.inf
    positive: bool = False
    default: float | None = None

    def check(self, value: float) -> str | None:
        """Return a problem description, or None when ``value`` is physical."""
        if not math.isfinite(value):
            return f"value {value} is not a finite number"
        if self.positive and value <= 0.0:
            return f"value {value:g} {self.unit} must be > 0"
        if value < self.min:
            return f"value {value:g} {self.unit} is below the physical minimum {self.min:g}"
        if value > self.max:
            return f"value {value:g} {self.unit} is above the physical maximum {self.max:g}"
        return None


class ParamTable:
    """An ordered set of :class:`Param`; turns a name->SI-value mapping into a vector."""

    def __init__(self, params: Iterable[Param]):
        self.params: tuple[Param, ...] = tuple(params)
        self._index = {}
        for i, p in enumerate(self.params):
            if p.name in self._index:
                raise ValueError(f"parameter '{p.name}' declared twice")
            self._index[p.name] = i

    def __len__(self) -> int:
        return len(self.params)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __iter__(self):
        return iter(self.params)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def index(self, name: str) -> int:
        return self._index[name]

    def get(self, name: str) -> Param:
        return self.params[self._index[name]]

    def vector(self, values: dict[str, float]) -> np.ndarray:
        """Build the parameter vector. Missing required parameters raise KeyError(name)."""
        v = np.empty(len(self.params), dtype=np.float64)
        for i, p in enumerate(self.params):
            if p.name in values:
                v[i] = float(values[p.name])
            elif p.default is not None:
                v[i] = p.default
            else:
                raise KeyError(p.name)
        return v

    def as_dict(self, vector: Sequence[float]) -> dict[str, float]:
        return {p.name: float(vector[i]) for i, p in enumerate(self.params)}
