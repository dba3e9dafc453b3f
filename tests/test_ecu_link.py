"""The bench's side channel to the reference controller (hil.runtime.ecu_link): its targets
are parameters of the bench's one control path (``set ecu.NAME``: ``hil ctl``, the pytest
plugin, the live view), applied by the controller at the tick the bench names and booked as
events; the input fault its detection latches is an event of the run (MCAP ``/events`` and
``/log``) and in the run's summary, not only on the controller's stderr. Lockstep benches
(hil_bench), so the cycles are exact."""

from __future__ import annotations

import json

import pytest

from hil.errors import HilError
from hil.io.mcap_read import read_mcap


def _events(log, kind):
    return [(t, e) for t, e in log.messages["/events"] if e["kind"] == kind]


@pytest.mark.hil(ecu_args=["--target", "0.5", "--hold", "3.0"])
def test_a_target_of_the_reference_controller_is_set_at_a_cycle_boundary(hil_bench):
    b = hil_bench
    ecu = b.ecu()
    assert ecu["connected"] and ecu["cycle"] == "lift_hold_lower"
    assert ecu["targets"]["target_height"] == 0.5 and ecu["targets"]["hold"] == 3.0
    b.run_for(0.5)                                  # lifting, the fork still low
    assert b.read("x_fork")["x_fork"] < 0.25
    ack = b.set("ecu.target_height", "300 mm")      # a unit, as hil ctl takes it
    assert ack["k"] == 500 and ack["value"] == pytest.approx(0.3) and ack["old"] == 0.5
    # refused by the bench at once, the run goes on: a bound of the schema (hold >= 0), a
    # name the controller does not offer, a unit of another dimension
    for name, value, why in (("ecu.hold", -1, "out of bounds"), ("ecu.nope", 1, "not a target"),
                             ("ecu.target_height", "3 bar", "target_height")):
        with pytest.raises(HilError, match=why):
            b.set(name, value)
    b.run_for(2.5)
    # the lift now stops at 0.3 m (within the controller's 5 mm band and the sag before
    # the poppet closes, 10 mm as in the example suite) and holds there; with the old
    # target it would pass 0.31 on its way to 0.5
    t_top = b.assert_reaches("x_fork", 0.3, tol=0.010, by=2.5)
    b.assert_in_band("x_fork", 0.0, 0.31, 0.0, 3.0)
    b.assert_in_band("x_fork", 0.29, 0.31, t_top + 0.2, 3.0)
    assert b.ecu()["targets"]["target_height"] == pytest.approx(0.3)
    # the controller applied it at the tick the bench named: cycle 500, in lockstep exactly
    applied = b.events("ecu_param")
    assert [(e["k"], e["name"], e["value"], e["old"], e["for_k"]) for e in applied] == \
        [(500, "target_height", pytest.approx(0.3), 0.5, 500)]
    ctl = [e for e in b.events("control") if e.get("ecu")]
    assert [(e["k"], e["name"]) for e in ctl] == [(500, "ecu.target_height")]
    b.close()
    # in the MCAP: both events at cycle 500's log time, and the change in the Log panel's topic
    log = read_mcap(b.log_path, topics=["/events", "/log"])
    (t_p, p), = _events(log, "ecu_param")
    assert t_p == 500 * 1_000_000 and p["value"] == pytest.approx(0.3)
    assert any(t == 500 * 1_000_000 and m["message"].startswith("ecu_param name=target_height")
               for t, m in log.messages["/log"])
    summary = json.loads(b.summary_path.read_text())
    assert summary["ecu"]["applied"][0]["k"] == 500


@pytest.mark.hil(ecu_args=["--target", "0.5"])
def test_the_reference_controllers_input_fault_is_in_the_events_the_mcap_and_the_summary(hil_bench):
    b = hil_bench
    b.at(1.0, "fault", "p_cyl", "open_wire")        # mid-lift
    b.run_for(1.2)
    # its detection: the channel decodes to NaN from cycle 1000's frames on; the stop
    # latches at the fault_debounce-th such tick (5 ms of 1 ms: tick 1004)
    n = round(b.profile.controller.fault_debounce / b.period_s)
    (f,) = b.ecu()["faults"]
    assert (f["channel"], f["code"], f["k"]) == ("p_cyl", "open_wire", 1000 + n - 1)
    (ev,) = b.events("ecu_fault")
    assert ev["k"] == f["k"] and ev["channel"] == "p_cyl" and ev["phase"] == "lift"
    b.close()
    summary = json.loads(b.summary_path.read_text())
    assert summary["ecu"]["faults"] == [f]
    assert [e["kind"] for e in summary["events"]].count("ecu_fault") == 1
    assert "ECU fault: p_cyl (open_wire)" in (b.out / "bridge.stderr").read_text()
    log = read_mcap(b.log_path, topics=["/events", "/log"])
    (t_e, e), = _events(log, "ecu_fault")
    assert t_e == f["k"] * 1_000_000 and e["code"] == "open_wire"
    # in Foxglove's Log panel as an error (foxglove.LogLevel 4)
    errs = [m for _t, m in log.messages["/log"] if m["level"] == 4]
    assert len(errs) == 1 and errs[0]["message"].startswith("ecu_fault channel=p_cyl code=open_wire")


def test_a_real_time_failure_says_when_the_bench_lost_real_time(tmp_path):
    """In real time a watchdog the test did not cause (no stop_ecu, no pause_link before
    it) is named in every failed assertion: the failure may be the machine's. One the test
    caused, and any in lockstep, is not."""
    from hil.testing.bench import BenchSpec, HilAssertion, HilBench
    b = HilBench(BenchSpec(mode="realtime"), tmp_path)       # not started: the events only
    wd = b.profile.bridge.watchdog_cycles
    evs = [{"kind": "watchdog", "k": 1695, "t": 1.695, "last_valid_k": 1695 - wd},
           {"kind": "watchdog", "k": 4050, "t": 4.05, "last_valid_k": 4050 - wd}]
    b.events_path.write_text("".join(json.dumps(e) + "\n" for e in evs))
    b._silenced.append((4.0, float("inf")))                  # stop_ecu at 4 s
    assert [e["k"] for e in b.lost_real_time()] == [1695]
    msg = str(b._fail("x_fork did not reach 0.5"))
    assert msg.startswith("x_fork did not reach 0.5\n  note: real time was not held")
    assert "t=1.695 s" in msg and "4.050" not in msg
    b._silenced.append((1.6, 1.65))                           # a pause_link before it
    assert b.lost_real_time() == [] and "note" not in str(b._fail("x"))
    lock = HilBench(BenchSpec(mode="fast"), tmp_path / "fast")
    lock.events_path.write_text(json.dumps(evs[0]) + "\n")
    assert isinstance(lock._fail("x"), HilAssertion) and str(lock._fail("x")) == "x"
