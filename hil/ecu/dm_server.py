"""The stand-in ECU's J1939 diagnostic messages (SAE J1939-73) on a J1939 contract, from its
DTC memory (hil.ecu.dtc_memory) and the SPN/FMI of each DTC in the diagnostic description;
the codec and the transport protocol's BAM are hil.contract.dm's. docs/diagnostics.md.

- DM1, the active DTCs (testFailed set), each with its SPN, FMI and occurrence count, and
  the lamps they light (amber by default, the description's ``lamp:``), broadcast once a
  second and at once when the set changes (a DTC going active or passive, its occurrence
  count, a clear). With no active DTC it still goes once a second (SPN 0, FMI 0: J1939-73).
- DM2, the previously active DTCs (testFailedSinceLastClear set, testFailed not), sent
  when asked: a Request (PGN 59904) for PGN 65227, to this ECU or to all. A Request for DM1
  sends DM1 at once.
- DM3 (a Request for PGN 65228) clears the previously active DTCs, DM11 (PGN 65235) all,
  as a UDS ClearDiagnosticInformation does (a fault still there sets its DTC again after
  the debounce). A request to this ECU alone is acknowledged (PGN 59392, positive); one
  for a PGN it does not serve is answered with a NACK, a global one ignored (J1939-21).
- More than one DTC does not fit a frame: the message goes as a BAM, its packets
  ``BAM_GAP_S`` (50 ms) apart on the controller's clock (the bench tick), so in lockstep
  as in real time. A new message waits for the BAM under way (J1939-21: one BAM at a time
  from a node).

Time is the controller's: :meth:`DmServer.tick` with the bench cycle ``k`` (``k *
period_s`` seconds), from the controller's task at each tick before its commands.
"""

from __future__ import annotations

from collections import deque
from typing import Callable

from hil.contract import dm
from hil.contract.j1939 import ACK_NACK, GLOBAL, PGN_ACK, PGN_REQUEST, destination, frame_id, pgn_of
from hil.ecu.dtc_memory import TF, TFSLC, DtcMemory

ACK_POSITIVE = 0
SERVED = (dm.PGN_DM1, dm.PGN_DM2, dm.PGN_DM3, dm.PGN_DM11)


class DmServer:
    """``send(can_id, data)`` puts a 29-bit frame on the bus."""

    def __init__(self, dtcs: DtcMemory, source_address: int, period_s: float, send: Callable,
                 dm1_period_s: float = 1.0, bam_gap_s: float = dm.BAM_GAP_S):
        self.dtcs = dtcs
        self.sa = source_address
        self.send = send
        self.dm1_every = max(1, round(dm1_period_s / period_s))
        self.bam_every = max(1, round(bam_gap_s / period_s))
        # the DTCs with an SPN, in number order
        self.watched = [s for _, s in sorted(dtcs.states.items()) if s.dtc.spn is not None]
        self.queue: deque = deque()        # frames waiting: (id, data); a BAM's TP.DT
        self.next_k = None                 # the tick the next queued frame may go
        self.last_dm1_k = None
        self.last_active = None            # the active set last sent
        self.dm1_sent = self.dm2_sent = self.bams = 0
        self.requests = {dm.PGN_DM1: 0, dm.PGN_DM2: 0, dm.PGN_DM3: 0, dm.PGN_DM11: 0}
        self.nacks = 0
        self._asked: list[tuple[int, int]] = []    # (PGN, requester) to answer at the next tick
        # the first tick at which something is due without a change in the DTC memory (the
        # next DM1 of the second, a BAM's next packet, a request): the controller calls
        # tick() at it or when its DTC memory ran, not every tick
        self.due_k = 0

    # ---- content ------------------------------------------------------------------------
    def active(self) -> tuple:
        return tuple((s.dtc.spn, s.dtc.fmi, min(s.occurrences, 126), s.dtc.lamp)
                     for s in self.watched if s.status & TF)

    def previous(self) -> tuple:
        return tuple((s.dtc.spn, s.dtc.fmi, min(s.occurrences, 126), s.dtc.lamp)
                     for s in self.watched if s.status & TFSLC and not s.status & TF)

    @staticmethod
    def payload(items) -> bytes:
        lamps = {lamp: dm.LAMP_ON for *_, lamp in items}
        return dm.encode_dm([dm.J1939Dtc(spn, fmi, oc) for spn, fmi, oc, _ in items], lamps)

    # ---- the bus ------------------------------------------------------------------------
    def on_request(self, arbitration_id: int, data) -> bool:
        """A 29-bit frame the controller does not read otherwise: True when it was a
        Request this ECU takes (answered at the next tick)."""
        if pgn_of(arbitration_id) != PGN_REQUEST or len(data) < 3:
            return False
        da = destination(arbitration_id)
        if da not in (self.sa, GLOBAL):
            return False
        asked = data[0] | (data[1] << 8) | (data[2] << 16)
        if asked not in SERVED:
            if da == self.sa:               # J1939-21: a request to us for what we lack
                self.nacks += 1
                self._ack(ACK_NACK, asked, arbitration_id & 0xFF)
            return da == self.sa
        self.requests[asked] += 1
        self._asked.append((asked, arbitration_id & 0xFF if da == self.sa else None))
        self.due_k = 0
        return True

    def _ack(self, control: int, pgn: int, requester: int) -> None:
        self.send(frame_id(PGN_ACK, self.sa, 6, GLOBAL),
                  bytes((control, 0xFF, 0xFF, 0xFF, requester,
                         pgn & 0xFF, (pgn >> 8) & 0xFF, (pgn >> 16) & 0xFF)))

    def _message(self, pgn: int, items, k: int) -> None:
        frames = dm.dm_frames(pgn, self.sa, self.payload(items))
        if len(frames) > 1:
            self.bams += 1
        self.queue.extend(frames)
        if self.next_k is None:
            self.next_k = k

    def tick(self, k: int, evaluated: bool = True) -> None:
        """One controller tick: answer the requests, send DM1 when due or changed, and the
        BAM packets due. ``evaluated``: the DTC memory ran this tick (else nothing in it
        changed and the active set is not looked at again)."""
        if self._asked:
            for pgn, requester in self._asked:
                if pgn == dm.PGN_DM1:
                    self._message(pgn, self.active(), k)
                    self.dm1_sent += 1
                    self.last_dm1_k = k
                elif pgn == dm.PGN_DM2:
                    self._message(pgn, self.previous(), k)
                    self.dm2_sent += 1
                else:
                    if pgn == dm.PGN_DM11:
                        self.dtcs.clear(0xFFFFFF)
                    else:
                        for s in self.watched:
                            if s.status & TFSLC and not s.status & TF:
                                self.dtcs.clear(s.dtc.number)
                    if requester is not None:
                        self._ack(ACK_POSITIVE, pgn, requester)
                    evaluated = True
            self._asked.clear()
        if evaluated or self.last_active is None:
            now = self.active()
            changed = now != self.last_active
            self.last_active = now
        else:
            changed = False
        if (changed or self.last_dm1_k is None or k - self.last_dm1_k >= self.dm1_every) \
                and not self.queue:
            self._message(dm.PGN_DM1, self.last_active, k)
            self.dm1_sent += 1
            self.last_dm1_k = k
        elif changed:
            self.last_active = None         # a BAM under way: send the change after it
        if self.queue and k >= self.next_k:
            fid, data = self.queue.popleft()
            self.send(fid, data)
            # the TP.CM and each TP.DT but the last are followed by a gap
            self.next_k = k + (self.bam_every if self.queue else 0)
            if not self.queue:
                self.next_k = None
        self.due_k = (k if self.last_active is None else
                      self.next_k if self.next_k is not None else
                      self.last_dm1_k + self.dm1_every)

    def report(self) -> dict:
        return {"source_address": self.sa, "dm1_sent": self.dm1_sent, "dm2_sent": self.dm2_sent,
                "bams": self.bams, "requests": {dm.DM_NAMES[p]: n for p, n in self.requests.items()},
                "nacks": self.nacks}
