"""``hil controller --profile P [--cycle NAME] ...``: the reference controller
(hil.ecu.controller), the ECU stand-in, on the bus until its cycle is done, the duration
ends or a signal comes; its counts on stderr (and as JSON with ``--record``)."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.contract.diagnostics import description_of
from hil.contract.model import SignalKind
from hil.ecu.controller import (DIAG_MISSING, TARGET_KEYS, Controller, UdsServer,
                                fault_debounce_cycles, off_the_bridge_cpu)
from hil.ecu.cycles import PlaybackCycle, make_cycle
from hil.errors import HilError
from hil.io.sessions import load_session
from hil.runtime.bus import ManagedBus, bus_config, with_fd
from hil.runtime.loop import realtime_setup
from hil.runtime.spec import RunSpec


def cmd_controller(args) -> int:
    # the profile with its rig's numba-free spec: the ECU side compiles no plant step
    prof = load_profile(args.profile)
    bridge_sec = prof.bridge
    channels = profile_channels(prof)
    contract = contract_for(prof, channels=channels, warn=None)
    cfg = RunSpec.from_profile(prof)     # the bench's cycle and watchdog
    # the cycle steps once per tick frame, at that frame's cycle time
    ticks = [f.cycle_ms * 1e-3 for f in contract.sensors if f.by_kind(SignalKind.TICK)]
    step_s = max(ticks[0] if ticks else 0.0, cfg.period_ns * 1e-9)
    cycle = make_cycle(prof, args.cycle, target=getattr(args, "target_height", None),
                       hold=getattr(args, "hold", None), period=step_s)
    if getattr(args, "play", None):
        # a recorded session's commands as this ECU's, from --play-at on (loaded before
        # the bus opens: the loop never waits for a file)
        cycle = PlaybackCycle(cycle, load_session(args.play, prof), at=args.play_at,
                              from_s=args.play_from, to_s=args.play_to,
                              inputs=prof.model.inputs, period=step_s)
    bcfg = with_fd(bus_config(bridge_sec, args.bus, args.channel, getattr(args, "bus_opt", None),
                              str(prof.path)), contract.has_fd)
    bus = ManagedBus(bcfg)
    # from here on every exit, a HilError included, closes the bus (an open python-can bus
    # left to the garbage collector says it "was not properly shut down")
    ctl = None
    try:
        bus.open()
        ctl = Controller(contract, channels, cycle, bus, cfg.period_ns * 1e-9,
                         status=prof.contract.controller if prof.contract is not None else None,
                         source=str(prof.path))
        ctl.join_after_watchdog = bool(getattr(args, "join_after_watchdog", False))
        desc = description_of(prof, channels=tuple(channels or ()), targets=TARGET_KEYS)
        if desc is not None and UdsServer is None:
            print(f"controller: {prof.path}: diagnostics: no UDS server, {DIAG_MISSING} is "
                  f"not installed (pip install 'hil-bench-bridge[diag]')", file=sys.stderr,
                  flush=True)
        elif desc is not None:
            ctl.enable_diagnostics(desc, prof.diagnostics)
        if prof.xcp is not None:
            ctl.enable_xcp(prof.xcp, f"HIL-REF-CTL {prof.name} {cycle.name}")
            if getattr(args, "a2l", None):
                Path(args.a2l).parent.mkdir(parents=True, exist_ok=True)
                Path(args.a2l).write_text(ctl.a2l())
        elif getattr(args, "a2l", None):
            raise HilError(f"--a2l: {prof.path}: xcp: missing (the profile has no XCP slave)")
        ctl.fault_detection = not getattr(args, "no_fault_detection", False)
        ctl.frame_timeout = not getattr(args, "no_frame_timeout", False)
        ctl.set_frame_timeout(cfg.watchdog_cycles)
        if getattr(args, "ecu_link", None):
            ctl.attach_link(args.ecu_link)
        ctl.fault_debounce_cycles = fault_debounce_cycles(prof, cfg.period_ns * 1e-9)

        def stop(*_):
            ctl.stop_requested = True
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, stop)
        rt = ({"sched_fifo": {"applied": False, "why": "--no-rt"}} if getattr(args, "no_rt", False)
              else {"sched_fifo": realtime_setup(priority=40, cpu=None, mlock=False)["sched_fifo"],
                    "affinity": off_the_bridge_cpu()})
        print(f"hil controller: {prof.name} cycle {cycle.name} on {bcfg.describe()}; SCHED_FIFO "
              f"{'applied' if rt['sched_fifo']['applied'] else 'not applied'}", file=sys.stderr, flush=True)
        s = ctl.run(duration_s=args.duration, linger_s=getattr(args, "linger", 0.5),
                    wait_first_s=getattr(args, "wait", 60.0))
    finally:
        bus.close()
        if ctl is not None and ctl.link is not None:
            ctl.link.close()
    print(f"controller: {s['sensor_frames']} sensor frames, {s['commands_sent']} commands, "
          f"{s['tick_gaps']} missed ticks, kernel drops {s['kernel_drops']}, "
          f"rejected {s['rejected']}, done {s['done']}; "
          f"reached {s['reached']}", file=sys.stderr)
    s["realtime"] = rt
    if getattr(args, "record", None):
        Path(args.record).parent.mkdir(parents=True, exist_ok=True)
        Path(args.record).write_text(json.dumps(s))
    return 0 if s["done"] or s["fault"] or args.duration is not None else 1
