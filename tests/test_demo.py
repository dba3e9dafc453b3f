"""`hil demo`, the README's main command, run as the user runs it: the bridge and the
reference controller as two real processes over python-can's udp_multicast on this host,
one forklift lift-hold-lower cycle, in real time and in lockstep. Nothing here asserts a
timing; the checks are on frames, positions, energy and the log."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("mode", ["realtime", "fast"])
def test_demo_runs_one_lift_hold_lower_and_writes_its_log(tmp_path, mode):
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "hil.cli", "demo", "--out", str(out)] + (["--fast"] if mode == "fast" else [])
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    text = p.stdout + p.stderr
    for line in ("Timing (", "TET p50", "Energy by phase", "lifting: potential", "lowering: electric"):
        assert line in text
    d = json.loads((out / "demo.json").read_text())
    b = json.loads((out / "bridge.json").read_text())
    assert d["mode"] == mode
    # where the bridge did its bus I/O: in its threads in real time, in the cycle in lockstep
    assert b["bus_io"]["mode"] == ("thread" if mode == "realtime" else "cycle")
    fr, c = d["frames"], d["controller"]
    assert fr["rejected_total"] == 0 and fr["unknown_ids"] == 0 and fr["tx_failed"] == 0
    assert c["commands_sent"] == fr["commands_in"]      # every command reached the bridge
    assert c["tick_gaps"] == 0 and c["kernel_drops"] == 0
    assert d["events"][0]["kind"] == "ecu_connected"
    # the cycle: up to the profile's 1.5 m (stop within the controller's 5 mm plus the sag
    # before the poppet closes), hold, down to the bottom
    top, bottom = c["reached"]["top"], c["reached"]["bottom"]
    assert 1.48 <= top <= 1.505 and bottom < 0.05
    # energy from the plant's ledger, against Minav 2011 Table I (63.3 % measured for the
    # full 1.7 m lift; the plant is calibrated to that table's energies)
    eff = d["efficiency"]
    assert 0.60 <= eff["lift_total_efficiency"] <= 0.67
    assert 0.45 <= eff["lower_regeneration_efficiency"] <= 0.70
    log = d["log"]
    assert Path(log["path"]).stat().st_size > 0
    assert log["dropped"] == 0 and log["written"] == log["logged"] > 10_000
