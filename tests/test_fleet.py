"""hil calibrate on several sessions: the fleet run on a local Dask cluster of two workers
equals the serial run bit for bit (every number of every session's report but the wall
times), and writes the summary table and one report folder per session."""

import json

import pytest

from hil.analysis.fleet import calibrate_many, session_files
from hil.analysis.synthetic import generate
from hil.profiles import load_profile
from hil.errors import HilError
from tests import calib_cases as cc

pytest.importorskip("distributed", reason="the fleet extra (dask.distributed) is part of the test extra")


def _strip_times(rep: dict) -> dict:
    rep = dict(rep)
    rep["method"] = {k: v for k, v in rep["method"].items() if k not in ("wall_s", "sim_wall_s")}
    rep["candidates"] = [{k: v for k, v in c.items() if k != "wall_s"} for c in rep["candidates"]]
    return rep


def test_fleet_on_two_workers_equals_the_serial_run(tmp_path):
    pp = cc.profile_without("forklift", "pump_leakage", tmp_path)
    prof = load_profile(pp)
    sessions = tmp_path / "sessions"
    cid, effect, ov, truth = next(c for c in cc.FORKLIFT_CASES if c[0] == "pl_hi")
    generate(prof, cc.forklift_commands(), 500.0, sessions / "leak.csv", overrides=ov, seed=11)
    generate(prof, cc.forklift_commands(), 500.0, sessions / "ctrl.csv", seed=3)
    assert [f.name for f in session_files([sessions])] == ["ctrl.csv", "leak.csv"]
    lines = []
    serial = calibrate_many([sessions], str(pp), tmp_path / "serial", scheduler="serial",
                            progress=lines.append)
    dask = calibrate_many([sessions], str(pp), tmp_path / "dask", workers=2,
                          progress=lines.append)
    assert [r["session"] for r in serial] == ["ctrl", "leak"]
    assert [r["verdict"] for r in serial] == ["no_missing_effect", "effect_found"]
    assert serial[1]["effects"] == ["pump_leakage"]
    for a, b in zip(serial, dask):
        a, b = dict(a), dict(b)
        a.pop("wall_s"), b.pop("wall_s")
        assert a == b                                  # bit for bit: floats compared with ==
    for name in ("ctrl", "leak"):
        ra = json.loads((tmp_path / "serial" / name / "report.json").read_text())
        rb = json.loads((tmp_path / "dask" / name / "report.json").read_text())
        assert _strip_times(ra) == _strip_times(rb)
        assert (tmp_path / "dask" / name / "profile.yaml").is_file()
    md = (tmp_path / "dask" / "summary.md").read_text()
    assert "| [leak](leak/report.md) | effect_found |" in md and "pump_leakage.K = " in md
    csv_text = (tmp_path / "dask" / "summary.csv").read_text().splitlines()
    assert csv_text[0].startswith("session,verdict,speed verdict") and len(csv_text) == 3
    # progress: one line per finished session and a closing line with the rate
    assert sum(line.startswith("[") for line in lines) == 4
    assert any("sessions per minute" in line for line in lines)


def test_fleet_refuses_a_folder_without_sessions_and_twin_names(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(HilError, match="no session files"):
        session_files([tmp_path / "empty"])
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "s.csv").write_text("t[s]\n")
    with pytest.raises(HilError, match="appears twice"):
        session_files([tmp_path / "a", tmp_path / "b"])
