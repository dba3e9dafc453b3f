"""The stand-in ECU's fault memory: one DTC per transducer channel and fault class, with the
ISO 14229-1 status bits, a counter debounce and a snapshot record (docs/diagnostics.md).

Each bench tick the controller hands every DTC's test result (:func:`channel_results`:
failed, passed, or not tested); :meth:`DtcMemory.evaluate` debounces and sets the bits:

- ``fail`` consecutive failed results: testFailed, testFailedThisOperationCycle, pendingDTC,
  testFailedSinceLastClear set; the test completed (the two testNotCompleted bits clear);
  the snapshot record (the channel's DIDs, as they read) is taken at the first failure since
  the last clear.
- testFailed held for ``confirm``: confirmedDTC. It stays until a clear (no aging).
- ``pass`` consecutive passed results: testFailed clears; the test completed.
- a new operation cycle (ECUReset): testFailedThisOperationCycle clears and
  testNotCompletedThisOperationCycle sets; pendingDTC clears when the cycle that ended had
  completed the test without a failure.
- ClearDiagnosticInformation: status 0x50 (both testNotCompleted bits), counters and
  snapshot dropped; a fault still there sets it again after the debounce.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.contract.diagnostics import Description, Dtc

TF, TFTOC, PDTC, CDTC, TNCSLC, TFSLC, TNCTOC, WIR = (1 << i for i in range(8))
STATUS_BITS = {"testFailed": TF, "testFailedThisOperationCycle": TFTOC, "pendingDTC": PDTC,
               "confirmedDTC": CDTC, "testNotCompletedSinceLastClear": TNCSLC,
               "testFailedSinceLastClear": TFSLC, "testNotCompletedThisOperationCycle": TNCTOC,
               "warningIndicatorRequested": WIR}
AVAILABILITY = 0x7F         # the bits this server supports: all but warningIndicatorRequested
CLEARED = TNCSLC | TNCTOC


@dataclass
class DtcState:
    dtc: Dtc
    status: int = CLEARED
    fails: int = 0                  # consecutive failed results
    passes: int = 0                 # consecutive passed results
    failed_at: int | None = None    # the tick testFailed set
    completed_this_cycle: bool = False
    snapshot: list[tuple[int, bytes]] | None = None     # [(DID, data)] at the first failure
    occurrences: int = 0


@dataclass
class DtcMemory:
    description: Description
    period_s: float                 # a tick k's length
    states: dict[int, DtcState] = field(default_factory=dict)
    every: int = 1                  # ticks between two evaluations (the tick frame's cycle)

    def __post_init__(self):
        d = self.description
        # fail and pass count results (one an evaluation), confirm counts ticks
        self.n_fail = max(1, round(d.fail_s / (self.period_s * self.every)))
        self.n_pass = max(1, round(d.pass_s / (self.period_s * self.every)))
        self.n_confirm = max(0, round(d.confirm_s / self.period_s))
        self.states = {x.number: DtcState(x) for x in d.dtcs.values()}
        # (channel, fault) -> state, for the controller's results
        self.by_test = {(s.dtc.channel, s.dtc.fault): s for s in self.states.values()}
        self.channels = sorted({s.dtc.channel for s in self.states.values()})
        # every test the last tick ran passed, long enough that another such tick changes
        # nothing: the controller may skip it (the CPU per tick when nothing is wrong)
        self.settled = False

    def evaluate(self, k: int, results: dict, snapshot) -> None:
        """One tick's results ``{(channel, fault): True failed | False passed}`` (a test not
        in it was not run). ``snapshot(channel)`` gives the snapshot record's DIDs."""
        for key, failed in results.items():
            s = self.by_test.get(key)
            if s is None:
                continue
            if failed:
                s.passes = 0
                s.fails += 1
                if s.fails >= self.n_fail:
                    if not s.status & TF:
                        s.status |= TF | TFTOC | PDTC | TFSLC
                        s.failed_at = k
                        s.occurrences += 1
                        if s.snapshot is None:
                            s.snapshot = snapshot(s.dtc.channel)
                    s.status &= ~(TNCSLC | TNCTOC)
                    s.completed_this_cycle = True
                    if k - s.failed_at >= self.n_confirm:
                        s.status |= CDTC
            else:
                s.fails = 0
                s.passes += 1
                if s.passes >= self.n_pass:
                    s.status &= ~(TF | TNCSLC | TNCTOC)
                    s.failed_at = None
                    s.completed_this_cycle = True
        self.settled = all(not failed and key in self.by_test
                           and self.by_test[key].passes >= self.n_pass
                           for key, failed in results.items() if key in self.by_test)

    def by_mask(self, mask: int) -> list[tuple[int, int]]:
        """``[(number, status)]`` of every DTC whose status has a bit of ``mask``, in number
        order (ISO 14229-1: status & mask != 0)."""
        m = mask & AVAILABILITY
        return [(n, s.status & AVAILABILITY) for n, s in sorted(self.states.items())
                if s.status & m]

    def clear(self, group: int) -> bool:
        """Clear all (0xFFFFFF) or one DTC; False when ``group`` is neither."""
        if group == 0xFFFFFF:
            targets = list(self.states.values())
        elif group in self.states:
            targets = [self.states[group]]
        else:
            return False
        for s in targets:
            s.status, s.fails, s.passes, s.failed_at = CLEARED, 0, 0, None
            s.snapshot, s.occurrences, s.completed_this_cycle = None, 0, False
        self.settled = False
        return True

    def new_operation_cycle(self) -> None:
        for s in self.states.values():
            if s.completed_this_cycle and not s.status & TFTOC:
                s.status &= ~PDTC
            s.status = (s.status & ~TFTOC) | TNCTOC
            s.completed_this_cycle = False
        self.settled = False

    def status_of(self, name: str) -> int:
        return self.states[self.description.dtcs[name].number].status


def channel_results(ch, volts, code, stale: bool) -> dict:
    """The fault classes' results of one channel this tick: ``{fault: failed}``. ``ch`` the
    channel (drivers.channel), ``volts`` what its input read (None: the contract carries
    the value in SI, the channel's detection is not applied), ``code`` its detection's code (None: good),
    ``stale`` its frame missing. A stale channel's wire tests are not run (no new reading).
    A channel carried as a value (``volts`` None) has ``signal_error`` instead: ``code``
    ``"signal_error"`` when it holds the contract's failed-channel value.
    ``short``: the reading at the input's top rail (one ADC count below the top or above: the
    input is driven to the supply); ``out_of_range``: over or under the sensor's span
    otherwise."""
    if stale:
        return {"stale": True}
    out = {"stale": False}
    if volts is None:       # carried as a value: the sender's failed-channel value or not
        out["signal_error"] = code == "signal_error"
        return out
    short = code == "over_range" and volts >= ch.adc_max - 1.5 * ch.volts_per_count
    out["open_wire"] = code == "open_wire"
    out["short"] = short
    out["out_of_range"] = code == "over_range" and not short
    return out
