"""The contract's frame set as the bridge and the reference controller see it: frames,
their signals (what each carries for the rig) and the cantools messages that encode them.
Built from our own frame spec (hil.contract.dbc) or from the ECU team's DBC and a mapping
(hil.contract.external)."""

from __future__ import annotations

from dataclasses import dataclass, field

from cantools.database.can import Database, Message, Signal
from cantools.database.can.formats.dbc import DbcSpecifics

from hil.config.schema import SignalKind
from hil.contract import e2e
from hil.contract.busload import BusLoad, bus_load
from hil.contract.codec import FrameCodec
from hil.errors import HilError


# the kinds only a sensor frame carries (the bench sends them), and the E2E scheme's own
SENSOR_KINDS = (SignalKind.OUTPUT, SignalKind.CHANNEL, SignalKind.TICK, SignalKind.STATE)
E2E_KINDS = (SignalKind.CRC, SignalKind.COUNTER)


@dataclass(kw_only=True)
class SignalDef:
    """One signal of a frame as both ends use it: its bits, its scaling to the bench's
    units and what it carries for the rig. Built by keyword only (hil.contract.dbc from
    ``bridge.frames``, hil.contract.external from the ECU's DBC and the mapping).

    - ``name``: the signal's name in the DBC.
    - ``kind``: what it carries (:class:`SignalKind`: input, output, channel, tick, state,
      crc, counter, mux, const).
    - ``ref``: what the kind refers to: the plant input's or output's name, the transducer
      channel's name; a mux's pages (a tuple of multiplexer values); a const's value in
      bench units; None for tick, state, crc and counter.
    - ``start``: the DBC start bit (bit).
    - ``length``: the signal's length (bits).
    - ``signed``: a signed raw value.
    - ``scale``: bench units per raw step (SI per bit; 1 for counts and bench signals).
    - ``offset``: the bench value at raw 0 (SI).
    - ``minimum``, ``maximum``: the signal's range in bench units (SI; counts for a counts
      channel, V for a volts channel); a value outside is clamped and counted.
    - ``unit``: the signal's unit as the bench reads it (an SI unit, ``counts``, ``V`` or
      ``-``).
    - ``signal``: its cantools signal (our DBC's, or the ECU DBC's in bench units).
    - ``carries``: channel signals: ``counts``, ``volts`` or ``value`` (None: by the unit).
    - ``fail``: channel signals: what a failed channel sends, as a label for the events
      (:func:`set_fail`); ``fail_value``: that value in bench units (None: the maximum).
    """
    name: str
    kind: SignalKind
    ref: str | float | tuple | None
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str
    signal: Signal | None = None
    carries: str | None = None
    fail: str = "max"
    fail_value: float | None = None

    @property
    def channel_form(self) -> str:
        """What a channel signal carries: the channel's ``counts``, its ``volts`` or its
        measured ``value`` in engineering units (SI on the bench's side)."""
        if self.carries is not None:
            return self.carries
        return "counts" if self.unit == "counts" else "volts"

    def raw_limits(self) -> tuple[int, int]:
        if self.signed:
            return -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        return 0, (1 << self.length) - 1


def set_fail(sd: SignalDef, spec, where: str, choices: dict | None = None,
             is_float: bool = False) -> None:
    """What channel signal ``sd`` sends while its channel has failed (NaN), from the
    mapping's ``fail:`` (hil.config.schema.FailValue; None: the signal's maximum): its SI
    value in ``sd.fail_value`` and a label for the events in ``sd.fail``. A raw value must
    fit the signal's bits; a name must be in the DBC's value table (``choices``)."""
    kind = "max" if spec is None else spec.kind
    if kind in ("max", "min"):
        sd.fail, sd.fail_value = kind, float(sd.maximum if kind == "max" else sd.minimum)
        return
    if is_float:
        raise HilError(f"{where}.fail: {kind}: a float signal has no raw values; use max or min")
    n = sd.length
    if kind == "raw":
        raw = spec.raw
    elif kind == "choice":
        by_name = {str(v): int(r) for r, v in (choices or {}).items()}
        if spec.name not in by_name:
            have = ", ".join(by_name) or "none"
            raise HilError(f"{where}.fail: {spec.name!r}: neither max, min, error, "
                           f"not_available nor a name of the DBC's value table ({have})")
        raw = by_name[spec.name]
    elif kind == "error":          # J1939-71: error indicator
        raw = (0xFE << (n - 8)) if n >= 8 else (1 << n) - 2
    else:                          # not_available: all ones
        raw = (1 << n) - 1
    if sd.signed and kind in ("error", "not_available") and raw >= 1 << (n - 1):
        raw -= 1 << n               # the same bits, as the signed raw value
    lo, hi = sd.raw_limits()
    if not lo <= raw <= hi:
        raise HilError(f"{where}.fail: raw {raw} does not fit {n} "
                       f"{'signed ' if sd.signed else ''}bits ({lo}..{hi})")
    sd.fail_value = raw * sd.scale + sd.offset
    sd.fail = f"{kind if kind != 'choice' else spec.name} (raw 0x{raw & ((1 << n) - 1):X})"


@dataclass
class FrameDef:
    name: str
    frame_id: int
    direction: str       # command | sensor
    cycle_ms: float
    dlc: int
    signals: list[SignalDef]
    extended: bool = False
    message: Message | None = None
    _codec: "FrameCodec | None" = field(default=None, repr=False, compare=False)
    is_fd: bool = False  # part of the frame's identity (our own contract: classic CAN)
    scheme: "e2e.Scheme | None" = None   # None: ours on command frames, none on sensor frames
    source_message: Message | None = None  # an external contract's message as the DBC has it
    watchdog_s: float | None = None      # command frames: no valid frame this long -> safe state

    @property
    def identity(self) -> tuple[int, bool, bool]:
        """What makes a frame this frame on the wire: id, id type (29-bit?), CAN FD."""
        return self.frame_id, self.extended, self.is_fd

    @property
    def codec(self) -> "FrameCodec":
        """The precompiled encoder/decoder of this frame, derived from its cantools message."""
        if self._codec is None:
            self._codec = FrameCodec(self.message)
        return self._codec

    @property
    def e2e_scheme(self) -> "e2e.Scheme":
        """The frame's E2E scheme (hil.contract.e2e)."""
        if self.scheme is None:
            self.scheme = e2e.Ours(self.frame_id) if self.direction == "command" else e2e.Scheme()
        return self.scheme

    @property
    def e2e(self) -> bool:
        return self.e2e_scheme.name != "none"

    @property
    def multiplexed(self) -> bool:
        return any(s.kind == SignalKind.MUX for s in self.signals)

    def by_kind(self, kind: SignalKind) -> list[SignalDef]:
        return [s for s in self.signals if s.kind == kind]


@dataclass
class EcuFrame:
    """A frame the ECU sends, as the contract's DBC describes it: a command frame the
    mapping binds (``command``) or one it does not (a status or diagnostic frame). The
    bridge decodes every signal of it with ``message`` (the DBC's own message: the DBC's
    units) and times its arrivals against ``cycle_ms`` (hil.runtime.ecu_frames)."""
    name: str
    frame_id: int
    extended: bool
    is_fd: bool
    dlc: int
    cycle_ms: float | None       # GenMsgCycleTime; None: the DBC gives none
    message: Message
    command: FrameDef | None = None

    @property
    def identity(self) -> tuple[int, bool, bool]:
        return self.frame_id, self.extended, self.is_fd

    @property
    def signal_names(self) -> list[str]:
        return [s.name for s in self.message.signals]


def _kind(f: FrameDef) -> str:
    return ("29-bit" if f.extended else "11-bit") + (" FD" if f.is_fd else "")


@dataclass
class Contract:
    name: str
    frames: list[FrameDef]
    bitrate: int
    db: Database
    by_id: dict[int, FrameDef] = field(default_factory=dict)   # id number -> frame (unique)
    source: str | None = None          # an external contract: its DBC/ARXML/KCD file
    data_bitrate: int | None = None    # CAN FD data phase (bit-rate switch)
    j1939: object | None = None        # the bench's J1939 node (hil.contract.j1939)
    # every frame the ECU sends that the DBC describes: the command frames and the ECU's
    # own frames the mapping does not bind (None: the command frames, from __post_init__)
    ecu_frames: list | None = None

    def __post_init__(self):
        # A frame's identity on the bus is its id, id type and FD-ness; the bench keys its
        # frames by the id number and checks the type and FD-ness on receipt (hil.contract.
        # endpoint), so two frames of one contract may not share an id number (an 11-bit and
        # a 29-bit 0x100, say): refused here, with both names.
        self.by_id = {}
        for f in self.frames:
            other = self.by_id.get(f.frame_id)
            if other is not None:
                raise HilError(f"{self.source or self.name}: frames {other.name} and {f.name} "
                               f"share the id 0x{f.frame_id:X} ({_kind(other)} and {_kind(f)}): "
                               "one contract needs distinct id numbers")
            self.by_id[f.frame_id] = f
        if self.ecu_frames is None:
            self.ecu_frames = [EcuFrame(f.name, f.frame_id, bool(f.extended), bool(f.is_fd),
                                        f.dlc, f.cycle_ms, f.source_message or f.message, f)
                               for f in self.commands]

    @property
    def ecu_own(self) -> list:
        """The ECU's frames the mapping does not bind (status, diagnosis)."""
        return [e for e in self.ecu_frames if e.command is None]

    @property
    def has_fd(self) -> bool:
        """A CAN FD frame in the set: the bus must be opened in FD mode (hil.runtime.bus)."""
        return any(f.is_fd for f in self.frames)

    @property
    def commands(self) -> list[FrameDef]:
        return [f for f in self.frames if f.direction == "command"]

    @property
    def sensors(self) -> list[FrameDef]:
        return [f for f in self.frames if f.direction == "sensor"]

    def frame(self, name: str) -> FrameDef:
        for f in self.frames:
            if f.name == name:
                return f
        raise KeyError(name)

    def bus_load(self, ecu_own: bool = False) -> BusLoad:
        """The worst-case load of the mapped frames; ``ecu_own``: with the ECU's own
        frames that have a cycle time (they share the bus)."""
        rows = [(f.name, f.dlc, f.extended, f.cycle_ms * 1e-3, f.is_fd) for f in self.frames]
        if ecu_own:
            rows += [(e.name, e.dlc, e.extended, e.cycle_ms * 1e-3, e.is_fd)
                     for e in self.ecu_own if e.cycle_ms]
        return bus_load(rows, self.bitrate, data_bitrate=self.data_bitrate)

    def dbc_text(self) -> str:
        """The frame set as DBC text that cantools reads back. An external contract's
        messages keep the attributes the ECU's DBC gave them (``VFrameFormat`` of an FD
        frame); cantools writes those (``BA_``) without their definitions (``BA_DEF_``)
        unless the database holds them, so every attribute a message or signal carries has
        its definition added first."""
        defs = {}
        for m in self.db.messages:
            for obj in (m, *m.signals):
                for name, attr in (obj.dbc.attributes.items() if obj.dbc is not None else ()):
                    defs.setdefault(name, attr.definition)
        if defs:
            if self.db.dbc is None:
                self.db.dbc = DbcSpecifics()
            have = self.db.dbc.attribute_definitions
            for name, d in defs.items():
                have.setdefault(name, d)
        return self.db.as_dbc_string()


