"""Replay and calibration on an FMU plant (the lab's C lift FMU, tests/fmu_lift/):

- ``hil replay --to-plant`` of a run the bench logged (the bridge stepping the FMU, its
  commands from CAN frames) gives the bench's outputs again: the same FMU, the same inputs
  held over the same 1 ms doSteps, so equal to rounding, not to a fit;
- ``hil calibrate`` on a session recorded from the FMU with its payload changed (1100 kg
  where the profile says 920 kg) and transducer-sized noise: before the fit p_cyl, p_pump,
  torque, p_el and x_fork are beyond their tolerance, after it the payload is back within
  1 % and every channel within its tolerance; the relief's cracking pressure (also open to
  the fit: bridge.tunable) is never reached in the session, so it is reported not
  identifiable and keeps the profile's value;
- a session at the profile's own values fits nothing; a session whose difference is in a
  parameter the fit may not move (the pump's volumetric efficiency) keeps its residual and
  says so.

Sessions of 3 s at 1 ms keep each test to seconds."""

from __future__ import annotations

import json
import math
import uuid

import can
import numpy as np
import pytest
import yaml

from hil.analysis.calibrate_fmu import run_fmu_calibration
from hil.analysis.replay import replay_to_plant
from hil.cli import main
from hil.profiles import load_profile
from hil.contract import e2e
from hil.contract.dbc import contract_for, profile_channels
from hil.io.mcap_log import McapLogger
from hil.io.session import Session
from hil.io.session_csv import write_csv
from hil.io.sessions import load_session
from hil.runtime.bridge import STATE_ACTIVE, Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.spec import RunSpec

PAYLOAD = 1100.0        # kg, the session's; the profile says 920
# noise sigma per channel, SI: a fifth or less of each channel's tolerance (half its accuracy)
NOISE = {"speed": 0.03, "torque": 0.03, "p_pump": 3e4, "p_cyl": 3e4, "x_fork": 2e-5, "p_el": 3.0}


def _profile_path(lift_fmu):
    return lift_fmu.parent / "lift.yaml"


def _session(prof, overrides: dict, name: str, noise: bool = True) -> Session:
    """3 s recorded from the FMU with ``overrides``: the pump ramps to 3000 rpm in 0.5 s,
    runs, ramps down by 2.5 s, the valve open to 2.7 s; row k holds the commands from t[k]
    to t[k+1] and the transducers at t[k] (the bench's logging convention)."""
    n = 3000
    t = np.arange(n) * 1e-3
    w = 100 * math.pi * np.clip(np.minimum(t / 0.5, (2.5 - t) / 0.5), 0.0, 1.0)
    valve = (t < 2.7).astype(float)
    pl = prof.make_plant(overrides)
    try:
        y0 = pl.y.copy()
        Y = np.vstack([y0, pl.run(np.column_stack([w, valve]))[:-1]])
    finally:
        pl.close()
    o = prof.model.outputs
    rng = np.random.default_rng(7)
    meas = {c: Y[:, o.index(c)] + (rng.normal(0.0, NOISE[c], n) if noise else 0.0)
            for c in prof.model.channels}
    return Session(name, t, {"speed_ref": w, "valve_open": valve}, meas, profile=prof.name)


def test_replay_to_plant_of_a_bench_run_gives_the_bench_outputs(lift_fmu, tmp_path):
    prof = load_profile(_profile_path(lift_fmu))
    chans = profile_channels(prof)
    c = contract_for(prof, channels=chans, warn=lambda m: None)
    chan = f"f-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}, 0))
    bus.open()
    ecu = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    cmd = c.frame("FL_Cmd")
    sender = e2e.Sender(cmd.frame_id)
    log = tmp_path / "run.mcap"
    lg = McapLogger(log, profile=prof, dbc_text=c.dbc_text())
    lg.start()
    br = Bridge(c, prof.make_plant(), RunSpec.from_profile(prof, mode="fast", realtime_setup=False,
                                                           trace_every=1), bus, channels=chans)
    br.attach_logger(lg)
    ys = []
    try:
        for k in range(1500):            # 1.5 s: ramp to 3000 rpm, run, stop the pump
            w = 100 * math.pi * min(k / 500, 1.0) * (k < 1200)
            data = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 1,
                                                 "speed_ref": w}, scaling=True, padding=False,
                                                strict=False))
            sender.protect(data)
            ecu.send(can.Message(arbitration_id=cmd.frame_id, data=data, is_extended_id=False))
            br.step_cycle()
            ys.append(br.plant.y.copy())
            while ecu.recv(0.0) is not None:
                pass
    finally:
        lg.close()
        ecu.shutdown()
        bus.close()
        br.plant.close()
    assert br.state == STATE_ACTIVE
    ys = np.array(ys)
    o = prof.model.outputs
    sess = load_session(log, prof)
    n = len(sess.t)
    assert n >= 1400
    # the log holds the bench's plant outputs; the fork rose 0.2 m
    x = ys[:n, o.index("x_fork")]
    np.testing.assert_array_equal(sess.measurements["x_fork"], x)
    assert x[-1] > 0.2
    res = replay_to_plant(sess, prof, plots=False)
    assert set(res.model) == set(prof.model.channels)
    for ch, ym in res.model.items():
        bench = ys[:n, o.index(ch)]
        scale = max(np.abs(bench).max(), 1e-9)
        assert np.nanmax(np.abs(ym[1:] - bench[1:])) <= 1e-12 * scale, ch
    # the command: hil replay --to-plant, its replay.json
    out = tmp_path / "replay"
    assert main(["replay", str(log), "--profile", str(_profile_path(lift_fmu)), "--to-plant",
                 "--out", str(out)]) == 0
    rep = json.loads((out / "replay.json").read_text())
    assert set(rep["channels"]) == set(prof.model.channels)
    assert all(d["fit_pct"] > 99.99999 for d in rep["channels"].values()), rep["channels"]


def test_hil_calibrate_fits_the_payload_of_an_fmu_plant(lift_fmu, tmp_path, capsys):
    ppath = _profile_path(lift_fmu)
    prof = load_profile(ppath)
    csv = write_csv(_session(prof, {"load.payload": PAYLOAD}, "lift_1100"),
                    tmp_path / "lift_1100.csv", prof)
    out = tmp_path / "cal"
    assert main(["calibrate", str(csv), "--profile", str(ppath), "--out", str(out),
                 "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[0] == "fitted"
    assert "load.payload = " in printed and "calibrated" in printed
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"] == "fitted"
    assert rep["effects"].startswith("not applicable")
    ch = rep["channels"]
    # before: the payload's 180 kg are 6.3 bar of static cylinder pressure, far beyond 1.5 bar
    for c in ("p_cyl", "p_pump", "torque", "p_el", "x_fork"):
        assert ch[c]["residual_rms_before"] > ch[c]["tolerance"], c
    assert ch["p_cyl"]["residual_rms_before"] > 3 * ch["p_cyl"]["tolerance"]
    for c, d in ch.items():
        assert d["residual_rms"] <= d["tolerance"], c
        assert d["verdict"] == "within_tolerance"
    pay = rep["params"]["load.payload"]
    assert pay["identifiable"] and pay["profile_value"] == pytest.approx(920.0)
    assert pay["value"] == pytest.approx(PAYLOAD, rel=0.01)
    assert pay["ci95"][0] < pay["value"] < pay["ci95"][1]
    crack = rep["params"]["relief.p_crack"]
    assert not crack["identifiable"] and crack["value"] == pytest.approx(200e5)
    assert any("relief.p_crack" in w for w in rep["warnings"])
    assert rep["after"]["p_cyl"]["fit_pct"] > rep["before"]["p_cyl"]["fit_pct"]
    md = (out / "report.md").read_text()
    assert "load.payload" in md and "not applicable" in md
    # the written profile loads on its own, its payload the fitted value, labelled calibrated
    raw = yaml.safe_load((out / "profile.yaml").read_text())
    leaf = raw["params"]["load"]["payload"]
    assert leaf["source"].startswith("calibrated: hil calibrate on lift_1100")
    fitted = load_profile(out / "profile.yaml")
    assert fitted.values["load.payload"] == pytest.approx(pay["value"])
    assert fitted.values["relief.p_crack"] == pytest.approx(200e5)


def test_calibrate_fits_nothing_on_a_session_at_the_profile_values(lift_fmu):
    prof = load_profile(_profile_path(lift_fmu))
    rep = run_fmu_calibration(_session(prof, {}, "lift_920"), prof, progress=lambda m: None)
    assert rep["verdict"] == "within_tolerance"
    assert rep["params"] == {}
    assert rep["method"]["simulations"] == 1


def test_calibrate_keeps_a_residual_the_open_parameters_do_not_explain(lift_fmu):
    """The session's pump delivers 5 % less (eta_vol 0.90, fixed in the FMU, not open to
    the fit): the fork's travel stays wrong whatever the payload, and the verdict says so."""
    prof = load_profile(_profile_path(lift_fmu))
    rep = run_fmu_calibration(_session(prof, {"pump.eta_vol": 0.90}, "lift_eta"), prof,
                              progress=lambda m: None)
    assert rep["verdict"] == "residual_remains"
    x = rep["channels"]["x_fork"]
    assert x["verdict"] == "beyond_tolerance" and x["residual_rms"] > 10 * x["tolerance"]


def test_calibrate_an_fmu_plant_refuses_a_fleet_and_adopt_in_one_line(lift_fmu, tmp_path, capsys):
    ppath = str(_profile_path(lift_fmu))
    assert main(["calibrate", "a.csv", "b.csv", "--profile", ppath, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "one session at a time" in err
    assert main(["calibrate", "a.csv", "--adopt", "--profile", ppath, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--adopt" in err
