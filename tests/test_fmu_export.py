"""``hil fmu export --profile forklift [--fmi 3]``: the forklift rig as an FMI 2.0 (pythonfmu)
or FMI 3.0 (pythonfmu3) co-simulation FMU, built offline, run back through the bench as a
profile's FMU plant.

The FMU steps the rig's own compiled step with the profile's parameters, the same number
of steps per doStep as the bench per cycle, and the bench's mapping converts its SI units
with factor 1: its lift is the rig's to the last bit (tolerance 0: position, pressures and
every ledger energy equal; a difference would be a second model, or a unit or parameter
lost on the way). The build takes a few seconds (pythonfmu copies its files and zips)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from hil.profiles import load_profile
from hil.fmu.description import read
from hil.procs import hil_command

PROFILE = """name: forklift_fmu
base: forklift
plant:
  fmu: forklift.fmu
  step: {value: 1, unit: ms, source: "the bench's cycle"}
  inputs: {speed_ref: speed_ref, valve_open: valve_open}
  outputs:
"""
LEDGER = ("E_el", "E_shaft", "E_hyd", "E_cu", "E_throttle", "E_relief", "E_pot", "E_kin", "E_comp")


@pytest.fixture(scope="module", params=["2", "3"], ids=["fmi2", "fmi3"])
def exported(tmp_path_factory, request):
    """The forklift exported as FMI 2.0 (pythonfmu) and as FMI 3.0 (pythonfmu3): the bench
    steps the one through FMPy's FMU2Slave, the other through FMU3Slave."""
    d = tmp_path_factory.mktemp(f"export{request.param}")
    # in a process of its own, as a user runs it: a PythonFMU FMU loaded in this process
    # before (crane-fmu's, tests/test_fmu_crane.py) puts its own pythonfmu on sys.path
    subprocess.run(hil_command("fmu", "export", "--profile", "forklift", "-o",
                               str(d / "forklift.fmu"), "--fmi", request.param),
                   check=True, capture_output=True, timeout=300)
    outs = ["speed", "torque", "p_pump", "p_cyl", "x_fork", "p_el", *LEDGER]
    (d / "forklift_fmu.yaml").write_text(PROFILE + "".join(f"    {n}: {n}\n" for n in outs))
    return d


def test_exported_fmu_declares_the_rigs_variables_and_units(exported):
    d = read(exported / "forklift.fmu")
    assert d.fmi_version == ("3.0" if exported.name.startswith("export3") else "2.0")
    rig = load_profile("forklift")
    v = d.variables
    assert v["speed_ref"].causality == "input" and v["speed_ref"].unit.name == "rad/s"
    assert v["p_cyl"].causality == "output" and v["p_cyl"].unit.exps == (1, -1, -2, 0, 0, 0, 0)
    assert v["pump.Vth"].unit.name == "m^3/rev"
    assert v["pump.Vth"].unit.factor == pytest.approx(1 / (2 * math.pi))
    assert v["load.payload"].variability == "tunable" and v["cyl.A"].variability == "fixed"
    assert v["load.payload"].start == rig.values["load.payload"]
    assert v["solver.dt"].start == rig.dt
    assert {n for n, x in v.items() if x.causality == "parameter"} == set(rig.model.params.names)
    assert v["x_fork"].type in ("Real", "Float64")


def test_exported_fmu_round_trips_through_the_bench(exported):
    rig = load_profile("forklift")
    fp = load_profile(exported / "forklift_fmu.yaml")
    assert fp.dt == pytest.approx(1e-3)
    n = 3000
    t = np.arange(n) * 1e-3
    U = np.column_stack([100 * math.pi * np.clip(np.minimum(t / 0.5, (2.5 - t) / 0.5), 0, 1),
                         (t < 2.7).astype(float)])
    # one 1 ms doStep a cycle: the FMU takes the rig's 32 steps of solver.dt (31.25 us)
    pl = rig.make_plant()
    Y = pl.run(U, int(round(1e-3 / rig.dt)))
    fpl = fp.make_plant()
    Yf = np.array([fpl.advance(U[k]).copy() for k in range(n)])
    o, of = rig.model.outputs, fp.model.outputs
    assert Y[-1, o.index("x_fork")] > 0.4                       # it lifted
    for name in ("x_fork", "p_cyl", "p_pump", "speed", *LEDGER):
        assert np.array_equal(Y[:, o.index(name)], Yf[:, of.index(name)]), name
    fpl.close()


def test_exported_fmu_refuses_a_step_that_is_not_a_multiple(exported):
    fp = load_profile(exported / "forklift_fmu.yaml")
    fpl = fp.make_plant(dt=1e-4)          # 3.2 rig steps
    with pytest.raises(Exception, match="doStep: the FMU refused"):
        fpl.advance(np.zeros(2), 1)
    fpl.close()


def test_an_export_after_a_pythonfmu_fmu_in_the_same_process_is_refused_in_one_line(tmp_path):
    """crane-fmu's MobileCrane.fmu runs in the process's interpreter with its own copy of
    pythonfmu (no binaries) on sys.path; an export built from that copy would be an FMU
    without binaries, so it is refused in one line (run in a process of its own, so this
    test's process keeps the installed pythonfmu)."""
    code = ("import sys\n"
            "from hil.profiles import load_profile\n"
            "from hil.errors import HilError\n"
            "load_profile('crane').make_plant()\n"
            "from hil.fmu.export import export_rig\n"
            "try:\n"
            f"    export_rig(load_profile('forklift'), {str(tmp_path / 'f.fmu')!r})\n"
            "except HilError as e:\n"
            "    print(e); sys.exit(2)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stdout.startswith("hil fmu export: ") and "export in a process of its own" in r.stdout
    assert r.stdout.count("\n") == 1 and not (tmp_path / "f.fmu").exists()
