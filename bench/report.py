#!/usr/bin/env python3
"""Write docs/benchmarks.md from the JSON that ``hil bench --out F.json`` writes.

    python bench/report.py out/bench.json docs/benchmarks.md [--date YYYY-MM-DD]
    hil bench --out out/bench.json --report docs/benchmarks.md

The measured figures of the project live in that one page, dated once, so that docstrings
and design pages can say why a thing is built as it is without carrying numbers that go
stale. The page is a set of tables, one per part, each row a figure of the JSON with what it
measures and its goal (met / missed is worked out here from the figure). A figure the JSON
lacks (its benchmark was not run, or the build cannot measure it) shows as "not measured";
JSON keys this file does not know are listed at the end, so a new figure is never lost.

Text below the line ``<!-- kept by bench/report.py -->`` in an existing output file is kept
as it is: observations that need more than one run (spreads over many runs, comparisons of
two configurations) go there, by hand.
"""

from __future__ import annotations

import argparse
import json
import math
import operator
import sys
import time
from pathlib import Path

KEEP_MARKER = "<!-- kept by bench/report.py -->"

# (section, benchmark name for --only, [(key, what it measures, goal)]); goal: (op, value) or None
SECTIONS: list[tuple[str, str, list[tuple[str, str, tuple[str, float] | None]]]] = [
    ("Plant", "forklift", [
        ("forklift_rtf", "forklift real-time factor: the Table I lift at the profile's step (31.25 us), one core, best of 5", (">=", 200)),
        ("forklift_rtf_median", "the same, median of the 5 runs", None),
        ("forklift_rtf_cpu", "the same per CPU second of the process", None),
        ("forklift_step_ns", "wall time of one plant step [ns]", None),
        ("forklift_import_s", "fresh process: import the rig and run its first step, warm numba cache [s]", None),
        ("forklift_torque_rise_ms", "10-90 % rise of the motor torque after a torque reference step [ms]", None),
    ]),
    ("Plant", "wheel_loader", [
        ("wheel_loader_rtf", "wheel-loader real-time factor: Figure 11 cycle, one call per 1 ms row at the 0.2 ms step", (">=", 100)),
        ("wheel_loader_dt_conv_rel", "largest relative difference of the convergence metrics, dt against dt/10", ("<=", 0.001)),
        ("sweep_wall_s", "`hil sweep accumulator`: 25 cases, 2 processes, whole command [s]", ("<=", 30)),
    ]),
    ("Reference controller (its task in-process, the bus taken out)", "controller", [
        ("controller_forklift_cpu_us_per_tick", "forklift: CPU per 1 ms tick, UDS server and DTC memory on, nothing asked [us]", None),
        ("controller_wheel_loader_j1939_cpu_us_per_tick", "wheel loader on J1939: CPU per 10 ms tick, UDS, DTC memory and DM1 on, nothing asked [us]", None),
    ]),
    ("Bridge loop (60 s at 1 kHz against an ECU process)", "loop", [
        ("loop_lateness_p50_us", "lateness of the cycle start, median [us]", None),
        ("loop_lateness_p99_us", "lateness p99 [us]", ("<=", 20)),
        ("loop_lateness_p999_us", "lateness p99.9 [us]", ("<=", 500)),
        ("loop_lateness_max_us", "lateness max [us]", None),
        ("loop_overruns", "cycles that ended after the next deadline", None),
        ("loop_cycles", "cycles run", None),
        ("loop_bus_io", "where the bus I/O ran (thread / cycle)", None),
        ("loop_tet_p50_us", "task execution time, median [us]", None),
        ("loop_tet_p99_frac", "task execution time p99, fraction of the period", ("<=", 0.10)),
        ("loop_output_latency_p50_us", "cycle start until its last sensor frame is with the kernel, median [us]", None),
        ("loop_output_latency_p99_us", "the same, p99 [us]", None),
        ("loop_io_rx_cpu_us_per_cycle", "receive thread's CPU per cycle (not in TET) [us]", None),
        ("loop_io_tx_cpu_us_per_cycle", "transmit thread's CPU per cycle (not in TET) [us]", None),
        ("loop_cpu_us_per_cycle", "the bridge's whole CPU per cycle: mean TET + the I/O threads [us]", None),
        ("loop_interruptions", "periodic interruptions of the loop's CPU found at start (rate, cost)", None),
        ("loop_rejected", "command frames rejected", None),
        ("loop_sched_fifo", "SCHED_FIFO applied", None),
        ("loop_mlockall", "mlockall applied", None),
        ("roundtrip_p50_periods", "ECU command until its effect shows in a sensor frame, median [periods]", None),
        ("roundtrip_p99_periods", "the same, p99 [periods]", ("<=", 2)),
        ("roundtrip_mid_p50_periods", "until the torque is half way to its new level, median [periods]", None),
        ("roundtrip_mid_p99_periods", "the same, p99 [periods]", None),
        ("roundtrip_swing_nm", "torque swing of the round-trip test [N*m]", None),
        ("roundtrip_samples", "round trips measured", None),
        ("rx_frames_per_s", "most command frames per second received, checked and decoded with <= 0.1 % loss", (">=", 9000)),
        ("rx_offered_per_s", "frames per second offered at that step", None),
        ("rx_lost", "frames lost at that step (the kernel's drop count)", None),
    ]),
    ("Logging and replay", "io", [
        ("mcap_msgs_per_s", "MCAP messages written per wall second, 250 offered a cycle at 1 kHz", (">=", 200000)),
        ("mcap_dropped", "messages dropped in that run", ("<=", 0)),
        ("mcap_offered_msgs_per_s", "messages offered per second", None),
        ("mcap_writer_msgs_per_cpu_s", "messages per CPU second of the writer process", None),
        ("mcap_lateness_p99_ratio", "loop lateness p99 with demo-like logging on / off (median of 3 runs each)", ("<=", 1.10)),
        ("loop_lateness_p99_log_on_us", "lateness p99 with logging [us]", None),
        ("loop_lateness_p99_log_off_us", "lateness p99 without logging [us]", None),
        ("loop_tet_p99_log_on_us", "TET p99 with logging [us]", None),
        ("loop_tet_p99_log_off_us", "TET p99 without logging [us]", None),
        ("mcap_log_cpu_us_per_cycle", "CPU the demo-like logging adds to a cycle [us]", None),
        ("mcap_bytes_per_hour", "MCAP size per hour of the bench's demo-like load [B]", None),
        ("replay_rtf", "replay of a 20 s, 1 kHz forklift session to the plant, multiple of real time", (">=", 100)),
    ]),
    ("FMI plants (1 ms cycle)", "fmu", [
        ("fmu_rig_cycle_p50_us", "the forklift rig (numba, 32 steps of 31.25 us): one cycle's plant call, p50 [us]", None),
        ("fmu_rig_cycle_p99_us", "the same, p99 [us]", None),
        ("fmu_rig_rtf", "the same, simulated over wall time of 2000 cycles", None),
        ("fmu_rig_loop_tet_p99_us", "the bridge's TET p99 with it, paced, virtual bus, no ECU [us]", None),
        ("fmu_lift_cycle_p50_us", "the lab's C lift FMU (500 steps of 2 us a doStep, FMPy): one cycle's set, doStep, get, p50 [us]", None),
        ("fmu_lift_cycle_p99_us", "the same, p99 [us]", None),
        ("fmu_lift_rtf", "the same, simulated over wall time", None),
        ("fmu_lift_loop_tet_p99_us", "the bridge's TET p99 with it [us]", None),
        ("fmu_forklift_fmu_cycle_p50_us", "the forklift exported by hil fmu export (pythonfmu): one cycle, p50 [us]", None),
        ("fmu_forklift_fmu_cycle_p99_us", "the same, p99 [us]", None),
        ("fmu_forklift_fmu_rtf", "the same, simulated over wall time", None),
        ("fmu_forklift_fmu_loop_tet_p99_us", "the bridge's TET p99 with it [us]", None),
        ("fmu_crane_cycle_p50_us", "crane-fmu's MobileCrane.fmu (Python, PythonFMU): one cycle, p50 [us]", None),
        ("fmu_crane_cycle_p99_us", "the same, p99 [us]", None),
        ("fmu_crane_rtf", "the same, simulated over wall time (< 1: slower than real time)", None),
        ("fmu_crane_loop_tet_p99_us", "the bridge's TET p99 with it, at --scale 0.05 [us]", None),
    ]),
    ("Calibration", "calibrate", [
        ("calibrate_wall_s", "`hil calibrate` on a 60 s forklift session at 1 kHz with one effect to find, fresh process [s]", ("<=", 60)),
    ]),
]

MACHINE = [("machine_cores", "{} cores"), ("machine_cpu", "CPU {}"), ("python_version", "Python {}"),
           ("numba_version", "numba {}")]
_OPS = {">=": operator.ge, "<=": operator.le}


def fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            return str(v)
        if v == int(v) and abs(v) >= 1000:
            return f"{int(v):,}"
        if abs(v) >= 1e6:
            return f"{v:.3g}"
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "; ".join(fmt(x) for x in v) if v else "none"
    return str(v).replace("|", "/")


def verdict(v, goal) -> str:
    if goal is None:
        return ""
    op, ref = goal
    if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
        return ""
    return "met" if _OPS[op](v, ref) else "missed"


def render(figures: dict, date: str, kept: str = "") -> str:
    lines = ["# Benchmarks", "",
             "Measured figures of the project, all in one place. This page is written by",
             "`bench/report.py` from the JSON of `hil bench --out F.json` "
             "(`hil bench --report docs/benchmarks.md` does both);",
             "the design pages say why each part is built as it is and point here for numbers.", "",
             f"Measured: {date}.", ""]
    mach = [label.format(fmt(figures[k])) for k, label in MACHINE if k in figures]
    if mach:
        lines += ["Machine: " + ", ".join(mach) + ".", ""]
    lines += ["Speed is given as ratios measured in one run (real-time factors, per CPU second) where",
              "it can be, since a shared machine's wall time varies from run to run. Benchmarks print;",
              "no test ever fails on a timing. Re-run one part with `hil bench --only NAME`.", ""]
    known = set(k for k, _ in MACHINE) | {"date_utc"}
    last_title = None
    for title, bench, rows in SECTIONS:
        if title != last_title:
            lines += [f"## {title}", ""]
            last_title = title
        lines += [f"`hil bench --only {bench}`:", "",
                  "| figure | what | value | goal |", "|---|---|---|---|"]
        for key, what, goal in rows:
            known.add(key)
            v = figures.get(key)
            val = fmt(v) if key in figures else "not measured"
            g = "" if goal is None else f"{goal[0]} {fmt(goal[1])}"
            vd = verdict(v, goal)
            lines.append(f"| `{key}` | {what} | {val} | {g}{' (' + vd + ')' if vd else ''} |")
        lines.append("")
    other = sorted(k for k in figures if k not in known)
    if other:
        lines += ["## Other figures", "", "| figure | value |", "|---|---|"]
        lines += [f"| `{k}` | {fmt(figures[k])} |" for k in other]
        lines.append("")
    lines += [KEEP_MARKER, ""]
    text = "\n".join(lines)
    if kept.strip():
        text += kept.lstrip("\n")
        if not text.endswith("\n"):
            text += "\n"
    return text


def write_report(json_path: str | Path, md_path: str | Path, date: str | None = None) -> Path:
    figures = json.loads(Path(json_path).read_text())
    md = Path(md_path)
    kept = ""
    if md.exists():
        old = md.read_text()
        if KEEP_MARKER in old:
            kept = old.split(KEEP_MARKER, 1)[1]
    if date is None:
        date = figures.get("date_utc") or time.strftime(
            "%Y-%m-%d", time.gmtime(Path(json_path).stat().st_mtime))
    md.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(render(figures, date, kept))
    return md


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Write the benchmarks page from hil bench JSON.")
    ap.add_argument("json", metavar="F.json")
    ap.add_argument("markdown", metavar="OUT.md")
    ap.add_argument("--date", default=None, help="date of the measurement (default: the JSON's date_utc, else its mtime)")
    a = ap.parse_args(argv)
    try:
        out = write_report(a.json, a.markdown, a.date)
    except (OSError, ValueError) as e:
        print(f"report: {a.json}: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
