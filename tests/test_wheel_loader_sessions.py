"""Wheel-loader sessions: a wheel-loader session commands valve_cmd and ers_cmd; the
rig's third input pump_cmd is filled from the profile's ``defaults:`` section when a session
has no column for it. Every other command column stays required."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from hil.errors import HilError
from hil.io.sessions import load_session
from hil.io.session_csv import command_defaults, load_csv
from hil.profiles import load_profile


@pytest.fixture(scope="module")
def prof():
    return load_profile("wheel_loader")


def _write(tmp_path, text, name="s.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_profile_gives_pump_default(prof):
    d = command_defaults(prof)
    assert d == {"pump_cmd": pytest.approx(34.0 / 64.0)}


def test_session_without_pump_cmd_uses_the_profile_default(tmp_path, prof):
    p = _write(tmp_path, "t[s],valve_cmd[-],ers_cmd[-],p3[bar],dl[mm]\n"
                         "0.000,0,0,80.0,350\n0.001,0.5,0,81.0,350.1\n0.002,,1,82.0,\n")
    s = load_csv(p, prof)
    assert list(s.commands) == ["valve_cmd", "ers_cmd", "pump_cmd"]
    assert np.all(s.commands["pump_cmd"] == 34.0 / 64.0)
    assert s.commands["valve_cmd"][2] == 0.5                     # held, as before
    assert s.measurements["p3"][1] == pytest.approx(81e5)
    s2 = load_session(p, prof)                                   # the dispatcher too
    assert np.all(s2.commands["pump_cmd"] == 34.0 / 64.0)


def test_a_given_pump_column_wins_over_the_default(tmp_path, prof):
    p = _write(tmp_path, "t[s],valve_cmd[-],ers_cmd[-],pump_cmd[-],p3[bar]\n"
                         "0.000,0,0,0.2,80.0\n0.001,0.5,0,,81.0\n")
    s = load_csv(p, prof)
    assert np.allclose(s.commands["pump_cmd"], [0.2, 0.2])


def test_a_command_without_default_is_still_required(tmp_path, prof):
    p = _write(tmp_path, "t[s],ers_cmd[-],p3[bar]\n0.000,0,80.0\n")
    with pytest.raises(HilError, match="missing command column 'valve_cmd"):
        load_csv(p, prof)


def test_bad_defaults_entry_is_one_line_error(tmp_path, prof):
    raw = yaml.safe_load(Path(prof.path).read_text())
    raw["defaults"] = {"pump_speed": {"value": 1.0, "unit": "-", "source": "x"}}
    pp = tmp_path / "wl_bad.yaml"
    pp.write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(HilError) as e:                      # checked when the profile loads
        load_profile(pp)
    msg = str(e.value)
    assert "defaults.pump_speed" in msg and "not a command" in msg and "\n" not in msg
