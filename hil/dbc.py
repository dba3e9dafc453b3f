"""The ECU contract: the DBC of a profile, built with cantools from the profile's
``bridge.frames`` section (a declarative frame spec), and ``hil dbc`` that exports it.

Frame spec (YAML, one entry per frame)::

    FL_Cmd:
      id: 0x100
      direction: command        # ECU -> bench; "sensor" is bench -> ECU
      cycle_ms: 1
      dlc: 4                    # default 8
      signals:
        speed_ref: {start: 16, length: 16, signed: true, scale: 0.02, input: speed_ref,
                    min: -471, max: 471, unit: rad/s}

A signal is one of:
- ``input: NAME``: a plant input (command frames), SI, ``scale``/``offset``/``min``/``max``;
- ``output: NAME``: a plant output in SI (sensor frames), e.g. the drive's speed and torque;
- ``channel: NAME``: a transducer channel (hil.channels): the signal carries the channel's
  counts (unit "counts", 0..counts_max) or volts (unit "V", 1 mV per bit) as the profile's
  channel chooses, so that the ECU does its own scaling;
- ``role: tick`` (bench cycle counter mod 2^length) or ``role: state`` (0 running, 1 safe).

Every command frame gets the E2E signals ``CRC`` (byte 0) and ``AliveCounter`` (byte 1,
bits 0..3), see hil.e2e. Byte order is little endian (Intel) throughout; ``start`` is the
DBC start bit. Cycle times go into the DBC as ``GenMsgCycleTime``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cantools
from cantools.database.can import Database, Message, Node, Signal
from cantools.database.conversion import BaseConversion, IdentityConversion

from hil.busload import BusLoad, bus_load, check_bus_load
from hil.errors import HilError

NODE_ECU = "ECU"
NODE_BENCH = "BENCH"
KINDS = ("input", "output", "channel", "role")


@dataclass
class SignalDef:
    name: str
    kind: str            # input | output | channel | tick | state | crc | counter
    ref: str | None      # plant input / output / channel name
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str
    signal: Signal | None = None

    def raw_limits(self) -> tuple[int, int]:
        if self.signed:
            return -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        return 0, (1 << self.length) - 1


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

    @property
    def codec(self) -> "FrameCodec":
        """The precompiled encoder/decoder of this frame, derived from its cantools message."""
        if self._codec is None:
            self._codec = FrameCodec(self.message)
        return self._codec

    @property
    def e2e(self) -> bool:
        return self.direction == "command"

    def by_kind(self, kind: str) -> list[SignalDef]:
        return [s for s in self.signals if s.kind == kind]


@dataclass
class Contract:
    name: str
    frames: list[FrameDef]
    bitrate: int
    db: Database
    by_id: dict[int, FrameDef] = field(default_factory=dict)

    def __post_init__(self):
        self.by_id = {f.frame_id: f for f in self.frames}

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

    def bus_load(self) -> BusLoad:
        return bus_load([(f.name, f.dlc, f.extended, f.cycle_ms * 1e-3) for f in self.frames],
                        self.bitrate)

    def dbc_text(self) -> str:
        return self.db.as_dbc_string()


def _num(where: str, v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise HilError(f"{where}: {what}: {v!r} is not a number")
    return float(v)


def _channel_layout(where: str, ch, length: int) -> tuple[float, float, float, str]:
    """(scale, min, max, unit) of a signal that carries a transducer channel."""
    enc = getattr(ch, "encoding", "counts")
    if enc == "counts":
        cmax = int(getattr(ch, "counts_max"))
        if cmax > (1 << length) - 1:
            raise HilError(f"{where}: length: {length} bits cannot hold {cmax} counts")
        return 1.0, 0.0, float(cmax), "counts"
    if enc == "volts":
        vmin = float(getattr(ch, "out_min", 0.0) or 0.0)
        vmax = getattr(ch, "out_max", None)
        scale = 0.001
        signed = vmin < 0
        rlo = -(1 << (length - 1)) if signed else 0
        rhi = (1 << (length - 1)) - 1 if signed else (1 << length) - 1
        vmax = rhi * scale if vmax is None else float(vmax)
        if vmax > rhi * scale + 1e-9 or vmin < rlo * scale - 1e-9:
            raise HilError(f"{where}: length: {length} bits at 1 mV cannot hold {vmin}..{vmax} V")
        return scale, vmin, vmax, "V"
    raise HilError(f"{where}: channel encoding {enc!r} is neither counts nor volts")


def build_contract(name: str, bridge: dict, *, inputs, outputs, channels: dict | None,
                   source: str = "profile") -> Contract:
    """Build the frame set and its cantools database from a ``bridge:`` section."""
    if not isinstance(bridge, dict) or "frames" not in bridge:
        raise HilError(f"{source}: bridge.frames: missing (the DBC frame spec)")
    specs = bridge["frames"]
    if not isinstance(specs, dict) or not specs:
        raise HilError(f"{source}: bridge.frames: expected a mapping of frame name -> spec")
    bitrate = bridge.get("bitrate", 500000)
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0:
        raise HilError(f"{source}: bridge.bitrate: {bitrate!r} is not a positive integer (bit/s)")
    frames: list[FrameDef] = []
    messages: list[Message] = []
    seen_ids: dict[int, str] = {}
    for fname, spec in specs.items():
        where = f"{source}: bridge.frames.{fname}"
        if not isinstance(spec, dict):
            raise HilError(f"{where}: expected a mapping")
        fid = spec.get("id")
        if isinstance(fid, bool) or not isinstance(fid, int) or not 0 <= fid <= 0x1FFFFFFF:
            raise HilError(f"{where}.id: {fid!r} is not a CAN id")
        extended = bool(spec.get("extended", fid > 0x7FF))
        if fid in seen_ids:
            raise HilError(f"{where}.id: 0x{fid:X} already used by {seen_ids[fid]}")
        seen_ids[fid] = fname
        direction = spec.get("direction")
        if direction not in ("command", "sensor"):
            raise HilError(f"{where}.direction: {direction!r} must be command or sensor")
        cycle_ms = _num(where, spec.get("cycle_ms"), "cycle_ms")
        if cycle_ms <= 0:
            raise HilError(f"{where}.cycle_ms: must be > 0")
        dlc = int(spec.get("dlc", 8))
        if not 1 <= dlc <= 8:
            raise HilError(f"{where}.dlc: {dlc} must be 1..8 (classic CAN)")
        sigs: list[SignalDef] = []
        if direction == "command":
            sigs.append(SignalDef("CRC", "crc", None, 0, 8, False, 1.0, 0.0, 0, 255, ""))
            sigs.append(SignalDef("AliveCounter", "counter", None, 8, 4, False, 1.0, 0.0, 0, 15, ""))
        for sname, s in (spec.get("signals") or {}).items():
            w = f"{where}.signals.{sname}"
            if not isinstance(s, dict):
                raise HilError(f"{w}: expected a mapping")
            keys = [k for k in KINDS if k in s]
            if len(keys) != 1:
                raise HilError(f"{w}: give exactly one of {', '.join(KINDS)}")
            kind, ref = keys[0], str(s[keys[0]])
            if kind == "role":
                if ref not in ("tick", "state"):
                    raise HilError(f"{w}.role: {ref!r} must be tick or state")
                kind, ref = ref, None
            if kind == "input" and direction != "command":
                raise HilError(f"{w}: a plant input belongs in a command frame")
            if kind in ("output", "channel", "tick", "state") and direction != "sensor":
                raise HilError(f"{w}: {kind} signals belong in a sensor frame")
            if kind == "input" and ref not in inputs:
                raise HilError(f"{w}.input: {ref!r} is not an input of the rig ({', '.join(inputs)})")
            if kind == "output" and ref not in outputs:
                raise HilError(f"{w}.output: {ref!r} is not an output of the rig")
            start = int(s.get("start", -1))
            length = int(s.get("length", 0))
            if start < 0 or length < 1 or start + length > 8 * dlc:
                raise HilError(f"{w}: start {start} / length {length} do not fit in {dlc} bytes")
            signed = bool(s.get("signed", False))
            scale = _num(w, s.get("scale", 1.0), "scale")
            offset = _num(w, s.get("offset", 0.0), "offset")
            unit = str(s.get("unit", "-"))
            if kind == "channel":
                if channels is None or ref not in channels:
                    raise HilError(f"{w}.channel: {ref!r} is not a transducer channel of the profile")
                scale, lo, hi, unit = _channel_layout(w, channels[ref], length)
                signed = lo < 0          # volts of a bipolar channel (-1..1 drive signals)
                offset = 0.0
            elif kind in ("tick", "state"):
                lo, hi, unit = 0.0, float((1 << length) - 1), "-"
                scale, offset = 1.0, 0.0
            else:
                lo = _num(w, s.get("min"), "min")
                hi = _num(w, s.get("max"), "max")
                if not lo < hi:
                    raise HilError(f"{w}: min {lo} must be below max {hi}")
            sd = SignalDef(sname, kind, ref, start, length, signed, scale, offset, lo, hi, unit)
            rlo, rhi = sd.raw_limits()
            if (lo - offset) / scale < rlo - 1e-6 or (hi - offset) / scale > rhi + 1e-6:
                raise HilError(f"{w}: range {lo}..{hi} {unit} does not fit {length} bits at scale {scale}")
            sigs.append(sd)
        # overlap check
        used = [0] * (8 * dlc)
        for sd in sigs:
            for b in range(sd.start, sd.start + sd.length):
                if used[b]:
                    raise HilError(f"{where}.signals.{sd.name}: bit {b} overlaps another signal")
                used[b] = 1
        sender, receiver = (NODE_ECU, NODE_BENCH) if direction == "command" else (NODE_BENCH, NODE_ECU)
        csigs = []
        for sd in sigs:
            choices = {0: "running", 1: "safe_state"} if sd.kind == "state" else None
            conv = BaseConversion.factory(scale=sd.scale, offset=sd.offset, choices=choices,
                                          is_float=False)
            sd.signal = Signal(sd.name, sd.start, sd.length, "little_endian", sd.signed,
                               conversion=conv, minimum=sd.minimum, maximum=sd.maximum,
                               unit=sd.unit, receivers=[receiver],
                               comment=(f"{sd.kind}: {sd.ref}" if sd.ref else sd.kind))
            csigs.append(sd.signal)
        msg = Message(frame_id=fid, name=fname, length=dlc, signals=csigs, senders=[sender],
                      cycle_time=int(round(cycle_ms)) if float(cycle_ms).is_integer() else None,
                      is_extended_frame=extended,
                      comment=f"{direction}; cycle {cycle_ms:g} ms"
                              + ("; E2E: CRC-8/SAE-J1850 byte 0, alive counter byte 1 bits 0-3" if direction == "command" else ""))
        messages.append(msg)
        frames.append(FrameDef(fname, fid, direction, cycle_ms, dlc, sigs, extended, msg))
    if not any(f.direction == "command" for f in frames):
        raise HilError(f"{source}: bridge.frames: no command frame")
    db = Database(messages=messages, nodes=[Node(NODE_ECU), Node(NODE_BENCH)])
    db.refresh()
    return Contract(name=name, frames=frames, bitrate=int(bitrate), db=db)


class FrameCodec:
    """Encode/decode one frame as cantools does, with the layout precompiled at start-up.

    Everything is derived from the cantools :class:`Message` (so the DBC stays the single
    contract): each signal's start bit, length, signedness, and cantools' own conversion
    object (``numeric_scaled_to_raw`` / ``raw_to_scaled``, so rounding and scaling are
    cantools' to the bit). Only the bit packing is done here: for little-endian (Intel)
    integer signals the payload as an integer is ``sum(raw_i & mask_i) << start_i``, which
    is what bitstruct builds. ``encode`` costs ~0.5 us instead of cantools' ~2-9 us.

    A frame it cannot express exactly (big-endian or float signals, multiplexing) uses
    cantools for everything (``fast`` False); a raw value outside its signal's bits or a
    payload of the wrong length is handed to cantools as well, so errors are cantools'.
    tests/test_bridge_contract.py checks both directions against cantools on every signal.
    """

    __slots__ = ("message", "length", "fast", "_enc", "_dec")

    def __init__(self, message: Message):
        self.message = message
        self.length = message.length
        sigs = list(message.signals)
        self.fast = (not message.is_multiplexed() and not message.is_container
                     and all(s.byte_order == "little_endian" and not s.conversion.is_float
                             and not s.is_multiplexer and s.multiplexer_ids is None
                             for s in sigs))
        self._enc = []
        self._dec = []
        for s in sigs:
            mask = (1 << s.length) - 1
            if s.is_signed:
                rlo, rhi = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
            else:
                rlo, rhi = 0, mask
            conv = s.conversion
            # cantools' IdentityConversion (integer): scaled -> raw is round(), raw -> scaled
            # is the raw value itself; called directly (the same operations, one call less)
            ident = isinstance(conv, IdentityConversion) and not conv.is_float
            self._enc.append((s.name, round if ident else conv.numeric_scaled_to_raw,
                              s.start, mask, rlo, rhi))
            sign = (1 << (s.length - 1)) if s.is_signed else 0
            self._dec.append((s.name, s.start, mask, sign, None if ident else conv.raw_to_scaled))
        self._enc = tuple(self._enc)
        self._dec = tuple(self._dec)

    def encode(self, values: dict) -> bytes:
        """``message.encode(values, scaling=True, padding=False, strict=False)``."""
        if self.fast:
            n = 0
            for name, to_raw, start, mask, rlo, rhi in self._enc:
                v = values[name]
                if type(v) is not int and type(v) is not float:
                    break
                r = to_raw(v)
                if r < rlo or r > rhi:
                    break
                n |= (r & mask) << start
            else:
                return n.to_bytes(self.length, "little")
        return self.message.encode(values, scaling=True, padding=False, strict=False)

    def decode(self, data) -> dict:
        """``message.decode(data, decode_choices=False, scaling=True)``."""
        if self.fast and len(data) == self.length:
            n = int.from_bytes(data, "little")
            out = {}
            for name, start, mask, sign, to_scaled in self._dec:
                r = (n >> start) & mask
                if r & sign:
                    r -= mask + 1
                out[name] = r if to_scaled is None else to_scaled(r, False)
            return out
        return self.message.decode(data, decode_choices=False, scaling=True)

    def decoder(self, names) -> tuple:
        """The decode plan of the named signals only, ``((name, start, mask, sign, fn), ...)``
        applied to ``int.from_bytes(data, "little")`` as in :meth:`decode`; None when the
        frame is not ``fast``."""
        if not self.fast:
            return None
        by = {d[0]: d for d in self._dec}
        return tuple(by[n] for n in names)


def profile_channels(profile):
    """The profile's transducer channels (hil.channels: ``{name: AnalogChannel}``)."""
    from hil.channels import build_channels
    return build_channels(profile)


def contract_for(profile, channels=None, warn=print) -> Contract:
    if channels is None:
        channels = profile_channels(profile)
    c = build_contract(profile.name, profile.section("bridge") or {}, inputs=profile.model.inputs,
                       outputs=profile.model.outputs, channels=channels, source=str(profile.path))
    check_bus_load(c.bus_load(), str(profile.path), warn=warn)
    return c


def cmd_dbc(args) -> int:
    import sys
    from hil.profile import load_profile
    prof = load_profile(args.profile)
    c = contract_for(prof, warn=lambda m: print(m, file=sys.stderr))
    text = c.dbc_text()
    # cantools must read back what it wrote
    cantools.database.load_string(text, "dbc")
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(text)
        print(f"wrote {args.output}: {len(c.frames)} frames, {c.bus_load().summary()}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
