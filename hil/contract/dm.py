"""SAE J1939 diagnostic messages (J1939-73) and the transport protocol's broadcast (BAM,
J1939-21) they travel in: the codec both ends use (docs/diagnostics.md).

- DM1 (PGN 65226, 0xFECA) the active DTCs, broadcast by an ECU once a second and on a
  change; DM2 (PGN 65227, 0xFECB) the previously active ones, sent when asked (a Request,
  PGN 59904); DM3 (PGN 65228) asked for clears the previously active DTCs, DM11 (PGN
  65235) all of them.
- A DM1/DM2 is two lamp bytes (malfunction indicator, red stop, amber warning, protect:
  two bits each, and their flash bits) and 4 bytes per DTC: the SPN's 19 bits, the FMI's
  5, the SPN conversion method bit (0: the one J1939-73 keeps) and the occurrence count's 7.
  No DTC: one of SPN 0, FMI 0, OC 0. At most 8 bytes (one DTC) in one frame, padded 0xFF;
  more through the transport protocol.
- BAM: a connection management frame (TP.CM, PGN 60416 = 0xEC00, control byte 32, the size,
  the packet count and the PGN carried) to the global address, then the data transfer
  frames (TP.DT, PGN 60160 = 0xEB00: a sequence number 1.. and 7 bytes, the last padded
  0xFF), 50 to 200 ms apart (J1939-21). :class:`BamReceiver` puts them back together, per
  source address, and drops a transfer whose next packet is late by more than T1 (750 ms)
  or out of sequence.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.contract.j1939 import GLOBAL, frame_id, pgn_of
from hil.errors import HilError

PGN_DM1, PGN_DM2, PGN_DM3, PGN_DM11 = 0xFECA, 0xFECB, 0xFECC, 0xFED3
PGN_TP_CM, PGN_TP_DT = 0xEC00, 0xEB00
DM_NAMES = {PGN_DM1: "DM1", PGN_DM2: "DM2", PGN_DM3: "DM3", PGN_DM11: "DM11"}
PRIORITY_DM = 6             # DM1, DM2: default priority 6 (J1939-73)
PRIORITY_TP = 7             # TP.CM, TP.DT (J1939-21)
TP_BAM = 32
BAM_GAP_S = 0.05            # J1939-21: 50 ms to 200 ms between a BAM's packets
T1_S = 0.75                 # J1939-21: a receiver's wait for the next packet
MAX_SPN, MAX_FMI, OC_NA = (1 << 19) - 1, 31, 127
# the lamps in the order of their bit pairs in byte 1, bits 1-2 first (J1939-73 5.7.1)
LAMPS = ("protect", "amber", "red", "mil")
LAMP_OFF, LAMP_ON, LAMP_NA = 0, 1, 3


class DmError(HilError, ValueError):
    """A DM1/DM2 that does not decode (its length, a TP transfer broken)."""


@dataclass(frozen=True)
class J1939Dtc:
    spn: int
    fmi: int
    oc: int = 0             # occurrence count, 0..126 (127: not available)


@dataclass(frozen=True)
class DmMessage:
    """One decoded DM1 or DM2 of one ECU."""
    pgn: int
    source_address: int
    lamps: dict             # LAMPS name -> 0 off, 1 on, 3 not available
    dtcs: tuple             # of J1939Dtc; empty: none active
    transport: str = "single"    # single | bam

    @property
    def name(self) -> str:
        return DM_NAMES.get(self.pgn, f"PGN 0x{self.pgn:04X}")

    def has(self, spn: int, fmi: int | None = None) -> bool:
        return any(d.spn == spn and (fmi is None or d.fmi == fmi) for d in self.dtcs)

    def record(self) -> dict:
        """The message as a log record (MCAP, events)."""
        return {"dm": self.name, "source_address": self.source_address,
                "lamps": dict(self.lamps), "transport": self.transport,
                "dtcs": [{"spn": d.spn, "fmi": d.fmi, "oc": d.oc} for d in self.dtcs]}


def encode_dm(dtcs, lamps: dict | None = None) -> bytes:
    """The data of a DM1/DM2: ``dtcs`` as J1939Dtc (or (spn, fmi, oc)), ``lamps`` LAMPS
    name -> state (a missing one: off). The flash bits are 'do not flash' (0b11)."""
    lamps = lamps or {}
    b0 = 0
    for i, name in enumerate(LAMPS):
        b0 |= (lamps.get(name, LAMP_OFF) & 3) << (2 * i)
    out = bytearray((b0, 0xFF))
    items = [d if isinstance(d, J1939Dtc) else J1939Dtc(*d) for d in dtcs]
    if not items:
        out += bytes(4)
    for d in items:
        if not (0 <= d.spn <= MAX_SPN and 0 <= d.fmi <= MAX_FMI and 0 <= d.oc <= OC_NA):
            raise DmError(f"DTC SPN {d.spn} FMI {d.fmi} OC {d.oc}: out of range (SPN 19 bits, "
                          f"FMI 0..31, OC 0..127)")
        out += bytes((d.spn & 0xFF, (d.spn >> 8) & 0xFF,
                      ((d.spn >> 11) & 0xE0) | d.fmi, d.oc & 0x7F))
    if len(out) < 8:
        out += b"\xff" * (8 - len(out))
    return bytes(out)


def decode_dm(pgn: int, source_address: int, data, transport: str = "single") -> DmMessage:
    """A DM1/DM2's data (one frame's 8 bytes, or a transfer's payload)."""
    data = bytes(data)
    if len(data) < 6:
        raise DmError(f"{DM_NAMES.get(pgn, hex(pgn))} from 0x{source_address:02X}: "
                      f"{len(data)} bytes, at least 6 (2 lamp bytes and a DTC)")
    lamps = {name: (data[0] >> (2 * i)) & 3 for i, name in enumerate(LAMPS)}
    n = (len(data) - 2) // 4
    if transport != "single" and (len(data) - 2) % 4:
        raise DmError(f"{DM_NAMES.get(pgn, hex(pgn))} from 0x{source_address:02X}: "
                      f"{len(data)} bytes is not 2 + 4 per DTC")
    dtcs = []
    for i in range(n):
        a, b, c, d = data[2 + 4 * i: 6 + 4 * i]
        if transport == "single" and i > 0 and (a, b, c, d) == (0xFF,) * 4:
            break                                  # the padding of a one-frame DM
        spn = a | (b << 8) | ((c & 0xE0) << 11)
        fmi, oc = c & 0x1F, d & 0x7F
        if spn == 0 and fmi == 0:
            continue                               # "no DTC" (SPN 0, FMI 0)
        dtcs.append(J1939Dtc(spn, fmi, oc))
    return DmMessage(pgn, source_address, lamps, tuple(dtcs), transport)


def dm_frames(pgn: int, source_address: int, payload: bytes,
              destination: int = GLOBAL) -> list[tuple[int, bytes]]:
    """The frames that carry ``payload`` of ``pgn`` from ``source_address``: one frame up
    to 8 bytes, else a BAM (TP.CM, then the TP.DT, to be sent BAM_GAP_S apart)."""
    if len(payload) <= 8:
        return [(frame_id(pgn, source_address, PRIORITY_DM, destination),
                 payload.ljust(8, b"\xff"))]
    n = -(-len(payload) // 7)
    cm = bytes((TP_BAM, len(payload) & 0xFF, len(payload) >> 8, n, 0xFF,
                pgn & 0xFF, (pgn >> 8) & 0xFF, (pgn >> 16) & 0xFF))
    out = [(frame_id(PGN_TP_CM, source_address, PRIORITY_TP, GLOBAL), cm)]
    dt = frame_id(PGN_TP_DT, source_address, PRIORITY_TP, GLOBAL)
    for i in range(n):
        out.append((dt, (bytes((i + 1,)) + payload[7 * i: 7 * i + 7]).ljust(8, b"\xff")))
    return out


def request_frame(pgn: int, source_address: int, destination: int = GLOBAL) -> tuple[int, bytes]:
    """A Request (PGN 59904) for ``pgn``: (id, data)."""
    return (frame_id(0xEA00, source_address, 6, destination),
            bytes((pgn & 0xFF, (pgn >> 8) & 0xFF, (pgn >> 16) & 0xFF)))


@dataclass
class BamReceiver:
    """Puts BAM transfers back together, per source address: :meth:`feed` each TP.CM and
    TP.DT frame with its time (s); a transfer done gives ``(pgn, source_address, payload)``."""
    open: dict = field(default_factory=dict)     # sa -> [pgn, size, packets, next, bytes, t]
    done: int = 0
    aborted: dict = field(default_factory=dict)  # why -> count

    def _abort(self, sa: int, why: str) -> None:
        self.open.pop(sa, None)
        self.aborted[why] = self.aborted.get(why, 0) + 1

    def feed(self, arbitration_id: int, data, t_s: float):
        pgn, sa = pgn_of(arbitration_id), arbitration_id & 0xFF
        data = bytes(data)
        cur = self.open.get(sa)
        if cur is not None and t_s - cur[5] > T1_S:
            self._abort(sa, "timeout")
            cur = None
        if pgn == PGN_TP_CM:
            if len(data) != 8 or data[0] != TP_BAM:
                return None                       # RTS/CTS and the rest: not a broadcast
            size, packets = data[1] | (data[2] << 8), data[3]
            if cur is not None:
                self._abort(sa, "restarted")      # a new BAM ends the one under way
            if not 9 <= size <= 1785 or packets != -(-size // 7):
                self.aborted["bad_header"] = self.aborted.get("bad_header", 0) + 1
                return None
            self.open[sa] = [data[5] | (data[6] << 8) | (data[7] << 16), size, packets, 1,
                             bytearray(), t_s]
            return None
        if pgn != PGN_TP_DT or cur is None or len(data) != 8:
            return None
        if data[0] != cur[3]:
            self._abort(sa, "sequence")
            return None
        cur[4] += data[1:]
        cur[3] += 1
        cur[5] = t_s
        if cur[3] <= cur[2]:
            return None
        del self.open[sa]
        self.done += 1
        return cur[0], sa, bytes(cur[4][: cur[1]])
