"""What the plugin and the scenarios share: the bench of a test from the options and its
marker, the report of a failed ECU test (the log named, the plot attached), and the HTML
report of every test on a bench (hil.testing.html_report), listed once per session."""

from __future__ import annotations

import inspect
import re

import pytest

from hil.errors import HilError
from hil.testing import html_report
from hil.testing.bench import BenchSpec, HilBench

BENCH_ATTR = "_hil_bench"      # the item's bench, for the report hook
NO_ECU_ATTR = "_hil_no_ecu"    # why the ECU did not take part (item and call report)
VERDICT_ATTR = "_hil_verdict"  # the verdict taken before the bench was closed (scenarios)
OUTCOME_ATTR = "_hil_outcome"  # (outcome, failure text) of the test, for its HTML report
REPORTS = pytest.StashKey[list]()   # the session's (nodeid, outcome, report path)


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
              ecu_expected=True, ecu_cmd=opt("--hil-ecu-cmd"), ecu_cwd=None,
              ecu_ready=opt("--hil-ecu-ready"))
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


def judge_ecu(item, rep, bench: HilBench) -> None:
    """After the call of an ECU test: did the ECU take part (HilBench.ecu_verdict)? A
    passed call whose ECU did not is booked on the item and its report, and the teardown
    raises it (:func:`raise_no_ecu`: an error, not a pass); a failed one gets the line in
    its report."""
    if hasattr(item, VERDICT_ATTR):
        why = getattr(item, VERDICT_ATTR)
    else:
        try:
            why = bench.ecu_verdict()
        except (HilError, OSError) as e:   # the bench is gone: its own failure says why
            why = None if rep.failed else f"the ECU verdict could not be taken: {e}"
    if not why:
        return
    if rep.failed:
        rep.sections.append(("hil ECU", why))
        return
    setattr(item, NO_ECU_ATTR, why)
    setattr(rep, NO_ECU_ATTR, why)


def raise_no_ecu(item) -> None:
    """At teardown: the ECU verdict booked by :func:`judge_ecu`, as an error (pytest's
    error of the test's teardown, one line; in JUnit XML an ``<error>``)."""
    why = getattr(item, NO_ECU_ATTR, None)
    if why:
        pytest.fail(f"hil: {why}", pytrace=False)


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
    lines = ([f"MCAP log: {bench.log_path}"] + ([f"plot: {png}"] if png else [])
             + [f"report: {bench.out / html_report.REPORT_NAME}"])
    rep.sections.append(("hil", "\n".join(lines)))
    if png is not None:
        line = f"[[ATTACHMENT|{png}]]\n"
        rep.sections.append(("Captured stdout hil", line))
        # junitxml writes the test's stdout from its teardown report, built from these
        item.add_report_section("call", "stdout", line)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)[:120]




def html_report_hook(item, rep, bench: HilBench) -> None:
    """Every phase's report of a test on a bench: the outcome kept; in the call, the
    histories of the signals the test read fetched while the bench runs; at the teardown
    (the bench stopped, its summary written) the HTML report written beside the MCAP log
    and its figures added to the JUnit properties (junitxml reads the teardown report's)."""
    if rep.failed or rep.when == "call":
        if rep.when == "call" or not hasattr(item, OUTCOME_ATTR):
            kind = ("error" if rep.when != "call" else
                    "failed" if rep.failed else "skipped" if rep.skipped else "passed")
            setattr(item, OUTCOME_ATTR, (kind, rep.longreprtext if rep.failed else ""))
    if rep.when == "call":
        try:
            html_report.collect(bench)
        except Exception as e:          # the report must not hide the test's own result
            rep.sections.append(("hil", f"report: signals not fetched: {type(e).__name__}: {e}"))
        return
    if rep.when != "teardown":
        return
    outcome, error = getattr(item, OUTCOME_ATTR, ("error", "the test did not run"))
    if rep.failed:                      # the teardown's own error (the bench's stop, a verdict)
        outcome, error = "error", "\n\n".join(x for x in (error, rep.longreprtext) if x)
    sc = getattr(item, "scenario", None)
    obj = getattr(item, "obj", None)
    desc = sc.description if sc is not None else inspect.cleandoc(getattr(obj, "__doc__", None) or "")
    try:
        path = html_report.write(bench, title=item.name, nodeid=item.nodeid, outcome=outcome,
                                 error=error, description=desc)
    except Exception as e:
        rep.sections.append(("hil", f"HTML report failed: {type(e).__name__}: {e}"))
        item.config.stash.setdefault(REPORTS, []).append((item.nodeid, outcome, None))
        return
    props = html_report.properties(bench, path)
    item.user_properties.extend(props)
    rep.user_properties = list(rep.user_properties) + props
    item.config.stash.setdefault(REPORTS, []).append((item.nodeid, outcome, path))


def reports_summary(config, terminal) -> None:
    """Once per session: where the HTML reports are (a page listing them)."""
    entries = config.stash.get(REPORTS, [])
    if not entries:
        return
    written = [e for e in entries if e[2] is not None]
    index = config._tmp_path_factory.getbasetemp() / html_report.INDEX_NAME
    html_report.write_index(index, written)
    failed = len(entries) - len(written)
    terminal.write_line(f"hil: HTML reports of {len(written)} tests, listed in {index}"
                        + (f" ({failed} could not be written: see their hil sections)"
                           if failed else ""))
