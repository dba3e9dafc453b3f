"""Text files from rig PCs: decode bytes to text, or say in one line why not and where.

A profile, a session sidecar, a session CSV is UTF-8 (a leading byte-order mark is dropped),
UTF-16 when it starts with a UTF-16 byte-order mark (a spreadsheet's "Unicode text"), and
otherwise Windows-1252: a Windows PC in Germany writes ``°``, ``ä`` or ``µ`` in its ANSI code
page, a superset of latin-1's printable characters. Bytes that are none of these (the five
bytes Windows-1252 leaves undefined, in a file that is not UTF-8) are refused with the line
and the byte.
"""

from __future__ import annotations

import codecs

from hil.errors import HilError


def decode_text(raw: bytes, where: str, error: type[HilError] = HilError) -> tuple[str, str]:
    """(text, encoding) of the bytes ``raw`` of the file ``where`` (see the module doc)."""
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return raw.decode("utf-16"), "utf-16"
        except UnicodeDecodeError as e:
            raise error(f"{where}: {_place(raw, e.start)}: not valid UTF-16 ({e.reason})") from None
    try:
        return raw.decode("utf-8-sig"), "utf-8"
    except UnicodeDecodeError as e:
        first_bad = e.start
    try:
        return raw.decode("cp1252"), "cp1252"
    except UnicodeDecodeError as e:
        raise error(f"{where}: {_place(raw, e.start)}: byte 0x{raw[e.start]:02X} is neither UTF-8 "
                    f"(first bad byte at {_place(raw, first_bad)}) nor Windows-1252/latin-1 text; "
                    f"save the file as UTF-8") from None


def _place(raw: bytes, pos: int) -> str:
    line = raw.count(b"\n", 0, pos) + 1
    col = pos - (raw.rfind(b"\n", 0, pos) + 1) + 1
    return f"line {line}, byte {col}"
