"""Sessions: CSV + sidecar (each defect with its line number), volts through the drivers,
our MCAP, CAN traces (candump .log and .asc written by python-can's writers) decoded with
the DBC, and the load_session dispatcher."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from hil.contract.model import SignalKind
from hil.errors import HilError
from hil.io.sessions import load_session
from hil.io.session_csv import load_csv, write_csv
from tests.io_testrig import BRIDGE, make_profile, plant_session


@pytest.fixture(scope="module")
def prof(tmp_path_factory):
    return make_profile(tmp_path_factory.mktemp("prof"))


@pytest.fixture(scope="module")
def sess(prof):
    return plant_session(prof, duration=2.0)


def _csv(tmp_path, text, name="s.csv", sidecar=None):
    p = tmp_path / name
    p.write_text(text)
    if sidecar is not None:
        p.with_suffix(".yaml").write_text(sidecar)
    return p


GOOD = "t[s],speed_ref[rpm],valve_open[-],p_cyl[bar],x_fork[mm]\n" \
       "0.000,0,0,34.0,100.0\n" \
       "0.001,100,1,34.5,\n" \
       "0.002,,1,,100.2\n" \
       "0.003,200,0,35.0,100.3\n"


def test_csv_units_to_si_empty_cells_and_sidecar(tmp_path, prof):
    p = _csv(tmp_path, GOOD, sidecar="profile: io_testrig\ndescription: bench run 3\n"
             "conditions:\n  load.m: {value: 1.2, unit: t}\n")
    s = load_csv(p, prof)
    assert np.allclose(s.t, [0, 1e-3, 2e-3, 3e-3])
    assert s.measurements["p_cyl"][0] == pytest.approx(34.0e5)
    assert math.isnan(s.measurements["p_cyl"][2])           # empty cell: a missing sample
    assert math.isnan(s.measurements["x_fork"][1])
    assert s.measurements["x_fork"][3] == pytest.approx(0.1003)
    # commands in SI; a missing command sample is held from the previous one
    assert s.commands["speed_ref"][1] == pytest.approx(100 * 2 * math.pi / 60)
    assert s.commands["speed_ref"][2] == s.commands["speed_ref"][1]
    assert s.conditions == {"load.m": {"value": 1.2, "unit": "t"}}
    assert s.description == "bench run 3" and s.profile == "io_testrig"
    assert "speed" not in s.measurements                   # a subset of the channels is fine


@pytest.mark.parametrize("text, pattern", [
    ("t[s],speed_ref[rpm],valve_open[-],p_cyl[bar]\n0,0,0,1\n0.001,0,0,1\n0.001,0,0,1\n",
     r"s\.csv: line 4, column 't\[s\]': time 0\.001 is not after the previous sample"),
    ("t[s],speed_ref[rpm],valve_open[-],p_cyl[bar]\n0,0,0,1\n0.002,0,0,1\n0.001,0,0,1\n",
     r"s\.csv: line 4, column 't\[s\]': time 0\.001 is not after"),
    ("t[s],speed_ref[rpm],valve_open[-],p_boom[bar]\n0,0,0,1\n",
     r"s\.csv: line 1, column 'p_boom\[bar\]': unknown channel 'p_boom'"),
    ("t[s],speed_ref[rpm],valve_open[-],p_cyl[psi]\n0,0,0,1\n",
     r"s\.csv: line 1, column 'p_cyl\[psi\]': unknown unit 'psi'"),
    ("t[s],speed_ref[rpm],valve_open[-],p_cyl[mm]\n0,0,0,1\n",
     r"s\.csv: line 1, column 'p_cyl\[mm\]': unit 'mm' is m, 'p_cyl' is Pa"),
    ("t[s],speed_ref[bar],valve_open[-],p_cyl[bar]\n0,0,0,1\n",
     r"s\.csv: line 1, column 'speed_ref\[bar\]': unit 'bar' is Pa, 'speed_ref' is rad/s"),
    ("t[s],speed_ref[rpm],p_cyl[bar]\n0,0,1\n",
     r"s\.csv: line 1: missing command column 'valve_open\[\.\.\.\]'"),
    ("t[s],speed_ref[rpm],valve_open[-],p_cyl[bar]\n0,0,0,1\n0.001,0,0,abc\n",
     r"s\.csv: line 3, column 'p_cyl\[bar\]': 'abc' is not a number"),
    ("t[s],speed_ref[rpm],valve_open[-],p_cyl[bar]\n0,0,0,1\n0.001,fast,0,1\n",
     r"s\.csv: line 3, column 'speed_ref\[rpm\]': 'fast' is not a number"),
    ("t[s],speed_ref[rpm],valve_open[-],p_cyl[bar]\n0,0,0,1\n0.001,0,0\n",
     r"s\.csv: line 3: 3 cells, the header has 4"),
    ("time,speed_ref[rpm],valve_open[-]\n0,0,0\n",
     r"s\.csv: line 1, column 1 'time': expected 'name\[unit\]'"),
])
def test_csv_defects_one_line_with_line_number(tmp_path, prof, text, pattern):
    p = _csv(tmp_path, text)
    with pytest.raises(HilError, match=pattern) as ei:
        load_csv(p, prof)
    assert "\n" not in str(ei.value)


def test_csv_line_numbers_count_blank_lines(tmp_path, prof):
    p = _csv(tmp_path, "t[s],speed_ref[rpm],valve_open[-]\n0,0,0\n\n0.001,0,0\n0.0005,0,0\n")
    with pytest.raises(HilError, match=r"line 5, column 't\[s\]'"):
        load_csv(p, prof)


def test_bad_sidecar(tmp_path, prof):
    p = _csv(tmp_path, GOOD, sidecar="conditions: [1, 2\n")
    with pytest.raises(HilError, match=r"s\.yaml: line \d+: not valid YAML"):
        load_csv(p, prof)
    p.with_suffix(".yaml").write_text("conditions:\n  load.m: 1200\n")
    with pytest.raises(HilError, match=r"s\.yaml: conditions\.load\.m: expected \{value, unit\}"):
        load_csv(p, prof)


def test_write_csv_round_trip(tmp_path, prof, sess):
    sess.conditions = {"load.m": {"value": 1000, "unit": "kg"}}
    sess.measurements["p_cyl"][10:20] = np.nan
    p = write_csv(sess, tmp_path / "run.csv", prof)
    head = p.read_text().splitlines()[0]
    assert head == "t[s],speed_ref[rpm],valve_open[-],speed[rpm],p_cyl[bar],x_fork[mm]"
    back = load_session(p, prof)
    assert np.array_equal(back.t, sess.t)
    for k, v in sess.commands.items():
        assert np.allclose(back.commands[k], v, rtol=1e-12, atol=1e-12)
    for k, v in sess.measurements.items():
        assert np.allclose(back.measurements[k], v, rtol=1e-12, atol=1e-12, equal_nan=True)
    assert back.conditions == sess.conditions
    sess.measurements["p_cyl"][10:20] = sess.measurements["p_cyl"][9]
    sess.conditions = {}


def _forklift():
    from hil.profiles import load_profile
    from hil.config.channels import build_channels
    p = load_profile("forklift")
    return p, build_channels(p)


def test_volt_columns_go_through_the_drivers_with_their_faults(tmp_path):
    prof, chans = _forklift()
    n = 400
    t = np.arange(n) * 1e-3
    p_true = 50e5 + 20e5 * np.sin(2 * np.pi * t)
    x_true = 0.2 + 0.3 * t
    ch_p = chans["p_cyl"]
    ch_x = chans["x_fork"]
    vp = np.empty(n)
    for k in range(n):                     # an open wire on p_cyl, 30 samples, by the driver
        if k == 100:
            ch_p.insert_fault("open_wire")
        if k == 130:
            ch_p.clear_fault("open_wire")
        vp[k] = ch_p.to_volts(float(p_true[k]), 1e-3)
    vx = ch_x.to_volts_array(x_true, 1e-3)
    rows = ["t[s],speed_ref[rpm],valve_open[-],p_cyl[V],x_fork[V]"]
    for k in range(n):
        rows.append(f"{float(t[k])!r},0,0,{float(vp[k])!r},{'' if k == 200 else repr(float(vx[k]))}")
    p = _csv(tmp_path, "\n".join(rows) + "\n", name="volts.csv")
    s = load_csv(p, prof, channels=chans)
    ok = np.isfinite(s.measurements["p_cyl"])
    assert not ok[100:130].any() and ok[:100].all() and ok[130:].all()
    acc_p = ch_p.accuracy + ch_p.volts_per_count * abs(ch_p._i1) if hasattr(ch_p, "_i1") else 2 * ch_p.accuracy
    assert np.nanmax(np.abs(s.measurements["p_cyl"] - p_true)) <= acc_p + 1e-6
    assert np.nanmax(np.abs(s.measurements["x_fork"] - x_true)) <= 2 * ch_x.accuracy + 1e-3
    assert math.isnan(s.measurements["x_fork"][200])
    codes = [(f["channel"], f["code"], f["i_start"], f["i_end"]) for f in s.faults]
    assert ("p_cyl", "open_wire", 100, 130) in codes
    assert not any(f["channel"] == "x_fork" for f in s.faults)     # an empty cell is no fault
    f = next(f for f in s.faults if f["code"] == "open_wire")
    assert f["t_start"] == pytest.approx(0.1) and f["t_end"] == pytest.approx(0.129)


def test_mcap_session_from_a_logged_run(tmp_path, prof, sess):
    from hil.io.mcap_log import McapLogger
    path = tmp_path / "run.mcap"
    lg = McapLogger(path, profile=prof, conditions={"load.m": {"value": 1000, "unit": "kg"}}).start()
    t0 = 5_000_000_000
    for k in range(len(sess.t)):
        t_ns = t0 + int(round(sess.t[k] * 1e9))
        assert lg.log_plant(t_ns, {n: float(v[k]) for n, v in sess.commands.items()},
                            {n: float(v[k]) for n, v in sess.measurements.items()})   # 1 kHz rate
    st = lg.close()
    assert st["dropped"] == 0
    back = load_session(path, prof)
    assert np.allclose(back.t, sess.t - sess.t[0], atol=1e-9)
    for k, v in sess.measurements.items():
        assert np.array_equal(back.measurements[k], v)
    for k, v in sess.commands.items():
        assert np.array_equal(back.commands[k], v)
    assert back.conditions == {"load.m": {"value": 1000, "unit": "kg"}}
    assert back.profile == "io_testrig"
    # and the logged run exports to the CSV format: a run is itself a session
    csvp = write_csv(back, tmp_path / "run.csv", prof)
    again = load_session(csvp, prof)
    assert np.allclose(again.measurements["p_cyl"], sess.measurements["p_cyl"], rtol=1e-12)


def _contract(prof):
    from hil.contract.dbc import build_contract
    return build_contract("io_testrig", BRIDGE, inputs=prof.model.inputs, outputs=prof.model.outputs,
                          channels=None, source="test")


def _frames(prof, sess, contract):
    """Command and sensor frames of the session, encoded with the DBC, 1 kHz."""
    cmd = contract.frame("T_Cmd").message
    sen = contract.frame("T_Sens").message
    t0 = 1_700_000_000.0
    frames = []
    for k in range(len(sess.t)):
        ts = t0 + float(sess.t[k])
        c = {"CRC": 0, "AliveCounter": k % 16, "speed_ref": float(sess.commands["speed_ref"][k]),
             "valve_open": int(sess.commands["valve_open"][k])}
        frames.append(can.Message(timestamp=ts, arbitration_id=0x100, is_extended_id=False,
                                  data=cmd.encode(c, strict=False), channel=0))
        s = {"speed": float(sess.measurements["speed"][k]), "p_cyl": float(sess.measurements["p_cyl"][k]),
             "x_fork": float(sess.measurements["x_fork"][k]), "tick": k % 65536}
        frames.append(can.Message(timestamp=ts + 0.0004, arbitration_id=0x200, is_extended_id=False,
                                  data=sen.encode(s, strict=False), channel=0))
    return frames


@pytest.mark.parametrize("suffix, writer", [(".log", can.CanutilsLogWriter), (".asc", can.ASCWriter)])
def test_can_trace_decodes_with_the_profile_dbc(tmp_path, prof, sess, suffix, writer):
    contract = _contract(prof)
    frames = _frames(prof, sess, contract)
    path = tmp_path / f"trace{suffix}"
    w = writer(str(path))
    for m in frames:
        w.on_message_received(m)
    w.stop()
    back = load_session(path, prof)
    assert len(back.t) == len(sess.t)
    assert np.allclose(np.diff(back.t), 1e-3, atol=2e-6)       # trace time stamps: us / 1e-6 s
    # values within the DBC's quantisation (scale / 2)
    assert np.max(np.abs(back.measurements["p_cyl"] - sess.measurements["p_cyl"])) <= 500 + 1e-6
    assert np.max(np.abs(back.measurements["x_fork"] - sess.measurements["x_fork"])) <= 2.5e-5 + 1e-9
    assert np.max(np.abs(back.measurements["speed"] - sess.measurements["speed"])) <= 0.025 + 1e-9
    # the command of the frame before each sensor frame
    assert np.max(np.abs(back.commands["speed_ref"] - sess.commands["speed_ref"])) <= 0.01 + 1e-9
    assert np.array_equal(back.commands["valve_open"], sess.commands["valve_open"])


def test_can_trace_with_a_plain_cantools_dbc(tmp_path, prof, sess):
    """A DBC file given by hand (no contract): signals named as the rig's channels/inputs,
    in bar and mm, converted to SI."""
    import cantools
    from cantools.database.can import Database, Message, Signal
    from cantools.database.conversion import BaseConversion
    sig = lambda n, start, scale, unit: Signal(n, start, 16, "little_endian", False,
                                               conversion=BaseConversion.factory(scale=scale, offset=0),
                                               unit=unit)
    db = Database(messages=[
        Message(frame_id=0x10, name="Cmd", length=4, signals=[sig("speed_ref", 0, 0.1, "rpm"),
                                                             sig("valve_open", 16, 1, "-")]),
        Message(frame_id=0x20, name="Sens", length=4, signals=[sig("p_cyl", 0, 0.01, "bar"),
                                                              sig("x_fork", 16, 0.1, "mm")])])
    dbc = tmp_path / "test.dbc"
    dbc.write_text(db.as_dbc_string())
    dbl = cantools.database.load_file(str(dbc))
    path = tmp_path / "plain.log"
    w = can.CanutilsLogWriter(str(path))
    for k in range(0, len(sess.t), 5):
        ts = 100.0 + float(sess.t[k])
        rpm = max(0.0, float(sess.commands["speed_ref"][k]) * 60 / (2 * math.pi))
        w.on_message_received(can.Message(timestamp=ts, arbitration_id=0x10, is_extended_id=False, channel="can0",
                                          data=dbl.encode_message(0x10, {"speed_ref": rpm, "valve_open": int(sess.commands["valve_open"][k])})))
        w.on_message_received(can.Message(timestamp=ts + 1e-4, arbitration_id=0x20, is_extended_id=False, channel="can0",
                                          data=dbl.encode_message(0x20, {"p_cyl": sess.measurements["p_cyl"][k] / 1e5,
                                                                         "x_fork": sess.measurements["x_fork"][k] * 1e3})))
    w.stop()
    back = load_session(path, prof, dbc=dbc)
    assert len(back.t) == len(range(0, len(sess.t), 5))
    assert np.max(np.abs(back.measurements["p_cyl"] - sess.measurements["p_cyl"][::5])) <= 0.005e5 + 1e-6
    assert np.max(np.abs(back.measurements["x_fork"] - sess.measurements["x_fork"][::5])) <= 0.05e-3 + 1e-9


def test_trace_errors(tmp_path, prof):
    p = tmp_path / "empty.asc"
    p.write_text("")
    with pytest.raises(HilError, match=r"empty\.asc: -: empty trace"):
        load_session(p, prof)
    q = tmp_path / "junk.log"
    q.write_text("this is not a candump line\n")
    with pytest.raises(HilError, match=r"junk\.log: line 1: not a \.log trace line \(ValueError"):
        load_session(q, prof)
    r = tmp_path / "x.parquet"
    r.write_text("x")
    with pytest.raises(HilError, match=r"x\.parquet: -: unknown session format"):
        load_session(r, prof)


def test_forklift_trace_through_the_contract_and_the_drivers(tmp_path):
    """The real forklift DBC: transducer signals carry counts, decoded through the drivers."""
    prof, chans = _forklift()
    from hil.contract.dbc import contract_for
    c = contract_for(prof, channels=chans, warn=lambda m: None)
    cmd, drive, sens = c.frame("FL_Cmd"), c.frame("FL_Drive"), c.frame("FL_Sensors")
    n = 300
    t = np.arange(n) * 1e-3
    truth = {"speed": 100 + 50 * np.sin(3 * t), "torque": 5 + t, "p_el": 500 + 0 * t,
             "p_pump": 60e5 + 1e5 * np.cos(5 * t), "p_cyl": 55e5 + 1e5 * np.cos(5 * t),
             "x_fork": 0.3 + 0.1 * t}
    path = tmp_path / "fl.asc"
    w = can.ASCWriter(str(path))
    for k in range(n):
        ts = 50.0 + t[k]
        data = cmd.message.encode({"CRC": 0, "AliveCounter": k % 16, "speed_ref": 120.0, "valve_open": 1},
                                  strict=False)
        w.on_message_received(can.Message(timestamp=ts, arbitration_id=cmd.frame_id, data=data,
                                          is_extended_id=cmd.extended, channel=0))
        for j, fr in enumerate((drive, sens)):
            d = {}
            for sg in fr.signals:
                if sg.kind == SignalKind.OUTPUT:
                    d[sg.name] = float(truth[sg.ref][k])
                elif sg.kind == SignalKind.CHANNEL:
                    ch = chans[sg.ref]
                    d[sg.name] = (ch.to_counts(float(truth[sg.ref][k]), 1e-3) if ch.encoding == "counts"
                                  else ch.to_volts(float(truth[sg.ref][k]), 1e-3))
                else:
                    d[sg.name] = k % 4 if sg.kind == SignalKind.TICK else 0
            w.on_message_received(can.Message(timestamp=ts + 2e-4 * (j + 1), arbitration_id=fr.frame_id,
                                              data=fr.message.encode(d, strict=False),
                                              is_extended_id=fr.extended, channel=0))
    w.stop()
    s = load_session(path, prof)
    assert len(s.t) == n
    assert np.allclose(s.commands["speed_ref"], 120.0, atol=0.01)
    for name in ("p_pump", "p_cyl", "x_fork", "speed", "torque"):
        ch = chans[name]
        tol = ch.accuracy + 2 * ch.volts_per_count * abs(ch._i1) if hasattr(ch, "_i1") else 3 * ch.accuracy
        # the transducer's first-order lag (tau) delays the reading by about tau
        lag = max(getattr(ch, "tau", 0.0), 0.0)
        slope = np.max(np.abs(np.gradient(truth[name], t)))
        err = np.abs(s.measurements[name][5:] - truth[name][5:])
        assert np.max(err) <= tol + slope * lag * 1.5 + 1e-9, (name, np.max(err), tol)


def test_mcap_session_from_flat_plant_records(tmp_path, prof, sess):
    """A log with per-cycle flat records on topic 'plant' (time after the step, the inputs
    applied during it, the outputs after it) reads as the same session."""
    from hil.io.mcap_log import McapLogger
    path = tmp_path / "flat.mcap"
    lg = McapLogger(path, profile=prof).start()
    n = len(sess.t)
    for k in range(n - 1):
        rec = {"k": k, "state": 0}
        rec.update({nm: float(v[k]) for nm, v in sess.commands.items()})
        rec.update({nm: float(v[k + 1]) for nm, v in sess.measurements.items()})
        lg.log("plant", int(round(sess.t[k + 1] * 1e9)), rec)
    lg.close()
    back = load_session(path, prof)
    assert len(back.t) == n
    assert np.isnan(back.measurements["p_cyl"][0])
    assert np.array_equal(back.measurements["p_cyl"][1:], sess.measurements["p_cyl"][1:])
    assert np.array_equal(back.commands["speed_ref"][:-1], sess.commands["speed_ref"][:-1])


def test_mcap_session_from_a_log_cut_off_by_a_crash(tmp_path, prof, sess):
    from hil.io.mcap_log import McapLogger
    path = tmp_path / "run.mcap"
    lg = McapLogger(path, profile=prof, chunk_seconds=0.25).start()
    for k in range(len(sess.t)):
        lg.log_plant(int(round(sess.t[k] * 1e9)), {n: float(v[k]) for n, v in sess.commands.items()},
                     {n: float(v[k]) for n, v in sess.measurements.items()})
    lg.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    s = load_session(cut, prof)
    assert "recovered" in s.meta["recovery"]
    n = len(s.t)
    assert 0.25 * len(sess.t) < n < len(sess.t)
    assert np.array_equal(s.measurements["x_fork"], sess.measurements["x_fork"][:n])
