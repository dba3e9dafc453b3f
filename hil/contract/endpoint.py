"""One frame of the contract at one end of the bus: what the bridge and the ECU stand-in
(hil.ecu.controller) both do with a frame, in one place.

Receiving (:meth:`Endpoint.receive`), in this order, the first failure is the verdict:

1. identity: a frame is its arbitration id, its id type (11-bit or 29-bit) and whether it
   is a CAN FD frame. The caller looks the frame up by id; a frame with that id but the
   other id type (``id_type``) or the other FD-ness (``fd``) is a different frame on the
   wire and is rejected;
2. length: the payload must have the contract's DLC (``dlc``): a short frame would decode
   the missing bytes as zeros, a long one carries bytes the contract does not know;
3. E2E (command frames): the CRC-8 (``crc``) and the alive counter (``counter_stale``,
   ``counter_jump``; the first frame after a reset only re-synchronises, ``resync``,
   hil.contract.e2e);
4. decode with the precompiled codec (hil.contract.codec), the named signals only;
5. clamp each value to its DBC range, counting each clamp per signal (``clamped``).

Sending: :meth:`Endpoint.encode` is the codec's precompiled encoder (the bridge's
per-cycle path, values already in range); :meth:`Endpoint.send` clamps to the DBC range,
encodes and, on an E2E frame, writes the alive counter and the CRC.
"""

from __future__ import annotations

from hil.contract import e2e
from hil.contract.dbc import FrameDef
from hil.contract.model import E2E_KINDS

ACCEPTED = None
RESYNC = "resync"


class Endpoint:
    """Receive and send one :class:`FrameDef` (see the module text for the order of checks).

    ``signals``: the names to decode on receive (default: the frame's signals without the
    E2E ones). After an accepted frame, ``values`` holds them (float, clamped) and
    ``valid`` / ``streak`` count accepted / consecutive accepted frames; ``rejected`` counts
    the verdicts other than acceptance and ``resync``.
    """

    __slots__ = ("frame", "frame_id", "extended", "is_fd", "dlc", "e2e", "names", "check",
                 "values", "valid", "streak", "resyncs", "rejected", "clamped", "_plan",
                 "_limits", "_codec", "_sender", "encode", "_send_names", "scheme", "partial",
                 "_e2e_zero")

    def __init__(self, frame: FrameDef, signals=None, max_delta: int = 1):
        self.frame = frame
        self.frame_id = frame.frame_id
        self.extended = bool(frame.extended)
        self.is_fd = bool(frame.is_fd)
        self.dlc = frame.dlc
        self.e2e = frame.e2e
        scheme = frame.e2e_scheme
        if signals is None:
            signals = [s.name for s in frame.signals if s.kind not in E2E_KINDS]
        by = {s.name: s for s in frame.signals}
        self.names = tuple(signals)
        self._limits = tuple((n, float(by[n].minimum), float(by[n].maximum)) for n in self.names)
        self.scheme = scheme
        self.check = e2e.CounterCheck(min(max_delta, scheme.mod - 1), scheme.mod) \
            if self.e2e else None
        # a multiplexed frame carries one page of signals: decode those present
        self.partial = frame.multiplexed
        self.values: dict[str, float] = {}
        self.valid = 0
        self.streak = 0
        self.resyncs = 0
        self.rejected: dict[str, int] = {}
        self.clamped: dict[str, int] = {}
        self._codec = frame.codec
        self._plan = self._codec.decoder(self.names)
        self.encode = self._codec.encode       # the precompiled encoder, values in range
        self._sender = e2e.SchemeSender(scheme) if self.e2e else None
        self._e2e_zero = {s.name: 0 for s in frame.signals if s.kind in E2E_KINDS}
        self._send_names = tuple((s.name, float(s.minimum), float(s.maximum))
                                 for s in frame.signals if s.kind not in E2E_KINDS)

    @property
    def sender(self):
        """The frame's E2E sender (hil.contract.e2e.SchemeSender: its alive counter, its
        CRC), None for a frame without E2E: what a network fault on the wire changes."""
        return self._sender

    @property
    def identity(self) -> tuple[int, bool, bool]:
        return self.frame_id, self.extended, self.is_fd

    # ---- receive -------------------------------------------------------------------------
    def _reject(self, why: str) -> str:
        self.rejected[why] = self.rejected.get(why, 0) + 1
        self.streak = 0
        return why

    def receive(self, data, extended: bool = False, fd: bool = False):
        """Check and decode one frame with this endpoint's id: None when accepted (then
        ``values`` holds it), else the verdict (``id_type``, ``fd``, ``dlc``, ``crc``,
        ``counter_stale``, ``counter_jump``, ``decode``, or ``resync``, not applied)."""
        if extended != self.extended:
            return self._reject("id_type")
        if fd != self.is_fd:
            return self._reject("fd")
        if len(data) != self.dlc:
            return self._reject("dlc")
        if self.e2e:
            if not self.scheme.crc_ok(data):
                return self._reject("crc")
            verdict = self.check.check(self.scheme.counter(data))
            if verdict == "resync":
                self.resyncs += 1
                self.streak = 0
                return RESYNC
            if verdict != "ok":
                return self._reject("counter_" + verdict)
        plan = self._plan
        try:
            if plan is not None:
                # the frame's precompiled decode (hil.contract.codec.FrameCodec), named signals only
                n = int.from_bytes(data, "little")
                raw = []
                for _name, start, mask, sign, to_scaled in plan:
                    r = (n >> start) & mask
                    if r & sign:
                        r -= mask + 1
                    raw.append(r if to_scaled is None else to_scaled(r, False))
            else:
                dec = self._codec.message.decode(data, decode_choices=False, scaling=True)
                raw = [dec.get(name) for name in self.names] if self.partial else \
                    [dec[name] for name in self.names]
        except Exception:
            return self._reject("decode")
        vals = {}
        clamped = self.clamped
        for (name, lo, hi), v in zip(self._limits, raw):
            if v is None:               # not on this page of a multiplexed frame
                continue
            v = float(v)
            if v < lo:
                v = lo
                clamped[name] = clamped.get(name, 0) + 1
            elif v > hi:
                v = hi
                clamped[name] = clamped.get(name, 0) + 1
            vals[name] = v
        self.values = vals
        self.valid += 1
        self.streak += 1
        return ACCEPTED

    def reset(self) -> None:
        """After a timeout: the next frame re-synchronises the alive counter."""
        if self.check is not None:
            self.check.reset()
        self.streak = 0

    # ---- send ----------------------------------------------------------------------------
    def send(self, values: dict) -> bytearray:
        """The payload of ``values`` (signal name -> value; a missing one is 0), each
        clamped to its DBC range, encoded, and on an E2E frame protected (alive counter and
        CRC; every call counts as one frame sent)."""
        vals = dict(self._e2e_zero)
        for name, lo, hi in self._send_names:
            v = float(values.get(name, 0.0))
            vals[name] = lo if v < lo else hi if v > hi else v
        payload = bytearray(self.encode(vals))
        if self._sender is not None:
            self._sender.protect(payload)
        return payload

    def encode_protected(self, values: dict) -> bytes:
        """The payload of ``values`` (in range, every signal but the E2E ones), encoded and,
        on an E2E frame, protected: a sensor frame of a contract that protects it."""
        if not self.e2e:
            return self.encode(values)
        payload = bytearray(self.encode({**values, **self._e2e_zero}))
        self._sender.protect(payload)
        return bytes(payload)
