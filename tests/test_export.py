"""``hil export``: a bench log as MF4, BLF and ASC, read back with the libraries a
colleague's tool stands for (python-can's BLFReader, ASCReader, MF4Reader; asammdf's MDF)
and compared frame for frame (id, extended, FD, direction, data, time within the format's
resolution); MF4's decoded signals and plant channels with their values and units; a broken
log is one line."""

from __future__ import annotations

import base64
import subprocess
import sys
from pathlib import Path

import asammdf
import can
import numpy as np
import pytest

from hil.commands.export import export, wall_start_s
from hil.profiles import load_profile
from hil.contract.dbc import contract_for
from hil.io.mcap_log import McapLogger
from hil.io.mcap_read import read_mcap

# (t_ns, id, extended, data, dir, fd): classic and FD, 11 and 29 bit, rx and tx, at times
# that are not on a microsecond (the formats' resolution shows)
FRAMES = [
    (1_000_000, 0x101, False, bytes(range(8)), "tx", False),
    (1_000_000, 0x0C1, False, b"\x01\x02", "rx", False),
    (1_234_567, 0x18FF0001, True, b"\xaa" * 8, "tx", False),
    (2_000_500, 0x3B0, False, bytes(range(64)), "tx", True),
    (2_700_001, 0x18DA00F1, True, bytes(range(12)), "rx", True),
    (3_000_000, 0x3B1, False, b"\x10" * 8, "tx", True),     # FD of 8 bytes: only the flag tells
    (4_500_000, 0x102, False, b"", "rx", False),
    (9_999_999, 0x1FFFFFFF, True, b"\xff" * 48, "rx", True),
]
RESOLUTION_S = {"blf": 1e-6, "asc": 1e-6, "mf4": 1e-6}   # Unix time in a float64: 0.24 us


def _synthetic(path: Path) -> Path:
    lg = McapLogger(path).start()
    for t, fid, ext, data, d, fd in FRAMES:
        lg.log_frame(t, fid, ext, len(data), data, d, fd=fd)
    lg.close()
    return path


def _read(out: Path, fmt: str) -> list[can.Message]:
    reader = {"blf": can.BLFReader, "asc": can.ASCReader, "mf4": can.MF4Reader}[fmt](out)
    try:
        return list(reader)
    finally:
        reader.stop()


@pytest.mark.parametrize("fmt", ["blf", "asc", "mf4"])
def test_frames_round_trip_frame_for_frame(tmp_path, fmt):
    src = _synthetic(tmp_path / "run.mcap")
    res = export(src, fmt)
    out = tmp_path / f"run.{fmt}"
    assert res["out"] == str(out) and res["frames"] == len(FRAMES)
    got = _read(out, fmt)
    assert len(got) == len(FRAMES)
    base = wall_start_s(read_mcap(src))
    assert base > 1.7e9                        # the run's wall start, from the log's metadata
    # in time order; at one time the ECU's (rx) first
    want = sorted(FRAMES, key=lambda f: (f[0], f[4] == "tx"))
    t_first = want[0][0] * 1e-9
    for m, (t, fid, ext, data, d, fd) in zip(got, want):
        assert m.arbitration_id == fid and m.is_extended_id == ext, (m, fid)
        assert m.is_fd == fd, (m, fd)
        assert bytes(m.data) == data, m
        assert m.is_rx == (d == "rx"), m
        # ASC: relative to the first frame; BLF and MF4: wall start + log time
        expect = t * 1e-9 - t_first if fmt == "asc" else base + t * 1e-9
        assert abs(m.timestamp - expect) <= RESOLUTION_S[fmt], (fmt, m.timestamp, expect)
    if fmt == "mf4":
        # the channel group's own time axis is the log's time (from 0), to the nanosecond
        mdf = asammdf.MDF(out, process_bus_logging=False)
        ts = mdf.get("CAN_DataFrame.ID").timestamps
        mdf.close()
        assert np.allclose(ts, [f[0] * 1e-9 for f in want], rtol=0, atol=1e-12), ts


def _hil(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "hil.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_mf4_holds_the_decoded_signals_and_the_plant_channels_with_units(tmp_path):
    """A short lockstep run of the forklift (no ECU: the bench's sensor frames, its plant
    state and ledger): MF4's channels equal the log's values, the decoded signals in the
    units of the DBC the log attaches, the plant's in SI; asammdf reads the bus-logging
    group as the frames."""
    log_path = tmp_path / "run.mcap"
    r = _hil("run", "--profile", "forklift", "--fast", "--duration", "0.1", "--bus", "virtual",
             "--log", str(log_path))
    assert r.returncode == 0, r.stderr
    r = _hil("export", str(log_path), "--to", "mf4", "-o", str(tmp_path / "x.mf4"))
    assert r.returncode == 0, r.stderr
    log = read_mcap(log_path)
    db = contract_for(load_profile("forklift"), warn=None).db
    # what the file holds (asammdf also decodes the bus-logging group with the attached DBC
    # when it loads a file: those channels are its own, not the file's)
    mdf = asammdf.MDF(tmp_path / "x.mf4", process_bus_logging=False)
    sig_topics = [t for t in log.topics() if t.startswith("/can/signals/")]
    assert sig_topics
    checked_units = set()
    for topic in sig_topics:
        frame = topic.removeprefix("/can/signals/")
        msgs = log.messages[topic]
        for name in msgs[0][1]:
            s = mdf.get(f"{frame}.{name}")
            want = np.array([m[name] for _t, m in msgs], dtype=float)
            assert np.array_equal(s.samples.astype(float), want), name
            assert np.allclose(s.timestamps, [t * 1e-9 for t, _m in msgs], rtol=0, atol=1e-12)
            unit = db.get_message_by_name(frame).get_signal_by_name(name).unit or ""
            assert s.unit == unit, (frame, name, s.unit, unit)
            if unit:
                checked_units.add(unit)
    assert {"counts", "-"} <= checked_units, checked_units       # the channels go out as counts
    state = log.messages["/plant/state"]
    for name, unit in (("x_fork", "m"), ("p_cyl", "Pa"), ("speed", "rad/s")):
        s = mdf.get(name)
        assert s.unit == unit
        assert np.array_equal(s.samples, [m["channels"][name] for _t, m in state])
    s = mdf.get("u.speed_ref")
    assert s.unit == "rad/s" and np.array_equal(s.samples, [m["inputs"]["speed_ref"]
                                                            for _t, m in state])
    energy = log.messages["/plant/energy"]
    s = mdf.get("E_el")
    assert s.unit == "J" and np.array_equal(s.samples, [m["E_el"] for _t, m in energy])
    mdf.close()
    frames = _read(tmp_path / "x.mf4", "mf4")
    tx = log.messages["/can/tx"]
    assert len(frames) == len(tx) > 0
    assert [bytes(f.data) for f in frames] == [base64.b64decode(m["data"]) for _t, m in tx]


def test_a_bench_run_on_can_fd_logs_and_exports_its_frames_as_fd(tmp_path):
    """forklift_fd's sensor frame is a 64-byte FD frame: the log says fd, and BLF and ASC
    carry it as FD (the FD flag is recorded per frame, not guessed from the length)."""
    log_path = tmp_path / "fd.mcap"
    r = _hil("run", "--profile", "forklift_fd", "--fast", "--duration", "0.05", "--bus",
             "virtual", "--log", str(log_path))
    assert r.returncode == 0, r.stderr
    tx = read_mcap(log_path).messages["/can/tx"]
    assert tx and all(m["fd"] is True for _t, m in tx)
    for fmt in ("blf", "asc"):
        export(log_path, fmt)
        got = _read(log_path.with_suffix("." + fmt), fmt)
        assert len(got) == len(tx) and all(m.is_fd and len(m.data) == 64 for m in got)


def test_a_broken_log_is_one_line(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    r = _hil("export", str(bad), "--to", "blf")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith(f"hil: {bad}: byte 0: not an MCAP file")
    assert not bad.with_suffix(".blf").exists()
    empty = tmp_path / "empty.mcap"
    lg = McapLogger(empty).start()
    lg.log("/plant/state", 0, {"t": 0.0, "inputs": {}, "channels": {}})
    lg.close()
    r = _hil("export", str(empty), "--to", "mf4")
    assert r.returncode == 2
    assert r.stderr == f"hil: {empty}: /can/rx, /can/tx: no CAN frames in this log\n"
    r = _hil("export", str(empty), "--to", "csv")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--to" in r.stderr


def test_a_log_cut_off_by_a_crash_is_exported_as_far_as_it_reads(tmp_path):
    """A log without its end (the writer killed): the complete chunks' frames are exported
    and one line on stderr says what was lost."""
    whole = tmp_path / "whole.mcap"
    lg = McapLogger(whole, chunk_seconds=0.1).start()
    for k in range(1000):
        lg.log_frame(k * 1_000_000, 0x101, False, 8, k.to_bytes(8, "little"), "tx")
    lg.close()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    kept = read_mcap(cut).messages["/can/tx"]
    assert 0 < len(kept) < 1000
    r = _hil("export", str(cut), "--to", "blf")
    assert r.returncode == 0, r.stderr
    assert r.stderr.startswith(f"hil: {cut}: recovery: recovered ") and r.stderr.count("\n") == 1
    got = _read(cut.with_suffix(".blf"), "blf")
    assert [bytes(m.data) for m in got] == [k.to_bytes(8, "little") for k in range(len(kept))]
