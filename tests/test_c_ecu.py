"""ECU code in C, as the ECU team would write it (tests/vcan/c_ecu/lift_ecu.c): pack/unpack
code generated from the bench's own DBC by ``cantools generate_c_source``, its own CRC-8 and
alive counter, a raw SocketCAN socket, compiled with the system's C compiler.

- here: the generated code and the C side's E2E give payloads the bench accepts and decodes
  to the values sent (the generated encoder truncates where cantools rounds: one step at
  most), byte for byte those of cantools and hil.contract.e2e on the scaling grid;
- over vcan0, which exists only where the kernel has CAN: on this project's machines in the
  qemu guest, by hand (tests/vcan/run_guest.sh tests/vcan/guest_job_c_ecu.sh; not in CI's
  guest run, whose budget it would not fit: docs/ci.md). Here they skip, saying so;
  HIL_REQUIRE_VCAN=1 (set by every guest job) turns the skip into a failure:
  - lockstep (``hil run --fast``): the C controller lifts the fork to its target and holds
    it; the bridge's command count equals the C side's, no tick is missed; can-utils beside
    it: ``candump -l`` records the run and ``hil replay --to-bus`` reads that log;
    ``cansend`` sends command frames with a broken CRC and good ones, and each kind shows in
    the bridge's summary (refused CRCs; a resync, valid commands and the resume they cause);
  - paced (real time, or ``--scale`` under emulation): the same lift twice, once on a quiet
    bus and once while ``cangen`` floods it with frames of another id, as many as a
    1 Mbit/s bus carries (7 a millisecond); the lateness of both runs is printed (figures,
    not asserted: tests do not fail on a timing), the frame ledger and the lift are
    asserted.

``hil run`` and ``hil replay`` run in this process (``hil.cli.main``, the bridge's loop in
the main thread, the rest in a helper thread), not as child processes: under emulation every
python start that loads the compiled plant costs about a minute, and this way the plant is
loaded once for the whole file.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import cantools
import pytest
from cantools.database.can import c_source

from hil import cli
from hil.profiles import PROFILE_DIR, load_profile
from hil.contract import e2e
from hil.contract.busload import frame_bits
from hil.contract.dbc import contract_for, profile_channels
from hil.runtime.control import ControlClient

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "tests" / "vcan" / "c_ecu" / "lift_ecu.c"
SCALE = float(os.environ.get("HIL_TEST_TIMEOUT_SCALE", "1") or 1)
TARGET = 0.10            # m, the lift's target
CMD_ID = 0x100           # FL_Cmd, the command frame
N_BAD = 5                # cansend frames with a broken CRC
N_GOOD = 3               # cansend good frames: a resync and resume_frames (2) valid ones
FLOOD_ID = 0x050         # cangen's frames: an id of no frame of the contract
FLOOD_EVERY_MS = 1.0     # cangen's gap between its bursts
# the paced runs: simulated seconds per wall second. 1 (real time) where python runs at
# the host's speed; the guest's TCG is 10-80 times slower, and its job sets less
# (HIL_C_ECU_LOOP_SCALE), so that a quiet bus there gives a loop that keeps its deadlines
LOOP_SCALE = float(os.environ.get("HIL_C_ECU_LOOP_SCALE", "1") or 1)
SKIP_REASON = ("no vcan0 on this kernel (CONFIG_CAN unset); not in CI's guest run (its budget, "
               "docs/ci.md): by hand in the qemu guest, tests/vcan/run_guest.sh "
               "tests/vcan/guest_job_c_ecu.sh")


def _cc():
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("no C compiler (cc, gcc or clang) on PATH: the C ECU cannot be built")


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} (can-utils) is not on PATH")
    return path


def _need_vcan() -> None:
    if not Path("/sys/class/net/vcan0").exists():
        if os.environ.get("HIL_REQUIRE_VCAN") == "1":
            pytest.fail("HIL_REQUIRE_VCAN=1 but /sys/class/net/vcan0 does not exist")
        pytest.skip(SKIP_REASON)


@pytest.fixture(scope="module")
def lift_ecu(tmp_path_factory) -> Path:
    """cantools' C generator (what ``cantools generate_c_source forklift.dbc`` runs, called
    in-process: the command line would load matplotlib for its other sub-commands, minutes
    under emulation) on the bench's DBC, then the C controller compiled."""
    d = tmp_path_factory.mktemp("c_ecu")
    db = cantools.database.load_file(str(PROFILE_DIR / "forklift.dbc"), strict=True)
    header, source, _fz, _mk = c_source.generate(db, "forklift", "forklift.h", "forklift.c",
                                                 "forklift_fuzzer.c")
    (d / "forklift.h").write_text(header)
    (d / "forklift.c").write_text(source)
    exe = d / "lift_ecu"
    r = subprocess.run([_cc(), "-O2", "-Wall", "-Werror", "-std=c11", "-D_DEFAULT_SOURCE",
                        "-I", str(d), "-o", str(exe), str(SRC), str(d / "forklift.c")],
                       capture_output=True, text=True, timeout=300 * SCALE)
    assert r.returncode == 0, r.stderr
    return exe


def _cmd_payload(counter: int, speed: float = 0.0, valve: int = 0) -> bytearray:
    """An FL_Cmd payload as the bench's own sender makes it (cantools + hil.contract.e2e)."""
    prof = load_profile("forklift")
    f = contract_for(prof, channels=profile_channels(prof), warn=None).frame("FL_Cmd")
    p = bytearray(f.message.encode({"CRC": 0, "AliveCounter": 0, "speed_ref": speed,
                                    "valve_open": valve}, scaling=True, strict=False))
    e2e.protect(f.frame_id, p, counter)
    return p


def test_the_c_ecu_packs_what_the_bench_decodes(lift_ecu):
    prof = load_profile("forklift")
    c = contract_for(prof, channels=profile_channels(prof), warn=None)
    f = c.frame("FL_Cmd")
    r = subprocess.run([str(lift_ecu), "--selftest"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = [ln.split() for ln in r.stdout.splitlines() if ln.startswith("SELFTEST ")]
    assert len(lines) == 6
    for _tag, speed, valve, counter, hexdata in lines:
        got = bytes.fromhex(hexdata)
        # the bench's checks: the CRC over id and payload, the counter, the values
        assert e2e.crc_ok(f.frame_id, got) and e2e.counter_of(got) == int(counter)
        dec = f.message.decode(got, decode_choices=False)
        assert dec["valve_open"] == int(valve)
        # the generated encoder truncates (value / scale) where cantools rounds: within
        # one step of 0.02 rad/s, and the same bytes where the value is on the grid
        assert abs(dec["speed_ref"] - float(speed)) < 0.02 + 1e-9, (speed, dec)
        want = bytearray(f.message.encode({"CRC": 0, "AliveCounter": 0, "speed_ref": float(speed),
                                           "valve_open": int(valve)}, scaling=True, strict=False))
        e2e.protect(f.frame_id, want, int(counter))
        if float(speed) in (-471.0, 0.0, 100.0, 471.0):
            assert got == bytes(want), (speed, hexdata, want.hex())


# ---------------------------------------------------------------- over vcan0
def _receivers(dev: str = "vcan0") -> int:
    """Raw CAN sockets bound to dev without a filter (the kernel's /proc/net/can/rcvlist_all):
    how the test knows candump listens before the bridge sends its first frame."""
    try:
        text = Path("/proc/net/can/rcvlist_all").read_text()
    except OSError:
        return -1
    return sum(1 for ln in text.splitlines() if ln.split()[:1] == [dev])


def _wait(cond, timeout: float, what: str, done: threading.Event | None = None) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if done is not None and done.is_set():
            raise AssertionError(f"hil run ended before {what}")
        if time.monotonic() > end:
            raise AssertionError(f"no {what} after {timeout:.0f} s")
        time.sleep(0.02)


def _events(path: Path) -> list[str]:
    try:
        return [json.loads(ln)["kind"] for ln in path.read_text().splitlines() if ln.strip()]
    except (OSError, ValueError):
        return []


def _hil_here(argv: list[str]) -> tuple[int, str, str]:
    """A hil command in this process: (exit code, stdout, stderr). ``hil run`` installs its
    own signal handlers (SIGINT, SIGTERM, SIGHUP, SIGUSR1); pytest's come back afterwards."""
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGUSR1)
    saved = {s: signal.getsignal(s) for s in sigs}
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main(argv)
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
    return rc, out.getvalue(), err.getvalue()


def _run_bridge(argv: list[str], control: Path, side) -> tuple[int, str, str, list]:
    """``hil run ARGV --control CONTROL`` here, in the main thread, while ``side(done)`` runs
    in a thread; the run is stopped through the control socket when ``side`` returns or
    fails. Returns (rc, stdout, stderr, [side's exception or None])."""
    done = threading.Event()
    failure: list = [None]

    def helper():
        try:
            side(done)
        except BaseException as e:          # noqa: BLE001 - handed to the test below
            failure[0] = e
        finally:
            # stop the loop (it may not have opened its socket yet, or be gone already)
            end = time.monotonic() + 120 * SCALE
            while not done.is_set() and time.monotonic() < end:
                try:
                    with ControlClient(control, timeout=30 * SCALE) as c:
                        c.request({"op": "stop"})
                    break
                except Exception:             # noqa: BLE001 - not up yet: try again
                    time.sleep(0.1)

    t = threading.Thread(target=helper, daemon=True)
    t.start()
    try:
        rc, out, err = _hil_here(["run", *argv, "--control", str(control),
                                  "--control-history", "0"])
    finally:
        done.set()
        t.join(timeout=180 * SCALE)
    return rc, out, err, failure


def _start_ecu(lift_ecu: Path, settle: int, hold: int, linger: int) -> subprocess.Popen:
    ch = profile_channels(load_profile("forklift"))["x_fork"]
    scale, offset = ch.counts_scaling()
    return subprocess.Popen([str(lift_ecu), "--channel", "vcan0", "--target", str(TARGET),
                             "--scale", repr(scale), "--offset", repr(offset), "--speed", "100",
                             "--settle", str(settle), "--hold", str(hold),
                             "--linger", str(linger), "--wait", str(120 * SCALE)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _ecu_result(ecu: subprocess.Popen) -> dict:
    try:
        out, err = ecu.communicate(timeout=600 * SCALE)
    except subprocess.TimeoutExpired:
        ecu.kill()
        out, err = ecu.communicate()
    res = [json.loads(ln.split(" ", 1)[1]) for ln in out.splitlines()
           if ln.startswith("C_ECU_RESULT ")]
    assert ecu.returncode == 0 and res, (ecu.returncode, out, err)
    return res[0]


def _stop(p: subprocess.Popen | None) -> None:
    if p is not None and p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


def _show(capsys, tag: str, obj) -> None:
    with capsys.disabled():
        print(f"{tag} {json.dumps(obj)}", flush=True)


def test_the_c_ecu_lifts_the_fork_over_vcan(lift_ecu, tmp_path, capsys):
    _need_vcan()
    summary, ready, evf = tmp_path / "b.json", tmp_path / "ready", tmp_path / "events.jsonl"
    before = _receivers()
    # can-utils: candump -l records the whole run (both directions), from before the first
    # frame (it listens once the kernel lists one more unfiltered receiver on vcan0)
    candump = subprocess.Popen([_tool("candump"), "-l", "vcan0"], cwd=tmp_path,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ecu = None
    seen: dict = {}
    bad = _cmd_payload(0)
    bad[0] ^= 0xFF                          # the CRC byte broken, the rest a valid command
    try:
        if before >= 0:
            _wait(lambda: _receivers() > before or candump.poll() is not None, 30 * SCALE,
                  "candump on vcan0")
        assert candump.poll() is None, candump.stderr.read()
        ecu = _start_ecu(lift_ecu, settle=200, hold=300, linger=50)

        def side(done):
            _wait(ready.exists, 120 * SCALE, "ready file", done)
            seen["ecu"] = _ecu_result(ecu)
            # the ECU has gone quiet: the watchdog fires (and resets the alive counter check)
            _wait(lambda: "watchdog" in _events(evf), 120 * SCALE, "watchdog event", done)
            # cansend: command frames with a broken CRC, refused and counted; then good ones
            # (counter 0, 1, 2; speed 0, valve closed): a resync and two valid ones, which
            # take the bridge out of the safe state again
            for _ in range(N_BAD):
                subprocess.run([_tool("cansend"), "vcan0", f"100#{bad.hex().upper()}"],
                               check=True, timeout=30 * SCALE)
            for n in range(N_GOOD):
                subprocess.run([_tool("cansend"), "vcan0", f"100#{_cmd_payload(n).hex().upper()}"],
                               check=True, timeout=30 * SCALE)
            # the resume comes with the last good frame, so every cansend frame was handled
            _wait(lambda: _events(evf).count("resume") >= 1, 60 * SCALE, "resume event", done)

        rc, _out, err, failure = _run_bridge(
            ["--profile", "forklift", "--bus", "socketcan", "--channel", "vcan0", "--fast",
             "--summary", str(summary), "--ready-file", str(ready), "--events-file", str(evf)],
            tmp_path / "ctl.sock", side)
    finally:
        if ecu is not None and ecu.poll() is None:
            ecu.kill()
            ecu.communicate()
        _stop(candump)
    if "ecu" in seen:
        _show(capsys, "C_ECU_RESULT", seen["ecu"])
    if failure[0] is not None:
        raise failure[0]
    assert rc == 0, err
    out, s = seen["ecu"], json.loads(summary.read_text())
    fr = s["frames"]
    assert out["phase"] == "done"
    # bang-bang at 100 rad/s: stops within a few mm past the target band
    assert out["top"] == pytest.approx(TARGET, abs=0.010)
    assert out["hold_end"] == pytest.approx(out["top"], abs=0.002)
    assert out["tick_gaps"] == 0 and out["bad_frames"] == 0 and out["send_failed"] == 0
    # every frame the C side and cansend sent reached the bridge: the refused CRCs are the
    # bad cansend frames, and only they; the resyncs are the C side's first frame and the
    # first good cansend frame after the watchdog; every other command was valid
    sent = out["commands_sent"]
    _show(capsys, "C_ECU_CANSEND", {"bad_sent": N_BAD, "good_sent": N_GOOD,
                                    "rejected": fr["rejected"], "resync": fr["resync"],
                                    "commands_in": fr["commands_in"],
                                    "commands_valid": fr["commands_valid"],
                                    "c_commands_sent": sent,
                                    "events": [e["kind"] for e in s["events"]]})
    assert fr["rejected"] == {"crc": N_BAD}, fr["rejected"]
    assert fr["commands_in"] == sent + N_BAD + N_GOOD
    assert fr["resync"] == 2
    assert fr["commands_valid"] == (sent - 1) + (N_GOOD - 1)
    assert [e["kind"] for e in s["events"]][:3] == ["ecu_connected", "watchdog", "resume"]
    assert s["bus"]["kernel_drops"] == 0
    # candump's log holds every command frame and every sensor frame the bridge sent
    logs = sorted(tmp_path.glob("candump-*.log"))
    assert len(logs) == 1, list(tmp_path.iterdir())
    lines = logs[0].read_text().splitlines()
    n_cmd = sum(" 100#" in ln for ln in lines)
    n_bad = sum(ln.endswith(f" 100#{bad.hex().upper()}") for ln in lines)
    # hil replay reads the log: its sensor frames go back out to a bus (python-can's virtual
    # bus, 50 times faster than recorded; replaying to the plant would simulate the whole
    # recorded wall time, minutes under emulation)
    rp_rc, rp_out, rp_err = _hil_here(["replay", str(logs[0]), "--profile", "forklift",
                                       "--to-bus", "--bus", "virtual", "--speed", "50"])
    n_sensor = sum((" 200#" in ln) or (" 201#" in ln) for ln in lines)
    rep = json.loads(rp_out.strip().splitlines()[0]) if rp_rc == 0 and rp_out.strip() else None
    _show(capsys, "C_ECU_CANDUMP", {"lines": len(lines), "commands": n_cmd, "bad_crc": n_bad,
                                    "sensor_frames": n_sensor, "replay_rc": rp_rc,
                                    "replay": rep})
    assert n_cmd == sent + N_BAD + N_GOOD and n_bad == N_BAD
    assert sum(" 200#" in ln for ln in lines) == fr["out_by_id"]["0x200"]
    assert sum(" 201#" in ln for ln in lines) == fr["out_by_id"]["0x201"]
    assert rp_rc == 0, rp_err
    assert rep["frames"] == n_sensor and rep["sent"] == n_sensor, rep


def _flood_burst() -> int:
    """cangen's flood: every millisecond, as many 8-byte classic frames as the profile's bus
    carries in one: each is 135 bits long at worst (Davis et al. 2007, eq. 1), so 7 at
    1 Mbit/s. In bursts, because cangen's gap is a sleep, and a sleep of 135 us lasts about
    a millisecond under emulation (960 frames/s measured in the guest with -g 0.135)."""
    bitrate = load_profile("forklift").bridge.bitrate
    return max(1, int(FLOOD_EVERY_MS * 1e-3 * bitrate // frame_bits(8)))


def _paced(lift_ecu, tmp: Path, n_flood: int) -> dict:
    """One paced run of the C ECU's lift (settle 100, hold 100, linger 20 cycles), with
    n_flood cangen frames from the moment the loop runs (0: a quiet bus). The run ends
    once the ECU is done and cangen has sent them all."""
    tmp.mkdir()
    summary, ready = tmp / "b.json", tmp / "ready"
    seen: dict = {}
    ecu = _start_ecu(lift_ecu, settle=100, hold=100, linger=20)
    flood = None
    try:
        def side(done):
            nonlocal flood
            _wait(ready.exists, 120 * SCALE, "ready file", done)
            if n_flood:
                t0 = time.monotonic()
                # -p 10: on a full queue poll and write again, so every frame is sent
                flood = subprocess.Popen([_tool("cangen"), "vcan0", "-I", f"{FLOOD_ID:03X}",
                                          "-L", "8", "-D", "r", "-g", f"{FLOOD_EVERY_MS:g}",
                                          "-c", str(_flood_burst()), "-p", "10",
                                          "-n", str(n_flood)],
                                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            seen["ecu"] = _ecu_result(ecu)
            if flood is not None:
                _o, ferr = flood.communicate(timeout=600 * SCALE)
                assert flood.returncode == 0, ferr
                seen["flood_s"] = time.monotonic() - t0

        rc, _out, err, failure = _run_bridge(
            ["--profile", "forklift", "--bus", "socketcan", "--channel", "vcan0",
             *(["--scale", repr(LOOP_SCALE)] if LOOP_SCALE != 1 else []),
             "--summary", str(summary), "--ready-file", str(ready)],
            tmp / "ctl.sock", side)
    finally:
        for p in (ecu, flood):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    if failure[0] is not None:
        raise failure[0]
    assert rc == 0, err
    return {"ecu": seen["ecu"], "summary": json.loads(summary.read_text()),
            "flood_s": seen.get("flood_s")}


def test_a_cangen_flood_is_counted_and_the_lift_still_completes(lift_ecu, tmp_path, capsys):
    _need_vcan()
    quiet = _paced(lift_ecu, tmp_path / "quiet", 0)
    # the flood lasts as long as the quiet run did, at the gap asked (cangen may not keep
    # it, and the run then lasts longer): at most HIL_C_ECU_FLOOD_FRAMES frames
    cap = int(os.environ.get("HIL_C_ECU_FLOOD_FRAMES", "30000"))
    n_flood = max(1, min(cap, int(quiet["summary"]["wall_s"] * 1e3 / FLOOD_EVERY_MS)
                         * _flood_burst()))
    runs = {"quiet": quiet, "flood": _paced(lift_ecu, tmp_path / "flood", n_flood)}
    figures = {}
    for name, r in runs.items():
        s, out = r["summary"], r["ecu"]
        t, fr = s["timing"], s["frames"]
        figures[name] = {
            "mode": s["mode"], "scale": s["scale"], "wall_period_us": round(t["period_us"] / s["scale"], 1),
            "cycles": t["cycles"], "overruns": t["overruns"],
            **{k: t.get(k) for k in ("lateness_p50_us", "lateness_p99_us", "lateness_p999_us",
                                     "lateness_max_us", "tet_p50_us", "tet_p99_us")},
            "wall_s": s["wall_s"], "reanchors": s["reanchors"], "bus_io": s["bus_io"].get("mode"),
            "c_commands_sent": out["commands_sent"], "commands_in": fr["commands_in"],
            "c_tick_gaps": out["tick_gaps"], "top_m": out["top"],
            "flood_frames": n_flood if name == "flood" else 0,
            "flood_burst": f"{_flood_burst()} per {FLOOD_EVERY_MS:g} ms" if name == "flood" else None,
            "flood_rate_hz": round(n_flood / r["flood_s"]) if r["flood_s"] else None,
            "unknown_ids": fr["unknown_ids"], "kernel_drops": s["bus"]["kernel_drops"]}
    _show(capsys, "C_ECU_FLOOD", figures)
    for name, r in runs.items():
        s, out = r["summary"], r["ecu"]
        fr = s["frames"]
        n = n_flood if name == "flood" else 0
        # the lift is done either way: the flood's id is no frame of the bridge's, it is
        # counted and dropped; the C side's kernel filter keeps it off its socket
        assert out["phase"] == "done" and out["bad_frames"] == 0, (name, out)
        assert out["top"] == pytest.approx(TARGET, abs=0.010), (name, out)
        assert out["hold_end"] == pytest.approx(out["top"], abs=0.002), (name, out)
        # the ledger of the bridge's socket: every frame cangen and the C side sent was
        # received by the bridge or dropped by the kernel (its counter, read from the socket)
        drops = s["bus"]["kernel_drops"]
        assert drops is not None
        assert fr["unknown_ids"] + fr["commands_in"] + drops == n + out["commands_sent"], (name, fr)
        assert fr["in_by_id"].get(f"0x{FLOOD_ID:X}", 0) == fr["unknown_ids"]
        assert fr["foreign"] == 0, (name, fr)
        # a command refused is one whose predecessor the kernel dropped (a counter jump)
        assert set(fr["rejected"]) <= ({"counter_jump"} if drops else set()), (name, fr)
