"""The precompiled frame codec: cantools' encoding and decoding of one frame, with the bit
layout worked out once at start-up (the bridge's per-cycle path)."""

from __future__ import annotations

from cantools.database.can import Message
from cantools.database.conversion import IdentityConversion


class FrameCodec:
    """Encode/decode one frame as cantools does, with the layout precompiled at start-up.

    Everything is derived from the cantools :class:`Message` (so the DBC stays the single
    contract): each signal's start bit, length, signedness, and cantools' own conversion
    object (``numeric_scaled_to_raw`` / ``raw_to_scaled``, so rounding and scaling are
    cantools' to the bit). Only the bit packing is done here: for little-endian (Intel)
    integer signals the payload as an integer is ``sum(raw_i & mask_i) << start_i``, which
    is what bitstruct builds, without cantools' per-call overhead (docs/benchmarks.md).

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
