"""The paced loop: absolute deadlines on the monotonic clock, sleep then spin, timing stats.

Deadline k is ``t0 + k * P`` (integer nanoseconds, ``P`` the wall period), computed from k
every cycle, never accumulated, so the schedule cannot drift. Waiting sleeps until
``spin_ns`` before the deadline (the OS wakes us somewhat late), then spins on
``time.monotonic_ns``. A cycle that ends after the next deadline is an *overrun*; the loop
then starts the next cycle at once (it catches up; simulated time never skips a cycle). If
it falls more than ``max_behind`` periods behind (the process was stopped, say) it
re-anchors ``t0`` and counts it.

Modes:
- ``realtime``: P = period.
- ``scaled``: P = period / scale (scale 0.5 = half speed, 2 = twice as fast as real time).
- ``fast``: no waiting at all (lockstep: the caller waits for its peer instead).

Where the OS permits, :func:`realtime_setup` asks for SCHED_FIFO, CPU affinity and
mlockall; each is reported applied or not with the reason.

Periodic interruptions take the loop's CPU away at fixed points of the monotonic clock: the
kernel's tick (CONFIG_HZ) and, on a virtual machine, the hypervisor's timer.
:func:`find_interruptions` finds them, with their rates and costs, by spinning on the clock
for 100 ms on the loop's CPU; the bridge reports them, since they tell whether a machine can
hold a 1 kHz loop. The deadlines are not placed around them: measured, that does not lower
the TET tail (docs/runtime.md; the figures in docs/benchmarks.md).

The garbage collector is kept out of the cycle: ``gc.freeze()`` after start-up,
``gc.disable()``, and a young-generation collection only in the slack after a cycle's work
when enough time remains.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import threading
import time
from fractions import Fraction

import numpy as np

MODES = ("realtime", "fast", "scaled")

# rates looked for by find_interruptions: the kernel's CONFIG_HZ (100, 250, 300, 1000) and
# other common timer rates (a hypervisor's, say; here one at 100 Hz takes ~100 us)
SOURCE_HZ = (1000, 500, 300, 250, 200, 100)


# the process's other threads (the control server's, the live page's, ...) under SCHED_FIFO
# at the lowest real-time priority: see raise_other_threads
OTHER_THREADS_PRIORITY = 1


def raise_other_threads(priority: int = OTHER_THREADS_PRIORITY) -> dict:
    """Put the process's threads other than the caller under SCHED_FIFO at ``priority``.

    Why: every Python thread shares the GIL with the loop. A thread under the normal class
    that wants the GIL makes the loop hand it over (after the switch interval) and wait
    until that thread has taken it; on a busy machine the normal class may leave that
    thread waiting for a CPU for tens of milliseconds, and the loop waits with it (a
    priority inversion: seen as 80-100 ms cycles, a few a minute, with the other core
    loaded). Under SCHED_FIFO, even at priority 1, such a thread runs as soon as it is
    woken: no normal process delays it, and the loop (priority 50) still preempts it.
    Threads created later by the loop inherit the loop's class. Returns the count raised and
    the count refused."""
    me = threading.get_native_id()
    raised, refused = 0, 0
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError as e:
        return {"applied": False, "why": e.strerror}
    for tid in tids:
        if tid == me:
            continue
        try:
            if os.sched_getscheduler(tid) != os.SCHED_FIFO:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            raised += 1
        except OSError:
            refused += 1
    return {"applied": refused == 0, "priority": priority, "threads": raised, "refused": refused}


def realtime_setup(priority: int = 50, cpu: int | None = -1, mlock: bool = True) -> dict:
    """Try SCHED_FIFO, CPU affinity and mlockall; report each as applied or not, and why."""
    rep: dict = {}
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        rep["sched_fifo"] = {"applied": True, "priority": priority}
    except (OSError, AttributeError) as e:
        rep["sched_fifo"] = {"applied": False, "why": getattr(e, "strerror", None) or str(e)}
    if rep["sched_fifo"]["applied"]:
        rep["other_threads"] = raise_other_threads(OTHER_THREADS_PRIORITY)
    if cpu is not None:
        try:
            cpus = sorted(os.sched_getaffinity(0))
            target = cpus[cpu] if -len(cpus) <= cpu < len(cpus) else cpu
            os.sched_setaffinity(0, {target})
            rep["affinity"] = {"applied": True, "cpu": target}
        except (OSError, AttributeError, IndexError) as e:
            rep["affinity"] = {"applied": False, "why": getattr(e, "strerror", None) or str(e)}
    else:
        rep["affinity"] = {"applied": False, "why": "not requested"}
    if mlock:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            MCL_CURRENT, MCL_FUTURE = 1, 2
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                err = ctypes.get_errno()
                rep["mlockall"] = {"applied": False, "why": os.strerror(err)}
            else:
                rep["mlockall"] = {"applied": True}
        except OSError as e:
            rep["mlockall"] = {"applied": False, "why": str(e)}
    else:
        rep["mlockall"] = {"applied": False, "why": "not requested"}
    return rep


def find_interruptions(clock=time.monotonic_ns, scan_ms: float = 100.0,
                       min_gap_ns: int = 10_000, bin_ns: int = 20_000) -> dict:
    """Periodic interruptions of this CPU, from the clock alone (call it on the loop's CPU).

    Spin reading ``clock`` for ``scan_ms`` and keep every gap between two readings longer
    than ``min_gap_ns``: the CPU was taken away. For each candidate rate in ``SOURCE_HZ``,
    shortest period first, fold the gaps' start times modulo the period P into bins of
    ``bin_ns``; a periodic source puts one gap per period into the same bin (give or take
    one). A best bin (with its neighbours) holding at least 80 % of scan/P gaps is a source:
    its gaps are taken out and the next, longer, period is tried. (A shorter candidate sees
    a source's gaps in one bin too, but expects more of them than there are; a longer one
    would see them in several bins, which is why they are taken out first.)

    Returns ``{"sources": [{"hz", "period_ns", "phase_ns" (times modulo the period),
    "cost_us" (median gap), "n"}], "gaps", "scan_ms"}``; an empty list when there is none.
    """
    end = clock() + int(scan_ms * 1e6)
    starts, lens = [], []
    prev = clock()
    while prev < end:
        now = clock()
        if now - prev > min_gap_ns:
            starts.append(prev)
            lens.append(now - prev)
        prev = now
    t = np.asarray(starts, dtype=np.int64)
    gap = np.asarray(lens, dtype=np.int64)
    left = np.ones(t.size, dtype=bool)
    sources = []
    for hz in sorted(SOURCE_HZ, reverse=True):       # shortest period first
        period = 1_000_000_000 // hz
        expect = int(scan_ms * 1e6 / period)
        if expect < 5 or not left.any():
            continue
        nb = max(3, period // bin_ns)
        bins = ((t % period) * nb // period).astype(np.int64)
        hist = np.bincount(bins[left], minlength=nb)
        win = hist + np.roll(hist, 1) + np.roll(hist, -1)
        b = int(np.argmax(win))
        if win[b] < 0.8 * expect:
            continue
        d = np.abs(bins - b)
        sel = left & ((d <= 1) | (d >= nb - 1))      # the best bin and its neighbours (cyclic)
        ph = t[sel] % period
        ang = np.angle(np.mean(np.exp(2j * np.pi * ph / period)))   # circular mean
        sources.append({"hz": hz, "period_ns": period,
                        "phase_ns": int(round((ang % (2 * np.pi)) / (2 * np.pi) * period)) % period,
                        "cost_us": round(float(np.median(gap[sel])) / 1e3, 1), "n": int(sel.sum())})
        left &= ~sel
    return {"sources": sources, "gaps": int(t.size), "scan_ms": scan_ms}


def realtime_undo(rep: dict) -> None:
    """Back to SCHED_OTHER (so that the process's own shut-down does not starve others)."""
    if rep.get("sched_fifo", {}).get("applied"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


class Pacer:
    """Absolute-deadline pacing. ``wait()`` blocks until the next deadline, returns lateness."""

    def __init__(self, period_ns: int, mode: str = "realtime", scale: float = 1.0,
                 spin_ns: int = 150_000, max_behind: int = 1000, clock=time.monotonic_ns):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if period_ns <= 0:
            raise ValueError("period must be > 0")
        if mode == "scaled" and not scale > 0:
            raise ValueError("scale must be > 0")
        self.period_ns = int(period_ns)
        self.mode = mode
        self.scale = float(scale) if mode == "scaled" else 1.0
        self.spin_ns = int(spin_ns)
        self.max_behind = int(max_behind)
        self.clock = clock
        self.k = 0                 # index of the next cycle
        self.t0 = 0
        self.reanchors = 0
        # wall period as an exact fraction num/den of ns, so that deadline(k) is exact
        if self.mode == "scaled":
            f = Fraction(self.period_ns) / Fraction(self.scale).limit_denominator(10**6)
            self._num, self._den = f.numerator, f.denominator
        else:
            self._num, self._den = self.period_ns, 1

    @property
    def wall_period_ns(self) -> float:
        return self._num / self._den

    def start(self) -> None:
        self.t0 = self.clock()
        self.k = 0

    def deadline(self, k: int) -> int:
        return self.t0 + (k * self._num) // self._den

    def sim_time_ns(self, k: int | None = None) -> int:
        return (self.k if k is None else k) * self.period_ns

    def wait(self) -> int:
        """Wait for deadline k (then k += 1). Returns the lateness in ns (0 in fast mode)."""
        k = self.k
        self.k = k + 1
        if self.mode == "fast":
            return 0
        dl = self.deadline(k)
        now = self.clock()
        if now < dl:
            rest = dl - now - self.spin_ns
            if rest > 0:
                time.sleep(rest * 1e-9)
            while True:
                now = self.clock()
                if now >= dl:
                    break
        late = now - dl
        if late > self.max_behind * self.wall_period_ns:
            # far behind (stopped, suspended): start a new schedule from here
            self.t0 = now - (k * self._num) // self._den
            self.reanchors += 1
        return late


def rt_share_limit(path: str = "/proc/sys/kernel") -> float | None:
    """The kernel's real-time throttling limit as a share of a CPU
    (``sched_rt_runtime_us / sched_rt_period_us``, 0.95 by default); None when it is off
    (runtime -1) or unreadable."""
    try:
        runtime = int(open(f"{path}/sched_rt_runtime_us").read())
        period = int(open(f"{path}/sched_rt_period_us").read())
    except (OSError, ValueError):
        return None
    return None if runtime < 0 or period <= 0 else runtime / period


class SpinBudget:
    """Keeps the real-time threads' share of their CPU under the kernel's throttling limit by
    shortening the pacer's spin.

    Why: a SCHED_FIFO thread that spins burns CPU, and once the real-time threads of a CPU
    have used more than ``sched_rt_runtime_us`` of a ``sched_rt_period_us`` window (95 % of
    1 s by default) the kernel stops them all for the rest of the window: a stall of up to
    50 ms, once a second, far worse than any wake-up the spin protects against. The loop's
    own work (TET), the bus I/O threads' and the spin add up; with a heavier cycle (a live
    view, a log) the spin is what gives way.

    Every ``every`` cycles, the CPU time of the loop thread (its spin included) and of the
    ``threads`` given (their thread CPU clocks) over the window is taken as a share of the
    window's wall time. Above ``target`` (the limit less ``margin``), the spin is shortened by
    the excess; below ``target - margin`` it is lengthened by half the room, never beyond
    the configured spin. ``update`` returns the spin to use (ns)."""

    def __init__(self, spin_ns: int, threads=(), limit: float | None = None,
                 margin: float = 0.15, every: int = 250, clock=time.monotonic_ns, cpu=None):
        self.max_spin_ns = int(spin_ns)
        self.spin_ns = int(spin_ns)
        self.limit = limit
        self.target = None if limit is None else limit - margin
        self.margin = margin
        self.every = int(every)
        self.clock = clock
        self._clocks = []
        for t in threads:
            try:
                self._clocks.append(time.pthread_getcpuclockid(t.ident))
            except (OSError, AttributeError, TypeError):
                pass
        self._cpu_fn = cpu or self._cpu       # CPU time used so far [ns] (a test gives its own)
        # the windows' shares, for the summary: their largest, sum and count (no list that
        # grows in the cycle)
        self.share_max: float | None = None
        self._share_sum, self._windows = 0.0, 0
        self.min_spin_ns = self.spin_ns
        self._t0 = self._cpu0 = None

    def _cpu(self) -> int:
        n = time.thread_time_ns()
        for c in self._clocks:
            try:
                n += time.clock_gettime_ns(c)
            except OSError:
                pass
        return n

    def start(self) -> None:
        self._t0, self._cpu0 = self.clock(), self._cpu_fn()

    def update(self, k: int) -> int:
        if self.target is None or self._t0 is None or (k + 1) % self.every:
            return self.spin_ns
        t, cpu = self.clock(), self._cpu_fn()
        wall, used = t - self._t0, cpu - self._cpu0
        self._t0, self._cpu0 = t, cpu
        if wall <= 0:
            return self.spin_ns
        share = used / wall
        self.share_max = share if self.share_max is None else max(self.share_max, share)
        self._share_sum += share
        self._windows += 1
        if share > self.target:
            cut = int((share - self.target) * wall / self.every) + 1     # ns a cycle
            self.spin_ns = max(0, self.spin_ns - cut)
        elif share < self.target - self.margin and self.spin_ns < self.max_spin_ns:
            room = int((self.target - share) * wall / self.every)
            self.spin_ns = min(self.max_spin_ns, self.spin_ns + room // 2)
        self.min_spin_ns = min(self.min_spin_ns, self.spin_ns)
        return self.spin_ns

    def report(self) -> dict:
        n = self._windows
        return {"rt_limit": self.limit, "target": self.target,
                "spin_us_configured": self.max_spin_ns / 1e3, "spin_us_end": self.spin_ns / 1e3,
                "spin_us_min": self.min_spin_ns / 1e3,
                "share_max": round(self.share_max, 3) if n else None,
                "share_mean": round(self._share_sum / n, 3) if n else None}


WINDOW_CYCLES = 60_000        # the lateness by window, in the summary: 60 s at 1 kHz


class LoopStats:
    """Per-cycle figures in preallocated arrays (no allocation in the cycle).

    The arrays are a ring of the last ``capacity`` cycles; the bridge sizes it to hold the
    whole run when the run's length is known (``--duration``), so that the summary can also
    say how the lateness tail moved from window to window (a soak). Nothing of that is
    computed in the cycle."""

    def __init__(self, capacity: int, period_ns: int):
        self.period_ns = period_ns
        self.capacity = max(1, int(capacity))
        self.tet = np.zeros(self.capacity, dtype=np.int64)
        self.late = np.zeros(self.capacity, dtype=np.int64)
        self.out = np.zeros(self.capacity, dtype=np.int64)   # cycle start -> last frame sent
        self.n = 0
        self.n_out = 0
        self.overruns = 0
        self.frames_in = 0
        self.frames_out = 0
        self.rejected: dict[str, int] = {}
        self.gc_collections = 0

    def record(self, tet_ns: int, late_ns: int, overrun: bool) -> None:
        i = self.n % self.capacity
        self.tet[i] = tet_ns
        self.late[i] = late_ns
        self.n += 1
        if overrun:
            self.overruns += 1

    def record_out(self, ns: int) -> None:
        """Output latency of one cycle: from its start until its last sensor frame was
        handed to the bus (in the cycle, or by the transmit thread after it)."""
        self.out[self.n_out % self.capacity] = ns
        self.n_out += 1

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def window_summary(self, window_cycles: int = WINDOW_CYCLES) -> list[dict]:
        """Lateness p99 / p99.9 / max per window of ``window_cycles`` cycles (the last one
        partial), over the cycles the ring still holds from the start of the run."""
        n = min(self.n, self.capacity)
        out = []
        for first in range(0, n, window_cycles):
            w = self.late[first:min(n, first + window_cycles)] / 1e3
            p99, p999 = np.percentile(w, [99, 99.9])
            out.append({"first_cycle": first, "cycles": int(len(w)),
                        "lateness_p99_us": round(float(p99), 2),
                        "lateness_p999_us": round(float(p999), 2),
                        "lateness_max_us": round(float(w.max()), 2)})
        return out

    def summary(self) -> dict:
        m = min(self.n, self.capacity)
        out = {"cycles": self.n, "overruns": self.overruns, "frames_in": self.frames_in,
               "frames_out": self.frames_out, "rejected": dict(self.rejected),
               "gc_collections": self.gc_collections, "period_us": self.period_ns / 1e3}
        if self.n <= self.capacity:
            out["lateness_windows"] = self.window_summary()
        if m:
            tet = self.tet[:m] / 1e3
            late = self.late[:m] / 1e3
            for name, arr in (("tet", tet), ("lateness", late)):
                p50, p99, p999 = np.percentile(arr, [50, 99, 99.9])
                out[f"{name}_p50_us"] = round(float(p50), 2)
                out[f"{name}_p99_us"] = round(float(p99), 2)
                out[f"{name}_p999_us"] = round(float(p999), 2)
                out[f"{name}_max_us"] = round(float(arr.max()), 2)
            out["tet_p99_frac"] = round(out["tet_p99_us"] / (self.period_ns / 1e3), 4)
            out["tet_mean_us"] = round(float(tet.mean()), 2)
            if self.n <= self.capacity:      # the worst cycles, by index (diagnostics)
                for name, arr in (("tet", tet), ("lateness", late)):
                    idx = np.argsort(arr)[-5:][::-1]
                    out[f"{name}_worst"] = [[int(i), round(float(arr[i]), 1)] for i in idx]
        mo = min(self.n_out, self.capacity)
        if mo:
            o = self.out[:mo] / 1e3
            p50, p99, p999 = np.percentile(o, [50, 99, 99.9])
            out.update({"output_latency_p50_us": round(float(p50), 2),
                        "output_latency_p99_us": round(float(p99), 2),
                        "output_latency_p999_us": round(float(p999), 2),
                        "output_latency_max_us": round(float(o.max()), 2)})
        return out


class GcGuard:
    """Keep the collector out of the cycle: freeze start-up objects, disable automatic
    collection, and collect the young generation only in a cycle's slack."""

    def __init__(self, every: int = 1000, min_slack_ns: int = 400_000):
        self.every = every
        self.min_slack_ns = min_slack_ns
        self._was_enabled = gc.isenabled()
        self.collections = 0
        self._pending = False

    def __enter__(self):
        gc.collect()
        gc.freeze()
        gc.disable()
        return self

    def maybe_collect(self, k: int, slack_ns: int | None) -> None:
        """Call after a cycle's work; ``slack_ns`` None means fast mode (always collect)."""
        if k % self.every == 0:
            self._pending = True
        if not self._pending or (slack_ns is not None and slack_ns < self.min_slack_ns):
            return
        gc.collect(0)
        self._pending = False
        self.collections += 1

    def __exit__(self, *exc):
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        return False
