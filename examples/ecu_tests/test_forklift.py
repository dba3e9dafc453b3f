"""ECU tests against the reference controller on the forklift bench, as a test engineer
writes them: the hil_bench fixture (hil.testing) starts the bridge and the ECU, the test
drives simulated time, changes the bench and asserts on the signals.

Run: ``python -m pytest examples/ecu_tests`` (lockstep; ``--hil-mode realtime`` for the 1 ms
loop; ``--hil-ecu none --hil-bus socketcan --hil-channel can0`` against a real ECU).
"""

import math

import numpy as np
import pytest

BAR = 1e5
RPM = 2 * math.pi / 60


@pytest.mark.hil(ecu_args=["--target", "0.5", "--hold", "1.0"])
def test_lift_reaches_its_target_and_holds(hil_bench):
    # the reference cycle to 0.5 m: idle 0.2 s, ramp to 3000 rpm, decelerate on the decoded
    # position, stop within its 5 mm band, close the poppet and hold 1 s
    hil_bench.run_for(4.0)
    # within 10 mm: the controller's 5 mm band on its decoded position, the draw wire's
    # accuracy and the sag when the speed drops to 0 before the poppet closes
    t_top = hil_bench.assert_reaches("x_fork", 0.5, tol=0.010, by=3.5)
    # and holds there from the end of the controller's settle (0.2 s) on: the fork swings
    # a few mm on the oil column when the poppet closes, never out of the band
    hil_bench.assert_in_band("x_fork", 0.490, 0.510, t_top + 0.2, 4.0)


def test_a_silent_ecu_puts_the_bench_in_its_safe_state_within_the_watchdog_time(hil_bench):
    hil_bench.run_for(1.0)                      # lifting
    assert hil_bench.read("state")["state"] == 0
    hil_bench.stop_ecu()                        # the ECU dies mid-lift
    hil_bench.run_for(0.2)
    last_cmd = max(e["last_valid_k"] for e in hil_bench.events("watchdog")) * 1e-3
    watchdog_s = hil_bench.profile.bridge.watchdog_cycles * hil_bench.period_s
    hil_bench.assert_within("state", lambda s: s == 1, after=last_cmd, within=watchdog_s + 0.001,
                            what="safe state")
    hil_bench.assert_in_band("u.speed_ref", 0.0, 0.0, last_cmd + watchdog_s + 0.001, hil_bench.t)


def test_open_wire_on_p_cyl_the_ecu_stops_the_pump_within_100_ms(hil_bench):
    hil_bench.at(3.0, "fault", "p_cyl", "open_wire")     # mid-lift
    hil_bench.run_for(3.5)
    # the ECU commands speed 0 and closes the valve within 100 ms ...
    hil_bench.assert_within("cmd.speed_ref", lambda w: np.abs(w) < 1e-6, after=3.0, within=0.1,
                            what="speed command 0")
    hil_bench.assert_in_band("cmd.speed_ref", 0.0, 0.0, 3.1, 3.5)
    hil_bench.assert_in_band("cmd.valve_open", 0.0, 0.0, 3.1, 3.5)
    # ... and the pump has come to rest (the drive's own speed loop) 0.4 s later
    hil_bench.assert_in_band("speed", -50 * RPM, 50 * RPM, 3.4, 3.5)


@pytest.mark.hil(profile="forklift")
def test_overload_the_relief_valve_limits_the_pressure_and_the_ecu_does_not_run_away(hil_bench):
    hil_bench.set("load.payload", "5000 kg")             # ~250 bar static: over the relief
    hil_bench.run_for(4.0)
    p_crack = hil_bench.profile.values["relief.p_crack"]          # 200 bar
    hil_bench.assert_in_band("p_pump", -1 * BAR, p_crack + 15 * BAR, 0.0, 4.0)
    # the ECU's speed command stays within its own limit (3000 rpm), the drive follows it
    hil_bench.assert_in_band("cmd.speed_ref", -3000 * RPM - 1, 3000 * RPM + 1, 0.0, 4.0)
    hil_bench.assert_in_band("speed", -3100 * RPM, 3100 * RPM, 0.0, 4.0)
    # and the fork does not go up: the load is too heavy for the relief setting
    hil_bench.assert_in_band("x_fork", 0.0, 0.01, 0.0, 4.0)
