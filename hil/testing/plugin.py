"""The pytest plugin (entry point ``pytest11``: ``hil``): options, the ``hil_bench`` fixture,
the ``hil`` marker, YAML scenarios (``*.hil.yaml``) and the failure report.

Options: ``--hil-profile`` (default forklift), ``--hil-bus``, ``--hil-channel``,
``--hil-bus-opt K=V`` (repeatable), ``--hil-ecu reference|none`` (default reference: the
reference controller is started as the ECU; none: the ECU under test is on the bus),
``--hil-ecu-arg ARG`` (repeatable, passed to the reference controller, e.g.
``--no-fault-detection``; appended to an ECU command), ``--hil-mode fast|realtime``
(default fast, lockstep), ``--hil-ecu-cmd "CMD"`` (the ECU under test started as a command,
with placeholders such as ``{port}``: hil.testing.bench.ecu_command, docs/ecu_tests.md),
``--hil-ecu-ready S`` (wall seconds for its first valid command frame, default 10).

The marker ``@pytest.mark.hil(profile=..., mode=..., ecu=..., ecu_args=[...],
run_args=[...], ecu_expected=..., ecu_cmd=..., ecu_ready=...)`` overrides them for one test
(a test that needs real time says ``mode="realtime"``; one that runs the bench without an
ECU, ``ecu_expected=False``; a marker's ECU command runs in the test file's folder).

The ECU verdict: a test whose ECU under test never connected (no valid command frame), had
every frame of a command rejected, or fell silent (the bench's watchdog) without a
``stop_ecu`` or ``pause_link`` before it is an error (at teardown), not a pass; a failed
test gets the same line in its report.

Every test on a bench gets an HTML report beside its MCAP log (``report.html``,
hil.testing.html_report): its checks with what they measured, the plots, the faults, the
events, the ECU's frame timing; its figures are JUnit properties too, and the session's
reports are listed once at its end (``hil-reports.html`` in pytest's base temporary folder).

On a failing test the report names the MCAP log and attaches a PNG of the signals the test
asserted on: as ``user_properties`` ``hil_log`` and ``hil_plot`` (``--junitxml`` writes them
as ``<property>``), as a section ``hil`` of the report, and as the JUnit attachment line
``[[ATTACHMENT|PATH]]`` on the test's stdout (in the XML with ``-o junit_logging=system-out``,
which CI servers such as Jenkins read as an attached file).
"""

from __future__ import annotations

import pytest

from hil.errors import HilError
from hil.testing.bench import ECU_READY_S, ECUS, MODES, HilBench
from hil.testing.report import (BENCH_ATTR, NO_ECU_ATTR, attach_report, html_report_hook,
                                judge_ecu, raise_no_ecu, reports_summary, spec_for)
from hil.testing.scenario import ScenarioFile


def pytest_addoption(parser):
    g = parser.getgroup("hil", "hardware-in-the-loop bench (hil.testing)")
    g.addoption("--hil-profile", default="forklift", help="profile of the bench (name or file)")
    g.addoption("--hil-bus", default=None, help="python-can interface (default: the profile's)")
    g.addoption("--hil-channel", default=None, help="python-can channel (default: the profile's)")
    g.addoption("--hil-bus-opt", action="append", default=[], metavar="K=V",
                help="extra python-can bus option (repeatable)")
    g.addoption("--hil-ecu", choices=ECUS, default="reference",
                help="reference: start the reference controller as the ECU; none: the ECU "
                     "under test is on the bus")
    g.addoption("--hil-ecu-arg", action="append", default=[], metavar="ARG",
                help="argument for the reference controller (repeatable)")
    g.addoption("--hil-mode", choices=MODES, default="fast",
                help="fast: lockstep, simulated time exact; realtime: the 1 ms loop")
    g.addoption("--hil-ecu-cmd", default=None, metavar="CMD",
                help="start the ECU under test as this command ({python} {bus} {channel} "
                     "{port} {profile} {dbc} {mode} {out}; HIL_BUS, HIL_CHANNEL, HIL_PORT, "
                     "... in its environment)")
    g.addoption("--hil-ecu-ready", type=float, default=ECU_READY_S, metavar="S",
                help="wall seconds the ECU command has for its first valid command frame")


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "hil(profile=None, mode=None, ecu=None, ecu_args=None, run_args=None, "
                   "ecu_cmd=None, ecu_ready=None): "
                   "the bench this ECU test needs (hil.testing)")


@pytest.fixture
def hil_bench(request, tmp_path):
    """A started :class:`hil.testing.bench.HilBench` in the test's tmp folder; stopped after
    the test, its log kept there. A test whose ECU did not take part (never connected, every
    command rejected, silent while the test did not silence it) is an error at teardown,
    not a pass (:meth:`HilBench.ecu_verdict`; ``ecu_expected=False`` in the marker: no ECU
    is expected)."""
    spec = spec_for(request.config, request.node.get_closest_marker("hil"),
                    where=request.node.path.parent)
    bench = HilBench(spec, tmp_path / "hil")
    setattr(request.node, BENCH_ATTR, bench)
    try:
        why = None
        try:
            bench.start()
        except HilError as e:      # a bench or an ECU that did not come up: one line
            why = str(e)
        if why is not None:
            pytest.fail(f"hil: {why}", pytrace=False)
        yield bench
    finally:
        bench.close()
    raise_no_ecu(request.node)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    bench = getattr(item, BENCH_ATTR, None)
    if bench is None:
        return
    html_report_hook(item, rep, bench)      # every test: its HTML report (hil.testing.report)
    if rep.when != "call":
        return
    judge_ecu(item, rep, bench)
    if rep.failed:
        attach_report(item, rep, bench)


def pytest_report_teststatus(report, config):
    """The call of a test whose ECU did not take part is not counted as passed: its
    teardown reports the error (hil.testing.report.judge_ecu)."""
    if report.when == "call" and report.passed and getattr(report, NO_ECU_ATTR, None):
        return "", "", ""
    return None


def pytest_terminal_summary(terminalreporter, config):
    reports_summary(config, terminalreporter)


def pytest_collect_file(parent, file_path):
    """A YAML scenario ``*.hil.yaml`` is a test (hil.testing.scenario)."""
    if file_path.name.endswith(".hil.yaml"):
        return ScenarioFile.from_parent(parent, path=file_path)
    return None
