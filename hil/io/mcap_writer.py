"""The MCAP writer process (``python -m hil.io.mcap_writer --writer PATH``), started by
:class:`hil.io.mcap_log.McapLogger` and fed through a pipe on its stdin: length-prefixed
pickled batches of records (hil.io.mcap_log says which). It builds every message
(hil.io.mcap_records), packs ZSTD-compressed chunks, fsyncs each, and on end-of-file
writes the summary and footer and prints its stats as one JSON line on stdout.

It never runs real-time (normal scheduling, nice +5, off the loop's CPU), ignores SIGINT,
SIGTERM and SIGHUP (it ends when its pipe closes, so the bridge can flush everything first),
and SIGXFSZ (a file-size limit becomes a failed write, not a kill).

A failed write (disk full, file too large, I/O error) ends it: the file is cut back to its
last complete record and finished if the summary still fits (:meth:`JsonMcapWriter.abort`),
the JSON line on stdout carries ``error``, and it closes its stdin at once, so that the
logger's next write fails and the bridge learns of it within a batch, not at the end.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import selectors
import signal
import struct
import sys
import time
import zlib

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd,
                          Footer, Header, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)

from hil.io.mcap_records import (DEFAULT_CHUNK_SECONDS, EVENT_SCHEMA, FRAME_SCHEMA, LOG_SCHEMA,
                                 LOG_TOPIC, event_log, frame_json, infer_schema, record_encoder,
                                 take_batches)

MAGIC = b"\x89MCAP0\r\n"


class JsonMcapWriter:
    """Chunked, ZSTD-compressed MCAP writer with a fast path for JSON messages.

    Records (header, schema, channel, chunk, message index, attachments, metadata, summary,
    footer) are serialised by the ``mcap`` library's record classes; only the message
    records inside a chunk are packed here directly (the library's ``Writer.add_message``
    is too slow per message for 200k messages/s in Python; docs/benchmarks.md).
    """

    def __init__(self, path: str, chunk_seconds: float, fsync: bool = True):
        # unbuffered: every record goes to the kernel whole or fails there, so ``good_end``
        # (the end of the last complete record) is exact when a write fails
        self.f = open(path, "wb", buffering=0)
        self.good_end = 0
        self.fsync = fsync
        self.chunk_ns = int(chunk_seconds * 1e9)
        self.chunk_wall = chunk_seconds
        self._zc = zstandard.ZstdCompressor(level=1)   # level 1: fastest, and on our JSON chunks smaller than 3 (4.9x vs 4.4x)
        self._rb = RecordBuilder
        self.failed = None
        self.schemas: dict[int, object] = {}
        self.channels: dict[int, object] = {}
        self.topic_ids: dict[str, int] = {}
        self.topic_schema: dict[str, dict] = {}
        self.seq: dict[int, int] = {}
        self.counts: dict[int, int] = {}
        self.chunk_indexes: list = []
        self.attachment_indexes: list = []
        self.metadata_indexes: list = []
        self.buf = bytearray()
        self.idx: dict[int, list] = {}
        self.c_start = None
        self.c_end = 0
        self.c_wall = time.monotonic()
        self.msg_start = None
        self.msg_end = 0
        self.written = 0
        self.written_done = 0
        self.n_chunks = 0
        self._out(MAGIC)
        self._write_record(Header(profile="", library="hil-bench-bridge mcap_log"))

    def _out(self, data) -> None:
        """Write all of ``data`` (a raw file may take part of it) or raise OSError."""
        view = memoryview(data)
        f = self.f
        while len(view):
            n = f.write(view)
            if not n:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            view = view[n:]
        self.good_end += len(data)

    def _write_record(self, rec) -> int:
        b = self._rb()
        rec.write(b)
        data = b.end()
        off = self.good_end
        self._out(data)
        return off, len(data)

    def add_metadata(self, name: str, data: dict) -> None:
        off, n = self._write_record(Metadata(name=name, metadata={str(k): str(v) for k, v in data.items()}))
        self.metadata_indexes.append(MetadataIndex(offset=off, length=n, name=name))

    def add_attachment(self, name: str, media_type: str, data: bytes, t_ns: int = 0) -> None:
        now = time.time_ns()
        off, n = self._write_record(Attachment(create_time=now, log_time=t_ns, name=name,
                                               media_type=media_type, data=data))
        self.attachment_indexes.append(AttachmentIndex(
            offset=off, length=n, create_time=now, log_time=t_ns, data_size=len(data),
            name=name, media_type=media_type))

    def channel(self, topic: str, schema: dict | None) -> int:
        """Register topic (schema + channel records in the data section, before its chunk)."""
        cid = self.topic_ids.get(topic)
        if cid is not None:
            return cid
        if schema is None:
            schema = self.topic_schema.get(topic) or {"type": "object"}
        sid = len(self.schemas) + 1
        title = schema.get("title") or "hil" + topic.replace("/", ".")
        sch = Schema(id=sid, name=title, encoding="jsonschema",
                     data=json.dumps(schema, separators=(",", ":")).encode())
        self.schemas[sid] = sch
        self._write_record(sch)
        cid = len(self.channels) + 1
        ch = Channel(id=cid, topic=topic, message_encoding="json", schema_id=sid, metadata={})
        self.channels[cid] = ch
        self._write_record(ch)
        self.topic_ids[topic] = cid
        self.seq[cid] = 0
        self.counts[cid] = 0
        return cid

    def message(self, cid: int, t_ns: int, data: bytes, _pack=struct.Struct("<BQHIQQ").pack) -> None:
        cs = self.c_start
        if cs is None:
            self.c_start = self.c_end = t_ns
        elif t_ns - cs >= self.chunk_ns:
            self.finish_chunk()
            self.c_start = self.c_end = t_ns
        elif t_ns > self.c_end:
            self.c_end = t_ns
        elif t_ns < cs:
            self.c_start = t_ns
        buf = self.buf
        ix = self.idx.get(cid)
        if ix is None:
            ix = self.idx[cid] = []
        ix.append(t_ns)
        ix.append(len(buf))
        seq = self.seq[cid]
        self.seq[cid] = seq + 1
        buf += _pack(5, 22 + len(data), cid, seq & 0xFFFFFFFF, t_ns, t_ns)
        buf += data
        self.written += 1

    def maybe_finish_by_wall(self) -> None:
        if self.buf and time.monotonic() - self.c_wall >= self.chunk_wall:
            self.finish_chunk()

    def finish_chunk(self) -> None:
        self.c_wall = time.monotonic()
        if not self.buf:
            return
        raw = bytes(self.buf)
        comp = self._zc.compress(raw)
        chunk = Chunk(compression="zstd", data=comp, message_start_time=self.c_start,
                      message_end_time=self.c_end, uncompressed_crc=zlib.crc32(raw),
                      uncompressed_size=len(raw))
        # the chunk and its message index are one unit: a write that fails in either leaves
        # good_end before the chunk, so that abort() cuts the whole unit away
        start = self.good_end
        try:
            off, n = self._write_record(chunk)
            # message index records (opcode 0x07: channel id, then (log time, offset)
            # pairs), packed in one struct call per channel (the library's
            # MessageIndex.write packs entry by entry, ~2 us each)
            offsets = {}
            base = self.good_end
            parts = []
            pos = 0
            for cid, flat in self.idx.items():
                m = len(flat) // 2
                offsets[cid] = base + pos
                rec = struct.pack(f"<BQHI{2 * m}Q", 0x07, 2 + 4 + 16 * m, cid, 16 * m, *flat)
                parts.append(rec)
                pos += len(rec)
            mi = b"".join(parts)
            self._out(mi)
        except OSError:
            self.good_end = start
            raise
        for cid, flat in self.idx.items():
            self.counts[cid] += len(flat) // 2
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=self.c_start, message_end_time=self.c_end,
            chunk_start_offset=off, chunk_length=n, message_index_offsets=offsets,
            message_index_length=len(mi), compression="zstd", compressed_size=len(comp),
            uncompressed_size=len(raw)))
        if self.msg_start is None or self.c_start < self.msg_start:
            self.msg_start = self.c_start
        self.msg_end = max(self.msg_end, self.c_end)
        self.n_chunks += 1
        self.written_done = self.written          # messages in finished chunks
        self.buf = bytearray()
        self.idx = {}
        self.c_start = None
        self._sync()

    def _sync(self) -> None:
        """fsync after a chunk, so that a crash loses at most the chunk being written. A
        failed fsync (EIO, ENOSPC of delayed allocation) is a failed write; a file that
        cannot be synced at all (a pipe, a character device: EINVAL) is written unsynced."""
        if self.fsync:
            try:
                os.fsync(self.f.fileno())
            except OSError as e:
                if e.errno != errno.EINVAL:
                    raise

    def close(self) -> dict:
        self.finish_chunk()
        return self._finish()

    def _finish(self) -> dict:
        """Data end, summary, footer, magic after the last complete chunk."""
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self.good_end
        sb = self._rb()
        offsets = []

        def group(op, recs):
            if not recs:
                return
            g0 = sb.count
            for r in recs:
                r.write(sb)
            offsets.append(SummaryOffset(group_opcode=op, group_start=summary_start + g0,
                                         group_length=sb.count - g0))

        group(Opcode.SCHEMA, list(self.schemas.values()))
        group(Opcode.CHANNEL, list(self.channels.values()))
        group(Opcode.STATISTICS, [Statistics(
            message_count=self.written_done, schema_count=len(self.schemas),
            channel_count=len(self.channels), attachment_count=len(self.attachment_indexes),
            metadata_count=len(self.metadata_indexes), chunk_count=self.n_chunks,
            message_start_time=self.msg_start or 0, message_end_time=self.msg_end,
            channel_message_counts=dict(self.counts))])
        group(Opcode.CHUNK_INDEX, self.chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self.attachment_indexes)
        group(Opcode.METADATA_INDEX, self.metadata_indexes)
        so_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, so_start), crc)
        self._out(summary)
        self._write_record(Footer(summary_start=summary_start, summary_offset_start=so_start,
                                  summary_crc=crc))
        self._out(MAGIC)
        self._sync()
        self.f.close()
        return self.stats()

    def stats(self) -> dict:
        """What the file holds: messages and chunks written, bytes, topics, the record time
        of its last message (``end_s``), how many of the messages are /log copies."""
        log_cid = self.topic_ids.get(LOG_TOPIC)
        return {"written": self.written_done, "chunks": self.n_chunks, "bytes": self.good_end,
                "topics": len(self.channels), "end_s": round(self.msg_end * 1e-9, 6),
                # of the written: the events' foxglove.Log copies on /log (not logged by
                # the loop: written = logged + log_copies when nothing was dropped)
                "log_copies": self.counts.get(log_cid, 0) if log_cid is not None else 0}

    def abort(self, err: OSError) -> dict:
        """A write failed (disk full, file too large, I/O error): keep what was written.

        The file is cut back to its last complete record (a chunk and its message index
        are written as one, so no message of a finished chunk is lost; the chunk in
        progress is), then the summary and footer are tried once: a write that failed for
        want of space may fit now that the partial chunk is gone. If they do not fit
        either, the file ends after its last complete chunk and hil.io.mcap_read reads it
        as a file cut off by a crash."""
        self.failed = f"{err.strerror or err}"
        self.buf = bytearray()
        self.idx = {}
        self.c_start = None
        keep = self.good_end        # the end of the last record written whole
        try:
            self._truncate(keep)
            self._finish()
        except OSError:
            try:
                self._truncate(keep)
            except OSError:
                pass
            try:
                self.f.close()
            except OSError:
                pass
        return self.stats()

    def _truncate(self, size: int) -> None:
        os.ftruncate(self.f.fileno(), size)
        os.lseek(self.f.fileno(), size, os.SEEK_SET)
        self.good_end = size


def _writer_priority(avoid_cpu: int | None) -> None:
    """The writer is never real-time: normal scheduling, niceness +5 (under contention the
    loop wins; the writer then falls behind and drops are counted), and off the loop's CPU
    when the loop is pinned to one (a writer started by an already real-time process would
    otherwise inherit SCHED_FIFO and its CPU)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    try:
        os.nice(5)
    except OSError:
        pass
    try:
        cpus = set(range(os.cpu_count() or 1))
        if avoid_cpu is not None and len(cpus) > 1:
            cpus.discard(avoid_cpu)
        os.sched_setaffinity(0, cpus)
    except (AttributeError, OSError, ValueError):
        pass


def _say(obj) -> None:
    """One line on stdout for the logger; a logger that is gone (its process died, e.g.
    by SIGHUP) does not make this process fail."""
    try:
        sys.stdout.write(obj if isinstance(obj, str) else json.dumps(obj) + "\n")
        sys.stdout.flush()
    except (BrokenPipeError, OSError):
        pass


def writer_main(path: str, chunk_seconds: float, fsync: bool, avoid_cpu: int | None = None) -> int:
    """The writer process: read pickled batches from stdin until EOF, then finish the file."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGXFSZ):
        signal.signal(sig, signal.SIG_IGN)
    _writer_priority(avoid_cpu)
    try:
        w = JsonMcapWriter(path, chunk_seconds, fsync)
    except OSError as e:
        _say({"error": f"cannot write the MCAP log ({e.strerror or e})"})
        return 1
    _say("ready\n")                    # file open, signals ignored: the logger may go on
    inp = sys.stdin.buffer
    fd = inp.fileno()
    try:
        rbuf = _pump(w, fd, chunk_seconds)
        stats = w.close()
    except OSError as e:
        stats = w.abort(e)
        stats["error"] = f"writing failed: {w.failed}"
        stats["cpu_s"] = time.process_time()
        _say(stats)
        os.close(fd)                     # the logger's next write fails: it knows now
        return 1
    stats["cpu_s"] = time.process_time()
    if rbuf:
        stats["trailing_bytes_lost"] = len(rbuf)
    _say(stats)
    return 0


def _pump(w: JsonMcapWriter, fd: int, chunk_seconds: float) -> bytearray:
    """Read and write until end-of-file on ``fd``; the unparsed rest."""
    rx_id = tx_id = log_id = None
    channel = w.channel
    message = w.message
    encode = record_encoder()
    # wake at least every chunk_seconds/4 to close chunks by wall time when data is slow
    sel = selectors.DefaultSelector()
    try:
        sel.register(fd, selectors.EVENT_READ)
    except (PermissionError, OSError, ValueError):     # a regular file as stdin: just read
        sel = None
    rbuf = bytearray()
    eof = False
    while not eof:
        if sel is not None and not sel.select(timeout=max(0.05, chunk_seconds / 4)):
            w.maybe_finish_by_wall()
            continue
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            eof = True
        rbuf += chunk
        for batch in take_batches(rbuf):
            for r in batch:
                if len(r) == 7 and type(r) is tuple:                     # raw frame
                    t_ns, aid, ext, dlc, data, tx, is_fd = r
                    if tx:
                        if tx_id is None:
                            tx_id = channel("/can/tx", FRAME_SCHEMA)
                        cid = tx_id
                    else:
                        if rx_id is None:
                            rx_id = channel("/can/rx", FRAME_SCHEMA)
                        cid = rx_id
                    message(cid, t_ns, frame_json(t_ns, aid, ext, dlc, data, tx, is_fd))
                elif type(r) is dict:                                    # control
                    op = r.get("op")
                    if op == "init":
                        for name, data in r.get("metadata", {}).items():
                            w.add_metadata(name, data)
                        for name, media, data in r.get("attachments", []):
                            w.add_attachment(name, media, data)
                    elif op == "schema":
                        w.topic_schema[r["topic"]] = r["schema"]
                else:
                    topic, t_ns, rec = r
                    cid = w.topic_ids.get(topic)
                    if cid is None:
                        sch = w.topic_schema.get(topic)
                        if sch is None:
                            sch = EVENT_SCHEMA if topic == "/events" else infer_schema(rec, "hil" + topic.replace("/", "."))
                        cid = channel(topic, sch)
                    message(cid, t_ns, encode(rec))
                    if topic == "/events":
                        # the same event as foxglove.Log, for Foxglove's Log panel
                        if log_id is None:
                            log_id = channel(LOG_TOPIC, LOG_SCHEMA)
                        message(log_id, t_ns, encode(event_log(t_ns, rec)))
        w.maybe_finish_by_wall()
    return rbuf


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="MCAP writer process (started by McapLogger)")
    ap.add_argument("--writer", required=True, metavar="PATH")
    ap.add_argument("--chunk-seconds", type=float, default=DEFAULT_CHUNK_SECONDS)
    ap.add_argument("--no-fsync", action="store_true")
    ap.add_argument("--avoid-cpu", type=int, default=None)
    a = ap.parse_args(argv)
    return writer_main(a.writer, a.chunk_seconds, not a.no_fsync, a.avoid_cpu)


if __name__ == "__main__":
    sys.exit(main())
