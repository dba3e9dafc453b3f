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
import os
import signal
import sys
from pathlib import Path

from hil.config.channels import apply_faults
from hil.config.profile import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.contract.diag_trace import diag_trace_for
from hil.errors import HilError
from hil.fmu.plant import preflight_line
from hil.io.mcap_log import McapLogger
from hil.live.feed import LiveFeed, Tee, parse_live
from hil.live.guard import TOKEN_ENV, check_origin_text
from hil.live.params import describe as describe_params, to_request
from hil.runtime.bridge import Bridge, BridgeConfig, all_rejected_lines
from hil.runtime.bus import ManagedBus, bus_config, with_fd
from hil.runtime.control import DEFAULT_HISTORY_S, Control, ControlServer
from hil.runtime.ecu_link import BenchLink
from hil.runtime.report import SIMULATED_TIME_NOTE, print_summary

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
EXIT_ALL_REJECTED = 3       # the ECU sent a command frame of which the bridge accepted none


def open_logger(path: str | None, profile, contract) -> McapLogger | None:
    """The run's McapLogger (started) when a path is given, else None."""
    if not path:
        return None
    lg = McapLogger(path, profile=profile, dbc_text=contract.dbc_text())
    lg.start()
    return lg


def open_live(text: str | None, profile, contract, channels, br, write: bool = False,
              allow_origins=()) -> LiveFeed | None:
    """The live server (``--live [HOST:PORT]``), started, or None without ``--live``.
    Steering needs the run's token (made here, or handed over by ``hil demo`` in the
    environment's HIL_LIVE_TOKEN); beyond loopback also ``--live-write``."""
    if text is None:
        return None
    try:
        host, port = parse_live(text)
        origins = [check_origin_text(o) for o in allow_origins or ()]
    except ValueError as e:
        raise HilError(f"--live: {e}") from None
    live = LiveFeed(host, port, profile=profile, dbc_text=contract.dbc_text(),
                    params=describe_params(channels or {}, br), name=f"hil {profile.name}",
                    token=os.environ.get(TOKEN_ENV) or None, write=write, allow_origins=origins)
    try:
        live.start()
    except (HilError, OSError) as e:
        raise HilError(f"--live: {text or f'{host}:{port}'}: {e}") from None
    return live


def live_requests(br: Bridge, control: Control, params: dict):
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
            br.event("live_refused", name=name, value=str(value), error=str(e))
            return
        ack = control.request(msg, timeout=5.0)
        if not ack.get("ok"):
            br.event("live_refused", name=name, value=str(value), error=ack.get("error"))
    return handle


def mode_of(args) -> tuple[str, float]:
    if getattr(args, "fast", False):
        return "fast", 1.0
    if getattr(args, "scale", None):
        return "scaled", float(args.scale)
    return "realtime", 1.0


def run_from_args(args) -> int:
    """The run ``hil run``'s arguments ask for (hil.commands.run), start to summary; its
    exit code."""
    prof = load_profile(args.profile)
    bridge_sec = prof.bridge
    channels = profile_channels(prof)
    contract = contract_for(prof, channels=channels, warn=lambda m: print(m, file=sys.stderr))
    cfg = BridgeConfig.from_section(bridge_sec)
    if getattr(args, "period", None):
        cfg.period_ns = int(round(float(args.period) * 1e6))
    if getattr(args, "bus_io", None):
        cfg.bus_io = args.bus_io
    if getattr(args, "watchdog_cycles", None):
        if args.watchdog_cycles < 1:
            raise HilError(f"--watchdog-cycles: {args.watchdog_cycles}: must be >= 1")
        cfg.watchdog_cycles = int(args.watchdog_cycles)
    bcfg = with_fd(bus_config(bridge_sec, args.bus, args.channel, getattr(args, "bus_opt", None),
                              str(prof.path)), contract.has_fd)
    fault_events = apply_faults(channels or {}, args.fault)
    plant = prof.make_plant()
    mode, scale = mode_of(args)
    slow = preflight_line(plant, cfg.period_ns * 1e-9, mode, scale)   # an FMU too slow for it
    if slow:
        print(f"hil run: {slow}", file=sys.stderr, flush=True)
    control_path = getattr(args, "control", None)
    hold = bool(getattr(args, "hold", False))
    if hold and not control_path:
        raise HilError("--hold: needs --control (the loop waits for advance requests)")
    hist_s = getattr(args, "control_history", None)
    live_wanted = getattr(args, "live", None) is not None
    ecu_link_path = getattr(args, "ecu_link", None)
    # the live view's parameters go through the same control path (without --control: no
    # socket and no history, only the request queue)
    control = (Control(history_s=(DEFAULT_HISTORY_S if hist_s is None else hist_s) if control_path
                       else 0.0, hold=hold and mode == "fast", hold_start=hold and mode != "fast")
               if control_path or live_wanted or ecu_link_path else None)
    if control is not None:
        control.run_s = args.duration       # a pause of the link is bounded by the run's
    server = None
    link = None
    bridge_ref = {}
    bus = ManagedBus(bcfg, on_event=lambda kind, **kw: bridge_ref["b"].event(kind, **kw))
    logger = None
    live = None
    # from here on every exit, a HilError included, closes the bus and the log (an open
    # python-can bus left to the garbage collector says it "was not properly shut down")
    try:
        bus.open()
        br = Bridge(contract, plant, cfg, bus, channels=channels, mode=mode, scale=scale,
                    trace_every=getattr(args, "trace_every", 0) or 0,
                    rt=not getattr(args, "no_rt", False), control=control,
                    tunable=bridge_sec.tunable)
        bridge_ref["b"] = br
        br.diag = diag_trace_for(prof, channels)
        if ecu_link_path:
            # the reference controller's targets and fault reports (hil.runtime.ecu_link)
            link = br.ecu_link = BenchLink(ecu_link_path, on_event=br.event).start()
        logger = open_logger(args.log, prof, contract)
        live = open_live(getattr(args, "live", None), prof, contract, channels, br,
                         write=bool(getattr(args, "live_write", False)),
                         allow_origins=getattr(args, "live_allow_origin", None) or ())
        sink = logger
        if live is not None:
            sink = Tee(logger, live)
            sink.bridge = br
            live.on_request(live_requests(br, control, live.params))
            # a refused connection (foreign Origin or Host) or change (no token): an event
            live.on_event(lambda ev: br.event("live_refused", **ev))
            print(f"hil run: {live.start_line()}", file=sys.stderr, flush=True)
            if mode == "fast" or getattr(args, "no_rt", False):
                print(f"hil run: live view: {SIMULATED_TIME_NOTE}", file=sys.stderr, flush=True)
        if sink is not None:
            br.attach_logger(sink)
        br.events_path = getattr(args, "events_file", None)
        for ev in fault_events:
            br.event("fault", **{k: v for k, v in ev.items() if k != "kind"}, fault=ev.get("kind"))
        for sig in STOP_SIGNALS:
            signal.signal(sig, br.request_stop)
        signal.signal(signal.SIGUSR1, br.request_report)
        print(f"hil run: {prof.name} on {bcfg.describe()}, {mode}"
              f"{f' x{scale:g}' if mode == 'scaled' else ''}, period {cfg.period_ns / 1e6:g} ms, "
              f"{br.n_sub} plant steps per cycle; {contract.bus_load().summary()}", file=sys.stderr, flush=True)
        ready = getattr(args, "ready_file", None)
        if control_path:
            # its threads start here, before the loop's real-time set-up, which raises them to
            # the lowest real-time priority (hil.runtime.loop.raise_other_threads)
            server = ControlServer(control, control_path).start()

        def progress(_br, k):
            # --ready-file: written when the loop has run its first cycle (not before its
            # set-up: the step compiled and run once, the bus read once; a peer started on
            # it finds the bridge taking its frames), whole at once: it appears with its text
            if k == 0 and ready:
                tmp = Path(f"{ready}.tmp")
                tmp.write_text(json.dumps({"pid": os.getpid()}))
                os.replace(tmp, ready)
        summary = br.run(args.duration, progress=progress)
    finally:
        if server is not None:
            server.close()
        if link is not None:
            link.close()
        bus.close()
        sink = Tee(logger, live) if live is not None else logger
        summary_log = _close_log(sink, bridge_ref.get("b"), cfg.period_ns)
    live_stats = summary_log.pop("live", None)
    summary["log"] = {"path": args.log, **summary_log} if logger is not None else None
    if live is not None:
        summary["live"] = {"url": live.url, "page": live.page_url, "steering": live.steering,
                           **(live_stats or {})}
    if link is not None:
        # what the reference controller reported: its targets, the changes it applied, the
        # input fault its detection latched (also events ecu_param / ecu_fault)
        summary["ecu"] = link.summary()
    _print(summary)
    if getattr(args, "summary", None):
        Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
        Path(args.summary).write_text(json.dumps(summary))
    if br.second_bench is not None:
        ev = br.second_bench
        raise HilError(f"bus {bcfg.describe()}: another bench sends the sensor frames "
                       f"{', '.join(ev['ids'])}: the bridge stopped at t={ev['t']:.3f} s")
    if summary_log.get("error"):
        raise HilError(f"{args.log}: -: the log failed ({summary_log['error']}); "
                       f"it holds {summary_log.get('written', 0)} messages up to "
                       f"t={summary_log.get('end_s', 0.0):.3f} s")
    return ecu_verdict(summary, bcfg)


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
