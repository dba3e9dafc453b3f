"""Bad inputs outside the bridge loop, each class one line ``hil: FILE: PLACE: PROBLEM``:
sessions that cannot be judged (empty or too few measurements, non-finite commands, a
sidecar of another rig), text encodings, csv-module limits, CSVs that are neither session
nor trace, malformed trace lines, DBC frame numbers, YAML that PyYAML refuses."""

from __future__ import annotations

import codecs
import csv
import math

import numpy as np
import pytest

from hil.cli import main
from hil.profiles import load_profile
from hil.config.yamlfile import read_yaml
from hil.contract.dbc import build_contract
from hil.errors import HilError
from hil.io.sessions import load_session
from hil.io.checks import MIN_FINITE_SAMPLES, check_session
from hil.io.session import Session
from hil.io.session_csv import load_csv
from tests.io_testrig import BRIDGE, make_profile

HEAD = "t[s],speed_ref[rpm],valve_open[-],p_cyl[bar],x_fork[mm]\n"


@pytest.fixture(scope="module")
def prof(tmp_path_factory):
    return make_profile(tmp_path_factory.mktemp("prof"))


def _rows(n, p_cyl=lambda k: f"{34 + 0.01 * k}", x_fork=lambda k: f"{100 + k}", cmd="100"):
    return "".join(f"{k * 1e-3:.3f},{cmd},1,{p_cyl(k)},{x_fork(k)}\n" for k in range(n))


def _write(tmp_path, text, name="s.csv", sidecar=None, mode="w"):
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    if sidecar is not None:
        p.with_suffix(".yaml").write_bytes(sidecar if isinstance(sidecar, bytes) else sidecar.encode())
    return p


# --- one session check for replay and calibrate ---------------------------------------------

def test_a_channel_with_no_finite_sample_is_an_error(tmp_path, prof):
    s = load_csv(_write(tmp_path, HEAD + _rows(50, p_cyl=lambda k: "")), prof)
    with pytest.raises(HilError, match=r"s\.csv: channel 'p_cyl': no finite sample"):
        check_session(s, prof)


def test_too_few_finite_samples_is_an_error_not_a_verdict(tmp_path, prof):
    few = MIN_FINITE_SAMPLES - 1
    s = load_csv(_write(tmp_path, HEAD + _rows(50, x_fork=lambda k: "100" if k < few else "")), prof)
    with pytest.raises(HilError, match=rf"channel 'x_fork': {few} finite sample\(s\), too few"):
        check_session(s, prof)
    # exactly the minimum is judged
    s = load_csv(_write(tmp_path, HEAD + _rows(50, x_fork=lambda k: "100" if k < few + 1 else ""),
                        name="ok.csv"), prof)
    check_session(s, prof)


def test_infinite_command_or_measurement_is_an_error(tmp_path, prof):
    s = load_csv(_write(tmp_path, HEAD + _rows(20, cmd="inf")), prof)
    with pytest.raises(HilError, match=r"t=0 s \(sample 0\): command 'speed_ref' is inf"):
        check_session(s, prof)
    s = load_csv(_write(tmp_path, HEAD + _rows(20, p_cyl=lambda k: "-inf" if k == 7 else "34"),
                        name="m.csv"), prof)
    with pytest.raises(HilError, match=r"sample 7\): measurement 'p_cyl' is -inf"):
        check_session(s, prof)


def test_no_measured_channel_is_an_error(prof):
    t = np.arange(20) * 1e-3
    s = Session("x", t, {"speed_ref": np.zeros(20), "valve_open": np.zeros(20)}, {}, source="x.csv")
    with pytest.raises(HilError, match=r"x\.csv: -: no measured channel of rig 'io_testrig'"):
        check_session(s, prof)


def test_sidecar_of_another_rig_or_no_profile_is_an_error(tmp_path, prof):
    for named, why in (("wheel_loader", r"is of profile 'wheel_loader' \(rig 'wheel_loader'\), not of 'io_testrig'"),
                       ("nosuch", r"names profile 'nosuch', which does not exist")):
        p = _write(tmp_path, HEAD + _rows(20), name=f"{named}.csv", sidecar=f"profile: {named}\n")
        s = load_csv(p, prof)
        with pytest.raises(HilError, match=rf"{named}\.yaml: profile: .*{why}"):
            check_session(s, prof)


def test_sidecar_of_a_variant_of_the_same_rig_is_accepted(tmp_path):
    fk = load_profile("forklift")
    s = Session("v", np.arange(20) * 1e-3, {n: np.zeros(20) for n in fk.model.inputs},
                {"p_cyl": np.linspace(30e5, 31e5, 20)}, profile="forklift", source="v.csv")
    import copy
    variant = copy.copy(fk)
    variant.raw = {**fk.raw, "name": "forklift_worn_pump"}
    check_session(s, variant)          # same rig, another name: a variant, accepted


def test_replay_and_calibrate_refuse_an_all_empty_channel(tmp_path, capsys):
    """The two entry points, through the CLI: exit 2 with one line, no verdict, no fit nan."""
    fk = load_profile("forklift")
    head = "t[s],speed_ref[rpm],valve_open[-],p_cyl[bar]\n"
    p = _write(tmp_path, head + "".join(f"{k * 1e-3:.3f},100,1,\n" for k in range(40)),
               sidecar="profile: forklift\n")
    out = tmp_path / "o"
    assert main(["calibrate", str(p), "--profile", str(fk.path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"hil: {p}: channel 'p_cyl': no finite sample (every sample missing)"]
    assert main(["replay", str(p), "--profile", "forklift", "--to-plant", "--out", str(out)]) == 2
    cap = capsys.readouterr()
    assert "fit" not in cap.out and cap.err.strip().splitlines()[-1].startswith(f"hil: {p}: channel 'p_cyl'")
    assert not (out / "report.json").exists() and not (out / "replay.json").exists()


def test_calibrate_refuses_inf_command_as_replay_does(tmp_path, capsys):
    head = "t[s],speed_ref[rpm],valve_open[-],p_cyl[bar]\n"
    p = _write(tmp_path, head + "".join(f"{k * 1e-3:.3f},{'inf' if k == 3 else 100},1,34\n"
                                        for k in range(40)))
    assert main(["calibrate", str(p), "--profile", "forklift", "--out", str(tmp_path / "o")]) == 2
    assert "command 'speed_ref' is inf" in capsys.readouterr().err


# --- encodings ---------------------------------------------------------------------------------

def test_latin1_sidecar_and_csv_are_read(tmp_path, prof):
    side = "profile: io_testrig\ndescription: Prüfstand Halle 3, 20 °C\n".encode("latin-1")
    p = _write(tmp_path, (HEAD + _rows(20)).encode("latin-1"), sidecar=side)
    s = load_csv(p, prof)
    assert s.description == "Prüfstand Halle 3, 20 °C"
    assert s.meta["encoding"] == "utf-8"
    # a latin-1 byte in a CSV cell is read as Windows-1252 and then judged as a number
    bad = _write(tmp_path, (HEAD + "0.000,100,1,34,1µ\n").encode("latin-1"), name="mu.csv")
    with pytest.raises(HilError, match=r"mu\.csv: line 2, column 'x_fork\[mm\]': '1µ' is not a number"):
        load_csv(bad, prof)


def test_bom_and_utf16_csv_are_read(tmp_path, prof):
    text = HEAD + _rows(20)
    s = load_session(_write(tmp_path, codecs.BOM_UTF8 + text.encode(), name="bom.csv"), prof)
    assert s.t.size == 20 and s.meta["encoding"] == "utf-8"
    s = load_session(_write(tmp_path, text.encode("utf-16"), name="u16.csv"), prof)
    assert s.t.size == 20 and s.meta["encoding"] == "utf-16"


def test_bytes_of_no_encoding_name_line_and_byte(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_bytes(b"name: x\nrig: forklift \x81\x9d\n")
    with pytest.raises(HilError, match=r"p\.yaml: line 2, byte 15: byte 0x81 is neither UTF-8"):
        read_yaml(p)


def test_yaml_control_character_and_bad_date_are_one_line(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("a: 1\nb: \x01\n")
    with pytest.raises(HilError, match=r"c\.yaml: line 2: not valid YAML \(.*U\+0001\)$"):
        read_yaml(p)
    p.write_text("date: 2024-13-45\n")
    with pytest.raises(HilError, match=r"c\.yaml: -: not valid YAML \(month must be in 1\.\.12\)"):
        read_yaml(p)


# --- csv module limits, CSV kinds -------------------------------------------------------------

def test_cell_over_the_field_limit_and_unclosed_quote(tmp_path, prof):
    big = "9" * (csv.field_size_limit() + 1)
    p = _write(tmp_path, HEAD + _rows(3) + f"0.010,100,1,34,{big}\n" + _rows(2).replace("0.00", "0.02"))
    with pytest.raises(HilError, match=r"s\.csv: line 5: a cell longer than \d+ characters"):
        load_csv(p, prof)
    p = _write(tmp_path, HEAD + _rows(3) + '0.010,100,1,"34,100\n0.011,100,1,34,100\n', name="q.csv")
    with pytest.raises(HilError, match=r"q\.csv: line 5: an unclosed quote"):
        load_csv(p, prof)


@pytest.mark.parametrize("head, why", [
    ("time[s],speed_ref[rpm],valve_open[-]\n", r"line 1, column 1: the first column must be time"),
    ("\ufeffx[s],speed_ref[rpm]\n", r"line 1, column 1: the first column must be time"),
    ("time,speed_ref\n", r"line 1: neither a session CSV .* nor a python-can CSV trace"),
])
def test_csv_that_is_no_session_says_what_it_needs(tmp_path, prof, head, why):
    p = _write(tmp_path, head + "0,1,2\n")
    with pytest.raises(HilError, match=why):
        load_session(p, prof)


# --- traces --------------------------------------------------------------------------------------

def _candump(tmp_path, lines, name="t.log"):
    p = tmp_path / name
    p.write_text("".join(lines))
    return p


def test_malformed_trace_line_is_named(tmp_path, prof):
    ok = [f"({1000 + k * 1e-3:.6f}) vcan0 200#0000000000000000\n" for k in range(5)]
    p = _candump(tmp_path, ok[:2] + ["(1000.0025) vcan0 garbage here\n"] + ok[2:])
    with pytest.raises(HilError, match=r"t\.log: line 3: not a \.log trace line \(.*\): '\(1000\.0025\) vcan0 garbage here'"):
        load_session(p, prof)


def test_truncated_last_trace_line_is_skipped_and_said(tmp_path):
    from hil.io.cantrace import read_frames
    ok = [f"({1000 + k * 1e-3:.6f}) vcan0 200#0000000000000000\n" for k in range(5)]
    notes = {}
    frames = read_frames(_candump(tmp_path, ok + ["(1000.0051) vca"]), notes)
    assert len(frames) == 5 and notes == {"skipped_last_line": 6}
    # a malformed line that is not the last is refused, even with good lines after it
    with pytest.raises(HilError, match=r"t2\.log: line 6: not a \.log trace line"):
        read_frames(_candump(tmp_path, ok + ["(1000.0051) vca\n"] + ok[:1], name="t2.log"))


def test_asc_with_latin1_comment_is_read(tmp_path):
    from hil.io.cantrace import read_frames
    p = tmp_path / "t.asc"
    body = ("date Mon Jan 5 10:00:00.000 am 2026\nbase hex  timestamps absolute\n"
            "// Prüfstand Halle 3\nBegin Triggerblock Mon Jan 5 10:00:00.000 am 2026\n"
            "   0.001000 1  200             Rx   d 8 00 00 00 00 00 00 00 00\n"
            "   0.002000 1  200             Rx   d 8 00 00 00 00 00 00 00 01\n")
    p.write_bytes(body.encode("latin-1"))
    frames = read_frames(p)
    assert [f.data[7] for f in frames] == [0, 1]


# --- DBC frame numbers -----------------------------------------------------------------------

@pytest.mark.parametrize("frame, key, value, why", [
    ("T_Sens", "signals.speed.scale", 0, r"T_Sens\.signals\.speed\.scale: 0 \(must not be zero\)"),
    ("T_Cmd", "dlc", "four", r"T_Cmd\.dlc: 'four' must be an integer 1\.\.8 \(bytes\)"),
    ("T_Sens", "signals.p_cyl.start", "x", r"T_Sens\.signals\.p_cyl\.start: 'x' must be an integer 0\.\.511"),
    ("T_Sens", "signals.p_cyl.length", 2.5, r"T_Sens\.signals\.p_cyl\.length: 2\.5 must be an integer 1\.\.64"),
    ("T_Sens", "signals.p_cyl.max", math.inf, r"T_Sens\.signals\.p_cyl\.max: inf is not a finite number"),
])
def test_dbc_frame_numbers(frame, key, value, why):
    import copy
    bridge = copy.deepcopy(BRIDGE)
    leaf = bridge["frames"][frame]
    *path, last = key.split(".")
    for k in path:
        leaf = leaf[k]
    leaf[last] = value
    with pytest.raises(HilError, match=rf"^p\.yaml: bridge\.frames\.{why}"):
        build_contract("t", bridge, inputs=("speed_ref", "valve_open"),
                       outputs=("speed", "p_cyl", "x_fork", "v"), channels=None, source="p.yaml")


def test_python_can_csv_trace_is_still_a_trace(tmp_path, prof):
    """The CSV kind is told by the header: python-can's CSV trace goes to the trace loader,
    with or without a byte-order mark."""
    import can
    from tests.io_testrig import plant_session
    from tests.test_io_sessions import _contract, _frames
    sess = plant_session(prof, duration=0.2)
    path = tmp_path / "trace.csv"
    w = can.CSVWriter(str(path))
    for m in _frames(prof, sess, _contract(prof)):
        w.on_message_received(m)
    w.stop()
    for raw in (path.read_bytes(), codecs.BOM_UTF8 + path.read_bytes()):
        path.write_bytes(raw)
        back = load_session(path, prof)
        assert back.description == "CAN trace trace.csv" and len(back.t) == len(sess.t)


def test_a_folder_named_like_a_session_is_one_line(tmp_path, prof):
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(HilError, match=r"d\.csv: -: cannot open"):
        load_session(tmp_path / "d.csv", prof)


def test_dbc_file_in_windows_1252_is_read(tmp_path, prof):
    """CANdb++ writes its DBC files in Windows-1252: a comment with 'ä' does not stop them."""
    from hil.io.cantrace import _load_db
    from tests.test_io_sessions import _contract
    text = _contract(prof).dbc_text().replace('VERSION ""', 'VERSION "Prüfstand"', 1)
    assert "Prüfstand" in text
    p = tmp_path / "x.dbc"
    p.write_bytes(text.encode("cp1252"))
    assert _load_db(p).version == "Prüfstand"


def test_session_csv_with_a_bom_is_not_replayed_to_the_bus(tmp_path, prof):
    from hil.runtime.player import recorded_frames
    p = _write(tmp_path, codecs.BOM_UTF8 + (HEAD + _rows(5)).encode())
    with pytest.raises(HilError, match=r"s\.csv: line 1: a session CSV holds no CAN frames"):
        recorded_frames(p, prof)
