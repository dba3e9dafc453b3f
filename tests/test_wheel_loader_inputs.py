"""The wheel loader's step reads its inputs by name (U_VALVE, U_ERS, U_PUMP from the spec's
INPUTS), as the forklift's does: a reordered spec moves the constants with the names, so
valve and pump cannot swap.

The reorder is simulated on the step's Python source (numba's ``py_func``, which reads the
module's constants when it runs): the constants are set as ``indices`` gives them for a
rotated INPUTS and the command vector is rotated the same way; the outputs must equal the
compiled step's on the spec's own order. A step that reads ``u[0]``, ``u[1]``, ``u[2]``
takes the rotated pump command as the valve and fails."""

import numpy as np
import pytest

from hil.profiles import load_profile
from plant.rig import indices
from plant.rigs import wheel_loader as wl


def test_input_constants_follow_the_spec():
    assert (wl.U_VALVE, wl.U_ERS, wl.U_PUMP) == tuple(
        wl.INPUTS.index(n) for n in ("valve_cmd", "ers_cmd", "pump_cmd"))


@pytest.mark.parametrize("u_named", [
    {"valve_cmd": 0.6, "ers_cmd": 0.0, "pump_cmd": 0.531},     # lifting, pump on
    {"valve_cmd": 0.0, "ers_cmd": 1.0, "pump_cmd": 0.2},       # accumulator charge
])
def test_step_reads_inputs_by_name_under_a_reorder(monkeypatch, u_named):
    p = load_profile("wheel_loader").param_vector({"load.m": 800.0})
    dt = 1e-4
    u = np.array([u_named[n] for n in wl.INPUTS])
    x_ref = wl.init(p)
    y_ref = np.zeros(wl.N_OUT)
    for _ in range(200):
        wl.step(x_ref, u, p, dt, y_ref)

    rotated = wl.INPUTS[1:] + wl.INPUTS[:1]
    monkeypatch.setattr(wl, "U_VALVE", indices(rotated, "valve_cmd"), raising=False)
    monkeypatch.setattr(wl, "U_ERS", indices(rotated, "ers_cmd"), raising=False)
    monkeypatch.setattr(wl, "U_PUMP", indices(rotated, "pump_cmd"), raising=False)
    u_rot = np.array([u_named[n] for n in rotated])
    x = wl.init(p)
    y = np.zeros(wl.N_OUT)
    M, F, dP = np.empty((4, 4)), np.empty(4), np.empty(4)
    for _ in range(200):
        wl._advance.py_func(x, u_rot, p, dt, M, F, dP)
        wl.write_outputs.py_func(x, u_rot, p, y)
    # the Python source against the compiled one: the same arithmetic, up to rounding
    np.testing.assert_allclose(x, x_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(y, y_ref, rtol=1e-9, atol=1e-9)
