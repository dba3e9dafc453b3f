"""Read our MCAP logs back, and recover one cut off by a crash.

Reading uses the ``mcap`` library's non-seeking :class:`mcap.stream_reader.StreamReader`
(one pass, record by record, ``emit_chunks=True``) and its ``breakup_chunk`` with CRC
validation, so a file without its summary (a crash) reads as far as its last complete
record. A complete file (footer seen) is ``complete=True``; otherwise :class:`McapLog`
``.recovery`` says what was lost: the bytes after the last complete record, and, when the
cut-off record was a chunk whose header survived, the time span of that chunk.

A file that is not MCAP, is empty, or is corrupt raises :class:`HilError` with one line
``FILE: PLACE: PROBLEM``. ``python -m hil.io.mcap_read FILE`` prints the channel list (and
the recovery note), exit 0; bad files print one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
from dataclasses import dataclass, field

from mcap.exceptions import EndOfFile, InvalidMagic, McapError, RecordLengthLimitExceeded
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

from hil.errors import HilError

MAGIC = b"\x89MCAP0\r\n"


@dataclass
class McapLog:
    path: str
    messages: dict[str, list] = field(default_factory=dict)   # topic -> [(log_time_ns, dict)]
    schemas: dict[str, dict] = field(default_factory=dict)    # topic -> JSON schema
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict] = field(default_factory=dict)
    complete: bool = True
    chunks: int = 0
    bad_chunks: int = 0
    recovery: dict = field(default_factory=dict)

    def topics(self) -> list[str]:
        return sorted(self.messages)

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, ()))

    def channel_list(self) -> list[dict]:
        out = []
        for topic in self.topics():
            msgs = self.messages[topic]
            fields = sorted((self.schemas.get(topic) or {}).get("properties", {}))
            t0 = msgs[0][0] if msgs else 0
            t1 = msgs[-1][0] if msgs else 0
            out.append({"topic": topic, "messages": len(msgs), "fields": fields,
                        "rate_hz": (len(msgs) - 1) / ((t1 - t0) * 1e-9) if t1 > t0 else 0.0})
        return out


def _err(path, place, problem) -> HilError:
    return HilError(f"{path}: {place}: {problem}")


def read_mcap(path, topics=None, strict: bool = False, decode: bool = True,
              on_message=None) -> McapLog:
    """Read a whole MCAP log. ``strict``: a file cut off (no footer) is an error instead of
    being recovered. ``topics``: only these topics' messages are kept (all records are still
    read). ``decode``: JSON-decode message payloads (else keep the raw bytes).
    ``on_message(topic, log_time_ns, payload)``: called for each kept message instead of
    storing it (streaming: a long log need not fit in memory as dicts)."""
    spath = str(path)
    try:
        size = os.path.getsize(spath)
        fh = open(spath, "rb")
    except OSError as e:
        raise _err(spath, "-", f"cannot open ({e.strerror})") from None
    with fh:
        if size == 0:
            raise _err(spath, "byte 0", "empty file, not an MCAP log")
        head = fh.read(8)
        if head != MAGIC:
            if MAGIC.startswith(head):
                raise _err(spath, f"byte {len(head)}", "file ends inside the MCAP magic (truncated to nothing)")
            raise _err(spath, "byte 0", f"not an MCAP file (starts with {head[:8]!r})")
        fh.seek(0)
        log = McapLog(path=spath)
        keep = set(topics) if topics else None
        schema_by_id: dict[int, dict] = {}
        chan: dict[int, tuple[str, int]] = {}
        reader = StreamReader(fh, emit_chunks=True, validate_crcs=True, record_size_limit=size)
        stream = reader._stream            # the library's ReadDataStream: .count = bytes consumed
        good_end = 8
        footer = False
        failure = None

        def take(rec):
            if isinstance(rec, Schema):
                try:
                    schema_by_id[rec.id] = json.loads(rec.data) if rec.data else {}
                except ValueError:
                    schema_by_id[rec.id] = {}
            elif isinstance(rec, Channel):
                chan[rec.id] = (rec.topic, rec.schema_id)
                log.schemas[rec.topic] = schema_by_id.get(rec.schema_id, {})
                log.messages.setdefault(rec.topic, [])
            elif isinstance(rec, Message):
                c = chan.get(rec.channel_id)
                if c is None:
                    raise _err(spath, f"byte {good_end}", f"message on unknown channel {rec.channel_id}")
                if keep is not None and c[0] not in keep:
                    return
                if decode:
                    try:
                        payload = json.loads(rec.data)
                    except ValueError:
                        raise _err(spath, f"byte {good_end}", f"message on {c[0]} is not JSON") from None
                else:
                    payload = rec.data
                if on_message is not None:
                    on_message(c[0], rec.log_time, payload)
                else:
                    log.messages[c[0]].append((rec.log_time, payload))

        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    try:
                        inner = breakup_chunk(rec, validate_crc=True)
                    except (CRCValidationError, Exception) as e:  # zstd error, bad lengths
                        if strict:
                            raise _err(spath, f"byte {good_end}", f"corrupt chunk ({e})") from None
                        log.bad_chunks += 1
                        good_end = stream.count
                        continue
                    for r in inner:
                        take(r)
                    log.chunks += 1
                elif isinstance(rec, Attachment):
                    log.attachments[rec.name] = rec.data
                elif isinstance(rec, Metadata):
                    log.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Footer):
                    footer = True
                else:
                    take(rec)
                good_end = stream.count
        except HilError:
            raise
        except (EndOfFile, struct.error) as e:
            failure = ("truncated", e)
        except RecordLengthLimitExceeded as e:
            failure = ("corrupt", e)
        except InvalidMagic as e:   # bad closing magic after the footer
            failure = ("corrupt", e)
        except (McapError, ValueError, UnicodeDecodeError, MemoryError) as e:
            failure = ("corrupt", e)

    if footer and failure is None:
        if log.bad_chunks:
            log.complete = False
            log.recovery = {"lost_chunks": log.bad_chunks, "lost_bytes": 0,
                            "note": f"{log.bad_chunks} corrupt chunk(s) skipped"}
        return log
    if footer and failure is not None:
        # footer read but the closing magic is wrong: data are whole
        log.recovery = {"note": f"bad closing magic ({failure[1]})", "lost_bytes": 0}
        return log
    kind, exc = failure if failure else ("truncated", None)
    if log.chunks == 0 and not log.messages:
        raise _err(spath, f"byte {good_end}", f"{kind} MCAP file, nothing recoverable ({exc or 'no data'})")
    if strict:
        raise _err(spath, f"byte {good_end}", f"{kind}: no footer, the file was not closed ({exc or 'EOF'})")
    log.complete = False
    lost = size - good_end
    rec = {"kind": kind, "good_bytes": good_end, "lost_bytes": lost,
           "chunks_recovered": log.chunks, "lost_chunks": log.bad_chunks,
           "messages_recovered": sum(len(v) for v in log.messages.values())}
    # describe the record that was cut off, if its header is there
    with open(spath, "rb") as fh:
        fh.seek(good_end)
        tail = fh.read(9 + 16)
    if len(tail) >= 1 and tail[0] == 0x06:
        rec["cut_record"] = "chunk"
        if len(tail) >= 9:
            rec["cut_chunk_declared_bytes"] = struct.unpack_from("<Q", tail, 1)[0]
        if len(tail) >= 25:
            t0, t1 = struct.unpack_from("<QQ", tail, 9)
            if t1 >= t0:
                rec["lost_span_s"] = (t1 - t0) * 1e-9
                rec["lost_from_ns"] = t0
    elif len(tail) >= 1:
        rec["cut_record"] = f"opcode 0x{tail[0]:02x}"
    last = max((m[-1][0] for m in log.messages.values() if m), default=None)
    if last is not None:
        rec["last_time_ns"] = last
    parts = [f"recovered {rec['chunks_recovered']} chunk(s), {rec['messages_recovered']} messages",
             f"lost {lost} trailing bytes after byte {good_end}"]
    if "lost_span_s" in rec:
        parts.append(f"an incomplete chunk of {rec['lost_span_s']:.3f} s")
    if log.bad_chunks:
        parts.append(f"{log.bad_chunks} corrupt chunk(s) skipped")
    parts.append("no summary (the file was not closed)")
    rec["note"] = "; ".join(parts)
    log.recovery = rec
    return log


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.io.mcap_read",
                                 description="channel list of an MCAP log (recovers a cut-off file)")
    ap.add_argument("file")
    ap.add_argument("--strict", action="store_true", help="a file without footer is an error")
    ap.add_argument("--json", action="store_true", help="print JSON")
    a = ap.parse_args(argv)
    try:
        log = read_mcap(a.file, strict=a.strict)
    except HilError as e:
        print(f"hil: {e}", file=sys.stderr)
        return 2
    chans = log.channel_list()
    if a.json:
        print(json.dumps({"file": a.file, "complete": log.complete, "chunks": log.chunks,
                          "channels": chans, "attachments": sorted(log.attachments),
                          "metadata": sorted(log.metadata), "recovery": log.recovery}, indent=2))
    else:
        print(f"{a.file}: {'complete' if log.complete else 'RECOVERED'}, {log.chunks} chunks, "
              f"attachments: {', '.join(sorted(log.attachments)) or '-'}; metadata: "
              f"{', '.join(sorted(log.metadata)) or '-'}")
        print(f"{'topic':34s} {'messages':>9s} {'rate Hz':>9s}  fields")
        for c in chans:
            f = ", ".join(c["fields"])
            print(f"{c['topic']:34s} {c['messages']:9d} {c['rate_hz']:9.1f}  {f[:90]}")
    if log.recovery:
        print(f"hil: {a.file}: recovery: {log.recovery.get('note')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
