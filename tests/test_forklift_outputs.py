"""The forklift's converter channels (torque, p_el) are means over the output period, as a
converter reports them; the states (speed, pressures, position) are the period's end values."""

import numpy as np

from hil.analysis.cycles import forklift_lift_cycle
from hil.profiles import load_profile
from plant.rigs import forklift as F


def _run(pr, U, n_sub):
    p = pr.param_vector()
    Y = np.zeros((U.shape[0], F.N_OUT))
    F.simulate(F.init(p), np.ascontiguousarray(U), p, pr.dt, n_sub, Y)
    return Y


def test_converter_channels_are_period_means_states_are_end_values():
    pr = load_profile("forklift")
    _, U = forklift_lift_cycle(speed_rpm=2500, t_acc=0.5, t_const=0.2, t_dec=0.3, row_dt=2e-3)
    n_sub = int(round(2e-3 / pr.dt))                       # 64 steps of 31.25 us per row
    Yrow = _run(pr, U, n_sub)
    Ystep = _run(pr, np.repeat(U, n_sub, axis=0), 1).reshape(U.shape[0], n_sub, F.N_OUT)
    O = {n: i for i, n in enumerate(F.OUTPUTS)}
    for c in ("torque", "p_el"):
        np.testing.assert_allclose(Yrow[:, O[c]], Ystep[:, :, O[c]].mean(axis=1),
                                   rtol=1e-9, atol=1e-9 * np.abs(Yrow[:, O[c]]).max())
    for c in ("speed", "p_pump", "p_cyl", "x_fork"):
        np.testing.assert_array_equal(Yrow[:, O[c]], Ystep[:, -1, O[c]])
    # the power channel is the ledger's: its mean over each period is dE_el/dt of that period
    dE = np.diff(Yrow[:, O["E_el"]]) / 2e-3
    np.testing.assert_allclose(Yrow[1:, O["p_el"]], dE, rtol=1e-9, atol=1e-6)
    # and on the speed ramp a point sample at the period's end reads the power low: about
    # 7 % over the acceleration (each held step of the reference kicks the torque)
    t = (np.arange(U.shape[0]) + 1) * 2e-3
    ramp = (t > 0.3) & (t < 0.6)
    ratio = Ystep[ramp, -1, O["p_el"]].mean() / Yrow[ramp, O["p_el"]].mean()
    assert 0.88 < ratio < 0.97, ratio
