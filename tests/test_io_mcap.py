"""MCAP logging: log then read back equal, crash recovery (SIGKILL), clean SIGTERM, bad files."""

from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hil.errors import HilError
from hil.io.mcap_log import McapLogger
from hil.io.mcap_read import read_mcap

ROOT = Path(__file__).resolve().parent.parent


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _write_sample(path: Path, n: int = 3000, **kw) -> dict:
    """Log n cycles of a bit of everything; return what was logged, for comparison."""
    lg = McapLogger(path, dbc_text='VERSION "test"\n', metadata={"run": "sample"},
                    conditions={"load.payload": {"value": 920, "unit": "kg"}}, **kw).start()
    sent = {"/can/rx": [], "/can/tx": [], "/can/signals/SENSORS": [], "/plant/state": [],
            "/plant/energy": [], "/events": [], "/loop/timing": []}
    t0 = 1_000_000_000
    for k in range(n):
        t = t0 + k * 1_000_000
        data = bytes([(k + j) & 0xFF for j in range(8)])
        lg.log_frame(t, 0x101, False, 8, data, "rx")
        sent["/can/rx"].append((t, {"id": 0x101, "extended": False, "dlc": 8,
                                    "data": base64.b64encode(data).decode(), "dir": "rx"}))
        sig = {"p_cyl": 1e5 * k / n, "speed": 10.0 + k}
        lg.log_frame(t, 0x18FF0001, True, 8, data[::-1], "tx", name="SENSORS", signals=sig)
        sent["/can/tx"].append((t, {"id": 0x18FF0001, "extended": True, "dlc": 8,
                                    "data": base64.b64encode(data[::-1]).decode(), "dir": "tx"}))
        sent["/can/signals/SENSORS"].append((t, sig))
        if lg.log_plant(t, {"speed_ref": 100.0, "valve_open": 1.0}, {"p_cyl": 2e6 + k},
                        states={"x": 0.001 * k}, energy={"E_el": 10.0 * k}):
            sent["/plant/state"].append((t, {"t": t * 1e-9, "inputs": {"speed_ref": 100.0, "valve_open": 1.0},
                                             "channels": {"p_cyl": 2e6 + k}, "states": {"x": 0.001 * k}}))
            sent["/plant/energy"].append((t, {"t": t * 1e-9, "E_el": 10.0 * k}))
        if k % 500 == 0:
            lg.event(t, "mode", mode="realtime", cycle=k)
            sent["/events"].append((t, {"t": t * 1e-9, "kind": "mode", "mode": "realtime", "cycle": k}))
            lg.log("/loop/timing", t, {"lateness_p99_us": 12.5, "overruns": 0, "nan": float("nan")})
            sent["/loop/timing"].append((t, {"lateness_p99_us": 12.5, "overruns": 0, "nan": None}))
    stats = lg.close()
    return {"sent": sent, "stats": stats}


def test_log_then_read_back_equal(tmp_path):
    path = tmp_path / "run.mcap"
    res = _write_sample(path, state_rate=100.0)
    sent, stats = res["sent"], res["stats"]
    n_sent = sum(len(v) for v in sent.values())
    assert stats["dropped"] == 0
    # each event is also written as foxglove.Log on /log (by the writer, not the loop)
    assert stats["logged"] == n_sent
    assert stats["written"] == n_sent + len(sent["/events"]) == stats["logged"] + stats["log_copies"]
    log = read_mcap(path, strict=True)
    assert log.complete and not log.recovery
    assert len(sent["/plant/state"]) == 300       # 3 s at 100 Hz (the state rate), not 1 kHz
    for topic, msgs in sent.items():
        got = log.messages[topic]
        assert len(got) == len(msgs), topic
        for (tg, dg), (ts, ds) in zip(got, msgs):
            assert tg == ts
            for k, v in ds.items():
                assert dg[k] == v, (topic, k)
    # every channel has a JSON schema (Foxglove needs no set-up)
    assert log.schemas["/can/rx"]["properties"]["data"]["contentEncoding"] == "base64"
    assert log.schemas["/plant/state"]["properties"]["channels"]["properties"]["p_cyl"]["type"] == "number"
    assert log.attachments["profile.dbc"] == b'VERSION "test"\n'
    assert log.metadata["hil"]["run"] == "sample"
    assert json.loads(log.metadata["session"]["conditions"])["load.payload"]["value"] == 920


def test_file_is_valid_for_the_mcap_library_seeking_reader(tmp_path):
    """The summary (statistics, chunk and message indexes) is what the library expects."""
    from mcap.reader import make_reader
    path = tmp_path / "run.mcap"
    res = _write_sample(path, n=1500, chunk_seconds=0.25)
    with open(path, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        assert s.statistics.message_count == res["stats"]["written"]
        assert len(s.chunk_indexes) >= 6          # 1.5 s of record time at 0.25 s a chunk
        assert all(ci.compression == "zstd" for ci in s.chunk_indexes)
        assert all(c.message_encoding == "json" for c in s.channels.values())
        assert all(sc.encoding == "jsonschema" for sc in s.schemas.values())
        n = sum(1 for _ in r.iter_messages(topics=["/can/rx"]))
        assert n == 1500


def test_events_are_also_foxglove_log_messages_for_the_mcap_library(tmp_path):
    """Each event is in the file twice: as hil.Event on /events (what the project's readers
    use) and as Foxglove's well-known foxglove.Log on /log, with the jsonschema encoding and
    the fields that schema requires; read here with the mcap library's own reader."""
    from mcap.reader import make_reader
    path = tmp_path / "run.mcap"
    lg = McapLogger(path).start()
    t0 = 2_500_000_000
    lg.event(t0, "ecu_connected", k=0)
    lg.event(t0 + 1_000_000, "watchdog", k=1, last_valid_k=-49)
    lg.event(t0 + 2_000_000, "ecu_fault", channel="p_cyl", code="open_wire")
    lg.log("/plant/energy", t0 + 3_000_000, {"E_el": 1.0})
    st = lg.close()
    assert st["logged"] == 4 and st["log_copies"] == 3 and st["written"] == 7
    with open(path, "rb") as f:
        r = make_reader(f)
        logs = [(sch, ch, m) for sch, ch, m in r.iter_messages(topics=["/log"])]
    assert len(logs) == 3
    sch = logs[0][0]
    assert sch.name == "foxglove.Log" and sch.encoding == "jsonschema"
    assert {c.message_encoding for _s, c, _m in logs} == {"json"}
    js = json.loads(sch.data)
    assert set(js["required"]) == {"timestamp", "level", "message", "name", "file", "line"}
    assert [o["const"] for o in js["properties"]["level"]["oneOf"]] == [0, 1, 2, 3, 4, 5]
    got = [json.loads(m.data) for _s, _c, m in logs]
    for (_s, _c, m), d in zip(logs, got):
        assert set(js["required"]) <= set(d)
        # the timestamp is the log time (the plots' time axis), split as the schema says
        assert d["timestamp"]["sec"] * 1_000_000_000 + d["timestamp"]["nsec"] == m.log_time
        assert 0 <= d["timestamp"]["nsec"] <= 999_999_999
        assert isinstance(d["line"], int) and isinstance(d["file"], str) and d["name"] == "hil.bridge"
    assert [m.log_time for _s, _c, m in logs] == [t0, t0 + 1_000_000, t0 + 2_000_000]
    # levels: INFO 2, WARNING 3, ERROR 4 (an ECU's own fault report)
    assert [d["level"] for d in got] == [2, 3, 4]
    assert got[1]["message"] == "watchdog k=1 last_valid_k=-49"
    assert got[2]["message"].startswith("ecu_fault ") and "channel=p_cyl" in got[2]["message"]
    # the project's reader: /events as before, /log beside it
    log = read_mcap(path, strict=True)
    assert [e["kind"] for _t, e in log.messages["/events"]] == ["ecu_connected", "watchdog", "ecu_fault"]
    assert log.schemas["/events"]["title"] == "hil.Event"
    assert log.schemas["/log"]["title"] == "foxglove.Log"


CHILD = textwrap.dedent("""
    import sys, time
    from hil.io.mcap_log import McapLogger
    lg = McapLogger(sys.argv[1], chunk_seconds=float(sys.argv[2])).start()
    print("writer", lg.writer_pid, flush=True)
    seq = 0
    t_start = time.monotonic()
    last_print = 0.0
    while True:
        for _ in range(20):
            t = time.monotonic_ns()
            lg.log("/seq", t, {"seq": seq, "x": seq * 0.5})
            seq += 1
        now = time.monotonic()
        if now - last_print > 0.05:
            print(seq - 1, t, flush=True)
            last_print = now
        time.sleep(0.01)        # ~2000 messages/s
""")


def _run_and_kill(tmp_path, name, chunk_s, kill_writer):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    path = tmp_path / name
    p = subprocess.Popen([sys.executable, str(script), str(path), str(chunk_s)], stdout=subprocess.PIPE,
                         text=True, env=_env(), start_new_session=True)
    last_seq = last_t = None
    writer = None
    t0 = time.monotonic()
    try:
        first = p.stdout.readline().split()
        assert first[0] == "writer"
        writer = int(first[1])
        for line in p.stdout:
            last_seq, last_t = (int(v) for v in line.split())
            if time.monotonic() - t0 > 2.0 and last_seq > 1000:
                break
    finally:
        if kill_writer and writer:
            os.kill(writer, signal.SIGKILL)    # a machine crash: the writer dies too
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    return path, last_seq, last_t, writer


def test_sigkill_while_logging_loses_at_most_the_last_chunk(tmp_path):
    chunk_s = 0.25
    path, last_seq, last_t, _ = _run_and_kill(tmp_path, "killed.mcap", chunk_s, kill_writer=True)
    assert last_seq is not None
    with pytest.raises(HilError, match="no footer"):
        read_mcap(path, strict=True)
    log = read_mcap(path)
    assert not log.complete
    assert log.recovery["chunks_recovered"] >= 2
    msgs = log.messages["/seq"]
    seqs = [m[1]["seq"] for m in msgs]
    assert seqs == list(range(len(seqs)))               # a clean prefix, nothing garbled
    assert all(m[1]["x"] == m[1]["seq"] * 0.5 for m in msgs)
    lost_s = (last_t - msgs[-1][0]) * 1e-9
    # stated tolerance: the chunk in progress (chunk_s) + what still sat in the pipe and the
    # loop's last batch (0.5 s: the writer runs at nice +5 and may lag on a loaded machine)
    assert lost_s <= chunk_s + 0.5, (lost_s, log.recovery)
    assert "recovered" in log.recovery["note"]


def test_bridge_killed_writer_finishes_the_file(tmp_path):
    """Only the logging process dies (SIGKILL): the writer sees its pipe close and writes
    the summary; everything handed to the pipe is there."""
    path, last_seq, last_t, writer = _run_and_kill(tmp_path, "bridge_killed.mcap", 1.0, kill_writer=False)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(writer, 0)
            time.sleep(0.05)
        except ProcessLookupError:
            break
    log = read_mcap(path, strict=True)
    assert log.complete
    seqs = [m[1]["seq"] for m in log.messages["/seq"]]
    assert seqs == list(range(len(seqs))) and seqs[-1] >= last_seq - 40   # the last batch may not have left


CHILD_TERM = textwrap.dedent("""
    import sys, time
    from hil.io.mcap_log import McapLogger, install_stop_handlers
    lg = McapLogger(sys.argv[1]).start()
    stop = []
    install_stop_handlers(lg, on_stop=lambda: stop.append(1))
    seq = 0
    print("ready", flush=True)
    while not stop:
        lg.log("/seq", time.monotonic_ns(), {"seq": seq})
        seq += 1
        if seq % 100 == 0:
            time.sleep(0.005)
    st = lg.close()
    print(seq, st["written"], st["dropped"], flush=True)
""")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_finish_the_file_cleanly(tmp_path, sig):
    script = tmp_path / "child.py"
    script.write_text(CHILD_TERM)
    path = tmp_path / "term.mcap"
    p = subprocess.Popen([sys.executable, str(script), str(path)], stdout=subprocess.PIPE, text=True,
                         env=_env(), start_new_session=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(0.5)
    os.killpg(p.pid, sig)                    # the whole group, as a terminal's Ctrl-C would
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 0
    n, written, dropped = (int(v) for v in out.split())
    log = read_mcap(path, strict=True)
    assert log.complete
    assert written == n and dropped == 0
    assert [m[1]["seq"] for m in log.messages["/seq"]] == list(range(n))


def test_writer_falling_behind_drops_and_counts_never_stalls(tmp_path):
    path = tmp_path / "flood.mcap"
    lg = McapLogger(path, max_pending_bytes=20_000, batch=64).start()
    n = 200_000
    big = {f"f{i}": float(i) for i in range(30)}
    for k in range(n):
        lg.log("/flood", k * 1000, big)
    st = lg.close()
    assert st["dropped"] > 0
    assert st["logged"] + st["dropped"] == n
    assert st["written"] == st["logged"]
    log = read_mcap(path, strict=True)
    assert log.count("/flood") == st["written"]


def test_empty_file_error(tmp_path):
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    with pytest.raises(HilError, match=r"empty\.mcap: byte 0: empty file"):
        read_mcap(p)


def test_garbage_file_error(tmp_path):
    p = tmp_path / "garbage.mcap"
    p.write_bytes(b"t[s],p_cyl[bar]\n0,1\n" * 10)
    with pytest.raises(HilError, match=r"garbage\.mcap: byte 0: not an MCAP file"):
        read_mcap(p)


def test_truncated_files(tmp_path):
    src = tmp_path / "full.mcap"
    _write_sample(src, n=2000, chunk_seconds=0.2)
    data = src.read_bytes()
    full = read_mcap(src)
    # cut in the middle of the data: recovers a prefix and says what was lost
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(HilError, match=r"cut\.mcap: byte \d+: truncated: no footer"):
        read_mcap(cut, strict=True)
    log = read_mcap(cut)
    assert not log.complete
    assert 0 < log.recovery["chunks_recovered"] < full.chunks
    assert log.recovery["lost_bytes"] == len(data) // 2 - log.recovery["good_bytes"]
    rx = log.messages["/can/rx"]
    assert rx == full.messages["/can/rx"][: len(rx)]
    # cut inside the magic, or right after the header with nothing recoverable
    for n, pat in ((5, "ends inside the MCAP magic"), (30, "nothing recoverable")):
        q = tmp_path / f"cut{n}.mcap"
        q.write_bytes(data[:n])
        with pytest.raises(HilError, match=pat):
            read_mcap(q)


def test_corrupt_chunk_is_skipped_and_reported(tmp_path):
    src = tmp_path / "full.mcap"
    _write_sample(src, n=2000, chunk_seconds=0.2)
    from mcap.reader import make_reader
    with open(src, "rb") as f:
        ci = make_reader(f).get_summary().chunk_indexes[3]
    data = bytearray(src.read_bytes())
    mid = ci.chunk_start_offset + ci.chunk_length - 40      # inside the compressed payload
    data[mid:mid + 8] = b"\xde\xad\xbe\xef" * 2
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(HilError, match=r"bad\.mcap: byte \d+: corrupt chunk"):
        read_mcap(bad, strict=True)
    log = read_mcap(bad)
    assert log.bad_chunks == 1 and not log.complete
    full = read_mcap(src)
    assert log.chunks == full.chunks - 1
    # a wild record length in the data section: corrupt, with the place
    data2 = bytearray(src.read_bytes())
    off = ci.chunk_start_offset
    data2[off + 1:off + 9] = (2 ** 62).to_bytes(8, "little")
    bad2 = tmp_path / "bad2.mcap"
    bad2.write_bytes(bytes(data2))
    with pytest.raises(HilError, match=rf"bad2\.mcap: byte {off}: corrupt"):
        read_mcap(bad2, strict=True)


def test_cli_one_line_and_nonzero_exit(tmp_path):
    p = tmp_path / "garbage.mcap"
    p.write_bytes(os.urandom(200))
    r = subprocess.run([sys.executable, "-m", "hil.io.mcap_read", str(p)], capture_output=True,
                       text=True, env=_env())
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"hil: {p}: byte 0: not an MCAP file")
    good = tmp_path / "good.mcap"
    _write_sample(good, n=200)
    r = subprocess.run([sys.executable, "-m", "hil.io.mcap_read", str(good)], capture_output=True,
                       text=True, env=_env())
    assert r.returncode == 0 and "/plant/state" in r.stdout and "complete" in r.stdout


def test_unwritable_log_path_is_one_line(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    (d / "x.mcap").mkdir()                    # a directory where the file should be
    with pytest.raises(HilError, match=r"x\.mcap: -: cannot write the MCAP log"):
        McapLogger(d / "x.mcap").start()
