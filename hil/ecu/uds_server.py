"""The stand-in ECU's UDS server (ISO 14229-1) on ISO-TP (ISO 15765-2) in user space
(can-isotp's TransportLayerLogic over the controller's own python-can bus, so it runs on
udp_multicast and socketcan alike). docs/diagnostics.md.

Services: DiagnosticSessionControl 0x10 (default 0x01, extended 0x03), TesterPresent 0x3E,
ReadDataByIdentifier 0x22 (the description's DIDs), ReadDTCInformation 0x19 (0x01 number
of DTCs by status mask, 0x02 DTCs by status mask, 0x04 snapshot record by DTC number),
ClearDiagnosticInformation 0x14, ECUReset 0x11 (hard 0x01, soft 0x03). The sub-function
services honour the suppress-positive-response bit (0x80). Negative responses: 0x11
service not supported, 0x12 sub-function not supported, 0x13 wrong length, 0x22 conditions
not correct (a reset while the machine moves), 0x31 request out of range (an unknown DID
or DTC, a DID of the extended session read in the default one), 0x21 busy (a request
while one is pending), and 0x78 response pending when an answer takes longer than P2 (the
clear, ``timing.clear`` of the description). Functionally addressed requests (0x7DF) get
no 0x11, 0x12 or 0x31 (ISO 14229-1 sec. 7.5).

The controller owns the bus: it hands the frames with the server's ids to
:meth:`UdsServer.on_frame` and calls :meth:`UdsServer.service` after each one and, while
:attr:`UdsServer.busy`, every millisecond.
"""

from __future__ import annotations

import struct
import time
from collections import deque
from typing import Callable

import isotp
from udsoncan import Response
from udsoncan import services as sv

from hil.contract.diagnostics import SESSIONS, Description
from hil.contract.uds import isotp_params
from hil.ecu.dtc_memory import AVAILABILITY, DtcMemory

NRC = Response.Code
SID_DSC = sv.DiagnosticSessionControl._sid
SID_TP = sv.TesterPresent._sid
SID_RDBI = sv.ReadDataByIdentifier._sid
SID_RDTCI = sv.ReadDTCInformation._sid
SID_CDTCI = sv.ClearDiagnosticInformation._sid
SID_ER = sv.ECUReset._sid
# NRCs a server does not send to a functionally addressed request
FUNCTIONAL_SILENT = (NRC.ServiceNotSupported, NRC.SubFunctionNotSupported,
                     NRC.RequestOutOfRange)
DTC_FORMAT_ISO14229 = 0x01


class Negative(Exception):
    def __init__(self, code: int):
        self.code = code


class UdsServer:
    """``value_of(source)``: the value of a DID's source (hil.contract.diagnostics);
    ``reset_refused()``: why an ECUReset may not happen now (None: it may);
    ``on_reset()``: what the reset does besides the session and the operation cycle."""

    def __init__(self, description: Description, section, dtcs: DtcMemory,
                 send: Callable, value_of: Callable, reset_refused: Callable = lambda: None,
                 on_reset: Callable = lambda: None, clock: Callable = time.monotonic):
        self.desc = description
        self.dtcs = dtcs
        self._send_can = send
        self.value_of = value_of
        self.reset_refused = reset_refused
        self.on_reset = on_reset
        self.clock = clock
        self.request_id, self.response_id = section.request_id, section.response_id
        self.functional_id = section.functional_id
        self.ids = (self.request_id, self.functional_id)
        params = isotp_params(section.stmin_s, section.block_size, blocking_send=False)
        self._rxq = {self.request_id: deque(), self.functional_id: deque()}
        self.phys = isotp.TransportLayerLogic(
            rxfn=lambda: self._pop(self.request_id), txfn=self._tx,
            address=isotp.Address(isotp.AddressingMode.Normal_11bits,
                                  txid=self.response_id, rxid=self.request_id), params=params)
        self.func = isotp.TransportLayerLogic(
            rxfn=lambda: self._pop(self.functional_id), txfn=self._tx,
            address=isotp.Address(isotp.AddressingMode.Normal_11bits,
                                  txid=self.response_id, rxid=self.functional_id),
            params=params)
        self.session = SESSIONS["default"]
        self.last_request = self.clock()
        self._pending: tuple[float, int, Callable] | None = None   # (due, sid, finish)
        self.requests = 0
        self.by_service: dict[str, int] = {}
        self.negative: dict[str, int] = {}
        self.resets = 0
        self.log: deque = deque(maxlen=256)     # (time, "rx"/"tx", bytes): the last exchanges

    # ---- CAN side ---------------------------------------------------------------------
    def _pop(self, can_id):
        q = self._rxq[can_id]
        return q.popleft() if q else None

    def _tx(self, m: isotp.CanMessage) -> None:
        self._send_can(m.arbitration_id, bytes(m.data))

    def on_frame(self, can_id: int, data: bytes) -> None:
        self._rxq[can_id].append(isotp.CanMessage(arbitration_id=can_id, dlc=len(data),
                                                  data=bytes(data)))

    @property
    def busy(self) -> bool:
        return (self._pending is not None or self.phys.transmitting() or
                self.phys.is_rx_active())

    # ---- the server -------------------------------------------------------------------
    def service(self) -> None:
        self.phys.process()
        self.func.process()
        now = self.clock()
        if self.session != SESSIONS["default"] and now - self.last_request > self.desc.s3_s:
            self.session = SESSIONS["default"]      # S3 passed without a request
        while self.phys.available():
            self._request(bytes(self.phys.recv()), functional=False, now=now)
        while self.func.available():
            self._request(bytes(self.func.recv()), functional=True, now=now)
        if self._pending is not None and now >= self._pending[0]:
            _, _, finish = self._pending
            self._pending = None
            self._answer(finish())
        self.phys.process(do_rx=False)

    def _answer(self, payload: bytes | None) -> None:
        if payload:
            self.log.append((self.clock(), "tx", payload))
            self.phys.send(payload)

    def _request(self, req: bytes, functional: bool, now: float) -> None:
        if not req:
            return
        self.last_request = now
        self.requests += 1
        self.log.append((now, "rx", req))
        sid = req[0]
        name = f"0x{sid:02X}"
        self.by_service[name] = self.by_service.get(name, 0) + 1
        try:
            if self._pending is not None:
                raise Negative(NRC.BusyRepeatRequest)
            resp = self._dispatch(sid, req, now)
        except Negative as e:
            self.negative[f"{name}:0x{e.code:02X}"] = self.negative.get(f"{name}:0x{e.code:02X}", 0) + 1
            if functional and e.code in FUNCTIONAL_SILENT:
                return
            resp = bytes((0x7F, sid, e.code))
        self._answer(resp)

    def _dispatch(self, sid: int, req: bytes, now: float) -> bytes | None:
        handler = {SID_DSC: self._session, SID_TP: self._tester_present,
                   SID_RDBI: self._read_did, SID_RDTCI: self._read_dtc,
                   SID_CDTCI: self._clear, SID_ER: self._reset}.get(sid)
        if handler is None:
            raise Negative(NRC.ServiceNotSupported)
        return handler(req, now)

    @staticmethod
    def _sub(req: bytes, length: int) -> tuple[int, bool]:
        """(sub-function, suppress positive response) of a sub-function request of
        exactly ``length`` bytes."""
        if len(req) < 2:
            raise Negative(NRC.IncorrectMessageLengthOrInvalidFormat)
        sub, suppress = req[1] & 0x7F, bool(req[1] & 0x80)
        if len(req) != length:
            raise Negative(NRC.IncorrectMessageLengthOrInvalidFormat)
        return sub, suppress

    def _session(self, req, now):
        sub, suppress = self._sub(req, 2)
        if sub not in SESSIONS.values():
            raise Negative(NRC.SubFunctionNotSupported)
        self.session = sub
        p2 = int(round(self.desc.p2_s * 1e3))
        p2s = int(round(self.desc.p2_star_s * 1e2))          # 10 ms units
        return None if suppress else bytes((0x50, sub)) + struct.pack(">HH", p2, p2s)

    def _tester_present(self, req, now):
        sub, suppress = self._sub(req, 2)
        if sub != 0x00:
            raise Negative(NRC.SubFunctionNotSupported)
        return None if suppress else bytes((0x7E, 0x00))

    def _read_did(self, req, now):
        if len(req) < 3 or len(req) % 2 != 1:
            raise Negative(NRC.IncorrectMessageLengthOrInvalidFormat)
        out = bytearray((0x62,))
        for i in range(1, len(req), 2):
            did_id = (req[i] << 8) | req[i + 1]
            did = self.desc.by_id.get(did_id)
            if did is None or SESSIONS[did.session] > self.session:
                raise Negative(NRC.RequestOutOfRange)
            out += struct.pack(">H", did_id) + did.encode(self.value_of(did.source))
        return bytes(out)

    def _read_dtc(self, req, now):
        if len(req) < 2:
            raise Negative(NRC.IncorrectMessageLengthOrInvalidFormat)
        sub = req[1] & 0x7F
        if sub == 0x01:
            self._sub(req, 3)
            n = len(self.dtcs.by_mask(req[2]))
            return bytes((0x59, 0x01, AVAILABILITY, DTC_FORMAT_ISO14229)) + struct.pack(">H", n)
        if sub == 0x02:
            self._sub(req, 3)
            out = bytearray((0x59, 0x02, AVAILABILITY))
            for number, status in self.dtcs.by_mask(req[2]):
                out += number.to_bytes(3, "big") + bytes((status,))
            return bytes(out)
        if sub == 0x04:
            self._sub(req, 6)
            number = int.from_bytes(req[2:5], "big")
            record = req[5]
            s = self.dtcs.states.get(number)
            if s is None or record not in (0x01, 0xFF):
                raise Negative(NRC.RequestOutOfRange)
            out = bytearray((0x59, 0x04)) + req[2:5] + bytes((s.status & AVAILABILITY,))
            if s.snapshot is not None:
                out += bytes((0x01, len(s.snapshot)))
                for did_id, data in s.snapshot:
                    out += struct.pack(">H", did_id) + data
            return bytes(out)
        raise Negative(NRC.SubFunctionNotSupported)

    def _clear(self, req, now):
        if len(req) != 4:
            raise Negative(NRC.IncorrectMessageLengthOrInvalidFormat)
        group = int.from_bytes(req[1:4], "big")
        if group != 0xFFFFFF and group not in self.dtcs.states:
            raise Negative(NRC.RequestOutOfRange)

        def finish():
            self.dtcs.clear(group)
            return bytes((0x54,))
        if self.desc.clear_s > self.desc.p2_s:
            # the erase takes longer than P2: response pending now, the answer when done
            self._pending = (now + self.desc.clear_s, SID_CDTCI, finish)
            return bytes((0x7F, SID_CDTCI, NRC.RequestCorrectlyReceived_ResponsePending))
        return finish()

    def _reset(self, req, now):
        sub, suppress = self._sub(req, 2)
        if sub not in (0x01, 0x03):             # hard, soft
            raise Negative(NRC.SubFunctionNotSupported)
        if self.reset_refused() is not None:
            raise Negative(NRC.ConditionsNotCorrect)
        self.session = SESSIONS["default"]
        self.dtcs.new_operation_cycle()
        self.resets += 1
        self.on_reset()
        return None if suppress else bytes((0x51, sub))

    def snapshot(self, channel: str) -> list[tuple[int, bytes]]:
        """The snapshot record of a DTC of ``channel``: its DIDs as they read now."""
        return [(d.id, d.encode(self.value_of(d.source)))
                for d in self.desc.snapshot_dids(channel)]

    def report(self) -> dict:
        return {"requests": self.requests, "by_service": dict(self.by_service),
                "negative": dict(self.negative), "resets": self.resets,
                "session": self.session,
                "dtcs": {s.dtc.name: s.status for s in self.dtcs.states.values()
                         if s.status != 0x50}}
