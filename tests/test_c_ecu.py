"""ECU code in C, as the ECU team would write it (tests/vcan/c_ecu/lift_ecu.c): pack/unpack
code generated from the bench's own DBC by ``cantools generate_c_source``, its own CRC-8 and
alive counter, a raw SocketCAN socket, compiled with the system's C compiler.

- here: the generated code and the C side's E2E give payloads the bench accepts and decodes
  to the values sent (the generated encoder truncates where cantools rounds: one step at
  most), byte for byte those of cantools and hil.contract.e2e on the scaling grid;
- over vcan0 (where vcan0 exists; HIL_REQUIRE_VCAN=1 turns the skip into a failure; in the
  qemu guest by hand, ``tests/vcan/run_guest.sh tests/vcan/guest_job_c_ecu.sh``, not yet in
  CI's guest run, whose every python start costs minutes under emulation): the C controller lifts the fork to its
  target against ``hil run --fast`` and holds it; the bridge's command count equals the C
  side's, no tick is missed; can-utils beside it: ``candump -l`` records the run and
  ``hil replay --to-bus`` reads that log, ``cansend`` sends command frames with a broken CRC whose
  count shows in the bridge's summary.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import cantools
import pytest
from cantools.database.can import c_source

from hil.commands.demo import hil_command
from hil.config.profile import PROFILE_DIR, load_profile
from hil.contract import e2e
from hil.contract.dbc import contract_for, profile_channels

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "tests" / "vcan" / "c_ecu" / "lift_ecu.c"
SCALE = float(os.environ.get("HIL_TEST_TIMEOUT_SCALE", "1") or 1)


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


def _wait_for(path: Path, proc, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"hil run exited early (rc {proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() > end:
            raise AssertionError(f"hil run not ready after {timeout:.0f} s")
        time.sleep(0.05)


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


def test_the_c_ecu_lifts_the_fork_over_vcan(lift_ecu, tmp_path, capsys):
    if not Path("/sys/class/net/vcan0").exists():
        if os.environ.get("HIL_REQUIRE_VCAN") == "1":
            pytest.fail("HIL_REQUIRE_VCAN=1 but /sys/class/net/vcan0 does not exist")
        pytest.skip("no vcan0 on this kernel (CONFIG_CAN unset); not in CI's guest run yet: "
                    "by hand in the qemu guest, tests/vcan/run_guest.sh tests/vcan/guest_job_c_ecu.sh")
    prof = load_profile("forklift")
    ch = profile_channels(prof)["x_fork"]
    scale, offset = ch.counts_scaling()
    target = 0.10
    summary, ready = tmp_path / "b.json", tmp_path / "ready"
    bridge = subprocess.Popen(hil_command("run", "--profile", "forklift", "--bus", "socketcan",
                                          "--channel", "vcan0", "--fast", "--summary", str(summary),
                                          "--ready-file", str(ready)),
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # can-utils: candump -l records the whole run (both directions)
    candump = subprocess.Popen([_tool("candump"), "-l", "vcan0"], cwd=tmp_path,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    n_bad = 5
    try:
        ecu = subprocess.Popen([str(lift_ecu), "--channel", "vcan0", "--target", str(target),
                                "--scale", repr(scale), "--offset", repr(offset), "--speed", "100",
                                "--settle", "200", "--hold", "300", "--linger", "50",
                                "--wait", str(120 * SCALE)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _wait_for(ready, bridge, 120 * SCALE)
        # cansend: command frames with a broken CRC, which the bridge must refuse and count
        good = bytearray(bytes.fromhex("00000000"))
        e2e.protect(0x100, good, 0)
        good[0] ^= 0xFF
        for _ in range(n_bad):
            subprocess.run([_tool("cansend"), "vcan0", f"100#{good.hex().upper()}"], check=True,
                           timeout=30 * SCALE)
        out_text, ecu_err = ecu.communicate(timeout=600 * SCALE)
    finally:
        bridge.send_signal(signal.SIGINT)
        try:
            _o, err = bridge.communicate(timeout=60 * SCALE)
        except subprocess.TimeoutExpired:
            bridge.kill()
            _o, err = bridge.communicate()
        candump.send_signal(signal.SIGINT)
        candump.communicate(timeout=30)
    r = subprocess.CompletedProcess(ecu.args, ecu.returncode, out_text, ecu_err)
    res = [json.loads(ln.split(" ", 1)[1]) for ln in r.stdout.splitlines()
           if ln.startswith("C_ECU_RESULT ")]
    with capsys.disabled():
        print(f"C_ECU_RESULT {json.dumps(res[0]) if res else None}", flush=True)
    assert r.returncode == 0 and res, (r.stdout, r.stderr)
    assert bridge.returncode == 0, err
    out, s = res[0], json.loads(summary.read_text())
    fr = s["frames"]
    assert out["phase"] == "done"
    # bang-bang at 100 rad/s: stops within a few mm past the target band
    assert out["top"] == pytest.approx(target, abs=0.010)
    assert out["hold_end"] == pytest.approx(out["top"], abs=0.002)
    # the cansend frames show in the bridge's summary as refused CRCs, and only they
    assert fr["rejected"] == {"crc": n_bad}, fr["rejected"]
    assert fr["commands_in"] == out["commands_sent"] + n_bad and out["send_failed"] == 0
    assert out["tick_gaps"] == 0 and out["bad_frames"] == 0
    # candump's log holds every command frame; hil replay reads it back to the plant
    logs = sorted(tmp_path.glob("candump-*.log"))
    assert len(logs) == 1, list(tmp_path.iterdir())
    lines = logs[0].read_text().splitlines()
    assert sum(" 100#" in ln for ln in lines) == out["commands_sent"] + n_bad
    assert sum(" 200#" in ln for ln in lines) == fr["out_by_id"]["0x200"]
    # hil replay reads the log: its sensor frames go back out to a bus (python-can's virtual
    # bus, 50 times faster than recorded; replaying to the plant would simulate the whole
    # recorded wall time, minutes under emulation)
    rp = subprocess.run(hil_command("replay", str(logs[0]), "--profile", "forklift", "--to-bus",
                                    "--bus", "virtual", "--speed", "50"),
                        cwd=ROOT, capture_output=True, text=True, timeout=600 * SCALE)
    with capsys.disabled():
        print(f"C_ECU_CANDUMP {json.dumps({'lines': len(lines), 'replay_rc': rp.returncode})}",
              flush=True)
    assert rp.returncode == 0, rp.stderr
    rep = json.loads(rp.stdout.strip().splitlines()[0])
    n_sensor = sum((" 200#" in ln) or (" 201#" in ln) for ln in lines)
    assert rep["frames"] == n_sensor and rep["sent"] == n_sensor, rep
