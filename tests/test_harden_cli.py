"""The command line's numbers and output paths: every bad value or unwritable path is one
line ``hil: ...`` and exit 2 before the command runs (nothing is opened, compiled or
written); --bus-opt keys are checked against python-can's interface."""

from __future__ import annotations

import os

import pytest

import hil.cli as cli
from hil.cli import check_writable, main
from hil.errors import HilError
from hil.runtime.bus import bus_config, interface_options


def _fails(capsys, argv, *expect):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hil: "), err
    for x in expect:
        assert x in err[0], err[0]
    return err[0]


RUN = ["run", "--profile", "forklift"]


@pytest.mark.parametrize("opt, value, why", [
    ("--duration", "nan", "finite number > 0"), ("--duration", "inf", "finite number > 0"),
    ("--duration", "-1", "finite number > 0"), ("--duration", "0", "finite number > 0"),
    ("--period", "nan", "finite number > 0"), ("--period", "0", "finite number > 0"),
    ("--scale", "-1", "finite number > 0"), ("--scale", "nan", "finite number > 0"),
    ("--scale", "0", "finite number > 0"), ("--scale", "fast", "is not a number"),
    ("--watchdog-cycles", "0", "whole number >= 1"), ("--watchdog-cycles", "2.5", "not a whole number"),
    ("--trace-every", "-1", "whole number >= 0"),
    ("--bus-opt", "frobnicate", "expected KEY=VALUE"), ("--bus-opt", "=1", "not an option name"),
])
def test_run_numbers(capsys, opt, value, why):
    line = _fails(capsys, RUN + [opt, value], why)
    assert line.startswith(f"hil: run: argument {opt}: ")


@pytest.mark.parametrize("speed", ["0", "-1", "nan", "inf"])
def test_replay_speed(capsys, speed):
    _fails(capsys, ["replay", "x.mcap", "--profile", "forklift", "--to-bus", "--speed", speed],
           "argument --speed", "finite number > 0")


@pytest.mark.parametrize("argv", [
    ["demo", "--port", "0"], ["demo", "--port", "70000"], ["demo", "--hold", "-1"],
    ["demo", "--target", "nan"], ["controller", "--profile", "forklift", "--wait", "0"],
    ["controller", "--profile", "forklift", "--linger", "inf"], ["sweep", "accumulator", "--jobs", "0"],
])
def test_other_numbers(capsys, argv):
    _fails(capsys, argv, "argument")


def test_usage_errors_are_one_line(capsys):
    _fails(capsys, ["run"], "hil: run: ", "--profile")
    _fails(capsys, ["nosuchcommand"], "invalid choice")


def test_accepted_numbers_reach_the_command():
    a = cli.build_parser().parse_args(RUN + ["--duration", "1.5", "--scale", "2", "--period", "0.5",
                                             "--watchdog-cycles", "3", "--trace-every", "0"])
    assert (a.duration, a.scale, a.period, a.watchdog_cycles, a.trace_every) == (1.5, 2.0, 0.5, 3, 0)


# --- output paths -------------------------------------------------------------------------------

def test_output_inside_a_file(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("x")
    for argv, flag in ((RUN + ["--duration", "1", "--log", f"{f}/x.mcap"], "--log"),
                       (RUN + ["--duration", "1", "--summary", f"{f}/a/b.json"], "--summary"),
                       (RUN + ["--duration", "1", "--ready-file", f"{f}/r"], "--ready-file"),
                       (RUN + ["--duration", "1", "--events-file", f"{f}/e"], "--events-file"),
                       (["dbc", "--profile", "forklift", "-o", f"{f}/x.dbc"], "-o"),
                       (["calibrate", "s.csv", "--profile", "forklift", "--out", str(f)], "--out"),
                       (["replay", "s.csv", "--profile", "forklift", "--to-plant", "--out", f"{f}/o"], "--out"),
                       (["demo", "--out", str(f)], "--out"),
                       (["bench", "--out", str(tmp_path)], "--out")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"hil: {flag}: "), err
    assert f.read_text() == "x"


def test_check_writable_kinds(tmp_path):
    check_writable(tmp_path / "new" / "deeper" / "x.json", "--summary")      # created on use
    check_writable(tmp_path / "new" / "dir", "--out", "dir")
    with pytest.raises(HilError, match=r"--summary: .*: is a folder, expected a file"):
        check_writable(tmp_path, "--summary")
    (tmp_path / "f").write_text("")
    with pytest.raises(HilError, match=r"--out: .*/f: exists and is not a folder"):
        check_writable(tmp_path / "f", "--out", "dir")
    with pytest.raises(HilError, match=r"--log: '': an empty path"):
        check_writable("", "--log")
    assert not (tmp_path / "new").exists()                  # the check creates nothing


def test_check_writable_full_disk(tmp_path, monkeypatch):
    real = os.statvfs(tmp_path)

    class Full:
        f_bavail, f_frsize, f_blocks, f_flag = 10, real.f_frsize, real.f_blocks, 0

    monkeypatch.setattr(cli.os, "statvfs", lambda p: Full)
    with pytest.raises(HilError, match=r"--log: .*: the disk is full \(\d+ KiB free"):
        check_writable(tmp_path / "x.mcap", "--log")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write in a read-only folder")
def test_check_writable_permission(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    try:
        with pytest.raises(HilError, match=r"--summary: .*permission denied"):
            check_writable(d / "s.json", "--summary")
    finally:
        d.chmod(0o700)


def test_unwritable_outputs_are_refused_before_the_run(tmp_path, capsys):
    """A bad --events-file stops `hil run` before the bus opens: no ready file, no log."""
    f = tmp_path / "f"
    f.write_text("")
    ready, log = tmp_path / "ready", tmp_path / "x.mcap"
    assert main(RUN + ["--duration", "0.1", "--fast", "--ready-file", str(ready), "--log", str(log),
                       "--events-file", f"{f}/events.jsonl"]) == 2
    assert "hil: --events-file: " in capsys.readouterr().err
    assert not ready.exists() and not log.exists()


# --- bus options ---------------------------------------------------------------------------------

def test_bus_option_keys_checked_against_the_interface():
    assert {"port", "hop_limit", "channel"} <= interface_options("udp_multicast")
    with pytest.raises(HilError, match=r"--bus-opt: frobnicate=1: 'frobnicate' is not an option of "
                                       r"python-can's 'udp_multicast' interface \(.*hop_limit.*\)"):
        bus_config({"bus": {"interface": "udp_multicast"}}, options=["frobnicate=1"])
    assert bus_config({"bus": {"interface": "udp_multicast"}}, options=["port=5000"]).options["port"] == 5000
    # an interface that reads options from **kwargs (pcan): only the syntax is checked
    assert interface_options("pcan") is None
    assert bus_config({}, "pcan", "PCAN_USBBUS1", ["f_clock=80000000"]).options["f_clock"] == 80000000


def test_replay_to_bus_takes_bus_options():
    a = cli.build_parser().parse_args(["replay", "s.mcap", "--profile", "forklift", "--to-bus",
                                       "--bus-opt", "port=43999"])
    assert a.bus_opt == ["port=43999"]


def test_check_writable_permission_refused_by_the_os(tmp_path, monkeypatch):
    """As root (where chmod does not stop a write) the refusal comes from os.access."""
    (tmp_path / "s.json").write_text("")
    monkeypatch.setattr(cli.os, "access", lambda p, mode: False)
    with pytest.raises(HilError, match=r"--summary: .*/s\.json: not writable \(permission denied\)"):
        check_writable(tmp_path / "s.json", "--summary")
    with pytest.raises(HilError, match=rf"--log: .*/new/x\.mcap: cannot create in {tmp_path} \(permission denied\)"):
        check_writable(tmp_path / "new" / "x.mcap", "--log")
