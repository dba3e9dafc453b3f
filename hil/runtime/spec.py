"""The specification of one run: everything a run is asked to do, fixed before it starts.

:class:`RunSpec` is built once, from a profile's checked ``bridge:`` section plus the
overrides of whoever starts the run (``hil run``'s flags, a test, a script), and is frozen:
every part of the run (hil.runtime.run builds them in order) reads it, none changes it.
Its fields carry their unit in their name (``_s`` seconds); the derived integers the loop
counts in (``period_ns``, ``spin_ns``) and the lockstep's idle wait are properties, computed
in one place.

    spec = RunSpec.from_profile("forklift", bus="virtual", mode="fast", hold=True)

A bad value is a :class:`hil.errors.HilError` naming the field (``run spec: scale: ...``);
the command line checks its flags before, naming them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from hil.profiles import Profile, load_profile
from hil.config.schema import BridgeSection
from hil.errors import HilError
from hil.runtime.loop import MODES

DEFAULT_HISTORY_S = 120.0    # simulated seconds of per-cycle values kept with a control socket
LOCKSTEP_IDLE_SHARE = 0.1    # after a missed cycle lockstep waits this share of its timeout
BUS_IO = ("thread", "cycle")


@dataclass(frozen=True)
class RunSpec:
    """What one run does. Build it with :meth:`from_profile` (or :meth:`from_section` for a
    bridge section without a profile, as the tests' tiny rig has); change a field with
    :func:`dataclasses.replace` (checked again)."""

    profile: Profile | None = None
    """The loaded profile (None: a bridge wired by hand from a section, tests)."""
    # ---- the bus
    bus: str | None = None
    """python-can interface (None: the profile's ``bridge.bus``)."""
    channel: str | None = None
    """python-can channel (None: the profile's)."""
    bus_options: tuple[str, ...] = ()
    """python-can options as ``KEY=VALUE`` texts, over the profile's ``bridge.bus``."""
    # ---- time
    mode: str = "realtime"
    """``realtime``, ``scaled`` (``scale`` simulated seconds per wall second) or ``fast``
    (lockstep with the ECU: no waiting on the clock)."""
    scale: float = 1.0
    """Simulated seconds per wall second, in ``scaled`` mode."""
    duration_s: float | None = None
    """Simulated seconds to run (None: until stopped)."""
    period_s: float = 1e-3
    """The bridge's cycle [s], a whole number of plant steps."""
    watchdog_cycles: int = 50
    """A command frame's own cycles without a valid frame before the safe state, for a
    frame without a watchdog time of its own."""
    resume_frames: int = 2
    """Consecutive valid commands that leave the safe state."""
    counter_max_delta: int = 1
    """Largest accepted alive-counter step."""
    lockstep_timeout_s: float = 0.2
    """Lockstep: longest wait [s] for the ECU's next command per cycle."""
    spin_s: float = 500e-6
    """Sleep until this long [s] before a deadline, then spin."""
    bus_io: str = "thread"
    """``thread``: frames in and out on threads (hil.runtime.busio); ``cycle``: in the cycle."""
    realtime_setup: bool = True
    """Ask for SCHED_FIFO, CPU affinity and mlockall (never in ``fast`` mode)."""
    tunable: tuple[str, ...] = ()
    """Plant parameters a running bench may change (the profile's ``bridge.tunable``)."""
    # ---- what the run does and keeps
    faults: tuple[str, ...] = ()
    """Transducer faults inserted at the start, ``CH:KIND[=VALUE]`` (hil.config.channels)."""
    trace_every: int = 0
    """Keep every n-th cycle's values in the summary's ``trace`` (0: none)."""
    log_path: str | None = None
    """The MCAP log (None: no log)."""
    events_path: str | None = None
    """Append each event to this file as a JSON line (None: no file)."""
    # ---- who steers it
    control_path: str | None = None
    """The control socket (hil.runtime.control; None: in-process requests only)."""
    control_history_s: float | None = None
    """Simulated seconds of per-cycle values kept for ``history`` (None: 120 s with a
    control socket, none without)."""
    hold: bool = False
    """Start held before cycle 0: lockstep runs only as far as ``advance`` requests say;
    real time starts its clock at the first ``advance``."""
    live: str | None = None
    """The live view's ``HOST:PORT`` (``""``: the default; None: no live view)."""
    live_write: bool = False
    """The live view steers beyond loopback too (with the run's token)."""
    live_allow_origins: tuple[str, ...] = ()
    """Further browser origins the live view accepts."""
    ecu_link_path: str | None = None
    """The reference controller's side channel (hil.runtime.ecu_link; None: none)."""
    # ---- the other traffic on the bus (docs/network.md)
    restbus: bool = True
    """Send the frames of the DBC's other nodes (the contract's restbus), when it has any."""
    play_bus: str | None = None
    """A recorded bus (candump log, .asc, .blf) played beside the run (None: none)."""
    play_bus_at_s: float = 0.0
    """Simulated time [s] at which the recorded bus starts."""

    def __post_init__(self) -> None:
        def bad(field: str, why: str):
            return HilError(f"run spec: {field}: {getattr(self, field)!r}: {why}")
        if self.mode not in MODES:
            raise bad("mode", f"must be one of {', '.join(MODES)}")
        if self.mode == "scaled" and not self.scale > 0:
            raise bad("scale", "must be > 0")
        if not self.period_s > 0:
            raise bad("period_s", "must be > 0 s")
        if self.duration_s is not None and not self.duration_s >= 0:
            raise bad("duration_s", "must be >= 0 s")
        if int(self.watchdog_cycles) < 1:
            raise bad("watchdog_cycles", "must be >= 1")
        if self.bus_io not in BUS_IO:
            raise bad("bus_io", f"must be one of {', '.join(BUS_IO)}")
        if self.control_history_s is not None and self.control_history_s < 0:
            raise bad("control_history_s", "must be >= 0 s")
        if self.live is None and (self.live_write or self.live_allow_origins):
            raise bad("live", "live_write and live_allow_origins need a live view")
        if int(self.trace_every) < 0:
            raise bad("trace_every", "must be >= 0")
        if not self.play_bus_at_s >= 0:
            raise bad("play_bus_at_s", "must be >= 0 s")

    # ---- construction ----------------------------------------------------------------
    @classmethod
    def from_profile(cls, profile: Profile | str | Path, **overrides) -> "RunSpec":
        """The run of ``profile`` (a loaded one, or a name or path to load) as its
        ``bridge:`` section says, with ``overrides`` (field name -> value) over it."""
        prof = profile if isinstance(profile, Profile) else load_profile(profile)
        return cls.from_section(prof.bridge, str(prof.path), profile=prof, **overrides)

    @classmethod
    def from_section(cls, bridge: BridgeSection | dict | None, source: str = "profile",
                     **overrides) -> "RunSpec":
        """The run a ``bridge:`` section describes (checked, or a raw mapping checked here,
        ``source`` naming it in errors), with ``overrides`` over it."""
        b = bridge if isinstance(bridge, BridgeSection) else BridgeSection.parse(bridge, source)
        base = dict(period_s=b.period_s, watchdog_cycles=b.watchdog_cycles,
                    resume_frames=b.resume_frames, counter_max_delta=b.counter_max_delta,
                    lockstep_timeout_s=b.lockstep_timeout_s, spin_s=b.spin_s,
                    bus_io=b.bus_io, tunable=tuple(b.tunable))
        unknown = set(overrides) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise HilError(f"run spec: {', '.join(sorted(unknown))}: not a field of a run "
                           f"(fields: {', '.join(f.name for f in dataclasses.fields(cls))})")
        for k in ("bus_options", "faults", "tunable", "live_allow_origins"):
            if overrides.get(k) is not None:
                overrides[k] = tuple(overrides[k])
        return cls(**{**base, **overrides})

    # ---- what the parts count in -----------------------------------------------------
    @property
    def period_ns(self) -> int:
        """The cycle in integer nanoseconds (the pacer's unit)."""
        return int(round(self.period_s * 1e9))

    @property
    def spin_ns(self) -> int:
        return int(round(self.spin_s * 1e9))

    @property
    def lockstep_idle_s(self) -> float:
        """Lockstep: the wait [s] after a cycle the ECU did not answer (or in the safe
        state): a tenth of ``lockstep_timeout_s``, so a silent ECU costs little."""
        return self.lockstep_timeout_s * LOCKSTEP_IDLE_SHARE

    @property
    def history_s(self) -> float:
        """Simulated seconds of per-cycle values the control path keeps."""
        if self.control_history_s is not None:
            return float(self.control_history_s)
        return DEFAULT_HISTORY_S if self.control_path else 0.0

    @property
    def realtime(self) -> bool:
        """Whether the loop asks for SCHED_FIFO, affinity and mlockall."""
        return self.realtime_setup and self.mode != "fast"

    @property
    def name(self) -> str:
        return self.profile.name if self.profile is not None else "bench"
