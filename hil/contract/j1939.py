"""SAE J1939 on the bench's side: the 29-bit id arithmetic (cantools' ``cantools.j1939``
helpers), the bench's own source address and NAME, and its answers to the network
management of J1939-81 and the request of J1939-21.

- A J1939 id is priority (3 bits), reserved and data page, PDU format (PF), PDU specific
  (PS) and source address (SA). With PF < 240 (PDU1) PS is the destination address and
  not part of the PGN; with PF >= 240 (PDU2) it is the group extension.
- The bench claims its address at start (Address Claimed, PGN 60928 = 0xEE00, to the
  global address 0xFF, its 8-byte NAME as data) and again whenever it is asked (a Request,
  PGN 59904 = 0xEA00, for PGN 60928).
- A Request for one of the bench's own PGNs (its sensor frames) sends that frame at once
  (the next cycle), besides its cycle. A Request sent to the bench alone for a PGN it does
  not have is answered with a NACK (Acknowledgment, PGN 59392 = 0xE800, control byte 1); a
  global request for one is ignored, as J1939-21 says.
- An Address Claimed from another node for the bench's address is a contention: the lower
  NAME wins. When the bench's NAME is lower it claims again; otherwise it has lost the
  address, which the bridge reports as an event (a bench cannot pick another address
  on its own: its sensor frames' ids are fixed by the contract).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cantools.j1939 as cj

PGN_REQUEST = 0xEA00
PGN_ADDRESS_CLAIMED = 0xEE00
PGN_ACK = 0xE800
GLOBAL = 0xFF
NULL_ADDRESS = 0xFE
PRIORITY_NM = 6          # network management and requests: default priority 6 (J1939-21)
ACK_NACK = 1


def unpack(frame_id: int):
    """``cantools.j1939.frame_id_unpack``: (priority, reserved, data_page, pdu_format,
    pdu_specific, source_address)."""
    return cj.frame_id_unpack(frame_id)


def pgn_of(frame_id: int) -> int:
    """The PGN of a 29-bit id (PDU1: without the destination address)."""
    return cj.pgn_from_frame_id(frame_id)


def destination(frame_id: int) -> int:
    """The destination address of a PDU1 id; GLOBAL for a PDU2 (broadcast) id."""
    u = unpack(frame_id)
    return u.pdu_specific if u.pdu_format < 240 else GLOBAL


def frame_id(pgn: int, source_address: int, priority: int = PRIORITY_NM,
             destination_address: int = GLOBAL) -> int:
    """``cantools.j1939.frame_id_pack`` of a PGN (PDU1: with its destination address)."""
    p = cj.pgn_unpack(pgn)
    ps = destination_address if p.pdu_format < 240 else p.pdu_specific
    return cj.frame_id_pack(priority, p.reserved, p.data_page, p.pdu_format, ps, source_address)


@dataclass
class J1939Node:
    """The bench's J1939 identity and its answers (:meth:`handle`)."""
    source_address: int
    name: int
    pgns: dict = field(default_factory=dict)   # PGN -> frame id of the bench's own frames
    claims_sent: int = 0
    requests_answered: int = 0
    nacks_sent: int = 0
    address_lost: bool = False

    def claim(self) -> tuple[int, bytes]:
        """The Address Claimed frame: (id, data)."""
        self.claims_sent += 1
        return (frame_id(PGN_ADDRESS_CLAIMED, self.source_address),
                self.name.to_bytes(8, "little"))

    def handle(self, arbitration_id: int, data) -> tuple[list, list, str | None, bool]:
        """A received 29-bit frame: (frames to send now as (id, data), own frame ids asked
        for, an event or None, whether it was network management for the bench)."""
        pgn = pgn_of(arbitration_id)
        sa = arbitration_id & 0xFF
        da = destination(arbitration_id)
        if pgn == PGN_REQUEST and da in (self.source_address, GLOBAL) and len(data) >= 3:
            asked = data[0] | (data[1] << 8) | (data[2] << 16)
            if asked == PGN_ADDRESS_CLAIMED:
                return [self.claim()], [], None, True
            if asked in self.pgns:
                self.requests_answered += 1
                return [], [self.pgns[asked]], None, True
            if da == self.source_address:
                self.nacks_sent += 1
                ack = bytes([ACK_NACK, 0xFF, 0xFF, 0xFF, sa, asked & 0xFF, (asked >> 8) & 0xFF,
                             (asked >> 16) & 0xFF])
                return [(frame_id(PGN_ACK, self.source_address), ack)], [], None, True
            return [], [], None, True
        if pgn == PGN_ADDRESS_CLAIMED and sa == self.source_address and len(data) == 8:
            theirs = int.from_bytes(bytes(data), "little")
            if theirs == self.name:
                return [], [], None, True   # our own claim, echoed
            if self.name < theirs:
                return [self.claim()], [], "j1939_address_defended", True
            self.address_lost = True
            return [], [], "j1939_address_lost", True
        return [], [], None, pgn in (PGN_REQUEST, PGN_ADDRESS_CLAIMED)
