"""The diagnostic description: what an ECU answers over UDS (docs/diagnostics.md).

Data, a YAML beside the profile (``diagnostics.description``): the data identifiers (DIDs:
id, what they carry, their encoding and unit, the session they need), the DTCs (3-byte
number, name, the transducer channel and fault class they watch; on J1939 their SPN, FMI
and DM1 lamp), the debounce and the server's timing. The ECU stand-in (hil.ecu) serves it, the bench's client (hil.contract.uds)
decodes by it; both read the same file, so the two cannot disagree.

A DID's ``source``: ``software_version``, ``session`` (the active session, 0x01 / 0x03),
``state`` (the cycle's phase), ``fault`` (the latched input fault, ``<channel>_<code>``),
``target.KEY`` (a target of the cycle, ``bridge.controller`` key, SI), ``channel.NAME`` (a
transducer channel's decoded value, SI; NaN when it reads a fault) or ``raw.NAME`` (what the
channel's input read: ADC counts or volts, as the contract carries it). Types: ``ascii``
(``length`` bytes, space padded), ``float32``, ``uint8``, ``uint16`` (big-endian).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.config.quantity import bounds, quantity
from hil.config.yamlfile import read_yaml
from hil.errors import HilError
from profiles import PROFILE_DIR

# the fault classes a transducer channel's DTC watches (hil.ecu.dtc_memory); signal_error:
# a channel the contract carries as a value, at the value the contract gives a failed channel
FAULT_CLASSES = ("open_wire", "short", "out_of_range", "stale", "signal_error")
# a DTC's lamp in J1939's DM1 (hil.contract.dm.LAMPS)
DM_LAMPS = ("amber", "red", "protect", "mil")
SESSIONS = {"default": 0x01, "extended": 0x03}
TYPES = {"float32": ">f", "uint8": ">B", "uint16": ">H"}
SOURCES = ("software_version", "session", "state", "fault")
SOURCE_PREFIXES = ("target", "channel", "raw")
TOP = ("software_version", "timing", "debounce", "dids", "dtcs")


class DescriptionError(HilError, ValueError):
    """A broken diagnostic description; one line: file, dotted place, problem."""


@dataclass(frozen=True)
class Did:
    name: str
    id: int
    source: str                 # software_version | session | state | fault | target.K | ...
    type: str                   # ascii | float32 | uint8 | uint16
    length: int                 # bytes
    unit: str = "-"
    session: str = "default"    # the least session it is read in

    def encode(self, value: Any) -> bytes:
        if self.type == "ascii":
            b = str(value).encode("ascii", "replace")[: self.length]
            return b.ljust(self.length, b" ")
        if self.type == "float32":
            return struct.pack(">f", float(value))
        fmt = TYPES[self.type]
        hi = (1 << (8 * self.length)) - 1
        v = 0 if value is None or (isinstance(value, float) and not math.isfinite(value)) else value
        return struct.pack(fmt, max(0, min(hi, int(round(v)))))

    def decode(self, data: bytes) -> Any:
        if len(data) != self.length:
            raise HilError(f"DID {self.name} (0x{self.id:04X}): {len(data)} bytes, "
                           f"expected {self.length}")
        if self.type == "ascii":
            return data.decode("ascii", "replace").rstrip(" \x00")
        return struct.unpack(TYPES[self.type], data)[0]


@dataclass(frozen=True)
class Dtc:
    name: str
    number: int                 # 3 bytes: ISO 15031-6 code (2 bytes) and failure type byte
    channel: str
    fault: str                  # one of FAULT_CLASSES
    spn: int | None = None      # J1939-73: its SPN and FMI in DM1/DM2 (None: not on J1939)
    fmi: int | None = None
    lamp: str = "amber"         # the DM1 lamp it lights while active (DM_LAMPS)


@dataclass(frozen=True)
class Description:
    path: str
    software_version: str
    dids: dict[str, Did]
    dtcs: dict[str, Dtc]
    fail_s: float               # consecutive failed results before testFailed
    pass_s: float               # consecutive passed results before testFailed clears
    confirm_s: float            # testFailed this long before confirmedDTC
    stale_cycles: int           # a sensor frame missing this many of its cycles is stale
    p2_s: float                 # the server's answer time before 0x78 response pending
    p2_star_s: float            # the longest wait after a 0x78
    s3_s: float                 # a non-default session without a request this long ends
    clear_s: float              # the time erasing the fault memory takes (0x14)
    by_id: dict[int, Did] = field(default_factory=dict)
    by_number: dict[int, Dtc] = field(default_factory=dict)

    def did(self, name: str) -> Did:
        if name not in self.dids:
            raise HilError(f"{self.path}: dids: no DID named {name!r} (have "
                           f"{', '.join(self.dids)})")
        return self.dids[name]

    def dtc_name(self, number: int) -> str:
        d = self.by_number.get(number)
        return d.name if d is not None else f"0x{number:06X}"

    def snapshot_dids(self, channel: str) -> list[Did]:
        """The DIDs a DTC of ``channel`` stores in its snapshot record: those that carry
        the channel (its value, its raw input), in the description's order."""
        return [d for d in self.dids.values()
                if d.source in (f"channel.{channel}", f"raw.{channel}")]


def _map(v: Any, file: str, place: str) -> dict:
    if not isinstance(v, dict):
        raise DescriptionError(f"{file}: {place}: expected a mapping, got {v!r}")
    return v


def _int(v: Any, file: str, place: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise DescriptionError(f"{file}: {place}: {v!r} must be an integer 0x{lo:X}..0x{hi:X}")
    return v


def _keys(m: dict, file: str, place: str, known) -> None:
    for k in m:
        if k not in known:
            raise DescriptionError(f"{file}: {place}.{k}: unknown key (known: "
                                   f"{', '.join(known)})")


def _seconds(m: dict, key: str, default: float, file: str, place: str, lo=0.0) -> float:
    if key not in m:
        return default
    return quantity(m[key], file, f"{place}.{key}", "s", error=DescriptionError,
                    check=bounds(lo, math.inf, "s"))


def load_description(path: str | Path, channels=(), targets=()) -> Description:
    """The description at ``path``; ``channels`` (names) and ``targets`` (bridge.controller
    keys), when given, are what ``channel.``/``raw.``/``target.`` sources and DTCs may name."""
    file = str(path)
    raw = _map(read_yaml(Path(path), DescriptionError), file, "-")
    _keys(raw, file, "", TOP)
    sv = raw.get("software_version")
    if not isinstance(sv, str) or not sv:
        raise DescriptionError(f"{file}: software_version: {sv!r} must be a text")
    tm = _map(raw.get("timing") or {}, file, "timing")
    _keys(tm, file, "timing", ("p2", "p2_star", "s3", "clear"))
    db = _map(raw.get("debounce") or {}, file, "debounce")
    _keys(db, file, "debounce", ("fail", "pass", "confirm", "stale_cycles"))
    stale = db.get("stale_cycles", 3)
    stale = _int(stale, file, "debounce.stale_cycles", 1, 10**6)

    dids: dict[str, Did] = {}
    by_id: dict[int, Did] = {}
    for name, spec in _map(raw.get("dids") or {}, file, "dids").items():
        place = f"dids.{name}"
        spec = _map(spec, file, place)
        _keys(spec, file, place, ("id", "source", "type", "length", "unit", "session"))
        did = _int(spec.get("id"), file, f"{place}.id", 0, 0xFFFF)
        if did in by_id:
            raise DescriptionError(f"{file}: {place}.id: 0x{did:04X} is also DID "
                                   f"{by_id[did].name}")
        src = spec.get("source")
        head, _, tail = str(src).partition(".")
        if src not in SOURCES and not (head in SOURCE_PREFIXES and tail):
            raise DescriptionError(f"{file}: {place}.source: {src!r} must be one of "
                                   f"{', '.join(SOURCES)} or target.KEY, channel.NAME, raw.NAME")
        if head in ("channel", "raw") and channels and tail not in channels:
            raise DescriptionError(f"{file}: {place}.source: {tail!r} is not a channel "
                                   f"({', '.join(channels)})")
        if head == "target" and targets and tail not in targets:
            raise DescriptionError(f"{file}: {place}.source: {tail!r} is not a target of "
                                   f"the cycle ({', '.join(targets)})")
        typ = spec.get("type")
        if typ == "ascii":
            length = _int(spec.get("length"), file, f"{place}.length", 1, 4000)
        elif typ in TYPES:
            length = struct.calcsize(TYPES[typ])
            if "length" in spec and spec["length"] != length:
                raise DescriptionError(f"{file}: {place}.length: a {typ} is {length} bytes")
        else:
            raise DescriptionError(f"{file}: {place}.type: {typ!r} must be ascii, "
                                   f"{', '.join(TYPES)}")
        sess = spec.get("session", "default")
        if sess not in SESSIONS:
            raise DescriptionError(f"{file}: {place}.session: {sess!r} must be "
                                   f"{' or '.join(SESSIONS)}")
        d = Did(str(name), did, str(src), typ, length, str(spec.get("unit", "-")), sess)
        dids[d.name] = by_id[did] = d

    dtcs: dict[str, Dtc] = {}
    by_number: dict[int, Dtc] = {}
    by_spn_fmi: dict[tuple[int, int], str] = {}
    for name, spec in _map(raw.get("dtcs") or {}, file, "dtcs").items():
        place = f"dtcs.{name}"
        spec = _map(spec, file, place)
        _keys(spec, file, place, ("number", "channel", "fault", "spn", "fmi", "lamp"))
        num = _int(spec.get("number"), file, f"{place}.number", 1, 0xFFFFFE)
        if num in by_number:
            raise DescriptionError(f"{file}: {place}.number: 0x{num:06X} is also DTC "
                                   f"{by_number[num].name}")
        ch = spec.get("channel")
        if not isinstance(ch, str) or (channels and ch not in channels):
            raise DescriptionError(f"{file}: {place}.channel: {ch!r} is not a channel"
                                   + (f" ({', '.join(channels)})" if channels else ""))
        fault = spec.get("fault")
        if fault not in FAULT_CLASSES:
            raise DescriptionError(f"{file}: {place}.fault: {fault!r} must be one of "
                                   f"{', '.join(FAULT_CLASSES)}")
        spn = fmi = None
        if "spn" in spec or "fmi" in spec:
            spn = _int(spec.get("spn"), file, f"{place}.spn", 1, (1 << 19) - 1)
            fmi = _int(spec.get("fmi"), file, f"{place}.fmi", 0, 31)
            if (spn, fmi) in by_spn_fmi:
                raise DescriptionError(f"{file}: {place}.fmi: SPN {spn} FMI {fmi} is also DTC "
                                       f"{by_spn_fmi[(spn, fmi)]}")
            by_spn_fmi[(spn, fmi)] = str(name)
        lamp = spec.get("lamp", "amber")
        if lamp not in DM_LAMPS:
            raise DescriptionError(f"{file}: {place}.lamp: {lamp!r} must be one of "
                                   f"{', '.join(DM_LAMPS)}")
        d = Dtc(str(name), num, ch, fault, spn, fmi, lamp)
        dtcs[d.name] = by_number[num] = d

    return Description(
        path=file, software_version=sv, dids=dids, dtcs=dtcs,
        fail_s=_seconds(db, "fail", 5e-3, file, "debounce"),
        pass_s=_seconds(db, "pass", 5e-3, file, "debounce"),
        confirm_s=_seconds(db, "confirm", 0.1, file, "debounce"),
        stale_cycles=stale,
        p2_s=_seconds(tm, "p2", 0.05, file, "timing"),
        p2_star_s=_seconds(tm, "p2_star", 5.0, file, "timing"),
        s3_s=_seconds(tm, "s3", 5.0, file, "timing"),
        clear_s=_seconds(tm, "clear", 0.0, file, "timing"),
        by_id=by_id, by_number=by_number)


def description_of(profile, channels=(), targets=()) -> Description | None:
    """The description a profile's ``diagnostics:`` names (None: it has none), its path
    relative to the profile's folder, else the name of a shipped one (profiles/)."""
    sec = getattr(profile, "diagnostics", None)
    if sec is None:
        return None
    # beside the profile, else a shipped one (a profile whose base: is a shipped profile
    # inherits its diagnostics: section, and with it the shipped description)
    for p in (Path(profile.path).parent / sec.description, PROFILE_DIR / sec.description):
        if p.is_file():
            return load_description(p, channels=channels, targets=targets)
    raise HilError(f"{profile.path}: diagnostics.description: {sec.description}: no such "
                   f"file (beside the profile, nor a shipped one)")
