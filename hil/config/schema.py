"""The checked sections of a profile: one frozen dataclass each, read and validated when the
profile loads (hil.profiles.load_profile), so a bad value fails there with one line
``FILE: dotted.place: problem`` and the users read typed SI values, never the raw YAML.

The sections that need only the YAML (``bridge:`` with its ``controller:``, ``logging:``)
are read by :func:`check_sections`, which the ECU side uses too (it does not load the rig).
The sections whose keys are names of the rig (``solver:``, ``defaults:``, ``variants:``,
``sensor_effects:``) are read with the rig's tables by :func:`solver_section`,
:func:`defaults_section`, :func:`variants_section` and :func:`sensor_effects_section`.

Each field of a section dataclass carries in its metadata the YAML key, the SI unit, the
bounds and a description; the dataclass default is the value used when the key is absent
(its source is in the description).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field, fields
from enum import StrEnum
from pathlib import Path
from typing import Any, Callable

from hil.config.quantity import bounds, quantity
from hil.config.units import UNITS
from hil.errors import HilError


class ProfileError(HilError, ValueError):
    """A broken profile; the message is one line: file, dotted place, problem."""


# ------------------------------------------------------------------------------ field kinds
def q(key: str, dim: str, default, doc: str, *, lo: float = -math.inf, hi: float = math.inf,
      positive: bool = False, bare: str | None = None):
    """A quantity field: ``{value, unit, source}`` in any unit of ``dim``, stored in SI.
    ``bare``: the unit a bare number is taken in (None: a bare number is refused)."""
    return field(default=default, metadata={"key": key, "kind": "q", "dim": dim, "doc": doc,
                                            "lo": lo, "hi": hi, "positive": positive,
                                            "bare": bare})


def n(key: str, default: int, doc: str, *, lo: int, hi: int, unit: str = "-"):
    """An integer field (``unit`` is what it counts)."""
    return field(default=default, metadata={"key": key, "kind": "int", "doc": doc,
                                            "lo": lo, "hi": hi, "unit": unit})


def choice(key: str, default: str, doc: str, options: tuple[str, ...]):
    return field(default=default, metadata={"key": key, "kind": "choice", "doc": doc,
                                            "options": options})


def text(key: str, doc: str):
    """An optional string field (a name: cycle, signal)."""
    return field(default=None, metadata={"key": key, "kind": "str", "doc": doc})


def names(key: str, doc: str):
    """A list of names (dotted parameter names, signal names), empty by default."""
    return field(default=(), metadata={"key": key, "kind": "names", "doc": doc})


def number(key: str, default, doc: str, *, nonzero: bool = False, positive: bool = False):
    """A plain finite number without a unit (a DBC scale, offset or range end)."""
    return field(default=default, metadata={"key": key, "kind": "num", "doc": doc,
                                            "nonzero": nonzero, "positive": positive})


def flag(key: str, default, doc: str):
    """true or false."""
    return field(default=default, metadata={"key": key, "kind": "bool", "doc": doc})


def mapping(key: str, doc: str, parse: Callable[[Any, str, str], Any] | None = None):
    """A mapping field, checked by ``parse(value, file, place)`` (default: a mapping)."""
    return field(default=None, metadata={"key": key, "kind": "map", "doc": doc,
                                         "parse": parse})


def unknown_key(file: str, place: str, key: Any, known) -> ProfileError:
    """The error for a key a section does not have, with the nearest known key
    (``place`` '' for a top-level key)."""
    close = difflib.get_close_matches(str(key), [str(k) for k in known], n=1)
    known = sorted(str(k) for k in known)
    if close:
        hint = f" (did you mean '{close[0]}'?)"
    else:
        hint = f" (known: {', '.join(known)})" if len(known) <= 20 else ""
    return ProfileError(f"{file}: {place + '.' if place else ''}{key}: unknown key{hint}")


def _mapping_of(value: Any, file: str, place: str, what: str) -> dict:
    if not isinstance(value, dict):
        raise ProfileError(f"{file}: {place}: expected {what}, got {value!r}")
    return value


def parse_section(cls, raw: Any, file: str, place: str):
    """An instance of the section dataclass ``cls`` from its raw YAML mapping."""
    if raw is None:
        raw = {}
    raw = _mapping_of(raw, file, place, f"a mapping ({place} section)")
    by_key = {f.metadata["key"]: f for f in fields(cls) if "key" in f.metadata}
    for k in raw:
        if k not in by_key:
            raise unknown_key(file, place, k, by_key)
    kw = {}
    for key, f in by_key.items():
        if key not in raw or raw[key] is None:
            continue
        v, m, where = raw[key], f.metadata, f"{place}.{key}"
        kind = m["kind"]
        if kind == "q":
            kw[f.name] = quantity(v, file, where, m["dim"], bare=m["bare"], error=ProfileError,
                                  check=bounds(m["lo"], m["hi"], m["dim"], m["positive"]))
        elif kind == "int":
            if isinstance(v, bool) or not isinstance(v, int) or not m["lo"] <= v <= m["hi"]:
                what = "" if m["unit"] == "-" else f" ({m['unit']})"
                raise ProfileError(f"{file}: {where}: {v!r} must be an integer "
                                   f"{m['lo']}..{m['hi']}{what}")
            kw[f.name] = v
        elif kind == "choice":
            if v not in m["options"]:
                opts = " or ".join(f"'{o}'" for o in m["options"])
                raise ProfileError(f"{file}: {where}: {v!r} must be {opts}")
            kw[f.name] = v
        elif kind == "str":
            if not isinstance(v, str) or not v:
                raise ProfileError(f"{file}: {where}: {v!r} must be a name")
            kw[f.name] = v
        elif kind == "names":
            if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
                raise ProfileError(f"{file}: {where}: {v!r} must be a list of names")
            if len(set(v)) != len(v):
                dup = next(x for x in v if v.count(x) > 1)
                raise ProfileError(f"{file}: {where}: '{dup}' is listed twice")
            kw[f.name] = tuple(v)
        elif kind == "num":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ProfileError(f"{file}: {where}: {v!r} is not a finite number")
            if m["nonzero"] and v == 0:
                raise ProfileError(f"{file}: {where}: 0 (must not be zero)")
            if m["positive"] and not v > 0:
                raise ProfileError(f"{file}: {where}: {v!r} must be > 0")
            kw[f.name] = float(v) if isinstance(v, float) else v
        elif kind == "bool":
            if not isinstance(v, bool):
                raise ProfileError(f"{file}: {where}: {v!r} must be true or false")
            kw[f.name] = v
        elif kind == "map":
            kw[f.name] = (m["parse"] or _plain_mapping)(v, file, where)
    for key, f in by_key.items():
        if f.metadata.get("required") and f.name not in kw:
            raise ProfileError(f"{file}: {place}.{key}: missing ({f.metadata['doc']})")
    return cls(**kw)


def required(fld):
    """The field ``fld`` (of the kinds above) must be given."""
    fld.metadata = {**fld.metadata, "required": True}
    return fld


def _plain_mapping(v: Any, file: str, place: str) -> dict:
    return dict(_mapping_of(v, file, place, "a mapping"))


# ------------------------------------------------------------------------------ controller
def _openings(v: Any, file: str, place: str) -> dict[str, dict[str, float]]:
    """``{name: {valve, pump}}``: command fractions 0..1 of one wheel-loader test opening."""
    out = {}
    for name, op in _mapping_of(v, file, place, "a mapping name -> {valve, pump}").items():
        op = _mapping_of(op, file, f"{place}.{name}", "{valve, pump}")
        entry = {}
        for k, x in op.items():
            if k not in ("valve", "pump"):
                raise unknown_key(file, f"{place}.{name}", k, ("valve", "pump"))
            entry[k] = quantity(x, file, f"{place}.{name}.{k}", "-", bare="-",
                                check=bounds(0.0, 1.0, "-"), error=ProfileError)
        out[str(name)] = entry
    return out


def cq(key: str, dim: str, doc: str, **kw):
    """A controller quantity: optional (None), a bare number taken in SI."""
    return q(key, dim, None, doc, bare=dim, **kw)


@dataclass(frozen=True)
class ControllerSection:
    """``bridge.controller:``, the reference controller's cycle (hil.ecu.controller). A key
    left out is None: the cycle of the rig then uses its own default or asks for it. A bare
    number is taken in SI."""
    cycle: str | None = text("cycle", "the cycle run by default (forklift lift_hold_lower; "
                                      "wheel loader S1..S4 or ers)")
    position: str | None = text("position", "decoded sensor signal the cycle moves on")
    speed: str | None = text("speed", "decoded motor speed signal (forklift)")
    openings: dict | None = mapping("openings", "wheel loader: test openings {name: {valve, "
                                                "pump}} as command fractions 0..1", _openings)
    target_height: float | None = cq("target_height", "m", "forklift: lift target")
    bottom_height: float | None = cq("bottom_height", "m", "forklift: lowering stop")
    speed_max: float | None = cq("speed_max", "rad/s", "forklift: motor speed of a move",
                                 positive=True)
    speed_min: float | None = cq("speed_min", "rad/s", "forklift: creep speed at the end of "
                                 "a move", lo=0.0)
    ramp_time: float | None = cq("ramp_time", "s", "forklift: 0 to speed_max", positive=True)
    settle: float | None = cq("settle", "s", "forklift: standstill before the poppet closes",
                              lo=0.0)
    top: float | None = cq("top", "m", "wheel loader: lift target")
    bottom: float | None = cq("bottom", "m", "wheel loader: lowering stop")
    max_move_time: float | None = cq("max_move_time", "s", "wheel loader: a move that takes "
                                     "longer is ended", positive=True)
    still_speed: float | None = cq("still_speed", "m/s", "wheel loader: the boom counts as "
                                   "stopped below this", positive=True)
    tolerance: float | None = cq("tolerance", "m", "position band that ends a move",
                                 positive=True)
    fault_debounce: float | None = cq("fault_debounce", "s", "a decoded channel that reads "
                                      "a fault (NaN: open wire, short, over range) this long "
                                      "stops the machine (default 5 ms)", lo=0.0)
    hold: float | None = cq("hold", "s", "hold time at the top", lo=0.0)
    idle: float | None = cq("idle", "s", "wait before the first move", lo=0.0)


# ------------------------------------------------------------------------------ failed channel
FAIL_KINDS = ("max", "min", "error", "not_available")


@dataclass(frozen=True)
class FailValue:
    """What the ECU receives in a channel signal while the channel has failed (its value
    is NaN: an open wire, a short, over range), chosen per signal with ``fail:``:

    - ``max`` (the default) / ``min``: the signal's DBC maximum / minimum;
    - ``error`` / ``not_available``: J1939's error indicator / not-available value of the
      signal's length (SAE J1939-71: 0xFE.. / 0xFF.. for 8 bits and more, 0b10 / 0b11 for
      2 bits; ``(1 << n) - 2`` / ``(1 << n) - 1`` below 8 bits);
    - ``{raw: N}``: a fixed raw value (an integer that the signal's bits hold);
    - any other name: the raw value the DBC names so (its value table, ``VAL_``)."""
    kind: str                  # max | min | error | not_available | raw | choice
    raw: int | None = None
    name: str | None = None


def fail_value(v: Any, file: str, place: str) -> FailValue:
    if isinstance(v, str) and v:
        return FailValue(v) if v in FAIL_KINDS else FailValue("choice", name=v)
    if isinstance(v, dict):
        for k in v:
            if k != "raw":
                raise unknown_key(file, place, k, ("raw",))
        r = v.get("raw")
        if isinstance(r, bool) or not isinstance(r, int):
            raise ProfileError(f"{file}: {place}.raw: {r!r} must be an integer (the raw value)")
        return FailValue("raw", raw=r)
    raise ProfileError(f"{file}: {place}: {v!r} must be {', '.join(FAIL_KINDS)}, a name of the "
                       f"DBC's value table or {{raw: N}}")


# ------------------------------------------------------------------------------ signal kinds
class SignalKind(StrEnum):
    """What a signal of a frame carries for the rig (``SignalDef.kind``, hil.contract.model).
    A ``str``: a member equals, hashes and formats as its word in the profile's YAML
    (``role: tick``), so ``SignalKind("tick")`` reads one and a message prints it bare."""
    INPUT = "input"         # a plant input the ECU commands (command frames), SI
    OUTPUT = "output"       # a plant output the bench sends (sensor frames), SI
    CHANNEL = "channel"     # a transducer channel: its counts, volts or measured value
    TICK = "tick"           # the bench tick, a cycle counter; the frame with it ends a cycle
    STATE = "state"         # the bench's state: 0 running, 1 safe state
    CRC = "crc"             # the frame's E2E checksum (written by its scheme)
    COUNTER = "counter"     # the frame's E2E alive counter (written by its scheme)
    MUX = "mux"             # a multiplexed frame's multiplexer: its pages in turn
    CONST = "const"         # a DBC signal the mapping leaves out: sent at its initial value


# the bench's own signals, ``role: NAME`` in a mapping
FRAME_ROLES = (SignalKind.TICK, SignalKind.STATE)       # bridge.frames
CONTRACT_ROLES = FRAME_ROLES + (SignalKind.CRC, SignalKind.COUNTER)   # contract.frames

# ------------------------------------------------------------------------------ bridge.frames
FRAME_KINDS = ("input", "output", "channel", "role")


@dataclass(frozen=True)
class FrameSignalSpec:
    """``bridge.frames.F.signals.S``: one signal of our own contract (hil.contract.dbc
    builds the DBC from it; the rig's names and the bits are checked there)."""
    input: str | None = text("input", "a plant input the command carries (SI)")
    output: str | None = text("output", "a plant output the sensor frame carries (SI)")
    channel: str | None = text("channel", "a transducer channel (its counts or volts)")
    role: str | None = choice("role", None, "a bench signal", FRAME_ROLES)
    start: int = required(n("start", None, "the DBC start bit", lo=0, hi=511, unit="bit"))
    length: int = required(n("length", None, "bits", lo=1, hi=64, unit="bits"))
    signed: bool = flag("signed", False, "a signed raw value")
    scale: float = number("scale", 1.0, "SI per bit", nonzero=True)
    offset: float = number("offset", 0.0, "SI at raw 0")
    minimum: float | None = number("min", None, "the signal's range, SI")
    maximum: float | None = number("max", None, "the signal's range, SI")
    unit: str | None = text("unit", "the signal's unit in the DBC")
    fail: FailValue | None = mapping("fail", "what a failed channel sends (FailValue)",
                                     fail_value)

    @property
    def kind(self) -> tuple[SignalKind, str | None]:
        """(kind, ref): input | output | channel with its name, or tick | state."""
        for k in FRAME_KINDS:
            ref = getattr(self, k)
            if ref is not None:
                return (SignalKind(ref), None) if k == "role" else (SignalKind(k), ref)
        raise AssertionError("checked at load")


def _frame_signals(v: Any, file: str, place: str) -> dict:
    out = {}
    for sname, raw in _mapping_of(v, file, place, "a mapping of signal name -> spec").items():
        w = f"{place}.{sname}"
        _mapping_of(raw, file, w, "a signal spec {start, length, input|output|channel|role, ...}")
        sp = parse_section(FrameSignalSpec, raw, file, w)
        given = [k for k in FRAME_KINDS if getattr(sp, k) is not None]
        if len(given) != 1:
            raise ProfileError(f"{file}: {w}: give exactly one of {', '.join(FRAME_KINDS)}")
        if sp.fail is not None and sp.channel is None:
            raise ProfileError(f"{file}: {w}.fail: only a channel signal fails")
        out[str(sname)] = sp
    return out


@dataclass(frozen=True)
class FrameSpec:
    """``bridge.frames.F``: one frame of our own contract (hil.contract.dbc)."""
    frame_id: int = required(n("id", None, "the CAN id", lo=0, hi=0x1FFFFFFF))
    direction: str = required(choice("direction", None, "command: ECU -> bench; sensor: "
                                     "bench -> ECU", ("command", "sensor")))
    cycle_ms: float = required(number("cycle_ms", None, "the frame's cycle time in ms",
                                       positive=True))
    dlc: int = n("dlc", 8, "bytes (classic CAN)", lo=1, hi=8, unit="bytes")
    extended: bool | None = flag("extended", None, "a 29-bit id (default: an id over 0x7FF)")
    signals: dict = mapping("signals", "signal name -> FrameSignalSpec", _frame_signals)
    watchdog_ms: float | None = number("watchdog_ms", None, "a command frame's watchdog in ms "
                                       "(default: watchdog_cycles of its own cycle)",
                                       positive=True)


def _frames(v: Any, file: str, place: str) -> dict:
    """``{frame name: FrameSpec}``, every key of every frame and signal checked."""
    specs = _mapping_of(v, file, place, "a mapping of frame name -> spec")
    out = {}
    for name, spec in specs.items():
        _mapping_of(spec, file, f"{place}.{name}", "a frame spec {id, direction, signals, ...}")
        out[str(name)] = parse_section(FrameSpec, spec, file, f"{place}.{name}")
    return out


# ------------------------------------------------------------------------------ bridge


def _bus(v: Any, file: str, place: str) -> dict:
    """python-can bus arguments: ``interface``, ``channel`` and any option of the interface."""
    spec = _mapping_of(v, file, place, "a mapping {interface, channel, options...}")
    if "interface" in spec and not isinstance(spec["interface"], str):
        raise ProfileError(f"{file}: {place}.interface: {spec['interface']!r} must be a name")
    return dict(spec)


def _controller(v: Any, file: str, place: str) -> ControllerSection:
    return parse_section(ControllerSection, v, file, place)


@dataclass(frozen=True)
class BridgeSection:
    """``bridge:``, the real-time bridge and its CAN side (hil.runtime.bridge, hil.contract)."""
    period_s: float = q("period", "s", 1e-3, "bridge cycle period (default: issue 5, 1 ms)",
                        positive=True)
    watchdog_cycles: int = n("watchdog_cycles", 50, "a command frame's own cycles without a "
                             "valid frame before the safe state, for a frame without a "
                             "watchdog time of its own", lo=1, hi=10**7, unit="cycles")
    resume_frames: int = n("resume_frames", 2, "consecutive valid commands that leave the "
                           "safe state", lo=1, hi=1000, unit="frames")
    counter_max_delta: int = n("counter_max_delta", 1, "largest accepted alive-counter step "
                               "(4-bit counter)", lo=1, hi=15)
    bitrate: int = n("bitrate", 500000, "CAN bit rate for the bus-load check", lo=1,
                     hi=10**8, unit="bit/s")
    receive_buffer: int = n("receive_buffer", 4 * 1024 * 1024, "socket receive buffer",
                            lo=0, hi=2**31 - 1, unit="bytes")
    lockstep_timeout_s: float = q("lockstep_timeout", "s", 0.2,
                                  "--fast: longest wait for the ECU per cycle", positive=True)
    spin_s: float = q("spin", "s", 500e-6, "sleep until this long before a deadline, then "
                      "spin (measured: docs/runtime.md, docs/benchmarks.md)", positive=True)
    bus_io: str = choice("bus_io", "thread", "frames in and out on threads or in the cycle",
                         ("thread", "cycle"))
    bus: dict | None = mapping("bus", "python-can bus: interface, channel, options", _bus)
    frames: dict | None = mapping("frames", "the DBC frame spec (hil.contract.dbc)", _frames)
    tunable: tuple[str, ...] = names("tunable", "plant parameters a running bench may change "
                                   "(hil ctl set, hil.runtime.control); checked against "
                                   "the rig's parameters when the profile loads")
    controller: ControllerSection = field(default_factory=ControllerSection,
                                          metadata={"key": "controller", "kind": "map",
                                                    "doc": "the reference controller",
                                                    "parse": _controller})

    @classmethod
    def parse(cls, raw: Any, file: str) -> "BridgeSection":
        return parse_section(cls, raw, file, "bridge")


# ------------------------------------------------------------------------------ contract
# The external contract: the ECU team's DBC, ARXML or KCD and how its signals bind to the
# rig (hil.contract.external builds the frame set from it). Example::
#
#     contract:
#       file: forklift_ecu.dbc          # relative to the profile; .dbc, .arxml, .kcd
#       bench_node: HIL                 # the DBC node that is the bench (checks senders)
#       j1939: {source_address: 0x80, name: 0x...}   # J1939: the bench's address and NAME
#       data_bitrate: 2000000           # CAN FD data phase, for the bus load
#       frames:
#         LiftCtrlReq:                  # a DBC message name
#           direction: command          # ECU -> bench ("sensor": bench -> ECU)
#           e2e: ours                   # none | ours | profile2 | profile5
#           signals:
#             LiftCtrlReq_Chk: {role: crc}
#             LiftCtrlReq_Ctr: {role: counter}
#             PumpSpdReq: {input: speed_ref}             # DBC unit rpm -> rad/s
#             ValveOpenReq: {input: valve_open}
#         LiftSens:
#           direction: sensor
#           signals:
#             ForkPos_cnt: {channel: x_fork, as: counts}
#             CylPress: {channel: p_cyl, as: value}      # engineering units (DBC: bar)
#             PumpPress_mV: {channel: p_pump, as: volts} # DBC unit mV
#             HilTick: {role: tick}
#
# A signal's unit is the DBC's (``unit:`` overrides it when the DBC's is not one of
# hil.config.units); values cross to the bench in SI. Unmapped signals of a sensor frame
# are sent at their initial value; a multiplexed frame's multiplexer needs no mapping.
CONTRACT_FORMATS = {".dbc": "dbc", ".arxml": "arxml", ".kcd": "kcd"}
CONTRACT_KINDS = ("input", "output", "channel", "role")
CHANNEL_FORMS = ("counts", "volts", "value")
E2E_SCHEMES = ("none", "ours", "profile2", "profile5")
STAND_IN_VALUES = ("phase", "dtc", "mode")   # contract.controller: what the stand-in writes


@dataclass(frozen=True)
class ContractSignal:
    name: str
    kind: SignalKind          # input | output | channel | tick | state | crc | counter
    ref: str | None           # plant input / output / channel name
    carries: str | None       # channel signals: counts | volts | value
    unit: str | None          # override of the DBC unit
    fail: FailValue | None = None   # channel signals: what a failed channel sends


@dataclass(frozen=True)
class ContractFrame:
    name: str
    direction: str
    e2e: str
    data_ids: tuple[int, ...] | None
    signals: dict
    watchdog_s: float | None = None   # command frames: the watchdog time (None: from the cycle)


@dataclass(frozen=True)
class ContractSection:
    """``contract:``, an external contract (hil.contract.external)."""
    file: Any                 # pathlib.Path of the DBC/ARXML/KCD
    format: str
    bench_node: str | None
    data_bitrate: int | None
    frames: dict              # name -> ContractFrame
    j1939: tuple[int, int] | None = None    # the bench's (source address, NAME)
    place: str = "contract"
    # the reference controller (the ECU stand-in) writes its own state into these signals
    # of the ECU's frames: "FRAME.SIGNAL" -> phase | dtc | mode (hil.ecu.controller)
    controller: dict = field(default_factory=dict)


def _int_field(v: Any, file: str, place: str, lo: int, hi: int, what: str = "") -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ProfileError(f"{file}: {place}: {v!r} must be an integer {lo}..{hi}{what}")
    return v


def contract_section(raw: Any, file: str, base_dir) -> ContractSection | None:
    """The shape of ``contract:`` (the DBC and the rig are checked against it by
    hil.contract.external.check_contract when the contract is built)."""
    if raw is None:
        return None
    raw = _mapping_of(raw, file, "contract", "a mapping {file, frames, ...}")
    known = ("file", "bench_node", "data_bitrate", "frames", "j1939", "controller")
    for k in raw:
        if k not in known:
            raise unknown_key(file, "contract", k, known)
    if not isinstance(raw.get("file"), str) or not raw["file"]:
        raise ProfileError(f"{file}: contract.file: missing (the ECU's DBC, ARXML or KCD)")
    path = Path(raw["file"])
    if not path.is_absolute():
        path = Path(base_dir) / path
    fmt = CONTRACT_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ProfileError(f"{file}: contract.file: {raw['file']}: not a .dbc, .arxml or .kcd file")
    if not path.is_file():
        raise ProfileError(f"{file}: contract.file: {path}: no such file")
    node = raw.get("bench_node")
    if node is not None and (not isinstance(node, str) or not node):
        raise ProfileError(f"{file}: contract.bench_node: {node!r} must be a node name")
    dbr = raw.get("data_bitrate")
    if dbr is not None:
        dbr = _int_field(dbr, file, "contract.data_bitrate", 1, 10**8, " (bit/s)")
    j1939 = None
    if raw.get("j1939") is not None:
        jr = _mapping_of(raw["j1939"], file, "contract.j1939", "a mapping {source_address, name}")
        for k in jr:
            if k not in ("source_address", "name"):
                raise unknown_key(file, "contract.j1939", k, ("source_address", "name"))
        if "source_address" not in jr or "name" not in jr:
            raise ProfileError(f"{file}: contract.j1939: give source_address and name")
        j1939 = (_int_field(jr["source_address"], file, "contract.j1939.source_address", 0, 253),
                 _int_field(jr["name"], file, "contract.j1939.name", 0, 2**64 - 1,
                            " (the 64-bit J1939 NAME)"))
    frames_raw = _mapping_of(raw.get("frames"), file, "contract.frames",
                             "a mapping of DBC frame name -> mapping")
    frames = {}
    fkeys = ("direction", "e2e", "data_id", "data_ids", "signals", "watchdog")
    for fname, spec in frames_raw.items():
        place = f"contract.frames.{fname}"
        spec = _mapping_of(spec, file, place, "a mapping {direction, e2e, signals}")
        for k in spec:
            if k not in fkeys:
                raise unknown_key(file, place, k, fkeys)
        direction = spec.get("direction")
        if direction not in ("command", "sensor", "restbus"):
            raise ProfileError(f"{file}: {place}.direction: {direction!r} must be 'command', "
                               f"'sensor' or 'restbus' (another node's frame the bench sends "
                               f"for it: hil.runtime.restbus)")
        scheme = spec.get("e2e", "none")
        if scheme not in E2E_SCHEMES:
            raise ProfileError(f"{file}: {place}.e2e: {scheme!r} must be "
                               + " or ".join(f"'{o}'" for o in E2E_SCHEMES))
        ids = None
        if "data_ids" in spec:
            lst = spec["data_ids"]
            if not isinstance(lst, list) or len(lst) != 16:
                raise ProfileError(f"{file}: {place}.data_ids: expected a list of 16 data ids "
                                   f"(one per counter value, AUTOSAR profile 2)")
            ids = tuple(_int_field(x, file, f"{place}.data_ids[{i}]", 0, 255)
                        for i, x in enumerate(lst))
        if "data_id" in spec:
            hi = 0xFF if scheme == "profile2" else 0xFFFF
            d = _int_field(spec["data_id"], file, f"{place}.data_id", 0, hi)
            ids = (d,) * 16 if scheme == "profile2" else (d,)
        if scheme in ("profile2", "profile5") and ids is None:
            raise ProfileError(f"{file}: {place}.data_id: missing (AUTOSAR {scheme} needs its "
                               f"data id{'s' if scheme == 'profile2' else ''})")
        sigs = {}
        for sname, sspec in _mapping_of(spec.get("signals") or {}, file, f"{place}.signals",
                                        "a mapping of DBC signal name -> binding").items():
            sp = f"{place}.signals.{sname}"
            sspec = _mapping_of(sspec, file, sp, "a binding {input|output|channel|role: NAME}")
            for k in sspec:
                if k not in CONTRACT_KINDS + ("as", "unit", "fail"):
                    raise unknown_key(file, sp, k, CONTRACT_KINDS + ("as", "unit", "fail"))
            kinds = [k for k in CONTRACT_KINDS if k in sspec]
            if len(kinds) != 1:
                raise ProfileError(f"{file}: {sp}: give exactly one of "
                                   + ", ".join(CONTRACT_KINDS))
            kind, ref = kinds[0], sspec[kinds[0]]
            if not isinstance(ref, str) or not ref:
                raise ProfileError(f"{file}: {sp}.{kind}: {ref!r} must be a name")
            if kind == "role":
                if ref not in CONTRACT_ROLES:
                    raise ProfileError(f"{file}: {sp}.role: {ref!r} must be "
                                       + " or ".join(f"'{o}'" for o in CONTRACT_ROLES))
                kind, ref = ref, None
            kind = SignalKind(kind)
            carries = sspec.get("as")
            if carries is not None and kind != SignalKind.CHANNEL:
                raise ProfileError(f"{file}: {sp}.as: only a channel signal says what it carries")
            if kind == SignalKind.CHANNEL:
                carries = carries or "counts"
                if carries not in CHANNEL_FORMS:
                    raise ProfileError(f"{file}: {sp}.as: {carries!r} must be "
                                       + " or ".join(f"'{o}'" for o in CHANNEL_FORMS))
            unit = sspec.get("unit")
            if unit is not None and str(unit) not in UNITS:
                raise ProfileError(f"{file}: {sp}.unit: unknown unit '{unit}'")
            fail = None
            if sspec.get("fail") is not None:
                if kind != SignalKind.CHANNEL:
                    raise ProfileError(f"{file}: {sp}.fail: only a channel signal fails")
                fail = fail_value(sspec["fail"], file, f"{sp}.fail")
            sigs[str(sname)] = ContractSignal(str(sname), kind, ref, carries,
                                              None if unit is None else str(unit), fail)
        wd = None
        if "watchdog" in spec:
            if direction != "command":
                raise ProfileError(f"{file}: {place}.watchdog: only a command frame has a watchdog")
            wd = quantity(spec["watchdog"], file, f"{place}.watchdog", "s", bare="s",
                          check=bounds(1e-4, 3600.0, "s"), error=ProfileError)
        frames[str(fname)] = ContractFrame(str(fname), direction, scheme, ids, sigs, wd)
    if not frames:
        raise ProfileError(f"{file}: contract.frames: no frame mapped")
    ctl = {}
    if raw.get("controller") is not None:
        cr = _mapping_of(raw["controller"], file, "contract.controller",
                         "a mapping FRAME.SIGNAL -> phase | dtc | mode")
        for k, v in cr.items():
            if not isinstance(k, str) or k.count(".") != 1:
                raise ProfileError(f"{file}: contract.controller.{k}: name a signal as FRAME.SIGNAL")
            if v not in STAND_IN_VALUES:
                raise ProfileError(f"{file}: contract.controller.{k}: {v!r} must be "
                                   + " or ".join(f"'{o}'" for o in STAND_IN_VALUES))
            ctl[k] = v
    return ContractSection(file=path, format=fmt, bench_node=node, data_bitrate=dbr,
                           frames=frames, j1939=j1939, controller=ctl)


# ------------------------------------------------------------------------------ diagnostics
@dataclass(frozen=True)
class DiagnosticsSection:
    """``diagnostics:``, UDS (ISO 14229) over ISO-TP (ISO 15765-2) on the contract's bus
    (docs/diagnostics.md): the CAN ids and the diagnostic description (DIDs, DTCs), a YAML
    beside the profile (hil.contract.diagnostics reads it). 11-bit ids, normal addressing."""
    description: str | None = text("description", "the diagnostic description YAML, relative "
                                                   "to the profile (DIDs, DTCs, debounce)")
    request_id: int = n("request_id", 0x7E0, "physical request id, tester -> ECU (default "
                        "0x7E0, ISO 15765-4's first ECU)", lo=0, hi=0x7FF, unit="CAN id")
    response_id: int = n("response_id", 0x7E8, "physical response id, ECU -> tester "
                         "(default 0x7E8)", lo=0, hi=0x7FF, unit="CAN id")
    functional_id: int = n("functional_id", 0x7DF, "functional request id, tester -> all "
                           "ECUs (default 0x7DF)", lo=0, hi=0x7FF, unit="CAN id")
    block_size: int = n("block_size", 0, "the ECU's flow control: consecutive frames per "
                        "block it receives (0: no limit)", lo=0, hi=255, unit="frames")
    stmin_s: float = q("stmin", "s", 0.0, "the ECU's flow control: least gap between "
                       "consecutive frames it receives (0 to 127 ms)", lo=0.0, hi=0.127,
                       bare=None)

    @classmethod
    def parse(cls, raw: Any, file: str) -> "DiagnosticsSection | None":
        if raw is None:
            return None
        sec = parse_section(cls, raw, file, "diagnostics")
        if sec.description is None:
            raise ProfileError(f"{file}: diagnostics.description: missing (the diagnostic "
                               f"description YAML: DIDs, DTCs)")
        ids = {"request_id": sec.request_id, "response_id": sec.response_id,
               "functional_id": sec.functional_id}
        for a, b in (("request_id", "response_id"), ("functional_id", "response_id"),
                     ("request_id", "functional_id")):
            if ids[a] == ids[b]:
                raise ProfileError(f"{file}: diagnostics.{b}: 0x{ids[b]:X} is also the "
                                   f"{a}")
        return sec


# ------------------------------------------------------------------------------ xcp
@dataclass(frozen=True)
class XcpSection:
    """``xcp:``, XCP on CAN (ASAM MCD-1 XCP) on the contract's bus (docs/diagnostics.md):
    the reference controller's XCP slave and the bench's master. 11-bit ids."""
    cmd_id: int = n("cmd_id", 0x6E0, "master -> slave id, the commands (CTO; default 0x6E0, "
                    "chosen: free in the shipped contracts and beside UDS's 0x7E0)",
                    lo=0, hi=0x7FF, unit="CAN id")
    res_id: int = n("res_id", 0x6E1, "slave -> master id, the answers and the DAQ frames "
                    "(default 0x6E1)", lo=0, hi=0x7FF, unit="CAN id")
    a2l: str | None = text("a2l", "the A2L of an ECU under test, relative to the profile "
                                  "(the reference controller writes its own)")

    @classmethod
    def parse(cls, raw: Any, file: str) -> "XcpSection | None":
        if raw is None:
            return None
        sec = parse_section(cls, raw, file, "xcp")
        if sec.cmd_id == sec.res_id:
            raise ProfileError(f"{file}: xcp.res_id: 0x{sec.res_id:X} is also the cmd_id")
        return sec


# ------------------------------------------------------------------------------ logging
@dataclass(frozen=True)
class LoggingSection:
    """``logging:``, the MCAP logger (hil.io.mcap_log). A bare number is taken in SI."""
    state_rate_hz: float = q("state_rate", "1/s", 100.0, "rate of the state records "
                             "(default: 100 Hz)", positive=True, bare="1/s")
    chunk_s: float = q("chunk_seconds", "s", 1.0, "MCAP chunk length, the most a crash loses "
                       "(default: issue 7, about 1 s)", positive=True, bare="s")
    commands: str = choice("commands", "hold", "how hil calibrate replays a command logged at "
                           "a lower rate than the session's samples: 'hold' (zero-order, as "
                           "the recorder held it; default) or 'interpolate' (linear between "
                           "the logged samples; a two-valued command, a switch, is held)",
                           ("hold", "interpolate"))

    @classmethod
    def parse(cls, raw: Any, file: str) -> "LoggingSection":
        return parse_section(cls, raw, file, "logging")


@dataclass(frozen=True)
class Sections:
    """The sections that need only the YAML."""
    bridge: BridgeSection
    logging: LoggingSection
    diagnostics: DiagnosticsSection | None = None
    xcp: XcpSection | None = None


def check_sections(raw: dict, file: str) -> Sections:
    """Check ``bridge:`` (with ``controller:``), ``logging:`` and ``diagnostics:`` of a raw
    profile."""
    return Sections(bridge=BridgeSection.parse(raw.get("bridge"), file),
                    logging=LoggingSection.parse(raw.get("logging"), file),
                    diagnostics=DiagnosticsSection.parse(raw.get("diagnostics"), file),
                    xcp=XcpSection.parse(raw.get("xcp"), file))


# ------------------------------------------------------------------------------ rig-named
def _params_flat(tree: Any, prefix: str, file: str, place: str, out: dict) -> dict:
    """Nested groups to dotted keys; a leaf is a mapping with a 'value' key."""
    if isinstance(tree, dict) and "value" in tree:
        out[prefix] = tree
        return out
    if not isinstance(tree, dict):
        raise ProfileError(f"{file}: {place}{'.' if prefix else ''}{prefix}: expected "
                           f"{{value, unit, source}}, got {tree!r}")
    for k, v in tree.items():
        _params_flat(v, f"{prefix}.{k}" if prefix else str(k), file, place, out)
    return out


def flatten(tree: Any, file: str, place: str) -> dict[str, Any]:
    """The leaves of a nested group, by dotted key (``place`` prefixes errors)."""
    return _params_flat(tree, "", file, place, {})


def param_leaf(leaf: Any, file: str, place: str, decl, *, need_source: bool = True,
               error: type[HilError] = ProfileError) -> float:
    """SI value of a leaf for the declared parameter ``decl`` (plant.params.Param): its
    unit's dimension (any unit when the plant declares 'SI') and its physical bounds."""
    dim = None if decl is None or decl.unit == "SI" else decl.unit
    return quantity(leaf, file, place, dim, need_source=need_source,
                    check=None if decl is None else decl.check, error=error,
                    extra=("tunable", "bounds"))


def tunable(leaf: dict, file: str, place: str, decl) -> tuple[float, float] | None | bool:
    """A parameter leaf's ``tunable: true`` (hil calibrate may fit it) and ``bounds: [lo, hi]``
    (in the leaf's unit): False when not tunable, else the SI bounds or None."""
    flag = leaf.get("tunable", False)
    if not isinstance(flag, bool):
        raise ProfileError(f"{file}: {place}.tunable: {flag!r} must be true or false")
    if "bounds" not in leaf:
        return None if flag else False
    b = leaf["bounds"]
    if not isinstance(b, (list, tuple)) or len(b) != 2:
        raise ProfileError(f"{file}: {place}.bounds: expected [min, max] in {leaf['unit']}, "
                           f"got {b!r}")
    dim = None if decl is None or decl.unit == "SI" else decl.unit
    lo, hi = (quantity({"value": x, "unit": leaf["unit"]}, file, f"{place}.bounds[{i}]", dim,
                       error=ProfileError) for i, x in enumerate(b))
    if not lo < hi:
        raise ProfileError(f"{file}: {place}.bounds: {b!r} must be [min, max] with min < max")
    return (lo, hi) if flag else False


@dataclass(frozen=True)
class SolverSection:
    """``solver:``: the plant's fixed step (the rig declares its bounds, solver.dt)."""
    dt_s: float


def solver_section(raw: Any, file: str, table) -> tuple[dict[str, float], dict[str, str]]:
    """The ``solver:`` leaves against the rig's parameter table (``solver.*``, with their
    bounds): (SI values by dotted name, sources). :class:`SolverSection` is built from the
    values, so a default the rig declares applies too."""
    values, sources = {}, {}
    if raw is None:
        return values, sources
    known = [p.name.split(".", 1)[1] for p in table if p.name.startswith("solver.")]
    for key, leaf in flatten(raw, file, "solver").items():
        full = f"solver.{key}"
        if full not in table:
            raise unknown_key(file, "solver", key, known)
        values[full] = param_leaf(leaf, file, full, table.get(full))
        sources[full] = str(leaf["source"])
    return values, sources


def defaults_section(raw: Any, file: str, inputs: tuple[str, ...],
                     input_units: dict | None = None, rig: str = "") -> dict[str, float]:
    """``defaults: {command: {value, unit, source}}`` (hil.io.session_csv): the value a
    command is held at when a session has no column for it. SI by command name."""
    if raw is None:
        return {}
    raw = _mapping_of(raw, file, "defaults", "a mapping {command: {value, unit, source}}")
    out = {}
    for name, leaf in raw.items():
        if name not in inputs:
            close = difflib.get_close_matches(str(name), list(inputs), n=1)
            hint = f"did you mean '{close[0]}'?" if close else ", ".join(inputs)
            raise ProfileError(f"{file}: defaults.{name}: not a command of rig '{rig}' "
                               f"({hint})")
        dim = (input_units or {}).get(name)
        out[str(name)] = quantity(leaf, file, f"defaults.{name}", dim, error=ProfileError)
    return out


def channel_accuracy(raw: Any, file: str, channel_units: dict | None = None
                     ) -> dict[str, float]:
    """The ``accuracy`` of each ``channels:`` entry that states one, in SI of the channel's
    unit (hil.analysis.fit's tolerance where no transducer driver gives it). The rest of a
    channel entry is the drivers' to check (hil.config.channels builds them)."""
    if raw is None:
        return {}
    raw = _mapping_of(raw, file, "channels", "a mapping of channel name -> entry")
    out = {}
    for name, entry in raw.items():
        if isinstance(entry, dict) and entry.get("accuracy") not in (None, "none"):
            out[str(name)] = quantity(entry["accuracy"], file, f"channels.{name}.accuracy",
                                      (channel_units or {}).get(name), error=ProfileError,
                                      check=bounds(0.0, unit="", positive=True))
    return out


def frame_input_units(frames: dict | None) -> dict[str, str]:
    """SI dimension of each plant input a command frame signal carries (``input`` + ``unit``
    of a ``bridge.frames`` signal), for a rig that does not declare its input units."""
    out: dict[str, str] = {}
    for fr in (frames or {}).values():
        for sig in (fr.signals or {}).values():
            if sig.input is not None and str(sig.unit) in UNITS:
                out.setdefault(sig.input, UNITS[str(sig.unit)][0])
    return out


def variants_section(raw: Any, file: str, table) -> dict[str, dict[str, float]]:
    """``variants: {name: {dotted.param: {value, unit, source}}}``: alternative parameter
    sets of the same rig (e.g. another motor). SI by variant, then parameter name."""
    if raw is None:
        return {}
    raw = _mapping_of(raw, file, "variants", "a mapping {variant: {parameter: leaf}}")
    out = {}
    for vname, entries in raw.items():
        place = f"variants.{vname}"
        entries = _mapping_of(entries, file, place, "a mapping {dotted.parameter: leaf}")
        vals = {}
        for key, leaf in entries.items():
            if key not in table:
                raise unknown_key(file, place, key, table.names)
            vals[str(key)] = param_leaf(leaf, file, f"{place}.{key}", table.get(key),
                                        need_source=False)
        out[str(vname)] = vals
    return out


def sensor_effects_section(raw: Any, file: str, table, effect_names,
                           channel_units: dict | None = None) -> dict[str, float]:
    """``sensor_effects: {effect: none | {channel: {param: leaf}}}`` for a rig that does not
    declare its sensor effects (plant.sensor_effects); ``table`` is the per-channel sensor
    parameter table, ``channel_units`` the SI unit of each channel (a parameter declared in
    the channel's unit, an offset, must have its dimension). SI by dotted name, with
    ``effects.NAME.on`` = 1 for each one given."""
    if raw is None:
        return {}
    raw = _mapping_of(raw, file, "sensor_effects", "a mapping {effect: none | parameters}")
    out = {}
    for ename, eparams in raw.items():
        if ename not in effect_names:
            raise unknown_key(file, "sensor_effects", ename, effect_names)
        if eparams in (None, "none"):
            continue
        out[f"effects.{ename}.on"] = 1.0
        for k, leaf in flatten(eparams, file, f"sensor_effects.{ename}").items():
            full = f"effects.{ename}.{k}"
            if full not in table:
                raise ProfileError(f"{file}: sensor_effects.{ename}.{k}: unknown parameter")
            decl = table.get(full)
            dim = (channel_units or {}).get(k.split(".")[0]) if decl.unit == "SI" else decl.unit
            out[full] = quantity(leaf, file, f"sensor_effects.{ename}.{k}", dim,
                                 need_source=True, check=decl.check, error=ProfileError)
    return out
