"""The loop's other threads under SCHED_FIFO (hil.runtime.loop.raise_other_threads): a thread
under the normal class that wants the GIL can keep the real-time loop waiting for as long as
a busy machine leaves it without a CPU (a priority inversion). realtime_setup puts every
other thread of the process at real-time priority 1 once the loop's own SCHED_FIFO is in."""

import os
import threading

import pytest

from hil.runtime.loop import OTHER_THREADS_PRIORITY, SpinBudget, raise_other_threads, rt_share_limit


def _with_a_sleeping_thread(fn):
    started, stop = threading.Event(), threading.Event()
    tid = []

    def body():
        tid.append(threading.get_native_id())
        started.set()
        stop.wait(10)

    t = threading.Thread(target=body, daemon=True)
    t.start()
    started.wait(5)
    try:
        return fn(tid[0])
    finally:
        stop.set()
        t.join(5)


def test_other_threads_are_raised_and_the_caller_is_left_alone():
    me = threading.get_native_id()
    mine = os.sched_getscheduler(me)

    def check(tid):
        before = os.sched_getscheduler(tid)
        rep = raise_other_threads()
        try:
            if rep["refused"]:
                # no permission (not root, no CAP_SYS_NICE): reported, nothing changed
                assert rep["applied"] is False
                assert os.sched_getscheduler(tid) == before
            else:
                assert rep["applied"] is True and rep["threads"] >= 1
                assert os.sched_getscheduler(tid) == os.SCHED_FIFO
                assert os.sched_getparam(tid).sched_priority == OTHER_THREADS_PRIORITY == 1
            assert os.sched_getscheduler(me) == mine          # the caller is not touched
        finally:
            for t in os.listdir("/proc/self/task"):
                if int(t) != me:
                    try:
                        os.sched_setscheduler(int(t), os.SCHED_OTHER, os.sched_param(0))
                    except OSError:
                        pass
    _with_a_sleeping_thread(check)


def _budget_run(shares, spin_us=500.0, limit=0.95, every=250, period_ns=1_000_000):
    """SpinBudget over windows of ``every`` cycles whose CPU share is each of ``shares``."""
    t = [0]
    cpu = [0]
    b = SpinBudget(int(spin_us * 1e3), limit=limit, every=every, clock=lambda: t[0],
                   cpu=lambda: cpu[0])
    b.start()
    spins = []
    for share in shares:
        for k in range(every):
            t[0] += period_ns
            cpu[0] += int(share * period_ns)
            spin = b.update(len(spins) * every + k)
        spins.append(spin / 1e3)
    return b, spins


def test_the_spin_gives_way_before_the_kernel_throttles_the_loop():
    # target = 0.95 - 0.15 = 0.80: a window at 0.95 takes 0.15 of the period (150 us) off
    # the spin; one at 0.90 another 100 us; at 0.5 (below target - margin) it grows back by
    # half the room, capped at the configured 500 us
    b, spins = _budget_run([0.95, 0.90, 0.80, 0.5, 0.5, 0.5])
    assert b.target == pytest.approx(0.80)
    assert spins[0] == pytest.approx(500 - 150, abs=0.01)
    assert spins[1] == pytest.approx(350 - 100, abs=0.01)
    assert spins[2] == pytest.approx(250, abs=0.01)           # at the target: left alone
    assert spins[3] == pytest.approx(250 + 150, abs=0.01)     # (0.80 - 0.5) / 2 of 1 ms
    assert spins[4] == spins[5] == 500.0                      # never beyond the configured
    rep = b.report()
    assert rep["spin_us_min"] == pytest.approx(250, abs=0.01)
    # the windows' shares in the summary: the largest and the mean of the six
    assert rep["share_max"] == 0.95 and rep["share_mean"] == pytest.approx(4.15 / 6, abs=1e-3)
    # never below zero
    _, spins = _budget_run([1.0] * 5)
    assert spins[-1] == 0.0


def test_without_a_throttling_limit_the_spin_stays():
    _, spins = _budget_run([1.0, 1.0], limit=None)
    assert spins == [500.0, 500.0]


def test_the_limit_is_read_from_the_kernel(tmp_path):
    (tmp_path / "sched_rt_runtime_us").write_text("950000\n")
    (tmp_path / "sched_rt_period_us").write_text("1000000\n")
    assert rt_share_limit(str(tmp_path)) == 0.95
    (tmp_path / "sched_rt_runtime_us").write_text("-1\n")     # throttling off
    assert rt_share_limit(str(tmp_path)) is None
