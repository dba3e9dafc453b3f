"""The bridge's bus I/O between cycles: a receive thread and a transmit thread.

On a dSPACE board the model task writes its CAN frames into the CAN controller's transmit
mailboxes and reads the newest received frames from its receive buffer; the controller
itself puts frames on the wire and takes them off it, outside the task's execution time.
:class:`BusIO` is that controller for a python-can bus:

- the receive thread blocks in ``bus.recv`` and appends every frame to ``rx`` (a deque),
  except the bridge's own sensor frames that a loopback bus echoes (udp_multicast), which
  it only counts (:class:`OwnFrames`: a frame with a sensor id that this bridge did not
  send is another bench's and goes to ``rx``); the cycle takes them all at its start and checks them itself (E2E,
  ranges); a frame the ECU sends (hil.runtime.ecu_frames) is stamped and decoded, every
  signal in the DBC's units, here before it goes to ``rx``, so the cycle only applies it;
- the cycle hands its encoded sensor frames to ``submit``; the transmit thread builds the
  ``can.Message`` objects and sends them, and books per batch when the last frame was
  handed to the kernel (``done``), which the cycle reads back for its counters and log. A
  send that blocks holds up this thread, not the loop (beyond ``MAX_BACKLOG`` cycles the
  frames are lost and counted, as with a full transmit queue).

Both threads inherit the loop thread's scheduling class and CPU (they are started after
:func:`hil.runtime.loop.realtime_setup`), so on one pinned CPU under SCHED_FIFO the transmit thread
runs while the loop thread sleeps. The receive thread runs one priority higher, so that a
command arriving while the loop thread spins towards its deadline still reaches ``rx``
before it: it preempts the spin and takes the GIL within the switch interval the bridge
sets (``hil.runtime.bridge.SWITCH_INTERVAL_S``); a frame that arrives later than that is taken at
the next cycle. (It can preempt a cycle in the same way; commands arrive early in a period,
when the ECU has answered the sensor frames, and a cycle takes about a twentieth of it.)
Their own CPU time is counted (``rx_cpu_ns``, ``tx_cpu_ns``) and reported beside the loop's
TET, so that moving the bus work out of the cycle is visible, not hidden.

One thread sends and one receives, never two of either: python-can's own ThreadSafeBus
makes the same assumption of its interfaces (send and receive may run at the same time;
it locks only two senders or two receivers against each other).

Only the loop thread touches the bridge's counters, the logger and its events; bus events
raised in these threads (a failed bus) are queued and replayed by the loop thread.
"""

from __future__ import annotations

import collections
import os
import queue
import threading
import time

import can


class OwnFrames:
    """The bridge's own sensor frames sent lately, to tell the bus's echo of them (a
    loopback bus such as udp_multicast delivers every frame to every member, the sender
    included) from another sender's frames with the same ids: a second bench on the bus.

    The sending side books each payload *before* the frame goes to the bus (``book``, a
    set's own ``add``: no Python call on the per-cycle path), the receiving side asks
    whether a frame with a sensor id carries one of them (``is_own``). The loop calls
    ``turn`` once a cycle; two generations of ``GENERATION_CYCLES`` cycles are kept, so a
    payload counts as this bridge's for 0.5 to 1 s at 1 kHz (an echo comes back within a
    millisecond; a receive thread held up longer than that has bigger problems).

    The key is the frame's id and payload. Every frame that differs from what this bridge
    sent in that window counts; one equal to it passes for an echo. The bench tick in the trigger
    frame makes that rare, with one exception: two benches that run the same plant from the
    same state send the same frames at the same tick, so a bench started less than the
    window after this one is seen by this one only once their plants part (the later bench
    sees the earlier one at once: those ticks are ahead of its own).
    """

    GENERATION_CYCLES = 500

    __slots__ = ("ids", "_cur", "_old", "_n")

    def __init__(self, ids=()):
        self.ids = frozenset(ids)
        self._cur: set = set()
        self._old: set = set()
        self._n = 0

    @property
    def book(self):
        """``book((frame_id, payload))``: this bridge is sending that frame (``payload``
        bytes). Fetch it once per cycle (or batch): after ``turn`` it books into the new
        generation."""
        return self._cur.add

    def turn(self) -> None:
        """Count a cycle; start a new generation every ``GENERATION_CYCLES`` (the loop)."""
        self._n += 1
        if self._n >= self.GENERATION_CYCLES:
            self._n = 0
            # the receive thread may look meanwhile: old first, then cur, so that a payload
            # is always in one of them (attribute stores are atomic under the GIL)
            self._old = self._cur
            self._cur = set()

    def is_own(self, frame_id: int, data) -> bool:
        key = (frame_id, bytes(data))
        return key in self._cur or key in self._old


class BusIO:
    """Receive and transmit threads around one :class:`hil.runtime.bus.ManagedBus`."""

    RX_TIMEOUT_S = 0.05     # the receive thread looks at its stop flag this often
    DOWN_SLEEP_S = 0.01     # bus down (being reopened by the loop): wait this long
    # cycles' frames waiting for the transmit thread (1 s at 1 kHz). After a host stall the
    # loop catches up without sleeping, so the transmit thread (same CPU) waits; this must
    # hold a long catch-up, which then goes out as one burst, as it would from the cycle.
    MAX_BACKLOG = 1000

    @property
    def threads(self) -> list:
        """The running I/O threads (their CPU clocks are read by hil.runtime.loop.SpinBudget)."""
        return list(self._threads)

    def __init__(self, mbus, own: OwnFrames | None = None, ecu=None):
        self.mbus = mbus
        self.ecu = ecu                   # hil.runtime.ecu_frames.EcuFrames: read on arrival
        self.own = own if own is not None else OwnFrames()  # the bridge's own sensor frames
        self.rx: collections.deque = collections.deque()
        self.done: collections.deque = collections.deque()
        self._tx: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.rx_frames = 0
        self.echo_frames = 0             # own frames looped back by the bus: counted, not queued
        self.rx_priority = None          # SCHED_FIFO priority of the receive thread, if raised
        self.rx_cpu_ns = 0
        self.tx_frames = 0
        self.tx_cpu_ns = 0
        self.submitted = 0               # batches handed over by the loop
        self.completed = 0               # batches the transmit thread has finished
        self.tx_backlog_lost = 0         # frames not queued because the backlog was full

    # ---- loop side ---------------------------------------------------------------------
    def start(self) -> None:
        for name, fn in (("hil-rx", self._rx_loop), ("hil-tx", self._tx_loop)):
            t = threading.Thread(target=fn, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def submit(self, k: int, t_start_ns: int, frames: list) -> None:
        """Hand one cycle's frames over: a list of ``(frame_id, extended, payload, tag)``;
        ``extended`` may be a pair ``(extended, fd)`` for a CAN FD frame (sent with the
        bit-rate switch).

        A transmit path that does not keep up (a send that blocks: a saturated or bus-off
        controller) never stalls the loop: beyond ``MAX_BACKLOG`` waiting cycles a cycle's
        frames are lost at once, as a full transmit queue loses them, and counted."""
        if self.submitted - self.completed >= self.MAX_BACKLOG:
            self.tx_backlog_lost += len(frames)
            self.done.append((k, t_start_ns, None, frames, [False] * len(frames)))
            return
        self.submitted += 1
        self._tx.put((k, t_start_ns, frames))

    def stop(self, timeout: float = 2.0) -> None:
        """Send what is queued, then end both threads."""
        self._tx.put(None)
        self._stop.set()
        for t in self._threads:
            t.join(timeout)
        self._threads = []

    # ---- the threads -------------------------------------------------------------------
    def _raise_priority(self) -> None:
        """Run this (receive) thread one SCHED_FIFO priority above the loop thread."""
        try:
            if os.sched_getscheduler(0) != os.SCHED_FIFO:
                return
            prio = min(os.sched_getparam(0).sched_priority + 1,
                       os.sched_get_priority_max(os.SCHED_FIFO))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            self.rx_priority = prio
        except (OSError, AttributeError):
            pass

    def _rx_loop(self) -> None:
        self._raise_priority()
        mbus, rx, stop = self.mbus, self.rx, self._stop
        own, is_own = self.own.ids, self.own.is_own
        ecu_ids = self.ecu.ids if self.ecu is not None else frozenset()
        take = self.ecu.take if self.ecu is not None else None
        cpu = time.thread_time_ns
        while not stop.is_set():
            m = mbus.recv(self.RX_TIMEOUT_S)
            if m is None:
                if not mbus.up:
                    time.sleep(self.DOWN_SLEEP_S)
                continue
            self.rx_frames += 1
            if m.arbitration_id in own and not m.is_error_frame and is_own(m.arbitration_id, m.data):
                self.echo_frames += 1
                continue
            if m.arbitration_id in ecu_ids:
                take(m)                 # an ECU frame: stamped and decoded here, not in the cycle
            rx.append(m)                # (a sensor id this bridge did not send goes on too:
                                        # the cycle counts it as another bench's)
        self.rx_cpu_ns = cpu()          # the thread's whole CPU time, recv calls included

    def _tx_loop(self) -> None:
        mbus, done, get, own = self.mbus, self.done, self._tx.get, self.own
        cpu = time.thread_time_ns
        clock = time.monotonic_ns
        while True:
            item = get()
            if item is None:
                break
            k, t_start, frames = item
            book = own.book
            oks = []
            for fid, ext, payload, _tag in frames:
                fd = False
                if type(ext) is tuple:
                    ext, fd = ext
                msg = can.Message(arbitration_id=fid, data=payload, is_extended_id=ext,
                                  is_fd=fd, bitrate_switch=fd)
                book((fid, payload))    # before the send: the echo may come back at once
                oks.append(mbus.send(msg))
            done.append((k, t_start, clock(), frames, oks))
            self.tx_frames += len(frames)
            self.completed += 1
        self.tx_cpu_ns = cpu()          # the thread's whole CPU time
