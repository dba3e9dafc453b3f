"""An FMU plant in the bridge (hil.fmu.plant): stepped through the bridge's plant interface,
its tunable parameters set on the FMU at a cycle boundary by the control path, the cost of
every cycle's doStep in the summary, and an FMU too slow for the period told in one line
before the run."""

from __future__ import annotations

import math
import subprocess
import uuid

import numpy as np
import pytest

from fmu_helpers import variant
from hil.commands.demo import hil_command
from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.fmu.plant import preflight_line
from hil.runtime.bridge import Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.control import Control
from hil.runtime.spec import RunSpec

VR_PAYLOAD = 49          # lift.c's value reference of load.payload


@pytest.fixture
def bench(lift_fmu):
    prof = load_profile(lift_fmu.parent / "lift.yaml")
    chans = profile_channels(prof)
    c = contract_for(prof, channels=chans, warn=lambda m: None)
    bus = ManagedBus(BusConfig("virtual", f"f-{uuid.uuid4().hex[:8]}",
                               {"receive_own_messages": False}, 0))
    bus.open()
    br = Bridge(c, prof.make_plant(), RunSpec.from_profile(prof, mode="fast", realtime_setup=False),
                bus, channels=chans)
    ctl = Control(br.port, history_s=1.0)
    yield br, ctl
    bus.close()
    br.plant.close()


def test_set_reaches_the_fmu_at_the_next_cycle_boundary(bench):
    br, ctl = bench
    fmu = br.plant.slave
    i_x = br.model.outputs.index("x_fork")
    i_pc = br.model.outputs.index("p_cyl")
    ctl.submit({"op": "force", "input": "speed_ref", "value": 100 * math.pi})
    ctl.submit({"op": "force", "input": "valve_open", "value": 1.0})
    for _ in range(800):
        br.step_cycle(ctl)
    assert br.plant.y[i_x] > 0.05                # it lifts, forced over the safe state
    p_before = float(br.plant.y[i_pc])
    r = ctl.submit({"op": "set", "name": "load.payload", "value": "3000 kg"})
    assert fmu.getReal([VR_PAYLOAD]) == [920.0]  # nothing between cycles
    br.step_cycle(ctl)
    ack = r.wait(0)
    assert ack["ok"] and ack["k"] == 800 and ack["old"] == 920.0
    assert fmu.getReal([VR_PAYLOAD]) == [3000.0]
    for _ in range(300):
        br.step_cycle(ctl)
    # 2080 kg more on 0.0028 m^2: ~73 bar more in the cylinder (settling about it)
    dp = float(br.plant.y[i_pc]) - p_before
    assert dp == pytest.approx(2080 * 9.80665 / 0.0028, rel=0.25)
    s = br.summary()["plant"]
    assert s["cycles"] == 1101 and s["fmu"].endswith("lift.fmu")
    assert s["p50_us"] > 0 and s["p99_us"] >= s["p50_us"] and s["real_time_factor"] > 0


def test_set_at_cycle_0_reinitialises_the_fmu(bench):
    br, ctl = bench
    r = ctl.submit({"op": "set", "name": "load.payload", "value": 1500.0})
    br.step_cycle(ctl)
    assert r.wait(0)["ok"]
    assert br.plant.slave.getReal([VR_PAYLOAD]) == [1500.0]
    assert br.plant.t == pytest.approx(1e-3)


def test_a_slow_fmu_is_told_before_the_run(lift_fmu, tmp_path):
    # 10 ns internal steps: 100,000 per 1 ms doStep, milliseconds of C a cycle
    (tmp_path / "lift.fmu").write_bytes(lift_fmu.read_bytes())
    (tmp_path / "lift.yaml").write_text((lift_fmu.parent / "lift.yaml").read_text() +
                                        "  solver:\n    h_int: {value: 0.01, unit: us, source: test}\n")
    prof = load_profile(tmp_path / "lift.yaml")
    plant = prof.make_plant()
    line = preflight_line(plant, 1e-3, "realtime", 1.0)
    assert line is not None and line.startswith("lift.fmu: doStep p99 ") and \
        line.endswith(" ms > period 1 ms: use --scale (--scale " + line.split("--scale ")[2])
    assert "or a longer period" in line
    assert preflight_line(plant, 1e-3, "scaled", 1e-4) is None   # 10 s a cycle: in time
    assert preflight_line(plant, 1e-3, "fast", 1.0) is None      # lockstep: not paced
    assert plant.t == 0.0                                        # timed on a second instance
    # hil run says it before it starts
    p = subprocess.run(hil_command("run", "--profile", str(tmp_path / "lift.yaml"), "--duration",
                                   "0.005", "--no-rt", "--bus", "virtual", "--channel", "x"),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    lines = p.stderr.splitlines()
    first = [i for i, ln in enumerate(lines) if ln.startswith("hil run: lift.fmu: doStep p99")]
    start = [i for i, ln in enumerate(lines) if ln.startswith("hil run: lift_fmu on ")]
    assert first and start and first[0] < start[0], p.stderr
    assert any(ln.strip().startswith("FMU ") and "doStep per cycle" in ln for ln in lines), p.stderr


def test_plant_interface_matches_the_rigs(bench):
    br, _ = bench
    pl = br.plant
    assert pl.y.shape == (len(br.model.outputs),) and pl.dt == pytest.approx(1e-3)
    pl.warm_up(np.zeros(2))                      # takes no step
    assert pl.t == 0.0 and pl.timing() == {"cycles": 0}


def test_an_fmu_instantiated_once_per_process_is_not_probed(lift_fmu, tmp_path):
    variant(lift_fmu, tmp_path, 'canNotUseMemoryManagementFunctions="true"',
            'canNotUseMemoryManagementFunctions="true" canBeInstantiatedOnlyOncePerProcess="true"')
    plant = load_profile(tmp_path / "lift.yaml").make_plant()
    line = preflight_line(plant, 1e-3, "realtime", 1.0)
    assert line == ("lift.fmu: not timed before the run (it can be instantiated only once per "
                    "process): its doStep cost is in the summary")
    plant.close()
