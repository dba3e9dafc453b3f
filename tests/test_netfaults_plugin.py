"""Network faults and the restbus from a test: the pytest plugin's ``hil_bench.net_fault``
and ``hil_bench.restbus`` (hil.testing.bench), scenario steps (``net_fault``, ``net_clear``,
``restbus``: checked when the scenario is collected), and ``hil ctl net-fault``; against
the reference controller on tests/profiles/forklift_net.yaml, in lockstep."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.testing.bench import BenchSpec, HilAssertion, HilBench
from test_playbus import write_trace
from hil.testing.scenario import ScenarioError, load_scenario, run_scenario

NET = Path(__file__).resolve().parent / "profiles" / "forklift_net.yaml"


def _crc_fault_run(tmp_path, ecu_args=()):
    with HilBench(BenchSpec(profile=str(NET), ecu_args=list(ecu_args)), tmp_path) as b:
        b.run_for(1.0)
        ack = b.net_fault("HIL_DRIVE", "crc", seconds=1.0)
        b.run_for(1.4)
        evs = b.events("net_fault") + b.events("net_fault_end")
        try:
            # the controller's frame timeout (0.5 s) stops the pump: every command 0
            b.assert_in_band("cmd.speed_ref", -1e-6, 1e-6, 1.6, 2.4)
            caught = None
        except HilAssertion as e:
            caught = e
        verdict = b.ecu_verdict()
    return ack, evs, caught, verdict


def test_hil_bench_net_fault_the_controller_stops_and_one_without_the_check_fails(tmp_path):
    """Two benches with the reference controller as processes (hil run and hil controller
    started, about 10 s each on a loaded machine): the one with its frame timeout stops the
    pump, the one started with --no-frame-timeout fails the same assertion."""
    ack, evs, caught, verdict = _crc_fault_run(tmp_path / "on")
    assert ack["k"] == 1000 and ack["fault"]["fault"] == "crc"
    assert [(e["kind"], e["k"]) for e in evs] == [("net_fault", 1000), ("net_fault_end", 2000)]
    assert caught is None and verdict is None
    # the same test against a controller that ignores the fault: red
    ack, evs, caught, verdict = _crc_fault_run(tmp_path / "off", ["--no-frame-timeout"])
    assert caught is not None and "cmd.speed_ref" in str(caught)


def _write(tmp_path, steps):
    p = tmp_path / "n.hil.yaml"
    p.write_text(f"duration: 2.0\nprofile: {NET}\nsteps:\n{steps}\n")
    return p


@pytest.mark.parametrize("step, expected", [
    ("{at: 1, net_fault: {frame: HIL_NOPE, kind: drop}}",
     "steps[0].net_fault: net_fault: frame 'HIL_NOPE': not a frame the bench sends (its "
     "frames: HIL_LIFT, HIL_DRIVE)"),
    ("{at: 1, net_fault: {frame: HIL_LIFT, kind: drop, seconds: 5}}",
     "steps[0].net_fault: net_fault: seconds: 5 s out of bounds (> 0, <= 2 s; the run's duration)"),
    ("{at: 1, net_fault: {frame: HIL_LIFT, kind: burst, value: 99}}",
     "steps[0].net_fault: net_fault: burst: 99 copies out of bounds (>= 2, <= 64 copies)"),
    ("{at: 1, net_fault: {frame: HIL_LIFT, knd: drop}}", "steps[0].net_fault"),
    ("{at: 1, net_clear: {frame: HIL_NOPE}}", "steps[0].net_clear: net_fault: frame 'HIL_NOPE'"),
    ("{at: 1, restbus: {node: TV, send: false}}",
     "steps[0].restbus: node 'TV': not a restbus node of profile forklift_net (nodes: DSP, ENG)"),
    ("{at: 1, restbus: {node: DSP, send: maybe}}", "steps[0].restbus.send: 'maybe' must be true or false"),
])
def test_net_steps_are_checked_when_the_scenario_is_collected(tmp_path, step, expected):
    with pytest.raises(ScenarioError) as e:
        load_scenario(_write(tmp_path, f"  - {step}"))
    assert expected in str(e.value) and "\n" not in str(e.value)


def test_good_net_steps_load(tmp_path):
    sc = load_scenario(_write(tmp_path, "\n".join([
        "  - {at: 0.5, net_fault: {frame: HIL_LIFT, kind: delay, value: 5 ms, seconds: 0.5}}",
        "  - {at: 1.0, net_fault: {kind: bus_off, seconds: 0.1}}",
        "  - {at: 1.2, net_clear: {}}",
        "  - {at: 1.5, restbus: {node: DSP, send: false}}",
        "  - expect: {event: net_fault, after: 0.4, within: 0.2}"])))
    assert [a for _t, a, _x in sc.stimuli] == ["net_fault", "net_fault", "net_clear", "restbus"]


def test_a_scenario_with_a_net_fault_runs_it_at_its_time(tmp_path):
    """The scenario's steps reach the bench (run_scenario, as ``hil test`` runs it): the
    frame's CRC corrupted for 1 s at t = 1 s, the controller's stop after its timeout
    expected and met; a restbus node off, a recorded bus, a stimulus on a restbus signal,
    each at its time. (The same check against a controller without the timeout is red in
    the test above.)"""
    p = tmp_path / "crc.hil.yaml"
    p.write_text(f"""
name: a corrupt HIL_DRIVE stops the pump
profile: {NET}
duration: 2.4
steps:
  - {{at: 1.0, net_fault: {{frame: HIL_DRIVE, kind: crc, seconds: 1.0}}}}
  - {{at: 1.0, restbus: {{node: DSP, send: false}}}}
  - {{at: 0.5, play_bus: {{file: other.asc}}}}
  - {{at: 0.2, stimulus: {{target: restbus.DSP_STATUS.DspBright, kind: ramp, from: 0, to: 100, seconds: 0.5}}}}
  - expect: {{event: stimulus_end, after: 0.69, within: 0.02}}
  - expect: {{event: play_bus, after: 0.49, within: 0.02}}
  - expect: {{event: net_fault, after: 0.99, within: 0.02}}
  - expect: {{event: restbus_node, after: 0.99, within: 0.02}}
  - expect: {{signal: cmd.speed_ref, band: [-0.000001, 0.000001], from: 1.6, to: 2.4}}
""")
    write_trace(tmp_path / "other.asc", [(0.0, 0x777, [1]), (0.1, 0x0C1, [0] * 8)])
    sc = load_scenario(p)
    spec = BenchSpec(profile=str(NET), run_args=sc.marker["run_args"])   # as the plugin's
    with HilBench(spec, tmp_path / "run") as b:
        run_scenario(sc, b)
        evs = b.events("net_fault") + b.events("restbus_node") + b.events("play_bus_end")
    assert [(e["kind"], e["k"]) for e in evs] == [("net_fault", 1000), ("restbus_node", 1000),
                                                  ("play_bus_end", 500)]
    assert evs[2]["sent"] == 1              # the recorded LIFT_CMD is not played
