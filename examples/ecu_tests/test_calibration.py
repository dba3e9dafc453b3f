"""ECU tests that read the ECU's mind over XCP (docs/diagnostics.md, XCP): the reference
controller's position error and approach loop measured on a DAQ list of its control tick,
next to the plant's state, and a gain calibrated over XCP that changes the lift.
``hil_bench.xcp`` is pyxcp's master on the bench's bus, by the names of the A2L the
controller wrote; the samples' times are the plant's clock, and they are logged to
``xcp.mcap`` beside the run's log.
"""

import numpy as np
import pytest

TARGET = 0.5            # m, the lift's target (--target)
TOL = 0.005             # m, the controller's band that ends a move (bridge.controller.tolerance)
RATE = 0.01             # s, the DAQ list's rate: every 10th control tick


def _plant_error(bench, sig):
    """The target minus the plant's fork position at each sample's time."""
    x = bench.history("x_fork")
    i = np.searchsorted(x.t, sig.t - 1e-9)
    return TARGET - x.v[np.minimum(i, len(x.v) - 1)]


@pytest.mark.hil(ecu_args=["--target", str(TARGET), "--hold", "1.0"])
def test_the_position_error_measured_in_the_ecu_follows_the_lift(hil_bench):
    xcp = hil_bench.xcp
    xcp.measure(["PosError", "PidInt"], rate=RATE)
    hil_bench.run_for(3.5)
    err, integ = xcp.signal("PosError"), xcp.signal("PidInt")
    # a sample every 10 ms of the plant's clock from t = 0, none missing, none extra
    assert np.allclose(err.t, np.arange(len(err.t)) * RATE, atol=1e-9), err.t[:5]
    assert len(err.t) >= int(3.4 / RATE)
    # the ECU's error is the target minus the plant's position, as its transducer saw it:
    # within the draw wire channel's accuracy (0.2 mm, the profile's x_fork) and a cycle's
    # travel (at most 0.3 m/s x 1 ms)
    acc = 0.2e-3
    dev = np.abs(err.v - _plant_error(hil_bench, err))
    assert dev.max() < acc + 0.3e-3, dev.max()
    # from the full 0.5 m at rest into the band, never past the target
    assert err.at(0.1) == pytest.approx(TARGET, abs=acc)
    assert 0.0 < err.v.min() <= TOL, err.v.min()
    # with the default gains (Kp 40 1/s: the braking law leads) it comes into the band at
    # ~50 mm/s and coasts on: the fork ends more than 2 mm inside the band, short of the top
    top = hil_bench.history("x_fork").v.max()
    assert TARGET - TOL + 2e-3 < top < TARGET, top
    # the approach loop's integral is that of the error it saw, tick by tick (a 10 ms
    # sample of a 1 ms sum: within the sum's change over one sample at the start)
    lift = err.window(0.2, 2.8)
    ref = np.cumsum(np.where(lift.t > 0.2, lift.v, 0.0)) * RATE
    got = integ.window(0.2, 2.8).v - integ.window(0.2, 2.8).v[0]
    assert np.abs(got - ref).max() < 0.02 * got.max(), np.abs(got - ref).max()


@pytest.mark.hil(ecu_args=["--target", str(TARGET), "--hold", "1.0"])
def test_kp_downloaded_over_xcp_sets_the_approach_speed_and_the_lift_stops_softer(hil_bench):
    xcp = hil_bench.xcp
    assert xcp.upload("Kp") == pytest.approx(40.0)
    # calibrate the approach loop's gain before the lift (the ECU computes with it from
    # its next tick on)
    xcp.download("Kp", 4.0)
    assert xcp.upload("Kp") == pytest.approx(4.0)
    xcp.measure(["State", "PosError", "SpeedRef", "SpeedGain"], rate=RATE)
    hil_bench.run_for(3.8)
    state, err = xcp.signal("State"), xcp.signal("PosError")
    w, gain = xcp.signal("SpeedRef"), xcp.signal("SpeedGain")
    # lifting, the ECU commands a fork speed (its speed reference x its own estimate of
    # the fork speed per pump speed) of at most Kp x the distance to go, and in the last
    # 15 mm, where the approach loop leads the braking law, that (float32; in the samples
    # where the fork swung back on its oil column the speed reference's ramp limit caps
    # the rise, below it)
    lift = (state.v == 1) & (err.v > TOL)
    fork_speed = w.v * gain.v
    assert np.all(fork_speed[lift] <= 4.0 * err.v[lift] * (1 + 1e-5))
    near = lift & (err.v < 0.015)
    assert near.sum() >= 10
    assert np.median(fork_speed[near] / err.v[near]) == pytest.approx(4.0, rel=1e-5)
    # it comes into the band at 4 x 5 mm = 20 mm/s, and the drive stops it within a
    # millimetre: the fork ends between 4 and 5 mm short of the target (with the default
    # gains it comes in at ~50 mm/s and coasts to ~2 mm short, test above)
    top = hil_bench.history("x_fork").v.max()
    assert TARGET - TOL <= top <= TARGET - TOL + 1e-3, top
