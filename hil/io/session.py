"""A recorded rig session, in memory: time, commands, measurements, conditions.

Files: ``NAME.csv`` with an optional ``NAME.yaml`` sidecar, our own MCAP, or a
CAN trace through python-can's LogReader. The loaders live in this package; every one of them
returns a :class:`Session` with everything in SI.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Session:
    name: str
    t: np.ndarray                                   # s, strictly increasing
    commands: dict[str, np.ndarray]                 # SI, one per profile input
    measurements: dict[str, np.ndarray]             # SI, NaN = missing sample
    profile: str | None = None                      # profile name from the sidecar
    conditions: dict = field(default_factory=dict)  # {dotted.key: {value, unit}}
    description: str = ""
    faults: list = field(default_factory=list)      # [{"channel","code","t_start","t_end"}]
    source: str = ""                                # file it came from
    units: dict = field(default_factory=dict)       # name -> SI unit of commands/measurements
    meta: dict = field(default_factory=dict)        # loader notes (sample counts, recovery)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) > 1 else 0.0

    def sample_interval(self) -> float:
        """Median interval between samples, s."""
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else 0.0
