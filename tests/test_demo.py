"""`hil demo`, the README's main command, run as the user runs it: the bridge and the
reference controller as two real processes over python-can's udp_multicast on this host,
one forklift lift-hold-lower cycle, in real time and in lockstep. Nothing here asserts a
timing; the checks are on frames, positions, energy and the log."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from hil.ecu.controller import ForkliftCycle
from hil.profiles import load_profile

SAG = 0.010     # m: the fork's sag with speed 0 before the poppet closes, at most


@pytest.mark.parametrize("mode", ["realtime", "fast"])
def test_demo_runs_one_lift_hold_lower_and_writes_its_log(tmp_path, mode):
    out = tmp_path / "demo"
    # from a directory that is not the checkout, with a relative --out: the bridge and the
    # controller must write where the demo then reads (the caller's directory)
    cmd = [sys.executable, "-m", "hil.cli", "demo", "--out", "demo"] + (["--fast"] if mode == "fast" else [])
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    text = p.stdout + p.stderr
    for line in ("Timing (", "TET p50", "Energy by phase", "lifting: potential", "lowering: electric"):
        assert line in text
    d = json.loads((out / "demo.json").read_text())
    b = json.loads((out / "bridge.json").read_text())
    assert d["mode"] == mode
    # where the bridge did its bus I/O: in its threads in real time, in the cycle in lockstep
    assert b["bus_io"]["mode"] == ("thread" if mode == "realtime" else "cycle")
    # in real time the bridge looked for the periodic interruptions of its CPU (each found
    # with its rate and cost); in lockstep it did not
    f = b["interruptions"]
    if mode == "fast":
        assert f == {"why": "fast mode"}
    else:
        assert f["scan_ms"] == 100.0 and isinstance(f["sources"], list)
        assert all(x["hz"] in (1000, 500, 300, 250, 200, 100) and x["cost_us"] > 10 for x in f["sources"])
        # and where each falls after a deadline: one offset per gcd of its period and 1 ms
        # (none listed when that makes more than ten: it falls anywhere)
        for x in f["sources"]:
            n = 1_000_000 // math.gcd(x["period_ns"], 1_000_000)
            pos = x["after_deadline_us"]
            assert (pos is None) if n > 10 else (len(pos) == n and all(0.0 <= p < 1000.0 for p in pos))
    fr, c = d["frames"], d["controller"]
    assert fr["rejected_total"] == 0 and fr["unknown_ids"] == 0 and fr["tx_failed"] == 0
    # every command reached the bridge: the controller exits before the demo stops the
    # bridge, which books what still waits in its socket (frames.after_last_cycle)
    assert c["commands_sent"] == fr["commands_in"]
    assert c["tick_gaps"] == 0 and c["kernel_drops"] == 0
    # the controller's hello on the ECU link (its targets), then its first command
    kinds = [e["kind"] for e in d["events"]]
    assert kinds[:2] == ["ecu_link", "ecu_connected"], kinds[:5]
    assert d["events"][0]["targets"]["target_height"] == load_profile("forklift").controller.target_height
    # the cycle, against the profile's own controller settings: the move ends within the
    # tolerance of the target; the fork then sags a few mm in the settle time before the
    # poppet closes (4 mm seen: SAG allows 10); the poppet holds it; the lowering ends within
    # the tolerance above the bottom height and cannot pass the end stop
    cyc = ForkliftCycle(load_profile("forklift").controller)
    top, hold_end, bottom = (c["reached"][k] for k in ("top", "hold_end", "bottom"))
    assert cyc.target - cyc.tol - SAG <= top <= cyc.target + cyc.tol
    assert abs(hold_end - top) <= cyc.tol
    assert 0.0 <= bottom <= cyc.bottom + cyc.tol
    # energy from the plant's ledger, against Minav 2011 Table I (63.3 % measured for the
    # full 1.7 m lift; the plant is calibrated to that table's energies)
    eff = d["efficiency"]
    assert 0.60 <= eff["lift_total_efficiency"] <= 0.67
    assert 0.45 <= eff["lower_regeneration_efficiency"] <= 0.70
    log = d["log"]
    assert (tmp_path / log["path"]).stat().st_size > 0      # relative to the run's directory
    # every record the loop logged is in the file, and each event once more as foxglove.Log
    assert log["dropped"] == 0 and log["written"] == log["logged"] + log["log_copies"]
    assert log["logged"] > 10_000 and log["log_copies"] > 0
