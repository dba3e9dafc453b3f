"""The paced loop: absolute deadlines that cannot drift, modes, stats; and the bridge's
loop run end to end in lockstep against an ECU thread over a real python-can bus."""

from __future__ import annotations

import dataclasses

import threading
import uuid

import can
import numpy as np
import pytest

from hil.contract import e2e
from hil.runtime.bridge import Bridge
from hil.runtime.spec import RunSpec
from hil.runtime.bus import BusConfig, ManagedBus
from hil.errors import HilError
from hil.runtime.loop import LoopStats, Pacer, find_interruptions

import bridge_tiny


def test_fast_mode_deadlines_do_not_drift_over_1e5_cycles():
    p = Pacer(1_000_000, mode="fast")
    p.start()
    t0 = p.t0
    n = 100_000
    for _ in range(n):
        assert p.wait() == 0
    assert p.k == n
    assert p.sim_time_ns() == n * 1_000_000              # exactly 100 s, no rounding drift
    assert p.deadline(n) == t0 + n * 1_000_000
    # the schedule is computed from k, so deadline k is the same however it is reached
    assert all(p.deadline(k) - p.deadline(k - 1) == 1_000_000 for k in range(1, n + 1, 997))


@pytest.mark.parametrize("scale,period_ns", [(0.5, 1_000_000), (3.0, 1_000_000), (1.0, 250_000), (7.0, 333_333)])
def test_scaled_deadlines_are_exact(scale, period_ns):
    p = Pacer(period_ns, mode="scaled", scale=scale)
    p.t0 = 10**12
    n = 100_000
    # deadline n is t0 + n * P / scale to the nanosecond, with no accumulated error
    assert abs(p.deadline(n) - (p.t0 + n * period_ns / scale)) < 1.0
    steps = np.diff([p.deadline(k) for k in range(0, n + 1, 1000)])
    assert steps.max() - steps.min() <= 1


def test_realtime_pacer_waits_on_a_given_clock():
    # a clock we drive ourselves: wait() spins until it passes the deadline, reports lateness
    now = [0]

    def clock():
        now[0] += 400_000            # each reading advances 0.4 ms
        return now[0]
    p = Pacer(1_000_000, mode="realtime", spin_ns=10**9, clock=clock)   # spin only
    p.start()                        # t0 = 0.4 ms
    late = p.wait()                  # deadline 0 = t0: already there
    assert p.k == 1 and late == 400_000
    late = p.wait()                  # deadline 1 = 1.4 ms; readings 1.2, 1.6 -> 0.2 ms late
    assert late == 200_000


def test_loop_stats_percentiles_and_overruns():
    st = LoopStats(1000, 1_000_000)
    for i in range(1000):
        st.record(tet_ns=50_000 + i, late_ns=i * 10, overrun=(i % 100 == 0))
    s = st.summary()
    assert s["cycles"] == 1000 and s["overruns"] == 10
    assert s["lateness_max_us"] == pytest.approx(9.99)
    assert s["tet_p50_us"] == pytest.approx(50.4995, abs=1e-3)
    assert s["tet_p99_frac"] == pytest.approx(s["tet_p99_us"] / 1000.0, abs=1e-4)


def test_bridge_lockstep_against_ecu_thread():
    """The bridge's own loop in --fast mode over a python-can virtual bus: every sensor
    frame is answered by one command; no frame lost, none rejected, deterministic result."""
    chan = f"lk-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="fast", realtime_setup=False, trace_every=1), bus)
    cmd, sens = c.frame("T_Cmd"), c.frame("T_Sens")
    stop = threading.Event()
    sent = [0]

    def ecu():
        b = can.Bus(interface="virtual", channel=chan)
        s = e2e.Sender(cmd.frame_id)
        while not stop.is_set():
            m = b.recv(0.05)
            if m is None or m.arbitration_id != sens.frame_id:
                continue
            d = sens.message.decode(m.data)
            w = 100.0 if d["tick"] < 1500 else 0.0
            data = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 1,
                                                 "speed_ref": w}, strict=False))
            b.send(can.Message(arbitration_id=cmd.frame_id, data=s.protect(data), is_extended_id=False))
            sent[0] += 1
        b.shutdown()
    th = threading.Thread(target=ecu, daemon=True)
    th.start()
    try:
        s = br.run(duration_s=2.0)
    finally:
        stop.set()
        th.join(2)
        bus.close()
    assert s["sim_time_s"] == pytest.approx(2.0)
    assert s["timing"]["cycles"] == 2000
    fr = s["frames"]
    assert fr["rejected_total"] == 0 and fr["unknown_ids"] == 0
    # every command reached the bridge, except the answer to the last sensor frame, which
    # may be sent after the loop has ended
    assert sent[0] - 1 <= fr["commands_in"] <= sent[0]
    assert fr["commands_in"] >= 1999
    assert fr["out_by_id"] == {"0x200": 2000, "0x201": 200}
    kinds = [e["kind"] for e in s["events"]]
    assert kinds == ["ecu_connected"]
    # speed 100 rad/s with the valve open for ~1.5 s, tau 0.05 s, g 7e-4 m/rad: ~0.1 m
    x = s["final"]["x_fork"]
    assert 0.09 < x < 0.11


def test_commands_waiting_when_a_stop_request_comes_are_booked_not_lost():
    """A stop request (SIGINT from hil demo once the controller has exited) can come while
    the ECU's last commands wait in the bridge's socket: the bridge takes them after its
    last cycle, checks and counts them (``frames.after_last_cycle``) and applies none. So
    a lockstep run loses no frame, and the demo's and the procs test's exact counts hold."""
    chan = f"st-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="fast", realtime_setup=False), bus)
    cmd = c.frame("T_Cmd")
    ecu = can.Bus(interface="virtual", channel=chan)
    snd = e2e.Sender(cmd.frame_id)

    def send(n):
        for _ in range(n):
            data = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 0,
                                                 "speed_ref": 0.0}, strict=False))
            ecu.send(can.Message(arbitration_id=cmd.frame_id, data=snd.protect(data),
                                 is_extended_id=False))

    def progress(b, k):
        if k == 1000:                     # three commands on the bus, then the stop request
            send(3)
            b.stop_requested = True
    try:
        send(1)
        s = br.run(duration_s=5.0, progress=progress)
    finally:
        ecu.shutdown()
        bus.close()
    fr = s["frames"]
    assert s["timing"]["cycles"] == 1001          # stopped after cycle 1000
    assert fr["after_last_cycle"] == 3
    assert fr["commands_in"] == 4 and fr["rejected_total"] == 0


@pytest.mark.parametrize("bus_io", ["thread", "cycle"])
def test_paced_bridge_delivers_every_frame_in_order(bus_io):
    """The paced loop (scaled x4 real time) with the bus I/O in hil.runtime.busio's threads or in
    the cycle: the ECU thread sees every sensor frame once, in tick order, and the bridge
    counts exactly what it sent; every command arrives, in a cycle or after the last one."""
    chan = f"rt-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    # spin 50 us of the 250 us wall period: the loop sleeps every cycle, so the ECU thread of
    # this same process gets the GIL (a spinning loop holds it for the 5 ms switch interval)
    # (the watchdog is set out of reach: a host stall must not make this a timing test)
    cfg = RunSpec.from_section({**bridge_tiny.BRIDGE, "bus_io": bus_io, "watchdog_cycles": 10**6,
                                     "spin": {"value": 50, "unit": "us", "source": "test"}}, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="scaled", scale=4.0, realtime_setup=False), bus)
    cmd, sens = c.frame("T_Cmd"), c.frame("T_Sens")
    stop = threading.Event()
    ticks, sent, ready = [], [0], threading.Event()

    def ecu():
        b = can.Bus(interface="virtual", channel=chan)
        s = e2e.Sender(cmd.frame_id)
        ready.set()
        while True:                      # until stopped and nothing left to read
            m = b.recv(0.05)
            if m is None and stop.is_set():
                break
            if m is None or m.arbitration_id != sens.frame_id:
                continue
            ticks.append(sens.message.decode(m.data)["tick"])
            data = bytearray(cmd.message.encode({"CRC": 0, "AliveCounter": 0, "valve_open": 1,
                                                 "speed_ref": 50.0}, strict=False))
            b.send(can.Message(arbitration_id=cmd.frame_id, data=s.protect(data), is_extended_id=False))
            sent[0] += 1
        b.shutdown()
    th = threading.Thread(target=ecu, daemon=True)
    th.start()
    ready.wait(2)
    try:
        s = br.run(duration_s=1.0)
        stop.set()
        th.join(5)          # the ECU answers what is still on its way, then stops
        left = 0            # commands that reached the bridge's bus after its last cycle
        while (m := bus.recv(0.0)) is not None:
            left += m.arbitration_id == cmd.frame_id
    finally:
        stop.set()
        th.join(2)
        bus.close()
    assert s["bus_io"]["mode"] == bus_io
    assert s["timing"]["cycles"] == 1000
    fr = s["frames"]
    assert fr["out_by_id"]["0x200"] == 1000 == len(ticks)
    assert ticks == [k & 0xFFFF for k in range(1000)][:len(ticks)]
    assert fr["tx_failed"] == 0 and fr["rejected_total"] == 0
    # no command lost: each was applied by a cycle, or booked after the last one (received
    # before the bridge ended, not applied), or reached the bus after the bridge had ended
    assert fr["commands_in"] + left == sent[0]
    assert fr["commands_valid"] == fr["commands_in"] - 1      # all but the first (resync)
    assert [e["kind"] for e in s["events"]] == ["ecu_connected"]
    # the output latency (cycle start -> last frame handed to the bus) is booked per cycle
    assert s["timing"]["output_latency_p50_us"] > 0
    if bus_io == "thread":
        # what the receive thread took, and what the bridge took from the socket after it
        assert s["bus_io"]["tx_frames"] == fr["out"]
        assert s["bus_io"]["rx_frames"] + fr["after_last_cycle"] >= fr["commands_in"]


def test_bus_failure_in_an_io_thread_is_an_event_of_the_loop_and_the_bus_reopens():
    """The receive thread's recv fails (the python-can bus under it is shut down): the
    failure is booked by the loop thread as an event, the loop reopens the bus and goes on."""
    chan = f"bf-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section(bridge_tiny.BRIDGE, "tiny")
    bus = ManagedBus(BusConfig("virtual", chan, {}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="scaled", scale=4.0, realtime_setup=False), bus)
    threads_seen = set()
    real_event = br.event

    def event(kind, **fields):
        threads_seen.add(threading.current_thread().name)
        real_event(kind, **fields)
    br.event = event
    bus.on_event = lambda kind, **kw: br.event(kind, **kw)

    def progress(b, k):                  # called every 1000 cycles
        if k == 1000:
            b.bus.bus.shutdown()         # under the I/O threads' feet
    try:
        s = br.run(duration_s=2.0, progress=progress)
    finally:
        bus.close()
    kinds = [e["kind"] for e in s["events"]]
    assert "bus_failed" in kinds and "bus_reopened" in kinds
    assert kinds.index("bus_failed") < kinds.index("bus_reopened")
    assert s["bus"]["reopens"] == 1 and s["timing"]["cycles"] == 2000
    # raised in an I/O thread, booked by the loop thread
    assert s["bus_io"]["mode"] == "thread"
    # the profile's 500 us spin is capped at half the 250 us wall period, so the loop sleeps
    assert s["bus_io"]["spin_us"] == 125.0
    assert "hil-rx" in threads_seen or "hil-tx" in threads_seen
    assert all(e["k"] >= 1000 for e in s["events"] if e["kind"].startswith("bus_"))


def test_bus_io_setting_is_checked():
    with pytest.raises(HilError, match=r"^tiny: bridge.bus_io: 'interrupt' must be 'thread' or 'cycle'$"):
        RunSpec.from_section({**bridge_tiny.BRIDGE, "bus_io": "interrupt"}, "tiny")
    assert RunSpec.from_section(bridge_tiny.BRIDGE, "tiny").bus_io == "thread"


class InterruptedClock:
    """A monotonic clock we drive ourselves: each reading advances ``step_ns``; a reading
    that passes an interruption's time jumps by its length, as when the CPU is taken away.
    ``sources``: (period_ns, phase_ns, length_ns); ``extra``: one-off (time_ns, length_ns)."""

    def __init__(self, sources=(), extra=(), step_ns=1000, t0=10**12 + 123_457):
        self.t = t0
        self.step = step_ns
        events = list(extra)
        for period, phase, length in sources:
            first = t0 + (phase - t0) % period
            events += [(first + j * period, length) for j in range(int(0.2e9 // period) + 2)]
        self.events = sorted(events)
        self.i = 0

    def __call__(self):
        self.t += self.step
        while self.i < len(self.events) and self.events[self.i][0] <= self.t:
            self.t += self.events[self.i][1]
            self.i += 1
        return self.t


def _random_gaps(n, seed=3, t0=10**12):
    rng = np.random.default_rng(seed)
    return [(t0 + int(x), int(g)) for x, g in zip(rng.uniform(0, 1e8, n), rng.uniform(11e3, 60e3, n))]


def test_periodic_interruptions_are_found_with_period_phase_and_cost():
    """A 250 Hz tick of 30 us and a 100 Hz interruption of 90 us among 40 one-off gaps: both
    found, with their phases (modulo their periods) and lengths; no false source."""
    clk = InterruptedClock(sources=[(4_000_000, 1_234_500, 30_000), (10_000_000, 7_100_000, 90_000)],
                           extra=_random_gaps(40))
    found = find_interruptions(clock=clk)
    by = {s["hz"]: s for s in found["sources"]}
    assert sorted(by) == [100, 250], found
    # the gap starts at the last reading before the interruption: within one step of it
    assert abs(by[250]["phase_ns"] - 1_234_500) <= 2_000 and abs(by[250]["cost_us"] - 30) <= 2
    assert abs(by[100]["phase_ns"] - 7_100_000) <= 2_000 and abs(by[100]["cost_us"] - 90) <= 2
    assert by[250]["n"] >= 24 and by[100]["n"] >= 9          # 100 ms: 25 ticks, 10 of the other


def test_no_source_in_random_gaps_and_a_1khz_tick_is_not_taken_for_a_slower_one():
    assert find_interruptions(clock=InterruptedClock(extra=_random_gaps(80)))["sources"] == []
    found = find_interruptions(clock=InterruptedClock(sources=[(1_000_000, 400_000, 15_000)]))
    assert [s["hz"] for s in found["sources"]] == [1000]


class StuckSendBus(ManagedBus):
    """A real virtual bus whose send blocks while ``stuck`` is set: what a saturated or
    bus-off CAN controller does to a blocking socketcan send. (No python-can interface
    that runs here blocks on send, so this one waits on an Event before sending.)"""

    def __init__(self, cfg):
        super().__init__(cfg)
        self.stuck = threading.Event()
        self.released = threading.Event()

    def send(self, msg):
        if self.stuck.is_set():
            self.released.wait(10)
        return super().send(msg)


def test_a_blocking_send_holds_up_the_transmit_thread_not_the_loop():
    chan = f"st-{uuid.uuid4().hex[:8]}"
    c = bridge_tiny.contract()
    cfg = RunSpec.from_section({**bridge_tiny.BRIDGE, "watchdog_cycles": 10**6}, "tiny")
    bus = StuckSendBus(BusConfig("virtual", chan, {}, 0))
    bus.open()
    br = Bridge(c, bridge_tiny.plant(), dataclasses.replace(cfg, mode="scaled", scale=4.0, realtime_setup=False), bus)
    peer = can.Bus(interface="virtual", channel=chan)

    def progress(b, k):                  # every 1000 cycles
        if k == 1000:
            bus.stuck.set()              # the transmit path blocks for 2000 cycles
        elif k == 3000:
            bus.released.set()
    try:
        s = br.run(duration_s=4.0, progress=progress)
        got = 0
        while peer.recv(0.0) is not None:
            got += 1
    finally:
        peer.shutdown()
        bus.close()
    io, fr = s["bus_io"], s["frames"]
    assert s["timing"]["cycles"] == 4000             # the loop kept its cycles
    lost = io["tx_backlog_lost"]
    # 2000 cycles of 1.1 frames blocked: all but the MAX_BACKLOG (1000) waiting cycles lost
    assert 1000 <= lost <= 1150
    assert fr["tx_failed"] == lost and fr["out"] + lost == 4400
    assert got == fr["out"]                          # what was counted sent, arrived
