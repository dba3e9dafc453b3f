"""The lab's lift FMU (tests/fmu_lift/lift.c: pump, line, poppet, single-acting cylinder,
mass, relief valve in plain C against FMPy's FMI 2.0 headers, built by the test with the
system's C compiler) against the forklift rig, and in closed loop with the reference
controller over udp_multicast in real time.

Where the two models' physics is the same (the profile gives the FMU the forklift's
parameters; the FMU has no motor and no converter, so it is driven by the rig's own shaft
speed, cycle by cycle) their lifts agree:

- fork position within 0.3 mm over a 5 s lift: the FMU holds each cycle's speed for the
  whole 1 ms (zero-order hold, the rig's speed is the end of the cycle before), half a
  cycle of lag on each 1 s ramp of 0..3000 rpm, 314 rad/s^2 x 0.5 ms x Vth*eta/(2 pi A) =
  0.11 mm (0.13 mm seen); 0.3 mm leaves the two integration schemes (explicit Euler at 2 us
  in the FMU, linearly implicit at 31.25 us in the rig) and nothing else;
- cylinder pressure within 0.1 bar at the end, 2 bar during the start (the line's
  pressure wave before the poppet opens, sampled 1 ms apart);
- the ledger's hydraulic, potential and shaft energies within 0.1 %: the FMU's pump has no
  Coulomb or Stribeck torque (the rig's 0.002 N*m of Tso), the rest is the same law.

One line changed in lift.c (a sign, a factor) moves these by far more.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys

import numpy as np
import pytest

from hil.commands.demo import free_udp_port, hil_command
from hil.analysis.replay import replay_to_plant
from hil.profiles import load_profile
from hil.io.sessions import load_session

T_END = 5.0


def _runs(lift_fmu):
    rig = load_profile("forklift")
    fp = load_profile(lift_fmu.parent / "lift.yaml")
    n = int(round(T_END / 1e-3))
    t = np.arange(n) * 1e-3
    w = 100 * math.pi * np.clip(np.minimum(t / 1.0, (4.0 - t) / 1.0), 0.0, 1.0)
    valve = (t < 4.3).astype(float)
    pl = rig.make_plant()
    Y = pl.run(np.column_stack([w, valve]), int(round(1e-3 / rig.dt)))
    o = rig.model.outputs
    speed = Y[:, o.index("speed")]
    fpl = fp.make_plant()
    Yf = np.array([fpl.advance(np.array([speed[k - 1] if k else 0.0, valve[k]])).copy()
                   for k in range(n)])
    of = fp.model.outputs
    return ({name: Y[:, o.index(name)] for name in o},
            {name: Yf[:, of.index(name)] for name in of}, fpl)


def test_lift_fmu_agrees_with_the_forklift_rig(lift_fmu):
    rig, fmu, fpl = _runs(lift_fmu)
    assert rig["x_fork"][-1] == pytest.approx(0.671, abs=0.005)      # it did lift
    assert np.abs(rig["x_fork"] - fmu["x_fork"]).max() < 0.3e-3
    assert np.abs(rig["p_cyl"] - fmu["p_cyl"]).max() < 2e5
    assert abs(rig["p_cyl"][-1] - fmu["p_cyl"][-1]) < 0.1e5
    for e in ("E_hyd", "E_pot", "E_shaft"):
        assert fmu[e][-1] == pytest.approx(rig[e][-1], rel=1e-3), e
    # microseconds a step: a 1 ms doStep is 500 internal steps of a few flops
    assert fpl.timing()["cycles"] == int(T_END / 1e-3)


def test_lift_fmu_closed_loop_with_the_reference_controller(lift_fmu, tmp_path):
    """``hil run`` on the FMU and ``hil controller`` over udp_multicast, real time: ~4 s of
    lift, hold and lower at 0.2 m, and two processes' start (numba's cached steps, the
    contract): some 30 s on the shared 2-core machine, the price of a real closed loop."""
    prof = str(lift_fmu.parent / "lift.yaml")
    bus = ["--bus", "udp_multicast", "--bus-opt", f"port={free_udp_port()}"]
    summary, ready, rec = tmp_path / "bridge.json", tmp_path / "ready", tmp_path / "c.json"
    log = tmp_path / "run.mcap"
    bridge = subprocess.Popen(hil_command("run", "--profile", prof, *bus, "--summary", str(summary),
                                          "--trace-every", "10", "--ready-file", str(ready),
                                          "--watchdog-cycles", "250", "--log", str(log)),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ctl = subprocess.Popen(hil_command("controller", "--profile", prof, *bus, "--target", "0.2",
                                       "--hold", "0.3", "--linger", "0.1", "--wait", "60",
                                       "--record", str(rec)),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _out, cerr = ctl.communicate(timeout=180)
    finally:
        if ctl.poll() is None:
            ctl.kill()
            ctl.communicate()
        bridge.send_signal(signal.SIGINT)
        try:
            _out, berr = bridge.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            bridge.kill()
            _out, berr = bridge.communicate()
    assert ctl.returncode == 0, cerr
    assert bridge.returncode == 0, berr
    c = json.loads(rec.read_text())
    s = json.loads(summary.read_text())
    assert c["done"], c["phases"]
    assert [p["phase"] for p in c["phases"]] == ["lift", "stop_top", "hold", "lower",
                                                  "stop_bottom", "done"]
    # the move ends inside the controller's 5 mm band (+ the draw wire's 0.64 mm); the
    # sample at the hold's start may be a few mm off it: the FMU's pump is an ideal speed
    # source, stopped within a cycle, and the mass rings on the oil column (zeta ~ 0.01,
    # 13.5 Hz) where the rig's drive (inertia, torque limit) stops it softer
    stop = {p["phase"]: p["x"] for p in c["phases"]}
    assert stop["stop_top"] == pytest.approx(0.2, abs=0.0057)
    assert c["reached"]["top"] == pytest.approx(0.2, abs=0.012)
    assert stop["stop_bottom"] == pytest.approx(c["bottom"], abs=0.0057)
    fr = s["frames"]
    assert fr["commands_valid"] > 1000 and fr["rejected_total"] == 0
    assert s["events"][0]["kind"] == "ecu_connected"
    # the FMU's fork went where the controller says it went (trace: every 10th cycle)
    cols = s["trace"]["columns"]
    xs = [r[cols.index("x_fork")] for r in s["trace"]["rows"]]
    assert max(xs) == pytest.approx(0.2, abs=0.01)
    assert s["plant"]["cycles"] == s["timing"]["cycles"] and s["plant"]["fmu"].endswith("lift.fmu")
    # the run's log replays to the FMU plant (hil replay --to-plant): the same plant, the
    # same commands at every 1 ms cycle, so the channels fit to the transducers' noise
    profile = load_profile(prof)
    res = replay_to_plant(load_session(log, profile), profile, plots=False)
    assert set(res.metrics) == {"speed", "torque", "p_pump", "p_cyl", "x_fork", "p_el"}
    assert all(m["fit_pct"] > 99.9 for m in res.metrics.values()), res.metrics


def test_lift_fmu_under_the_pytest_plugin(lift_fmu, tmp_path):
    """The pytest plugin's bench (``hil_bench``) on the FMU's profile in lockstep, the
    reference controller as the ECU: it connects and every sensor reads a finite value. A
    bench start (two processes, the FMU and numba's cached steps loaded in each): some 20 s
    on the shared 2-core machine. YAML scenarios (``hil test``) run on the same bench."""
    (tmp_path / "test_rig.py").write_text(
        "import math\nimport pytest\n\n\n@pytest.mark.hil(ecu_expected=True)\n"
        "def test_the_rig_runs(hil_bench):\n    hil_bench.run_for(0.3)\n"
        "    vals = hil_bench.read()\n    sensors = [n for n in vals if n.startswith('sensor.')]\n"
        "    assert len(sensors) == 12 and all(math.isfinite(vals[n]) for n in sensors), vals\n"
        "    cmds = hil_bench.commands()\n"
        "    assert cmds and all(c['first_valid_k'] is not None for c in cmds), cmds\n")
    p = subprocess.run([sys.executable, "-m", "pytest", "test_rig.py",
                        f"--hil-profile={lift_fmu.parent / 'lift.yaml'}", "--hil-mode=fast",
                        "-p", "no:cacheprovider", "-q"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "1 passed" in p.stdout, p.stdout
