"""ECU tests of the LCU (lcu/lcu.py), an ECU the bench did not write, on its own contract
(lcu/lcu.dbc, mapped by lcu/lcu.yaml): the bench starts it as a command (the marker's
``ecu_cmd``, run in this folder, the bus handed over by placeholders), waits for its first
valid command frame, and stops it after the test (SIGINT, SIGTERM, SIGKILL of its group).

Run: ``python -m pytest examples/ecu_tests/test_lcu.py`` (lockstep); the real-time test says
``mode="realtime"``.
"""

import math

import numpy as np
import pytest

RPM = 2 * math.pi / 60
LCU = "{python} lcu/lcu.py --interface {bus} --channel {channel} --port {port}"
PROFILE = "examples/ecu_tests/lcu/lcu.yaml"
FORK_OPEN_WIRE, PRESS_OPEN_WIRE = 0xC10113, 0xC10213
LIFT, HOLD, LOWER, DONE, FAULT = 1, 2, 3, 4, 15


@pytest.mark.hil(profile=PROFILE, ecu_cmd=LCU + " --target 0.15 --hold 0.3")
def test_lcu_lifts_to_its_target_holds_and_lowers_at_its_frame_cycles(hil_bench):
    hil_bench.run_for(2.6)
    # lifts to 0.15 m: its P loop stops within its 5 mm band, the fork holds there
    t_top = hil_bench.assert_reaches("x_fork", 0.15, tol=0.010, by=1.5)
    state = hil_bench.history("ecu.LCU_LiftCmd.LcuState")
    t_hold = float(state.t[np.flatnonzero(state.v == HOLD)[0]])
    # (its hold is 0.3 s from its 20 ms step that entered it: the lower begins then)
    hil_bench.assert_in_band("x_fork", 0.14, 0.16, t_hold, t_hold + 0.28)
    hil_bench.assert_in_band("cmd.valve_open", 0.0, 0.0, t_hold + 0.001, t_hold + 0.28)
    assert t_top <= t_hold + 0.02
    # then lowers: its state says so and the fork comes down to its 0.02 m
    assert LOWER in state.v and DONE in state.v
    hil_bench.assert_reaches("x_fork", 0.02, tol=0.010, by=2.6)
    # its own view of the fork (status page 0) agrees with the bench's within the
    # encoder's accuracy and one 50 ms status cycle of motion at rest
    assert abs(hil_bench.read("ecu.LCU_Status.LcuForkPos")["ecu.LCU_Status.LcuForkPos"]
               - 1e3 * hil_bench.read("x_fork")["x_fork"]) < 3.0
    assert hil_bench.read("ecu.LCU_Diag.LcuActiveDtc")["ecu.LCU_Diag.LcuActiveDtc"] == 0
    # its frame timing: the command and the diagnosis go with a command the bench waits for
    # in lockstep (exact); the 50 ms status is sent on ticks the bench does not wait on,
    # so it is taken at the latest with the next command (10 ms on, and one cycle)
    hil_bench.assert_cycle_time("LCU_LiftCmd", 0.020, jitter=0.0005)
    hil_bench.assert_cycle_time("LCU_Diag", 0.100, jitter=0.0005)
    hil_bench.assert_cycle_time("LCU_Status", 0.050, jitter=0.011)


@pytest.mark.hil(profile=PROFILE, ecu_cmd=LCU + " --target 0.3")
def test_lcu_open_wire_on_the_pressure_channel_sets_its_dtc_and_stops_the_pump(hil_bench):
    hil_bench.at(0.8, "fault", "p_cyl", "open_wire")          # mid-lift
    hil_bench.run_for(1.3)
    assert hil_bench.history("u.speed_ref").at(0.79) > 500 * RPM     # it was lifting
    hil_bench.assert_within("cmd.speed_ref", lambda w: np.abs(w) < 1e-6, after=0.8,
                            within=0.1, what="speed command 0")
    hil_bench.assert_in_band("cmd.speed_ref", 0.0, 0.0, 0.9, 1.3)
    hil_bench.assert_within("ecu.LCU_Diag.LcuActiveDtc", lambda w: w == PRESS_OPEN_WIRE,
                            after=0.8, within=0.15, what="DTC CylPressOpenWire")
    hil_bench.assert_in_band("ecu.LCU_LiftCmd.LcuState", FAULT, FAULT, 0.9, 1.3)
    assert hil_bench.read("ecu.LCU_Diag.LcuDtcCount")["ecu.LCU_Diag.LcuDtcCount"] == 1
    # its status page 1 shows the pressure it read: the open wire's -1 V, -60 bar
    assert hil_bench.read("ecu.LCU_Status.LcuCylPress")["ecu.LCU_Status.LcuCylPress"] < -50


@pytest.mark.hil(profile=PROFILE, mode="realtime", ecu_cmd=LCU + " --target 0.3")
def test_lcu_in_real_time_lifts_and_keeps_its_command_cycle(hil_bench):
    hil_bench.run_for(1.2)
    hil_bench.assert_reaches("x_fork", 0.05, tol=0.05, by=1.2)      # on its way up
    assert hil_bench.read("ecu.LCU_LiftCmd.LcuState")["ecu.LCU_LiftCmd.LcuState"] == LIFT
    # in real time the receive thread stamps each frame: the ECU's, the bus's and the
    # machine's jitter together; the LCU sends on the bench's ticks, so its mean interval
    # is the bench's clock's (a loaded machine delays single frames, not the mean)
    tm = hil_bench.frame_timing("LCU_LiftCmd")
    assert tm["cycle_ms"] == 20 and tm["accepted"] >= 40
    assert abs(tm["interval_mean_ms"] - 20.0) < 1.0
