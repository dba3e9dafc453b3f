"""An FMU as a profile's plant, loaded (hil.fmu.description, hil.fmu.mapping): ``hil fmu
info``, the mapping and its unit conversions, and every broken .fmu or mapping that does
not fit its modelDescription as one line naming the file and the place, exit 2.

The FMU is the lab's lift (tests/fmu_lift/, compiled once a session by the ``lift_fmu``
fixture); the broken ones are it with one thing changed."""

from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest

from fmu_helpers import variant
from hil.cli import main
from hil.profiles import load_profile
from hil.errors import HilError


def _hil(capsys, *argv) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def test_info_prints_variables_units_and_ranges(lift_fmu, capsys):
    rc, out, _ = _hil(capsys, "fmu", "info", str(lift_fmu))
    assert rc == 0
    rows = {ln.split()[0]: ln.split() for ln in out.splitlines()[2:]}
    assert rows["pump.n_ref"][:5] == ["pump.n_ref", "input", "continuous", "Real", "rpm"]
    assert rows["pump.n_ref"][-3:] == ["0", "-4500", "4500"]
    assert "x0.10472" in " ".join(rows["pump.n_ref"])          # rpm in SI: rad/s x 2 pi/60
    assert rows["line.p"][4:8] == ["bar", "kg", "m-1", "s-2"]
    assert rows["relief.p_crack"][2] == "tunable" and rows["relief.p_crack"][-2:] == ["100000", "4e+07"]
    assert len(rows) == 37


def test_info_with_profile_shows_the_mapping(lift_fmu, capsys):
    rc, out, _ = _hil(capsys, "fmu", "info", str(lift_fmu), "--profile", str(lift_fmu.parent / "lift.yaml"))
    assert rc == 0
    assert any(ln.split()[:4] == ["input", "speed_ref", "->", "pump.n_ref"] and "9.5493 x SI" in ln
               for ln in out.splitlines()), out
    assert any(ln.split()[:4] == ["channel", "p_cyl", "<-", "cyl.p"] and "x 100000" in ln
               for ln in out.splitlines()), out


def test_contract_check_shows_the_mapping(lift_fmu, capsys):
    rc, out, _ = _hil(capsys, "contract", "check", "--profile", str(lift_fmu.parent / "lift.yaml"))
    assert rc == 0
    assert any(ln.split()[:4] == ["channel", "x_fork", "<-", "cyl.x"] for ln in out.splitlines()), out


def test_mapping_converts_units_through_the_fmus_definitions(lift_fmu):
    prof = load_profile(lift_fmu.parent / "lift.yaml")
    m = prof.model
    assert m.inputs == ("speed_ref", "valve_open")
    assert m.channels == ("speed", "torque", "p_pump", "p_cyl", "x_fork", "p_el")
    assert m.channel_units["p_cyl"] == "Pa"
    b = {x.name: x for x in m.in_bind}
    assert b["speed_ref"].a == pytest.approx(30 / math.pi)        # rad/s -> rpm
    o = {x.name: x for x in m.out_bind}
    assert o["p_cyl"].a == pytest.approx(1e5) and o["speed"].a == pytest.approx(math.pi / 30)
    # cm^3/rev in the profile, m3/rev in the FMU (m3 rad-1 x 1/2pi): the same number
    assert prof.values["pump.Vth"] == pytest.approx(13.3e-6)
    pb = {x.name: x for x in m.param_bind}
    assert pb["pump.Vth"].a == pytest.approx(1.0)
    assert prof.values["relief.p_crack"] == pytest.approx(200e5)
    # and the plant steps it: 1 s at 3000 rpm with the valve open lifts (SI out)
    pl = prof.make_plant()
    for _ in range(1000):
        y = pl.advance(np.array([100 * math.pi, 1.0]))
    out = dict(zip(m.outputs, y))
    assert out["speed"] == pytest.approx(100 * math.pi)
    assert out["p_cyl"] > 3047 * 9.80665 / 0.0028 * 0.9        # Pa: holding the load
    assert 0.05 < out["x_fork"] < 0.23
    assert pl.t == pytest.approx(1.0)
    assert pl.timing()["cycles"] == 1000


@pytest.mark.parametrize("how,place", [
    ("truncated", "-: not a zip archive, or truncated"),
    ("not_zip", "-: not a zip archive, or truncated"),
    ("no_md", "modelDescription.xml: missing from the archive"),
])
def test_broken_fmu_is_one_line(lift_fmu, tmp_path, capsys, how, place):
    bad = tmp_path / "bad.fmu"
    data = lift_fmu.read_bytes()
    if how == "truncated":
        bad.write_bytes(data[: len(data) // 2])
    elif how == "not_zip":
        bad.write_text("hello")
    else:
        with zipfile.ZipFile(bad, "w") as zf:
            zf.writestr("binaries/linux64/lift.so", b"x")
    rc, _, err = _hil(capsys, "fmu", "info", str(bad))
    assert rc == 2
    line = _one_line(err)
    assert line.startswith(f"hil: {bad}: {place}"), line


@pytest.mark.parametrize("old,new,expect", [
    # XML that does not parse
    ('<CoSimulation modelIdentifier="lift"', '<CoSimulation modelIdentifier="lift" <',
     "modelDescription.xml: "),
    # does not validate against the FMI 2.0 schema
    ('causality="input" variability="continuous" description="pump speed command"',
     'causality="inflow" variability="continuous" description="pump speed command"',
     "modelDescription.xml: not valid FMI: "),
    # a start value outside its own min/max
    ('<Real unit="kg" start="920" min="0" max="10000"/>', '<Real unit="kg" start="20000" min="0" max="10000"/>',
     "modelDescription.xml: variable load.payload: start 20000 outside its own range [0, 10000]"),
    # a unit the FMU does not define
    ('<Real unit="N.m"/>', '<Real unit="Nm"/>',
     'modelDescription.xml: not valid FMI: The unit "Nm" of variable "pump.torque" (line 33) is not defined'),
    # model exchange only
    ('<CoSimulation modelIdentifier="lift" canHandleVariableCommunicationStepSize="true"\n    canNotUseMemoryManagementFunctions="true"/>',
     '<ModelExchange modelIdentifier="lift"/>', "modelDescription.xml: model exchange only"),
])
def test_bad_model_description_is_one_line(lift_fmu, tmp_path, capsys, old, new, expect):
    bad = variant(lift_fmu, tmp_path, old, new)
    rc, _, err = _hil(capsys, "fmu", "info", str(bad))
    assert rc == 2
    line = _one_line(err)
    assert line.startswith(f"hil: {bad}: {expect}"), line
    # the same when a profile loads it
    rc, _, err = _hil(capsys, "contract", "check", "--profile", str(tmp_path / "lift.yaml"))
    assert rc == 2 and _one_line(err).startswith(f"hil: {bad}: {expect}"), err


def _profile_with(lift_fmu, tmp_path, old: str, new: str):
    (tmp_path / "lift.fmu").write_bytes(lift_fmu.read_bytes())
    text = (lift_fmu.parent / "lift.yaml").read_text()
    assert old in text, old
    (tmp_path / "lift.yaml").write_text(text.replace(old, new))
    return tmp_path / "lift.yaml"


@pytest.mark.parametrize("old,new,expect", [
    ("speed_ref: pump.n_ref", "speed_ref: pump.nref",
     "plant.inputs.speed_ref: 'pump.nref': no such variable in lift.fmu (did you mean 'pump.n_ref'?)"),
    ("speed_ref: pump.n_ref", "speed_ref: pump.n",
     "plant.inputs.speed_ref: pump.n: causality output in lift.fmu, expected input"),
    ("speed_ref: pump.n_ref", "speed_ref: valve.cmd",
     "plant.inputs.speed_ref: valve.cmd: unit '1' (1) in lift.fmu does not convert to rad/s (s-1)"),
    ("valve_open: valve.cmd", "valve_open: pump.n_ref",
     "plant.inputs.valve_open: pump.n_ref: already bound to plant input speed_ref"),
    ("x_fork: cyl.x", "x_fork: cyl.v",
     "plant.outputs.x_fork: cyl.v: unit 'm/s' (m s-1) in lift.fmu does not convert to m (m)"),
    ("x_fork: cyl.x", "x_fork: cyl.L",
     "plant.outputs.x_fork: cyl.L: causality parameter in lift.fmu, expected output"),
    ("    speed_ref: pump.n_ref          # rad/s on the bus, rpm in the FMU\n", "",
     "plant.inputs: speed_ref: the command FL_Cmd.speed_ref sets it: bind it to an FMU input"),
    ("payload: {value: 920, unit: kg,", "payload: {value: 20000, unit: kg,",
     "params.load.payload: value 20000 kg is above the physical maximum 10000"),
    ("payload: {value: 920, unit: kg,", "payload: {value: 920, unit: bar,",
     "params.load.payload.unit: 'bar' is Pa, expected a unit of kg"),
    ("    Vth: {value", "    n: {value",
     "params.pump.n: pump.n: causality output in lift.fmu: not a parameter the bench can set"),
    ("    Vth: {value", "    Vthh: {value",
     "params.pump.Vthh: no such parameter in lift.fmu (did you mean 'pump.Vth'?)"),
    ("    p_el: pump.P_shaft ", "    p_el: {fmu: pump.P_shaft, unit: kN}",
     "plant.outputs.p_el.unit: 'kN' (kg m s-2) is not of the dimension of pump.P_shaft's unit 'W' in lift.fmu (kg m2 s-3)"),
    ("    p_el: pump.P_shaft ", "    #",
     "channels.p_el: no FMU output feeds it: bind it in plant.outputs"),
    ("  fmu: lift.fmu", "  fmu: lift.fmu\n  solver: 1",
     "plant.solver: unknown key"),
])
def test_mapping_that_does_not_fit_is_one_line(lift_fmu, tmp_path, capsys, old, new, expect):
    prof = _profile_with(lift_fmu, tmp_path, old, new)
    rc, _, err = _hil(capsys, "contract", "check", "--profile", str(prof))
    assert rc == 2
    line = _one_line(err)
    assert line.startswith(f"hil: {prof}: {expect}"), line


def test_tunable_must_be_tunable_in_the_fmu(lift_fmu, tmp_path):
    prof = _profile_with(lift_fmu, tmp_path, "base: forklift", "base: forklift")
    text = prof.read_text()
    bridge = (load_profile("forklift").raw["bridge"])
    import yaml
    raw = yaml.safe_load(text)
    raw["bridge"] = {**bridge, "tunable": ["load.payload", "cyl.b"]}
    prof.write_text(yaml.safe_dump(raw))
    with pytest.raises(HilError, match=r"bridge.tunable\[1\]: cyl.b: variability fixed in lift.fmu"):
        load_profile(prof)


def test_a_variable_without_a_unit_takes_the_mappings(lift_fmu, tmp_path):
    bad = variant(lift_fmu, tmp_path, '<Real unit="bar"/></ScalarVariable>\n    <ScalarVariable name="cyl.x"',
                  '<Real/></ScalarVariable>\n    <ScalarVariable name="cyl.x"')
    prof = tmp_path / "lift.yaml"
    prof.write_text(prof.read_text().replace("p_cyl: cyl.p", "p_cyl: {fmu: cyl.p, unit: bar}"))
    m = load_profile(prof).model
    assert {b.name: b.a for b in m.out_bind}["p_cyl"] == pytest.approx(1e5)
    assert bad.exists()


def test_calibrate_of_an_fmu_plant_on_a_missing_session_is_one_line(lift_fmu, tmp_path, capsys):
    """An FMU plant is calibrated (tests/test_fmu_calibrate.py); a session that is not
    there is one line naming it, as for a rig."""
    rc, _, err = _hil(capsys, "calibrate", "nosuch.csv", "--profile", str(lift_fmu.parent / "lift.yaml"),
                      "--out", str(tmp_path / "out"))
    assert rc == 2
    assert _one_line(err) == "hil: nosuch.csv: -: no such session file", err


@pytest.mark.parametrize("old,new,expect", [
    # an Integer input where the contract sets a number
    ('variability="continuous" description="pump speed command"><Real unit="rpm" start="0" min="-4500" max="4500"/>',
     'variability="discrete" description="pump speed command"><Integer start="0" min="-4500" max="4500"/>',
     "plant.inputs.speed_ref: pump.n_ref: type Integer in lift.fmu: the bench binds Real (Float64) variables only"),
    # a constant the profile sets (FMI: a constant is local or an output, never a parameter)
    ('name="cyl.b" valueReference="47" causality="parameter" variability="fixed" initial="exact"',
     'name="cyl.b" valueReference="47" causality="local" variability="constant"',
     "params.cyl.b: cyl.b: causality local in lift.fmu: not a parameter the bench can set"),
])
def test_model_description_that_does_not_fit_the_mapping(lift_fmu, tmp_path, capsys, old, new, expect):
    variant(lift_fmu, tmp_path, old, new)
    prof = tmp_path / "lift.yaml"
    rc, _, err = _hil(capsys, "contract", "check", "--profile", str(prof))
    assert rc == 2
    line = _one_line(err)
    assert line.startswith(f"hil: {prof}: {expect}"), line
