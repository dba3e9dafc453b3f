"""A forklift session whose position reads elsewhere at its start (hil.analysis.start): a
position sensor with a gain error and a few-millimetre offset while the fork rests on its
bottom stop, a true start elsewhere (at rest 5 mm up, holding the load), and both at once.
Told apart by what else they change: a start elsewhere the cylinder's pressure and volume
(every channel), a sensor only its reading. Sessions from our generator on a cycle whose
lowerings put the fork back on its stop (tests/calib_cases.forklift_commands_to_stop); the
start is not in the sidecar.

Kills: the start-elsewhere rule taking a sensor's offset (the old verdict: nothing fitted,
x_fork unexplained with r = +1.00 on position), a sensor effect refused for its size though
the start analysis showed it, no rival reported, a start taken for an offset.
Each case calibrates a 17 s session (10-25 s on a shared machine: the start analysis runs
the plant about 40 times, the rounds as in any case)."""

from tests import calib_cases as cc

GAIN, OFFSET, X0 = 1.02, 4e-3, 5e-3
SENSOR = cc._on("sensor_offset", **{"x_fork.offset": OFFSET, "x_fork.gain": GAIN})


def _run(tmp_path, cid, overrides, hidden_start=None):
    rep, _ = cc.run_case("forklift", tmp_path, cid, "sensor_offset", overrides,
                         commands=cc.forklift_commands_to_stop(), hidden_start=hidden_start)
    return rep


def _rivals_scored(ist):
    chosen = ist["alternatives"][ist["chosen"]]
    assert set(ist["rivals"]) | {ist["chosen"]} == {"start_elsewhere", "sensor_gain_offset", "both"}
    for r in ist["rivals"]:
        a = ist["alternatives"][r]
        assert a["train_cost"] >= chosen["train_cost"] * 0.999, (r, a, chosen)
    assert chosen["channels_beyond"] == [], chosen


def _sensor_found(rep):
    assert rep["verdict"] == "effect_found", (rep["verdict"], rep["selected"], rep["unexplained"])
    assert rep["selected"] == ["sensor_offset"], rep["selected"]
    g = rep["params"]["sensor_offset.x_fork.gain"]["value"]
    o = rep["params"]["sensor_offset.x_fork.offset"]["value"]
    assert abs((g - 1.0) / (GAIN - 1.0) - 1.0) < 0.05, g
    # the offset includes the transducer's own bias (up to 0.6 of its 0.1 mm accuracy)
    assert abs(o - OFFSET) < 0.15 * OFFSET, o
    assert rep["channels"]["x_fork"]["verdict"] == "effect"


def test_gain_and_offset_at_rest_on_the_stop_is_the_sensor(tmp_path):
    rep = _run(tmp_path, "so_stop", SENSOR)
    _sensor_found(rep)
    ist = rep["initial_state"]
    assert ist["chosen"] == "sensor_gain_offset", ist
    _rivals_scored(ist)
    # the start elsewhere would put the load on the cylinder: the pressures say no
    assert {"p_cyl", "p_pump"} <= set(ist["alternatives"]["start_elsewhere"]["channels_beyond"])
    assert not any(w.startswith("the session does not start") for w in rep["warnings"]), rep["warnings"]
    w = [w for w in rep["warnings"] if w.startswith("x_fork reads elsewhere at the start")]
    assert len(w) == 1 and "rivals: " in w[0] and "start_elsewhere (init.x0" in w[0], w
    md = (tmp_path / "out_so_stop" / "report.md").read_text()
    assert "## Where the session starts" in md


def test_a_true_start_elsewhere_is_the_start(tmp_path):
    rep = _run(tmp_path, "x0_stop", {}, hidden_start=X0)
    assert "sensor_offset" not in rep["selected"], rep["selected"]
    assert rep["verdict"] == "no_missing_effect", (rep["verdict"], rep["selected"], rep["unexplained"])
    ist = rep["initial_state"]
    assert ist["chosen"] == "start_elsewhere", ist
    _rivals_scored(ist)
    x0 = ist["alternatives"]["start_elsewhere"]["params"]["init.x0"]
    assert abs(x0 / X0 - 1.0) < 0.02, x0
    assert rep["method"]["initial_state"].startswith("at rest at init.x0 = "), rep["method"]["initial_state"]
    assert "sensor_offset" not in rep["selected"], rep["selected"]
    assert rep["verdict"] == "no_missing_effect", (rep["verdict"], rep["selected"], rep["unexplained"])


def test_a_start_elsewhere_and_a_sensor_error_together(tmp_path):
    rep = _run(tmp_path, "both_stop", SENSOR, hidden_start=X0)
    _sensor_found(rep)
    ist = rep["initial_state"]
    assert ist["chosen"] == "both", ist
    _rivals_scored(ist)
    x0 = ist["alternatives"]["both"]["params"]["init.x0"]
    assert abs(x0 / X0 - 1.0) < 0.05, x0
