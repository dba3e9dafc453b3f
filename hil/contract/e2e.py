"""End-to-end protection of the command frames: an alive counter and a CRC-8 (SAE J1850).

Layout (every command frame, as in AUTOSAR E2E profile 1 with the CRC in byte 0):

- byte 0: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, final xor 0xFF, not reflected) over the
  two bytes of the *data id* (the frame's arbitration id, little endian) followed by bytes
  1..DLC-1 of the payload. Including the id means a frame that arrives under the wrong id
  fails its CRC even if its payload is intact.
- byte 1, bits 0..3: the alive counter, 0..15, incremented by one per frame sent.

The receiver (:class:`CounterCheck`) accepts a frame when its counter moved forward by
1..``max_delta`` (mod 16). A repeated counter is *stale*, a larger step is a *jump*; both
are rejected and counted. After a jump the check re-synchronises on the received value, so
one lost burst costs one rejected frame, not all later ones. After a timeout (the
watchdog) the check is reset and the next frame with a good CRC re-synchronises it: that
frame is not applied, it only re-establishes the sequence.

An external contract (hil.contract.external) chooses its scheme per frame
(:func:`scheme`): ``none``; ``ours`` (the above); AUTOSAR E2E ``profile2`` (CRC-8H2F
in byte 0 over bytes 1.. and the data id of the counter's value, a 4-bit counter in the
low nibble of byte 1) or ``profile5`` (CRC-16/CCITT in bytes 0..1, little endian, over bytes
2.. and the 16-bit data id; an 8-bit counter in byte 2). The two AUTOSAR CRCs are
cantools' own (``cantools.autosar.end_to_end``), not copies.
"""

from __future__ import annotations

from cantools.autosar import end_to_end as autosar_e2e

COUNTER_MOD = 16


def _make_table(poly: int = 0x1D) -> tuple[int, ...]:
    table = []
    for b in range(256):
        c = b
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


_TABLE = _make_table()


def crc8_sae_j1850(data: bytes | bytearray, init: int = 0xFF, xorout: int = 0xFF) -> int:
    """CRC-8/SAE-J1850: width 8, poly 0x1D, init 0xFF, refin/refout false, xorout 0xFF.

    Check value (of b"123456789"): 0x4B.
    """
    c = init
    t = _TABLE
    for b in data:
        c = t[c ^ b]
    return c ^ xorout


def frame_crc(frame_id: int, payload: bytes | bytearray) -> int:
    """The CRC of a command frame: over the data id (2 bytes, LE) and payload[1:]."""
    c = 0xFF
    t = _TABLE
    c = t[c ^ (frame_id & 0xFF)]
    c = t[c ^ ((frame_id >> 8) & 0xFF)]
    for b in payload[1:]:
        c = t[c ^ b]
    return c ^ 0xFF


def protect(frame_id: int, payload: bytearray, counter: int) -> bytearray:
    """Write the counter (byte 1, low nibble) and then the CRC (byte 0) into ``payload``."""
    payload[1] = (payload[1] & 0xF0) | (counter % COUNTER_MOD)
    payload[0] = frame_crc(frame_id, payload)
    return payload


def counter_of(payload: bytes | bytearray) -> int:
    return payload[1] & 0x0F


def crc_ok(frame_id: int, payload: bytes | bytearray) -> bool:
    return len(payload) >= 2 and payload[0] == frame_crc(frame_id, payload)


class CounterCheck:
    """Alive-counter supervision of one command frame on the receiving side."""

    __slots__ = ("max_delta", "last", "synced", "mod")

    def __init__(self, max_delta: int = 1, mod: int = COUNTER_MOD):
        if not 1 <= max_delta < mod:
            raise ValueError(f"max_delta must be 1..{mod - 1}, got {max_delta}")
        self.max_delta = max_delta
        self.mod = mod
        self.last = -1
        self.synced = False

    def reset(self) -> None:
        self.synced = False
        self.last = -1

    def check(self, counter: int) -> str:
        """Return "ok", "resync" (first frame after a reset), "stale" or "jump"."""
        if not self.synced:
            self.synced = True
            self.last = counter
            return "resync"
        delta = (counter - self.last) % self.mod
        if delta == 0:
            return "stale"
        self.last = counter
        if delta > self.max_delta:
            return "jump"
        return "ok"


class Sender:
    """The sending side (the ECU, or the reference controller): its own counter and CRC."""

    __slots__ = ("frame_id", "counter")

    def __init__(self, frame_id: int, start: int = 0):
        self.frame_id = frame_id
        self.counter = start % COUNTER_MOD

    def protect(self, payload: bytearray) -> bytearray:
        protect(self.frame_id, payload, self.counter)
        self.counter = (self.counter + 1) % COUNTER_MOD
        return payload


# ---------------------------------------------------------------- schemes per frame
class Scheme:
    """One frame's E2E scheme: where its counter is, how its CRC is made and checked.

    ``mod`` is the counter's modulus; ``crc_ok(data)`` checks a received payload;
    ``counter(data)`` reads its counter; ``write(payload, counter)`` puts the counter and
    then the CRC into a payload being sent; ``signals`` are the (start bit, length) of the
    bits the scheme owns, so a mapping can name the DBC signals that hold them."""

    name = "none"
    mod = COUNTER_MOD
    signals: tuple = ()

    def crc_ok(self, data) -> bool:
        return True

    def counter(self, data) -> int:
        return 0

    def write(self, payload: bytearray, counter: int) -> bytearray:
        return payload

    def crc_cause(self) -> str:
        """What a receiver that rejects every frame for its CRC most likely disagrees on."""
        return "no CRC in this scheme"


class Ours(Scheme):
    """CRC-8/SAE-J1850 over the frame id and bytes 1.. in byte 0; counter byte 1 bits 0..3."""

    name = "ours"
    signals = ((0, 8), (8, 4))

    def __init__(self, frame_id: int):
        self.frame_id = frame_id

    def crc_ok(self, data) -> bool:
        return data[0] == frame_crc(self.frame_id, data)

    def counter(self, data) -> int:
        return data[1] & 0x0F

    def write(self, payload, counter):
        return protect(self.frame_id, payload, counter)

    def crc_cause(self) -> str:
        return (f"CRC-8/SAE-J1850 in byte 0 over the data id 0x{self.frame_id:04X} (the frame "
                f"id) and bytes 1..: the ECU's CRC, its data id or its byte 0 differ")


class Profile2(Scheme):
    """AUTOSAR E2E profile 2: ``cantools.autosar.end_to_end.compute_profile2_crc`` with the
    data id that the counter selects from the frame's 16 data ids."""

    name = "profile2"
    signals = ((0, 8), (8, 4))

    def __init__(self, data_ids):
        self.data_ids = tuple(int(d) for d in data_ids)
        if len(self.data_ids) != 16:
            raise ValueError(f"profile 2 needs 16 data ids, got {len(self.data_ids)}")

    def crc_ok(self, data) -> bool:
        return data[0] == autosar_e2e.compute_profile2_crc(bytes(data),
                                                           self.data_ids[data[1] & 0x0F])

    def counter(self, data) -> int:
        return data[1] & 0x0F

    def crc_cause(self) -> str:
        ids = sorted(set(self.data_ids))
        shown = (f"0x{ids[0]:02X}" if len(ids) == 1 else
                 "[" + ", ".join(f"0x{d:02X}" for d in self.data_ids) + "]")
        return f"profile2 data id{'s' if len(ids) > 1 else ''} {shown} in the mapping"

    def write(self, payload, counter):
        counter %= 16
        payload[1] = (payload[1] & 0xF0) | counter
        payload[0] = autosar_e2e.compute_profile2_crc(bytes(payload), self.data_ids[counter])
        return payload


class Profile5(Scheme):
    """AUTOSAR E2E profile 5: ``cantools.autosar.end_to_end.compute_profile5_crc``, the
    16-bit CRC little endian in bytes 0..1, the 8-bit counter in byte 2."""

    name = "profile5"
    mod = 256
    signals = ((0, 16), (16, 8))

    def __init__(self, data_id: int):
        self.data_id = int(data_id)

    def crc_ok(self, data) -> bool:
        return (data[0] | (data[1] << 8)) == autosar_e2e.compute_profile5_crc(bytes(data),
                                                                               self.data_id)

    def counter(self, data) -> int:
        return data[2]

    def crc_cause(self) -> str:
        return f"profile5 data id 0x{self.data_id:04X} in the mapping"

    def write(self, payload, counter):
        payload[2] = counter % 256
        crc = autosar_e2e.compute_profile5_crc(bytes(payload), self.data_id)
        payload[0], payload[1] = crc & 0xFF, crc >> 8
        return payload


SCHEMES = ("none", "ours", "profile2", "profile5")


def scheme(name: str, frame_id: int, data_ids=None) -> Scheme:
    """The scheme ``name`` of one frame (``data_ids``: profile 2's 16, profile 5's one)."""
    if name == "none":
        return Scheme()
    if name == "ours":
        return Ours(frame_id)
    if name == "profile2":
        return Profile2(data_ids)
    if name == "profile5":
        return Profile5(data_ids[0] if isinstance(data_ids, (list, tuple)) else data_ids)
    raise ValueError(f"unknown E2E scheme {name!r} ({', '.join(SCHEMES)})")


class SchemeSender:
    """The sending side of any scheme: its own counter."""

    __slots__ = ("scheme", "counter")

    def __init__(self, sch: Scheme, start: int = 0):
        self.scheme = sch
        self.counter = start % sch.mod

    def protect(self, payload: bytearray) -> bytearray:
        self.scheme.write(payload, self.counter)
        self.counter = (self.counter + 1) % self.scheme.mod
        return payload
