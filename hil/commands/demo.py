"""``hil demo``: the bridge and the reference controller as two processes over a loopback
bus, one full forklift lift-hold-lower cycle in real time. No CAN hardware, no set-up.

The bus is python-can's ``udp_multicast`` on this host only (the profile's IPv6 group, hop
limit 0) on a free UDP port. The bridge (``hil run``) writes the MCAP log and its stats as
JSON; the controller (``hil controller``) its
counts. The demo prints the timing and an energy summary per phase from the plant's energy
ledger (cumulative joules, sampled every 10 cycles), and writes ``OUT/demo.json``.

Both processes are supervised by hil.procs: a SIGTERM, SIGHUP or SIGINT to the demo is
passed on to them and waited for (the log finished), each stops by itself if the demo is
killed, and their stderr is kept in ``OUT/bridge.stderr`` and ``OUT/controller.stderr``.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import tempfile
import time
from pathlib import Path

from hil.profiles import load_profile
from hil.errors import HilError
from hil.live.feed import parse_live
from hil.live.guard import TOKEN_ENV, check_origin_text, is_loopback
from hil.procs import Child, free_udp_port, hil_command
from hil.runtime.report import SIMULATED_TIME_NOTE, interruptions_line, io_line


def energy_by_phase(bridge: dict, ctl: dict, period_s: float) -> list[dict]:
    """Ledger differences between the controller's phase changes (from the bridge's trace)."""
    cols = bridge["trace"]["columns"]
    rows = bridge["trace"]["rows"]
    e_names = [c for c in cols if c.startswith("E_")]
    if not rows or not e_names or ctl.get("first_k") is None:
        return []

    def at(k):
        best = min(rows, key=lambda r: abs(r[0] - k))
        return {n: best[cols.index(n)] for n in e_names + ["x_fork"]}
    k0 = ctl["first_k"]
    marks = [(p["phase"], k0 + int(round(p["t"] / period_s))) for p in ctl["phases"]]
    out = []
    for (name, ka), (_n2, kb) in zip(marks, marks[1:]):
        a, b = at(ka), at(kb)
        d = {n: b[n] - a[n] for n in e_names}
        out.append({"phase": name, "t_s": round((kb - ka) * period_s, 3),
                    "dx_m": round(b["x_fork"] - a["x_fork"], 4),
                    **{n: round(v, 1) for n, v in d.items()}})
    return out


def cmd_demo(args) -> int:
    prof = load_profile(args.profile)
    if prof.model.name != "forklift":
        raise HilError(f"--profile: {args.profile}: the demo runs the forklift lift-hold-lower cycle")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    port = args.port or free_udp_port()
    bus_args = ["--bus", "udp_multicast", "--bus-opt", f"port={port}"]
    log_path = out / "demo.mcap"
    ready = out / ".bridge_ready"
    ready.unlink(missing_ok=True)
    run_args = ["run", "--profile", args.profile, *bus_args, "--summary", str(out / "bridge.json"),
                "--trace-every", "10", "--ready-file", str(ready), "--log", str(log_path)]
    if args.fast:
        run_args.append("--fast")
    live_env = None
    if getattr(args, "live", None) is not None:
        run_args += ["--live", args.live] if args.live else ["--live"]
        if getattr(args, "live_write", False):
            run_args.append("--live-write")
        for o in getattr(args, "live_allow_origin", None) or ():
            run_args += ["--live-allow-origin", o]
        # the run's token, made here so this line can print it; handed to the bridge in
        # its environment (a command line is readable by every user of the machine)
        live_env = {**os.environ, TOKEN_ENV: secrets.token_urlsafe(24)}
    # the controller's side channel (hil.runtime.ecu_link): its targets are parameters of
    # the bench (hil ctl, the live view), its input-fault stop an event of the run; a
    # socket path of its own (a Unix socket's path has at most 107 bytes)
    link_dir = tempfile.mkdtemp(prefix="hil-demo-")
    link = str(Path(link_dir) / "ecu.sock")
    run_args += ["--ecu-link", link]
    ctl_args = ["controller", "--profile", args.profile, *bus_args, "--record",
                str(out / "controller.json"), "--linger", "0.3", "--ecu-link", link]
    if args.target_height is not None:
        ctl_args += ["--target", str(args.target_height)]
    if args.hold is not None:
        ctl_args += ["--hold", str(args.hold)]
    print(f"hil demo: bridge and controller over udp_multicast port {port} "
          f"({'lockstep' if args.fast else 'real time'}), output in {out}", flush=True)
    if getattr(args, "live", None) is not None:
        try:
            host, lport = parse_live(args.live)
            for o in getattr(args, "live_allow_origin", None) or ():
                check_origin_text(o)
        except ValueError as e:
            raise HilError(f"--live: {e}") from None
        where = f"[{host}]" if ":" in host else host
        if is_loopback(host) or getattr(args, "live_write", False):
            tok = live_env[TOKEN_ENV]
            print(f"  live view, steering with the token in these URLs, read-only without it: "
                  f"Foxglove at ws://{where}:{lport}/?token={tok}, the page at "
                  f"http://{where}:{lport + 1}/#token={tok}", flush=True)
        else:
            print(f"  live view, read-only (bound beyond loopback; --live-write to steer with a "
                  f"token): Foxglove at ws://{where}:{lport}/, the page at http://{where}:{lport + 1}/",
                  flush=True)
        if args.fast:
            print(f"  live view: {SIMULATED_TIME_NOTE}", flush=True)
    t0 = time.monotonic()
    # both children supervised (hil.procs): their own process groups, SIGTERM/SIGHUP/SIGINT
    # to the demo passed on to them, each dies with the demo; their stderr beside the log
    bridge = Child("hil run", hil_command(*run_args), log=out / "bridge.stderr", stdout=None,
                   env=live_env)
    ctl = Child("hil controller", hil_command(*ctl_args), log=out / "controller.stderr")
    ctl_rc = None
    try:
        bridge.start()
        bridge.wait_until(ready.exists, 180.0, "no ready file")
        print("  bridge up; starting the controller (lift, hold, lower) ...", flush=True)
        ctl.start()
        ctl_rc = ctl.wait(600.0)
    finally:
        ctl.stop(grace_s=10.0)
        bridge.stop(grace_s=120.0)
        ready.unlink(missing_ok=True)
        shutil.rmtree(link_dir, ignore_errors=True)
    if ctl_rc != 0:
        raise HilError(ctl.exited())
    if bridge.returncode != 0:
        raise HilError(bridge.exited())
    b = json.loads((out / "bridge.json").read_text())
    c = json.loads((out / "controller.json").read_text())
    period = b["period_s"]
    phases = energy_by_phase(b, c, period)
    t = b["timing"]
    fr = b["frames"]
    print(f"\nTiming ({b['mode']}, period {period * 1e3:g} ms, {b['n_sub']} plant steps per cycle, "
          f"{t['cycles']} cycles in {b['wall_s']:.1f} s):")
    if "lateness_p99_us" in t:
        print(f"  lateness p50 {t['lateness_p50_us']} us, p99 {t['lateness_p99_us']} us, "
              f"p99.9 {t['lateness_p999_us']} us, max {t['lateness_max_us']} us; overruns {t['overruns']}")
    print(f"  TET p50 {t['tet_p50_us']} us, p99 {t['tet_p99_us']} us ({100 * t['tet_p99_frac']:.1f} % of the period)")
    print(f"  {io_line(b)}")
    print(f"  {interruptions_line(b)}")
    rt = b["realtime"]
    print("  " + ", ".join(f"{k} {'applied' if v.get('applied') else 'not applied'}" for k, v in rt.items()))
    print(f"  frames: bridge sent {fr['out']}, received {fr['commands_in']} commands "
          f"(controller sent {c['commands_sent']}), rejected {fr['rejected_total']}, "
          f"missed sensor ticks {c['tick_gaps']}, kernel drops {b['bus']['kernel_drops']}")
    print("  events: " + ", ".join(f"{e['kind']} at {e['t']:.3f} s" for e in b["events"]))
    print(f"\nCycle: target {c['target']:.3f} m; reached top {c['reached'].get('top', float('nan')):.4f} m, "
          f"bottom {c['reached'].get('bottom', float('nan')):.4f} m")
    print("\nEnergy by phase (J, from the plant's ledger):")
    keys = ["E_el", "E_shaft", "E_hyd", "E_pot", "E_throttle", "E_pump_fric", "E_pump_vol", "E_cu", "E_conv"]
    keys = [k for k in keys if phases and k in phases[0]]
    print("  " + f"{'phase':12s} {'t [s]':>7s} {'dx [m]':>8s} " + " ".join(f"{k:>11s}" for k in keys))
    for p in phases:
        print("  " + f"{p['phase']:12s} {p['t_s']:7.2f} {p['dx_m']:8.3f} " + " ".join(f"{p[k]:11.1f}" for k in keys))
    lift = next((p for p in phases if p["phase"] == "lift"), None)
    lower = next((p for p in phases if p["phase"] == "lower"), None)
    eff = {}
    if lift and lift.get("E_el", 0) > 0:
        eff["lift_total_efficiency"] = lift["E_pot"] / lift["E_el"]
        print(f"\n  lifting: potential {lift['E_pot']:.0f} J / electric {lift['E_el']:.0f} J = "
              f"{100 * eff['lift_total_efficiency']:.1f} % total efficiency")
    if lower and lower.get("E_pot", 0) < 0:
        eff["lower_regeneration_efficiency"] = -lower["E_el"] / -lower["E_pot"]
        print(f"  lowering: electric {-lower['E_el']:.0f} J regenerated of {-lower['E_pot']:.0f} J "
              f"potential = {100 * eff['lower_regeneration_efficiency']:.1f} %")
    summary = {"profile": prof.name, "mode": b["mode"], "wall_s": round(time.monotonic() - t0, 2),
               "timing": t, "frames": fr, "events": b["events"], "realtime": rt,
               "controller": {k: c[k] for k in ("commands_sent", "sensor_frames", "tick_gaps",
                                                 "kernel_drops", "reached", "phases", "target")},
               "energy_by_phase": phases, "efficiency": eff,
               "log": b["log"]}
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    where = f"{log_path} ({b['log'].get('written')} messages, {b['log'].get('dropped')} dropped)"
    print(f"\nwrote {out / 'demo.json'}, {out / 'bridge.json'}, {out / 'controller.json'}; log {where}")
    return 0
