"""What goes into the MCAP log, record by record: the JSON schemas of the fixed topics, the
schema inferred for any other topic from its first record, and the JSON encoding of a
record (raw CAN frames by a template, everything else by ``json``; numpy values become
lists or numbers, non-finite floats ``null``). The writer process (hil.io.mcap_writer)
builds every message with these; the loop side (hil.io.mcap_log) only queues tuples.

Each event is written twice: as ``hil.Event`` on ``/events`` (every field, what the
project's readers use) and as Foxglove's well-known ``foxglove.Log`` on ``/log``
(:func:`event_log`), which Foxglove's Log panel shows with no set-up, in the log file as on
the live server (hil.live.server)."""

from __future__ import annotations

import base64
import json
import math
import pickle
import struct

import numpy as np

from hil.config.schema import LoggingSection

DEFAULT_CHUNK_SECONDS = LoggingSection.chunk_s      # the logging: section's default
LEN = struct.Struct("<I")       # the pipe from logger to writer: each pickled batch's length


def take_batches(rbuf: bytearray):
    """The whole batches at the front of ``rbuf`` (each a 4-byte length and a pickled list),
    unpickled one by one; what they took is removed from ``rbuf`` once the caller has read
    them all, a partial batch stays for the next read."""
    pos = 0
    try:
        while len(rbuf) - pos >= 4:
            (n,) = LEN.unpack_from(rbuf, pos)
            if len(rbuf) - pos - 4 < n:
                break
            batch = pickle.loads(memoryview(rbuf)[pos + 4:pos + 4 + n])
            pos += 4 + n
            yield batch
    finally:
        if pos:
            del rbuf[:pos]

FRAME_SCHEMA = {
    "type": "object", "title": "hil.CanFrame",
    "description": "one raw CAN frame as seen on the bus",
    "properties": {
        "t": {"type": "number", "description": "loop clock, s"},
        "id": {"type": "integer", "description": "arbitration id"},
        "extended": {"type": "boolean"},
        "dlc": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "dir": {"type": "string", "enum": ["rx", "tx"]},
        "fd": {"type": "boolean", "description": "a CAN FD frame (absent in older logs: classic)"},
    },
}
EVENT_SCHEMA = {
    "type": "object", "title": "hil.Event",
    "description": "watchdog, rejected frame, inserted fault, mode change, ...",
    "properties": {"t": {"type": "number", "description": "s"}, "kind": {"type": "string"}},
    "additionalProperties": True,
}

# Foxglove's well-known schema foxglove.Log in its JSON Schema form (foxglove-sdk,
# schemas/jsonschema/Log.json): the six fields the schema requires; level is the
# foxglove.LogLevel enum (0 UNKNOWN, 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL)
LOG_TOPIC = "/log"
LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
LOG_SCHEMA = {
    "title": "foxglove.Log", "description": "A log message", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time", "description": "Timestamp of log message",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0,
                                              "maximum": 999999999}}},
        "level": {"title": "foxglove.LogLevel", "description": "Log level",
                  "oneOf": [{"title": n, "const": v} for n, v in LOG_LEVELS.items()]},
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}
LOG_NAME = "hil.bridge"
# the events that are a warning in the Log panel (the rest are info; an ECU's own fault
# report is an error)
WARN_EVENTS = frozenset({"watchdog", "second_bench", "log_failed", "fault_inserted", "bus_down",
                         "pause_link", "rejected_frame", "live_refused"})
ERROR_EVENTS = frozenset({"ecu_fault"})


def event_level(kind: str) -> int:
    """The foxglove.LogLevel of an event kind."""
    if kind in ERROR_EVENTS:
        return LOG_LEVELS["ERROR"]
    return LOG_LEVELS["WARNING"] if kind in WARN_EVENTS else LOG_LEVELS["INFO"]


def event_message(rec: dict) -> str:
    """An event as one line: its kind, then its other fields as ``key=value``."""
    kind = str(rec.get("kind", ""))
    rest = " ".join(f"{k}={v}" for k, v in rec.items() if k not in ("t", "kind"))
    return f"{kind} {rest}".strip()


def event_log(t_ns: int, rec: dict) -> dict:
    """The ``foxglove.Log`` record (LOG_SCHEMA) of an event logged at ``t_ns``: its
    timestamp is the event's log time, so the Log panel and the plots share one time axis."""
    t_ns = max(int(t_ns), 0)
    return {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
            "level": event_level(str(rec.get("kind", ""))), "message": event_message(rec),
            "name": LOG_NAME, "file": "", "line": 0}


# one raw frame as JSON (``frame_json``), the format of FRAME_SCHEMA
_FRAME = '{"t":%r,"id":%d,"extended":%s,"dlc":%d,"data":"%s","dir":"%s","fd":%s}'


def frame_json(t_ns: int, arbitration_id: int, extended: bool, dlc: int, data: bytes,
               tx: bool, fd: bool = False, _b64=base64.b64encode) -> bytes:
    """The ``/can/rx`` or ``/can/tx`` message of one raw frame."""
    return (_FRAME % (t_ns * 1e-9, arbitration_id, "true" if extended else "false", dlc,
                      _b64(data).decode(), "tx" if tx else "rx",
                      "true" if fd else "false")).encode()


def record_encoder():
    """``encode(record) -> bytes``: compact JSON; NaN and infinities become null."""
    enc = json.JSONEncoder(separators=(",", ":"), default=json_default).encode

    def encode(rec) -> bytes:
        s = enc(rec)
        if "NaN" in s or "Infinity" in s:
            s = enc(clean_nan(rec))
        return s.encode()
    return encode


def infer_schema(rec, title: str = "") -> dict:
    """A JSON schema for a record (dicts nest; numbers, booleans, strings, arrays)."""
    if isinstance(rec, bool):
        return {"type": "boolean"}
    if isinstance(rec, int):
        return {"type": "integer"}
    if isinstance(rec, float):
        return {"type": "number"}
    if isinstance(rec, str):
        return {"type": "string"}
    if isinstance(rec, dict):
        s = {"type": "object", "properties": {str(k): infer_schema(v) for k, v in rec.items()}}
        if title:
            s["title"] = title
        return s
    if isinstance(rec, (list, tuple)):
        return {"type": "array", "items": infer_schema(rec[0]) if len(rec) else {}}
    if isinstance(rec, np.ndarray):         # numpy scalars / arrays
        return {"type": "array", "items": {"type": "number"}}
    if isinstance(rec, np.bool_):
        return {"type": "boolean"}
    if isinstance(rec, np.integer):
        return {"type": "integer"}
    if isinstance(rec, np.floating):
        return {"type": "number"}
    return {}


def json_default(o):
    tolist = getattr(o, "tolist", None)
    if tolist is not None:
        return tolist()
    if isinstance(o, (bytes, bytearray)):
        return base64.b64encode(o).decode()
    return str(o)


def clean_nan(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: clean_nan(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean_nan(v) for v in o]
    return o
