"""The one entry point, ``hil``. Each command lives in its own module, imported on use so
that ``hil --help`` is instant and a command compiles only what it needs."""

from __future__ import annotations

import argparse
import importlib
import sys

from hil.errors import HilError


def _add_bus(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", metavar="IFACE", default=None,
                   help="python-can interface (socketcan, udp_multicast, virtual, ...); default from the profile")
    p.add_argument("--channel", metavar="CH", default=None,
                   help="python-can channel (vcan0, can0, a multicast group, ...); default from the profile")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hil", description="Hardware-in-the-loop bench bridge for electro-hydraulic machines.")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("demo", help="bridge + reference controller over a loopback bus, one lift-hold-lower cycle")
    p.add_argument("--profile", default="forklift")
    p.add_argument("--out", default="out/demo", help="folder for the log and the summary")
    p.add_argument("--fast", action="store_true", help="lockstep, as fast as possible, instead of real time")
    p.add_argument("--target", dest="target_height", type=float, default=None, metavar="M", help="lift height in m (default: the profile's)")
    p.add_argument("--hold", type=float, default=None, metavar="S", help="hold time at height in s (default: the profile's)")
    p.add_argument("--port", type=int, default=None, help="UDP port of the loopback multicast bus (default: a free one)")
    p.set_defaults(target="hil.demo:cmd_demo")

    p = sub.add_parser("run", help="run the bridge: plant paced in real time, talking CAN to an ECU")
    p.add_argument("--profile", required=True)
    _add_bus(p)
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds to run (default: until Ctrl-C)")
    p.add_argument("--log", default=None, metavar="F.mcap", help="MCAP log file")
    p.add_argument("--fast", action="store_true", help="lockstep, as fast as possible")
    p.add_argument("--scale", type=float, default=None, help="scaled time: simulated seconds per wall second")
    p.add_argument("--fault", action="append", default=[], metavar="CH:KIND[=VALUE]",
                   help="insert a fault on a channel at start, e.g. p_cyl:offset=5 (repeatable)")
    p.add_argument("--bus-opt", action="append", default=[], metavar="K=V",
                   help="extra python-can bus option, e.g. port=43114 or bitrate=500000 (repeatable)")
    p.add_argument("--summary", default=None, metavar="F.json", help="write the run's stats, events and trace as JSON")
    p.add_argument("--trace-every", type=int, default=0, metavar="N", help="keep every N-th cycle's plant channels in the summary")
    p.add_argument("--period", type=float, default=None, metavar="MS", help="cycle period in ms (default: the profile's)")
    p.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO, CPU affinity or mlockall")
    p.add_argument("--bus-io", choices=("thread", "cycle"), default=None,
                   help="bus I/O in receive/transmit threads between cycles, or in the cycle (default: the profile's bridge.bus_io)")
    p.add_argument("--watchdog-cycles", type=int, default=None, metavar="N", help="safe state after N cycles without a valid command (default: the profile's)")
    p.add_argument("--ready-file", default=None, metavar="F", help="write F once the bus is open and the loop starts")
    p.add_argument("--events-file", default=None, metavar="F", help="append each event (watchdog, resume, bus) to F as a JSON line when it happens")
    p.set_defaults(target="hil.bridge:cmd_run")

    p = sub.add_parser("controller", help="the reference controller (ECU stand-in), its own process")
    p.add_argument("--profile", required=True)
    _add_bus(p)
    p.add_argument("--cycle", default=None, metavar="NAME", help="which cycle to run (default: the profile's)")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--bus-opt", action="append", default=[], metavar="K=V", help="extra python-can bus option (repeatable)")
    p.add_argument("--target", dest="target_height", type=float, default=None, metavar="M", help="lift height (forklift) or top dl (wheel loader) in m")
    p.add_argument("--hold", type=float, default=None, metavar="S", help="hold time in s")
    p.add_argument("--linger", type=float, default=0.5, metavar="S", help="keep commanding this long after the cycle ends (simulated s)")
    p.add_argument("--wait", type=float, default=60.0, metavar="S", help="give up after S wall seconds without a sensor frame")
    p.add_argument("--record", default=None, metavar="F.json", help="write the controller's counts and decoded positions as JSON")
    p.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO")
    p.add_argument("--join-after-watchdog", action="store_true",
                   help="stay silent until the bench falls from running into its safe state (another ECU stopped), then take over")
    p.set_defaults(target="hil.controller:cmd_controller")

    p = sub.add_parser("dbc", help="export the profile's DBC (the ECU contract)")
    p.add_argument("--profile", required=True)
    p.add_argument("-o", "--output", default=None, metavar="F.dbc")
    p.set_defaults(target="hil.dbc:cmd_dbc")

    p = sub.add_parser("tables", help="the papers' tables, measured beside ours")
    p.add_argument("--out", default="out/tables", metavar="DIR")
    p.add_argument("--only", default=None, help="comma list of tables (table_I, forklift_fig_8_9, table_4, table_5)")
    p.add_argument("--calibrate", action="store_true", help="also run calibration on the papers' measured tables")
    p.set_defaults(target="hil.analysis.tables:cmd_tables")

    p = sub.add_parser("sweep", help="parameter studies")
    p.add_argument("study", choices=["accumulator"])
    p.add_argument("--profile", default="wheel_loader")
    p.add_argument("--out", default="out/sweep", metavar="DIR")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")
    p.set_defaults(target="hil.analysis.sweep:cmd_sweep")

    p = sub.add_parser("replay", help="replay a recorded session to a bus or to the plant")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--profile", required=True)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--to-bus", action="store_true")
    g.add_argument("--to-plant", action="store_true")
    _add_bus(p)
    p.add_argument("--speed", type=float, default=1.0, help="time scale for --to-bus (2 = twice as fast)")
    p.add_argument("--out", default="out/replay", metavar="DIR")
    p.set_defaults(target="hil.replay:cmd_replay")

    p = sub.add_parser("calibrate", help="residual -> missing effect -> fit -> error before and after")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--profile", required=True)
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(target="hil.analysis.calibrate:cmd_calibrate")

    p = sub.add_parser("bench", help="benchmarks: print figures and write one flat JSON")
    p.add_argument("--only", default=None, metavar="NAME,...")
    p.add_argument("--out", default="out/bench.json", metavar="F.json")
    p.set_defaults(target="hil.benchrun:cmd_bench")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    module, func = args.target.split(":")
    try:
        fn = getattr(importlib.import_module(module), func)
        rc = fn(args)
    except HilError as e:
        print(f"hil: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
