"""The bridge's summary on the console: timing, bus I/O, frames, bus, real-time set-up and
the periodic interruptions of the loop's CPU, from the summary dict of
:meth:`hil.runtime.bridge.Bridge.summary` (``hil run``, ``hil demo``)."""

from __future__ import annotations

import sys

# the live view's clock is the loop's, k * period: in lockstep and without the real-time
# set-up it is not the wall clock, and a viewer must not read it as one (hil run, hil demo)
SIMULATED_TIME_NOTE = ("the view shows simulated time (the loop's cycles), not real time: "
                       "in lockstep or with --no-rt a second of it is not a second of the clock")


def io_line(s: dict) -> str:
    """Where the bus I/O ran, the output latency and the I/O threads' CPU (not in TET)."""
    t, io = s["timing"], s.get("bus_io", {})
    out = (f"output latency p50/p99 {t['output_latency_p50_us']}/{t['output_latency_p99_us']} us"
           if "output_latency_p50_us" in t else "no output latency")
    if io.get("mode") == "thread" and "rx_thread_cpu_us_per_cycle" in io:
        return (f"bus I/O in its threads: {out}; their CPU {io['rx_thread_cpu_us_per_cycle']} "
                f"(rx) + {io['tx_thread_cpu_us_per_cycle']} (tx) us per cycle, not in TET")
    return f"bus I/O in the cycle: {out}"


def interruptions_line(s: dict) -> str:
    """The periodic interruptions of the loop's CPU found at start, with their cost."""
    f = s.get("interruptions") or {}
    if "sources" not in f:
        return f"periodic interruptions of the loop's CPU: not looked for ({f.get('why')})"
    if not f["sources"]:
        return f"periodic interruptions of the loop's CPU: none over 10 us in {f['scan_ms']:g} ms"

    def at(x):
        pos = x.get("after_deadline_us", ())
        if pos is None:
            return ", anywhere in the period"
        if not pos:
            return ""
        return f", at {'/'.join(f'{p:g}' for p in pos[:4])}{'/...' if len(pos) > 4 else ''} us after a deadline"
    return ("periodic interruptions of the loop's CPU: "
            + "; ".join(f"{x['hz']} Hz ({x['cost_us']} us each{at(x)})" for x in f["sources"]))


def ecu_frame_lines(s: dict) -> list[str]:
    """Each frame the ECU sent, timed against its DBC cycle (hil.runtime.ecu_frames)."""
    out = []
    for name, t in (s.get("ecu_frames") or {}).items():
        cyc = f"{t['cycle_ms']:g} ms" if t.get("cycle_ms") else "no cycle time"
        line = f"ECU frame {name} ({cyc}): {t['frames']} frames"
        if "interval_mean_ms" in t:
            line += f", interval mean {t['interval_mean_ms']:g} ms"
        if "jitter_p50_ms" in t:
            line += (f", jitter p50/p99/max {t['jitter_p50_ms']:g}/{t['jitter_p99_ms']:g}/"
                     f"{t['jitter_max_ms']:g} ms, missed {t['missed']}, bursts {t['bursts']}")
        if t.get("unreadable"):
            line += f", unreadable {t['unreadable']}"
        out.append(line)
    return out


def print_summary(s: dict, file=sys.stderr) -> None:
    t = s["timing"]
    fr = s["frames"]
    print(f"bridge {s['profile']} {s['mode']}: {s['sim_time_s']:.3f} s simulated in {s['wall_s']:.3f} s, "
          f"{t['cycles']} cycles, {t['overruns']} overruns", file=file)
    if "lateness_p99_us" in t:
        print(f"  lateness p50/p99/p99.9/max {t['lateness_p50_us']}/{t['lateness_p99_us']}/"
              f"{t['lateness_p999_us']}/{t['lateness_max_us']} us; TET p99 {t['tet_p99_us']} us "
              f"({100 * t['tet_p99_frac']:.1f} % of the period)", file=file)
    pl = s.get("plant")
    if pl and pl.get("cycles"):         # an FMU plant (hil.fmu.plant): its calls per cycle
        print(f"  FMU {pl['fmu']}: doStep per cycle p50/p99/max {pl['p50_us']}/{pl['p99_us']}/"
              f"{pl['max_us']} us, real-time factor {pl['real_time_factor']}, "
              f"{pl.get('over_period', 0)} cycles over the period", file=file)
    print(f"  {io_line(s)}", file=file)
    print(f"  frames in {fr['in']} (commands {fr['commands_in']}, valid {fr['commands_valid']}), "
          f"out {fr['out']}; rejected {fr['rejected']}; clamped {fr['clamped']}; "
          f"unknown ids {fr['unknown_ids']}; error frames {fr['error_frames']}", file=file)
    for line in ecu_frame_lines(s):
        print(f"  {line}", file=file)
    b = s["bus"]
    print(f"  bus {b['config']}: rcvbuf {b.get('rcvbuf_bytes')} B "
          f"({'applied' if b.get('rcvbuf_applied') else 'not applied'}: {b.get('rcvbuf_how')}), "
          f"kernel drops {b['kernel_drops']}, reopens {b['reopens']}", file=file)
    rt = s["realtime"]
    print("  " + ", ".join(f"{k} {'applied' if v.get('applied') else 'not applied (' + str(v.get('why')) + ')'}"
                           for k, v in rt.items()), file=file)
    print(f"  {interruptions_line(s)}", file=file)
    for ev in s["events"]:
        print(f"  event t={ev['t']:.3f} s: {ev['kind']}", file=file)
    for f in (s.get("ecu") or {}).get("faults", ()):
        print(f"  ECU fault: {f.get('channel')} ({f.get('code')}) at t={f.get('t', 0.0):.3f} s "
              f"in phase {f.get('phase')}: the reference controller stopped the machine", file=file)
