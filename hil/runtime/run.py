"""``hil run``: the bridge from a profile, on a bus, with its MCAP log, until the duration
or a signal; the summary on stderr (and as JSON with ``--summary``).

SIGTERM, SIGINT and SIGHUP (the terminal went away) all end the loop after the current
cycle; the log is then finished and the summary printed, as at the end of the duration.
SIGUSR1 prints the summary so far.

``--control PATH`` opens the control socket (hil.runtime.control; ``hil ctl``) beside the
loop: faults, tunable parameters, forced inputs, a paused link and reads, each applied at a
cycle boundary and logged as an event. ``--hold`` (with ``--fast``) starts the lockstep loop
held before cycle 0: it runs only as far as ``advance`` requests say, so a test decides
simulated time exactly.

``--ecu-link PATH`` is the reference controller's side channel (hil.runtime.ecu_link): its
targets become parameters of the control path (``set ecu.NAME``), and the changes it
applied and the input fault it latched are events of the run and its summary's ``ecu``.

``--live [HOST:PORT]`` serves the run live (hil.live: the log's topics over Foxglove's
WebSocket protocol, a page beside it; docs/live.md); the clients' parameter changes and
fault buttons are requests of the same control path (without ``--control``: no socket).

The run fails (``hil: ...``, exit 2, after the summary) when it could not do what it was
asked: another bench was sending this bridge's sensor frames (the bridge stopped), or the
log could not be written to its end (the file holds what was written before). A run in
which the ECU sent a command frame and the bridge accepted none of them (every one rejected:
a wrong E2E data id, another DLC) ends with one line per such frame, its reasons and their
likely causes, and exits 3 (:data:`EXIT_ALL_REJECTED`).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
from contextlib import ExitStack
from pathlib import Path

from hil.config.channels import apply_faults
from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.contract.diag_trace import diag_trace_for
from hil.errors import HilError
from hil.fmu.plant import preflight_line
from hil.io.mcap_log import McapLogger
from hil.live.feed import LiveFeed, Tee, parse_live
from hil.live.guard import TOKEN_ENV, check_origin_text
from hil.live.params import describe as describe_params, to_request
from hil.runtime.bridge import Bridge, BridgePort, all_rejected_lines
from hil.runtime.bus import ManagedBus, bus_config, with_fd
from hil.runtime.control import Control, ControlServer, ControlSocketError
from hil.runtime.ecu_link import BenchLink
from hil.runtime.report import SIMULATED_TIME_NOTE, print_summary
from hil.runtime.playbus import PlayBus
from hil.runtime.restbus import Restbus
from hil.runtime.spec import RunSpec

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
EXIT_ALL_REJECTED = 3       # the ECU sent a command frame of which the bridge accepted none

log = logging.getLogger(__name__)


def open_logger(path: str | None, profile, contract) -> McapLogger | None:
    """The run's McapLogger (started) when a path is given, else None."""
    if not path:
        return None
    lg = McapLogger(path, profile=profile, dbc_text=contract.dbc_text())
    lg.start()
    return lg


def open_live(text: str | None, profile, contract, params: dict, write: bool = False,
              allow_origins=(), on_request=None, on_event=None) -> LiveFeed | None:
    """The live server (``HOST:PORT``), started, or None without one (``text`` None).
    Steering needs the run's token (made here, or handed over by ``hil demo`` in the
    environment's HIL_LIVE_TOKEN); beyond loopback also ``write``. ``params``: what it
    offers (hil.live.params.describe); ``on_request`` and ``on_event`` as
    :class:`hil.live.feed.LiveFeed` takes them."""
    if text is None:
        return None
    try:
        host, port = parse_live(text)
        origins = [check_origin_text(o) for o in allow_origins or ()]
    except ValueError as e:
        raise HilError(f"--live: {e}") from None
    live = LiveFeed(host, port, profile=profile, dbc_text=contract.dbc_text(),
                    params=params, name=f"hil {profile.name}",
                    token=os.environ.get(TOKEN_ENV) or None, write=write, allow_origins=origins,
                    on_request=on_request, on_event=on_event)
    try:
        live.start()
    except (HilError, OSError) as e:
        raise HilError(f"--live: {text or f'{host}:{port}'}: {e}") from None
    return live


def live_requests(port: BridgePort, control: Control, params: dict):
    """What the live view's clients ask (a parameter set, a fault button): a request of
    the control path (hil.runtime.control), applied at the next cycle boundary and booked
    there as an event. Called in the live feed's reader thread, which waits for the
    acknowledgement; a refused change is an event ``live_refused`` (the clients see it in
    /events and /log; the value they see stays the bench's)."""
    def handle(req: dict) -> None:
        name, value = req.get("name"), req.get("value")
        try:
            msg = to_request(params, name, value)
        except ValueError as e:
            port.event("live_refused", name=name, value=str(value), error=str(e))
            return
        ack = control.request(msg, timeout=5.0)
        if not ack.get("ok"):
            port.event("live_refused", name=name, value=str(value), error=ack.get("error"))
    return handle


class Run:
    """One run of the bench, built from a :class:`RunSpec` in one order and closed in the
    reverse (a :class:`contextlib.ExitStack`): the contract and the transducer channels
    (their faults of the spec inserted), the plant, the bus (opened), the bridge, the ECU
    link, the control path, the log, the live view, the control socket::

        with Run(spec) as run:
            run.start()                              # the loop, in a thread of its own
            run.control.call("fault", channel="p_cyl", kind="open_wire")
            run.control.call("advance", seconds=0.5)  # with spec.hold: lockstep to t=0.5 s
        run.result()                                 # the summary (log, live, ecu too)

    or ``run.run()`` (the loop in the calling thread, as ``hil run`` does). Each part gets
    what it needs when it is built; the one thing handed over later is the bridge's logger
    (``attach_logger``: the log is made after the bridge); leaving the ``with``
    stops the loop (after its current cycle) and closes every part, a failure included.
    Attributes: ``spec``, ``profile``, ``contract``, ``channels``, ``plant``,
    ``bus_config``, ``bus``, ``bridge``, ``port`` (the bridge's, what the control path and
    the live view use), ``link`` (or None), ``control`` (always: the in-process client,
    :meth:`Control.call`), ``logger`` (or None), ``live`` (or None), ``server`` (or None),
    ``log_stats`` (after the close)."""

    def __init__(self, spec: RunSpec):
        if spec.profile is None:
            raise HilError("run spec: profile: a run needs a profile (RunSpec.from_profile)")
        self.spec = spec
        self.profile = spec.profile
        self.bridge: Bridge | None = None
        self.control: Control | None = None
        self.link: BenchLink | None = None
        self.logger: McapLogger | None = None
        self.live: LiveFeed | None = None
        self.server: ControlServer | None = None
        self.log_stats: dict = {}
        self._sink = None                   # what the bridge logs to: the log, the live view
        self.summary: dict | None = None
        self._stack: ExitStack | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    # ---- building and closing --------------------------------------------------------
    def __enter__(self) -> "Run":
        stack = ExitStack()
        try:
            self._build(stack)
        except BaseException:
            stack.close()
            raise
        self._stack = stack
        return self

    def __exit__(self, *exc) -> bool:
        try:
            self._join()
        finally:
            stack, self._stack = self._stack, None
            if stack is not None:
                stack.close()
        return False

    def _build(self, stack: ExitStack) -> None:
        spec, prof = self.spec, self.profile
        self.channels = profile_channels(prof)
        self.contract = contract_for(prof, channels=self.channels, warn=log.warning)
        self.bus_config = with_fd(bus_config(prof.bridge, spec.bus, spec.channel,
                                             list(spec.bus_options) or None, str(prof.path)),
                                  self.contract.has_fd)
        fault_events = apply_faults(self.channels or {}, spec.faults)
        self.plant = prof.make_plant()
        if hasattr(self.plant, "close"):    # an FMU's instance (hil.fmu.plant), freed last
            stack.callback(self.plant.close)
        slow = preflight_line(self.plant, spec.period_s, spec.mode, spec.scale)
        if slow:                            # an FMU too slow for the period: said before
            log.warning(f"hil run: {slow}")
        # from here on every exit, a HilError included, closes the bus (an open python-can
        # bus left to the garbage collector says it "was not properly shut down")
        self.bus = ManagedBus(self.bus_config)
        stack.callback(self.bus.close)
        self.bus.open()
        self.bridge = br = Bridge(self.contract, self.plant, spec, self.bus,
                                  channels=self.channels)
        self.port = br.port
        br.diag = diag_trace_for(prof, self.channels)     # the diagnostic traffic, read
        if self.contract.restbus and spec.restbus:
            br.restbus = Restbus(br, self.contract.restbus)     # the other nodes' frames
        if spec.play_bus:
            # read whole before the loop starts; the contract's own frames left out
            br.playbus = PlayBus(br, spec.play_bus,
                                 at_k=int(round(spec.play_bus_at_s / br.period_s)))
        if spec.ecu_link_path:
            # the reference controller's targets and fault reports (hil.runtime.ecu_link)
            self.link = BenchLink(spec.ecu_link_path, on_event=br.event).start()
            stack.callback(self.link.close)
        self.control = Control(self.port, history_s=spec.history_s,
                               hold=spec.hold and spec.mode == "fast",
                               hold_start=spec.hold and spec.mode != "fast",
                               run_s=spec.duration_s, link=self.link)
        # the log and the live view: finished at the close, the end of the run booked
        stack.callback(self._close_log)
        self.logger = self._sink = open_logger(spec.log_path, prof, self.contract)
        if spec.live is not None:
            params = describe_params(self.channels or {}, self.port, self.link)
            self.live = open_live(spec.live, prof, self.contract, params,
                                  write=spec.live_write, allow_origins=spec.live_allow_origins,
                                  on_request=live_requests(self.port, self.control, params),
                                  # a refused connection (foreign Origin or Host) or change
                                  # (no token): an event
                                  on_event=lambda ev: br.event("live_refused", **ev))
        if self.live is not None:
            self._sink = Tee(self.logger, self.live, self.port, self.link)
        if self._sink is not None:
            br.attach_logger(self._sink)
        for ev in fault_events:
            br.event("fault", **{k: v for k, v in ev.items() if k != "kind"}, fault=ev.get("kind"))
        if spec.control_path:
            # its threads start here, before the loop's real-time set-up, which raises them to
            # the lowest real-time priority (hil.runtime.loop.raise_other_threads)
            self.server = ControlServer(self.control, spec.control_path).start()
            stack.callback(self.server.close)

    def _close_log(self) -> None:
        self.log_stats = _close_log(self._sink, self.bridge, self.spec.period_ns)

    # ---- the loop --------------------------------------------------------------------
    def run(self, progress=None) -> dict:
        """The loop in the calling thread until the spec's duration or a stop; the
        bridge's summary. ``progress(bridge, k)`` every 1000 cycles."""
        self.summary = self.bridge.run(self.spec.duration_s, progress=progress,
                                       control=self.control)
        return self.summary

    def start(self) -> "Run":
        """The loop in a thread of its own (a script, a test): steer it with
        :attr:`control`, end it with :meth:`stop` or :meth:`wait`. (No real-time set-up
        and no signal handlers there: those are the main thread's, ``hil run``'s.)"""
        if self._thread is not None:
            raise HilError("run: already started")

        def loop():
            try:
                self.run()
            except BaseException as e:      # handed to wait() / the with's end
                self._error = e
        self._thread = threading.Thread(target=loop, name="hil-run", daemon=True)
        self._thread.start()
        return self

    def stop(self, *_signal) -> None:
        """End the loop after its current cycle (also a signal handler)."""
        self.bridge.request_stop()

    def wait(self, timeout_s: float | None = None) -> dict | None:
        """Wait (wall seconds) for the loop started by :meth:`start` to end; its summary
        (None while it still runs). An error of the loop is raised here."""
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                return None
        if self._error is not None:
            err, self._error = self._error, None
            raise err
        return self.summary

    def _join(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            self.stop()
            self._thread.join()

    def result(self) -> dict:
        """The run's summary after the close: the bridge's, with ``log`` (path and the
        log's stats, or None), ``live`` (with a live view) and ``ecu`` (with an ECU link)."""
        if self.summary is None:
            raise HilError("run: the loop has not run")
        out = dict(self.summary)
        stats = dict(self.log_stats)
        live_stats = stats.pop("live", None)
        out["log"] = {"path": self.spec.log_path, **stats} if self.logger is not None else None
        if self.live is not None:
            out["live"] = {"url": self.live.url, "page": self.live.page_url,
                           "steering": self.live.steering, **(live_stats or {})}
        if self.link is not None:
            # what the reference controller reported: its targets, the changes it applied,
            # the input fault its detection latched (also events ecu_param / ecu_fault)
            out["ecu"] = self.link.summary()
        return out


def open_bench(spec: RunSpec) -> Run:
    """A bench in this process, for a test or a script: the :class:`Run` of ``spec``, to
    be used as a context manager (``with open_bench(spec) as run:``), its loop stepped by
    hand (``run.bridge.step_cycle(run.control)``) or started (``run.start()``)."""
    return Run(spec)


def mode_of(args) -> tuple[str, float]:
    if getattr(args, "fast", False):
        return "fast", 1.0
    if getattr(args, "scale", None):
        return "scaled", float(args.scale)
    return "realtime", 1.0


def spec_from_args(args) -> RunSpec:
    """``hil run``'s flags as a :class:`RunSpec` over the profile's ``bridge:`` section;
    each flag checked here, named in its error."""
    a = vars(args)
    if a.get("live") is None and (a.get("live_write") or a.get("live_allow_origin")):
        raise HilError("--live-write, --live-allow-origin: only with --live")
    if a.get("hold") and not a.get("control"):
        raise HilError("--hold: needs --control (the loop waits for advance requests)")
    if a.get("watchdog_cycles") is not None and a["watchdog_cycles"] < 1:
        raise HilError(f"--watchdog-cycles: {a['watchdog_cycles']}: must be >= 1")
    mode, scale = mode_of(args)
    over = dict(bus=a.get("bus"), channel=a.get("channel"),
                bus_options=tuple(a.get("bus_opt") or ()), mode=mode, scale=scale,
                duration_s=a.get("duration"), realtime_setup=not a.get("no_rt", False),
                faults=tuple(a.get("fault") or ()), trace_every=a.get("trace_every") or 0,
                log_path=a.get("log"), events_path=a.get("events_file"),
                control_path=a.get("control"), control_history_s=a.get("control_history"),
                hold=bool(a.get("hold")), live=a.get("live"),
                live_write=bool(a.get("live_write")),
                live_allow_origins=tuple(a.get("live_allow_origin") or ()),
                ecu_link_path=a.get("ecu_link"), restbus=not a.get("no_restbus", False),
                play_bus=a.get("play_bus"), play_bus_at_s=a.get("play_bus_at") or 0.0)
    if a.get("period"):
        over["period_s"] = float(a["period"]) * 1e-3       # --period is in ms
    if a.get("bus_io"):
        over["bus_io"] = a["bus_io"]
    if a.get("watchdog_cycles") is not None:
        over["watchdog_cycles"] = int(a["watchdog_cycles"])
    return RunSpec.from_profile(load_profile(a["profile"]), **over)


def run_from_args(args) -> int:
    """The run ``hil run``'s arguments ask for (hil.commands.run), start to summary; its
    exit code."""
    spec = spec_from_args(args)
    ready = getattr(args, "ready_file", None)

    def progress(_br, k):
        # --ready-file: written when the loop has run its first cycle (not before its
        # set-up: the step compiled and run once, the bus read once; a peer started on
        # it finds the bridge taking its frames), whole at once: it appears with its text
        if k == 0 and ready:
            tmp = Path(f"{ready}.tmp")
            tmp.write_text(json.dumps({"pid": os.getpid()}))
            os.replace(tmp, ready)

    run = Run(spec)
    try:
        with run:
            br, prof = run.bridge, run.profile
            for sig in STOP_SIGNALS:
                signal.signal(sig, run.stop)
            signal.signal(signal.SIGUSR1, br.request_report)
            if run.live is not None:
                _say(f"hil run: {run.live.start_line()}")
                if spec.mode == "fast" or not spec.realtime_setup:
                    _say(f"hil run: live view: {SIMULATED_TIME_NOTE}")
            _say(f"hil run: {prof.name} on {run.bus_config.describe()}, {spec.mode}"
                 f"{f' x{spec.scale:g}' if spec.mode == 'scaled' else ''}, period "
                 f"{spec.period_ns / 1e6:g} ms, {br.n_sub} plant steps per cycle; "
                 f"{run.contract.bus_load().summary()}")
            run.run(progress=progress)
    except ControlSocketError as e:     # the socket the flag named (hil ctl's is --socket)
        raise HilError(f"--control: {e.path}: {e.problem}") from None
    summary = run.result()
    summary_log = run.log_stats
    _print(summary)
    if getattr(args, "summary", None):
        Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
        Path(args.summary).write_text(json.dumps(summary))
    if br.second_bench is not None:
        ev = br.second_bench
        raise HilError(f"bus {run.bus_config.describe()}: another bench sends the sensor frames "
                       f"{', '.join(ev['ids'])}: the bridge stopped at t={ev['t']:.3f} s")
    if summary_log.get("error"):
        raise HilError(f"{spec.log_path}: -: the log failed ({summary_log['error']}); "
                       f"it holds {summary_log.get('written', 0)} messages up to "
                       f"t={summary_log.get('end_s', 0.0):.3f} s")
    return ecu_verdict(summary, run.bus_config)


def ecu_verdict(summary: dict, bcfg) -> int:
    """The end of a run as far as the ECU is concerned, one line each on stderr: a command
    frame the ECU sent and the bridge never accepted (every one rejected: its reasons and
    their likely causes) is a failed run, exit :data:`EXIT_ALL_REJECTED`; a run on
    python-can's virtual bus that heard no ECU frame says why (that bus lives inside one
    process) and still exits 0."""
    fr = summary["frames"]
    lines = all_rejected_lines(fr.get("commands_by_frame", ()))
    for line in lines:
        _say(f"hil: error: {line}")
    if bcfg.interface == "virtual" and not fr["commands_in"] and not fr["unknown_ids"]:
        _say(f"hil run: heard no ECU frame on the virtual bus {bcfg.channel}: python-can's "
             f"virtual bus lives inside one process, an ECU in another process is never "
             f"heard; use --bus udp_multicast (the profile's default loopback bus)")
    return EXIT_ALL_REJECTED if lines else 0


def _say(line: str) -> None:
    try:
        print(line, file=sys.stderr, flush=True)
    except OSError:
        pass


def _close_log(logger, br, period_ns: int) -> dict:
    """Book the end of the run in the log and finish the file; the logger's stats."""
    if logger is None:
        return {}
    if br is not None and not logger.failed:
        t_end = br.pacer.k * period_ns
        logger.log("/loop/timing", t_end, br.stats.summary())
        # each ECU frame's arrivals against its DBC cycle time (hil.runtime.ecu_frames)
        logger.log("/ecu/timing", t_end, {"t": t_end * 1e-9, "frames": br.ecu.timing()})
        fr = {k: v for k, v in br.summary()["frames"].items()
              if k not in ("in_by_id", "out_by_id")}
        logger.event(t_end, "stop", **fr)
    return logger.close()


def _print(summary: dict) -> None:
    """The summary on stderr; a stderr that went away with its terminal (SIGHUP) is not
    an error of the run (the --summary file still gets it)."""
    try:
        print_summary(summary)
    except OSError:
        pass
