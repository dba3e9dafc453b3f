"""The MCAP writer on a disk that fills up: wherever the space ends (inside a chunk, its
message index, the summary), what was written reads back, holds a prefix of the messages
(every message of each complete chunk, none beyond), and the writer's stats say exactly
that. The disk is a real file whose writes stop at a byte count (as write(2) does on a full
file system: a short write, then ENOSPC); everything else is the writer's own code."""

from __future__ import annotations

import errno
import json
import os

import pytest
from mcap.reader import make_reader

from hil.errors import HilError
from hil.io.mcap_read import read_mcap
from hil.io.mcap_records import FRAME_SCHEMA
from hil.io.mcap_writer import JsonMcapWriter


class _Disk:
    """A raw file that takes bytes up to ``capacity`` (the file's size), then fails."""

    def __init__(self, f, capacity: int):
        self.f, self.capacity = f, capacity

    def write(self, data) -> int:
        room = self.capacity - os.lseek(self.f.fileno(), 0, os.SEEK_CUR)
        if room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self.f.write(memoryview(data)[:room])

    def fileno(self) -> int:
        return self.f.fileno()

    def close(self) -> None:
        self.f.close()


N = 1000            # messages, 1 ms apart
CHUNK_S = 0.1       # a chunk every 100 messages


def _write(path, capacity):
    w = JsonMcapWriter(str(path), CHUNK_S, fsync=True)
    w.f = _Disk(w.f, capacity)
    try:
        w.add_metadata("hil", {"profile": "test"})
        cid = w.channel("/can/tx", FRAME_SCHEMA)
        for k in range(N):
            w.message(cid, k * 1_000_000, json.dumps({"k": k, "pad": "x" * 40}).encode())
        return w.close(), None
    except OSError as e:
        return w.abort(e), w.failed


def test_a_full_disk_anywhere_leaves_a_readable_prefix(tmp_path):
    whole, err = _write(tmp_path / "whole.mcap", 1 << 30)
    assert err is None and whole["written"] == N
    size = whole["bytes"]
    seen = {"complete": 0, "cut": 0}
    for i, cap in enumerate(range(300, size, max(1, size // 37))):
        p = tmp_path / f"full{i}.mcap"
        st, err = _write(p, cap)
        assert err == os.strerror(errno.ENOSPC)
        assert p.stat().st_size == st["bytes"] <= cap
        try:
            back = read_mcap(p)
        except HilError as e:
            # full before the first chunk and no room for the summary: no message to keep,
            # and the reader says so in one line
            assert st["written"] == 0 and "nothing recoverable" in str(e)
            seen["empty"] = seen.get("empty", 0) + 1
            continue
        msgs = back.messages.get("/can/tx", [])
        ks = [m["k"] for _t, m in msgs]
        assert ks == list(range(len(ks)))                       # a prefix, in order
        assert len(ks) == st["written"] and len(ks) % 100 == 0  # whole chunks only
        if ks:
            assert msgs[-1][0] * 1e-9 == pytest.approx(st["end_s"], abs=1e-9)
        if back.complete:
            seen["complete"] += 1
            with open(p, "rb") as fh:
                stats = make_reader(fh).get_summary().statistics
            assert stats.message_count == len(ks) == sum(stats.channel_message_counts.values())
        else:
            seen["cut"] += 1
            assert back.recovery.get("lost_bytes", 0) == 0       # it ends after a whole record
    # the limit fell both where the summary still fitted after the cut and where it did not
    assert seen["complete"] > 0 and seen["cut"] > 0, seen
