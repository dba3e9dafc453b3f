"""The loop's other threads under SCHED_FIFO (hil.runtime.loop.raise_other_threads): a thread
under the normal class that wants the GIL can keep the real-time loop waiting for as long as
a busy machine leaves it without a CPU (a priority inversion). realtime_setup puts every
other thread of the process at real-time priority 1 once the loop's own SCHED_FIFO is in."""

import os
import threading

from hil.runtime.loop import OTHER_THREADS_PRIORITY, raise_other_threads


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
