"""What the plugin and the scenarios share: the bench of a test from the options and its
marker, and the report of a failed ECU test (the log named, the plot attached)."""

from __future__ import annotations

import re

import pytest

from hil.testing.bench import BenchSpec, HilBench

BENCH_ATTR = "_hil_bench"      # the item's bench, for the report hook


def spec_for(config, marker=None, where=None, **over) -> BenchSpec:
    """The bench of a test: command-line options, then the marker, then ``over``. An ECU
    command of the marker runs in ``where`` (the test file's folder) unless the marker
    names its ``ecu_cwd``; one of ``--hil-ecu-cmd`` in the current folder. ``--hil-ecu
    none`` on the command line means the ECU under test is on the bus: no ECU command of a
    marker or scenario is started."""
    opt = config.getoption
    kw = dict(profile=opt("--hil-profile"), bus=opt("--hil-bus"), channel=opt("--hil-channel"),
              bus_opts=list(opt("--hil-bus-opt")), ecu=opt("--hil-ecu"),
              ecu_args=list(opt("--hil-ecu-arg")), mode=opt("--hil-mode"), run_args=[],
              ecu_cmd=opt("--hil-ecu-cmd"), ecu_cwd=None, ecu_ready=opt("--hil-ecu-ready"))
    mk = marker.kwargs if marker is not None else {}
    if mk.get("ecu_cmd") and "ecu_cwd" not in mk and where is not None:
        kw["ecu_cwd"] = str(where)
    for src in (mk, over):
        for k, v in src.items():
            if v is None:
                continue
            if k in ("ecu_args", "run_args", "bus_opts"):
                kw[k] = kw[k] + list(v)
            elif k in kw:
                kw[k] = v
            else:
                raise pytest.UsageError(f"hil marker: unknown argument {k!r}")
    if opt("--hil-ecu") == "none":
        kw["ecu"], kw["ecu_cmd"] = "none", None
    return BenchSpec(**kw)


def attach_report(item, rep, bench: HilBench) -> None:
    """Name the log and attach the plot of a failed ECU test (see the module docstring)."""
    png = None
    try:
        png = bench.plot(bench.out / f"{_safe(item.name)}.png")
    except Exception as e:          # a plot that fails must not hide the test's failure
        rep.sections.append(("hil", f"plot failed: {type(e).__name__}: {e}"))
    props = [("hil_log", str(bench.log_path))]
    if png is not None:
        props.append(("hil_plot", str(png)))
    item.user_properties.extend(props)
    rep.user_properties = list(rep.user_properties) + props
    lines = [f"MCAP log: {bench.log_path}"] + ([f"plot: {png}"] if png else [])
    rep.sections.append(("hil", "\n".join(lines)))
    if png is not None:
        line = f"[[ATTACHMENT|{png}]]\n"
        rep.sections.append(("Captured stdout hil", line))
        # junitxml writes the test's stdout from its teardown report, built from these
        item.add_report_section("call", "stdout", line)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)[:120]


