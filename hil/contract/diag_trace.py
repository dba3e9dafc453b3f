"""The bench's reading of the diagnostic traffic on its bus, whoever sends it: UDS on
ISO-TP on the profile's ids (every request and response, put back together from its
frames and decoded: service, sub-function, DIDs, DTCs, negative response code) and J1939's
DM1/DM2 from any source address (single frames and BAM transfers, hil.contract.dm), with
the Requests, DM3 and DM11 that ask for them. The bridge feeds it each frame that is not
of the contract and logs what it gives on MCAP topics on the plant's clock
(docs/diagnostics.md): ``/diag/uds`` and ``/j1939/dm``.

It only listens: the ISO-TP reading sends no flow control (the tester and the ECU do
that), so it takes the consecutive frames as they pass, per CAN id, and drops a transfer
whose sequence number jumps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.contract import dm
from hil.contract.diagnostics import description_of
from hil.contract.j1939 import PGN_ACK, PGN_REQUEST, destination, pgn_of

try:        # the diag extra: udsoncan's names of the services and response codes
    from udsoncan import Request, Response
except ModuleNotFoundError:     # without it: the bytes only (service 0x22, NRC 0x31)
    Request = Response = None

TOPIC_UDS = "/diag/uds"
TOPIC_DM = "/j1939/dm"
SID_RDBI, SID_RDTCI, SID_CDTCI = 0x22, 0x19, 0x14
DM_ASKED = (dm.PGN_DM1, dm.PGN_DM2, dm.PGN_DM3, dm.PGN_DM11)
# the fixed fields of a /diag/uds record (the topic's JSON schema comes from the first one)
UDS_EMPTY = {"direction": "", "can_id": 0, "sid": 0, "service": "", "positive": True,
             "subfunction": -1, "nrc": 0, "nrc_name": "", "dids": [], "values": {},
             "dtcs": [], "length": 0, "data": ""}


@dataclass
class IsoTpReader:
    """ISO 15765-2 frames of one CAN id back into messages (classic CAN, normal
    addressing): single frame, first frame and its consecutive frames; flow control
    frames are the other side's and passed over."""
    size: int = 0
    buf: bytearray = field(default_factory=bytearray)
    seq: int = 0
    broken: int = 0

    def feed(self, data) -> bytes | None:
        if not data:
            return None
        pci = data[0] >> 4
        if pci == 0:                                  # single frame
            n = data[0] & 0x0F
            self.size = 0
            return bytes(data[1:1 + n]) if 0 < n <= len(data) - 1 else None
        if pci == 1 and len(data) >= 2:               # first frame
            self.size = ((data[0] & 0x0F) << 8) | data[1]
            self.buf = bytearray(data[2:])
            self.seq = 1
            return None
        if pci == 2 and self.size:                    # consecutive frame
            if data[0] & 0x0F != self.seq & 0x0F:
                self.broken += 1
                self.size = 0
                return None
            self.buf += data[1:]
            self.seq += 1
            if len(self.buf) >= self.size:
                out, self.size = bytes(self.buf[: self.size]), 0
                return out
        return None


def _service_name(sid: int) -> str:
    if Request is not None:
        try:
            r = Request.from_payload(bytes((sid,)))
            if r.service is not None:
                return r.service.get_name()
        except Exception:
            pass
    return f"0x{sid:02X}"


def _nrc_name(code: int) -> str:
    if Response is not None:
        name = Response.Code.get_name(code)
        if name:
            return name
    return f"0x{code:02X}"


def decode_uds(payload: bytes, direction: str, can_id: int, description=None) -> dict:
    """One UDS message as a record: ``direction`` request | response."""
    rec = dict(UDS_EMPTY, direction=direction, can_id=can_id, length=len(payload),
               data=payload.hex(), dids=[], values={}, dtcs=[])
    if not payload:
        return rec
    b0 = payload[0]
    if direction == "response" and b0 == 0x7F and len(payload) >= 3:
        rec.update(sid=payload[1], service=_service_name(payload[1]), positive=False,
                   nrc=payload[2], nrc_name=_nrc_name(payload[2]))
        return rec
    sid = b0 - 0x40 if direction == "response" else b0
    rec.update(sid=sid, service=_service_name(sid))
    body = payload[1:]
    if sid in (0x10, 0x11, 0x3E, SID_RDTCI) and body:
        rec["subfunction"] = body[0] & 0x7F
    if sid == SID_RDBI:
        if direction == "request":
            rec["dids"] = [f"0x{(body[i] << 8) | body[i + 1]:04X}"
                           for i in range(0, len(body) - 1, 2)]
        elif description is not None:          # DID, its data, DID, ... by the lengths
            i = 0
            while i + 2 <= len(body):
                did = (body[i] << 8) | body[i + 1]
                d = description.by_id.get(did)
                rec["dids"].append(f"0x{did:04X}")
                if d is None or i + 2 + d.length > len(body):
                    break
                v = d.decode(body[i + 2: i + 2 + d.length])
                rec["values"][d.name] = v if isinstance(v, str) or v == v else None
                i += 2 + d.length
    elif sid == SID_CDTCI and direction == "request" and len(body) >= 3:
        rec["dtcs"] = [f"0x{int.from_bytes(body[:3], 'big'):06X}"]
    elif sid == SID_RDTCI and direction == "response" and len(body) >= 2 and body[0] in (0x02,):
        recs = body[2:]
        rec["dtcs"] = [f"0x{int.from_bytes(recs[i:i + 3], 'big'):06X}:{recs[i + 3]:02X}"
                       for i in range(0, len(recs) - 3, 4)]
    elif sid == SID_RDTCI and direction == "request" and len(body) >= 4 and body[0] == 0x04:
        rec["dtcs"] = [f"0x{int.from_bytes(body[1:4], 'big'):06X}"]
    return rec


class DiagTrace:
    """``uds``: the profile's diagnostics section (its ids; None: no UDS reading),
    ``description`` the diagnostic description (for the DIDs' values), ``j1939`` whether to
    read J1939 DM traffic (29-bit frames)."""

    def __init__(self, uds=None, description=None, j1939: bool = True):
        self.description = description
        self.uds_dir = {}
        if uds is not None:
            self.uds_dir = {uds.request_id: "request", uds.functional_id: "request",
                            uds.response_id: "response"}
        self.isotp = {cid: IsoTpReader() for cid in self.uds_dir}
        self.j1939 = j1939
        self.bam = dm.BamReceiver()
        self.last_dm1: dict[int, tuple] = {}     # source address -> (lamps, dtcs) last seen
        self.uds_messages = 0
        self.dm_messages = 0
        self.dm_errors = 0

    def take(self, arbitration_id: int, extended: bool, data, t_s: float):
        """One frame: None when it is not diagnostic traffic, else ``(records, consumed)``:
        the records to log as ``(topic, record)`` (a DM record with ``changed``: a DM1
        that differs from its sender's last), and whether the frame is only that (a
        Request goes on to the bench's own J1939 node too)."""
        data = bytes(data)
        if not extended:
            d = self.uds_dir.get(arbitration_id)
            if d is None:
                return None
            payload = self.isotp[arbitration_id].feed(data)
            if payload is None:
                return [], True
            self.uds_messages += 1
            return [(TOPIC_UDS, decode_uds(payload, d, arbitration_id, self.description))], True
        if not self.j1939:
            return None
        pgn = pgn_of(arbitration_id)
        sa = arbitration_id & 0xFF
        if pgn in (dm.PGN_DM1, dm.PGN_DM2):
            return self._dm(pgn, sa, data, "single"), True
        if pgn in (dm.PGN_TP_CM, dm.PGN_TP_DT):
            done = self.bam.feed(arbitration_id, data, t_s)
            if done is not None and done[0] in (dm.PGN_DM1, dm.PGN_DM2):
                return self._dm(done[0], done[1], done[2], "bam"), True
            return [], True
        if pgn in (PGN_REQUEST, PGN_ACK) and len(data) >= 3:
            at = 0 if pgn == PGN_REQUEST else 5
            if len(data) < at + 3:
                return None
            asked = data[at] | (data[at + 1] << 8) | (data[at + 2] << 16)
            if asked not in DM_ASKED:
                return None
            rec = {"dm": "request" if pgn == PGN_REQUEST else
                   ("ack" if data[0] == 0 else "nack"), "source_address": sa,
                   "destination": destination(arbitration_id) if pgn == PGN_REQUEST
                   else data[4], "pgn": dm.DM_NAMES[asked], "lamps": {}, "dtcs": [],
                   "transport": "single", "changed": False}
            return [(TOPIC_DM, rec)], False
        return None

    def _dm(self, pgn: int, sa: int, data: bytes, transport: str) -> list:
        try:
            m = dm.decode_dm(pgn, sa, data, transport)
        except dm.DmError:
            self.dm_errors += 1
            return []
        self.dm_messages += 1
        rec = m.record()
        key = (tuple(sorted(m.lamps.items())), m.dtcs)
        changed = True
        if pgn == dm.PGN_DM1:
            changed = self.last_dm1.get(sa) != key
            self.last_dm1[sa] = key
        rec.update(destination=0xFF, pgn=m.name, changed=changed)
        return [(TOPIC_DM, rec)]

    def report(self) -> dict:
        return {"uds_messages": self.uds_messages, "dm_messages": self.dm_messages,
                "dm_errors": self.dm_errors, "bam_done": self.bam.done,
                "bam_aborted": dict(self.bam.aborted),
                "isotp_broken": sum(r.broken for r in self.isotp.values())}


def diag_trace_for(profile, channels=None) -> DiagTrace:
    """The reading for a profile's bus: UDS on its ``diagnostics:`` ids (with its
    description's DIDs), J1939 DM traffic always (any ECU may send it)."""
    sec = getattr(profile, "diagnostics", None)
    desc = description_of(profile, channels=tuple(channels or ())) if sec is not None else None
    return DiagTrace(uds=sec, description=desc, j1939=True)
