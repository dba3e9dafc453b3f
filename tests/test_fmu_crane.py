"""crane-fmu's MobileCrane.fmu (an FMI 2.0 co-simulation FMU built with PythonFMU by
another team) as the shipped profile ``crane``'s plant: its boom driven by the ECU's
commands, its outputs through the transducer channels onto CAN and into the MCAP log.

The FMU is a Python model: its instantiation costs seconds (its interpreter and pint), a
doStep about a millisecond; the tests run a few hundred cycles."""

from __future__ import annotations

import json
import math
import subprocess
import uuid

import can
import pytest

from hil.commands.demo import hil_command
from hil.profiles import load_profile
from hil.contract import e2e
from hil.contract.dbc import contract_for, profile_channels
from hil.io.mcap_log import McapLogger
from hil.io.mcap_read import read_mcap
from hil.runtime.bridge import STATE_ACTIVE, Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.spec import RunSpec

LUFF = -0.1            # rad/s: raises the boom (its angle from the vertical shrinks)


def test_crane_boom_follows_the_commands_onto_can_and_into_the_log(tmp_path):
    prof = load_profile("crane")
    chans = profile_channels(prof)
    c = contract_for(prof, channels=chans, warn=lambda m: None)
    chan = f"c-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    ecu = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    cmd = c.frame("CR_Cmd")
    sensors = c.frame("CR_Sensors")
    sender = e2e.Sender(cmd.frame_id)
    log = tmp_path / "crane.mcap"
    lg = McapLogger(log, profile=prof, dbc_text=c.dbc_text())
    lg.start()
    br = Bridge(c, prof.make_plant(), RunSpec.from_profile(prof, mode="fast", realtime_setup=False,
                                                           trace_every=1), bus, channels=chans)
    br.attach_logger(lg)
    fmu = br.plant.slave
    vr_angle = prof.model.fmu.variables["boom.boom[1]"].vr
    got = []
    try:
        for k in range(300):
            if k % 10 == 0:          # the ECU's 10 ms command
                data = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0,
                                                     "luff_rate": LUFF, "slew_rate": 0.0,
                                                     "wire_rate": 0.0},
                                                    scaling=True, padding=False, strict=False))
                sender.protect(data)
                ecu.send(can.Message(arbitration_id=cmd.frame_id, data=data, is_extended_id=False))
            br.step_cycle()
            while (m := ecu.recv(0.0)) is not None:
                if m.arbitration_id == sensors.frame_id:
                    got.append((br.plant.y.copy(), sensors.message.decode(m.data, scaling=True)))
        angle = fmu.getReal([vr_angle])[0]
    finally:
        lg.close()
        ecu.shutdown()
        bus.close()
        br.plant.close()
    assert br.state == STATE_ACTIVE
    cols = br.trace_cols
    u = [r[cols.index("u.luff_rate")] for r in br.trace]
    assert sum(1 for v in u if v == pytest.approx(LUFF)) > 250
    # the FMU turned the boom by the commanded rate (it counts in degrees) ...
    expect = 90.0 + math.degrees(sum(u) * 1e-3)
    assert angle == pytest.approx(expect, abs=1e-6)
    assert angle < 88.5
    # ... and the boom tip rose with it: the pedestal's 3 m + the 8 m boom at that angle
    o = prof.model.outputs
    y = br.plant.y
    assert y[o.index("boom_z")] == pytest.approx(3.0 + 8.0 * math.cos(math.radians(angle)), abs=1e-6)
    # on the bus: the channel's counts, which read back to the plant's value
    assert len(got) >= 29
    ch = chans["boom_z"]
    tol = ch.describe()["accuracy"] + ch.describe()["resolution"] + 1e-3
    last_y, last = got[-1]
    assert ch.from_counts(last["boom_z"]) == pytest.approx(last_y[o.index("boom_z")], abs=tol)
    assert chans["moment"].from_counts(last["moment"]) == pytest.approx(
        last_y[o.index("moment")], abs=2e3)
    # in the log: the channels of the plant, every 10 ms
    m = read_mcap(log, topics=["/plant/state"])
    rows = [msg for _t, msg in m.messages["/plant/state"]]
    assert len(rows) >= 25
    assert rows[-1]["channels"]["boom_z"] > 3.1
    assert rows[-1]["inputs"]["luff_rate"] == pytest.approx(LUFF)


def test_hil_run_profile_crane_runs_paced(tmp_path):
    """``hil run --profile crane`` scaled to a twentieth of real time (the FMU's doStep
    costs about a millisecond here, the line before the run says which --scale fits). Some
    20 s: the crane's Python model is instantiated twice (the timing probe, the bench)."""
    summary, log = tmp_path / "s.json", tmp_path / "run.mcap"
    p = subprocess.run(hil_command("run", "--profile", "crane", "--scale", "0.05", "--duration",
                                   "0.1", "--no-rt", "--bus", "virtual", "--channel", "crane",
                                   "--summary", str(summary), "--log", str(log)),
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads(summary.read_text())
    assert s["mode"] == "scaled" and s["scale"] == 0.05 and s["sim_time_s"] == pytest.approx(0.1)
    assert s["plant"]["cycles"] == 100 and s["plant"]["fmu"].endswith("MobileCrane.fmu")
    assert s["frames"]["out_by_id"]["0x310"] == 10
    assert any(ln.startswith("hil run: crane on virtual:crane, scaled x0.05") for ln in p.stderr.splitlines())
    assert read_mcap(log).count("/can/signals/CR_Sensors") == 10
