"""Beyond the catalogue (hil.analysis.laws): on sessions with an effect the catalogue does
not have (hil.analysis.synthetic's Outside effects: an electrical loss, a flow, a force, a
sensor law, one that changes over time, and a sensor law on the wheel loader), the proposed
law has the right terms, its coefficients within 15 %, and on the held-out last third it
brings every channel within its tolerance; a control gets no proposal. The learned-term
slots of the plant (plant.learned) act where they say.

The effect cases call hil.analysis.laws.propose on what the calibration hands it (the
nominal replay and the channels beyond tolerance): the catalogue's own search is tested
elsewhere, and one case here (test_calibrate_proposes_and_adopts) runs it end to end. Each
case costs 30-80 plant runs of a 14 s session, so tens of seconds rather than a few: a
law's regression needs the plant's response to each candidate term (one run each), and the
fit through the plant re-runs it for each coefficient's derivative."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from hil.analysis import fit as ft
from hil.analysis import laws
from hil.analysis import synthetic as sy
from hil.profiles import load_profile
from hil.io.sessions import load_session
from tests import calib_cases as cc
from tests import laws_cases as lc

# (case, the law's site, {term name: true coefficient}, a drift's true tau or None)
EXPECT = {
    "cable": ("p_el", {"i2": 1.5 * 0.15}, None),
    "interspace": ("flow_cyl", {"v": -6e-6}, None),
    "reel": ("force", {"x": -4000.0}, None),
    "nonlin": ("sensor.x_fork", {"x^2": 0.01}, None),
    "warming": ("p_el", {"i2*(1-exp(-t))": 1.5 * 0.12}, 5.5),
}


def _strip_tau(name: str) -> str:
    """A drift term's name without its fitted tau: i2*(1-exp(-t/5.79 s)) -> i2*(1-exp(-t))."""
    i = name.find("(1-exp(-t/")
    return name if i < 0 else name[:i] + "(1-exp(-t))"


@pytest.mark.parametrize("cid,outside", lc.FORKLIFT_OUTSIDE, ids=[c for c, _ in lc.FORKLIFT_OUTSIDE])
def test_outside_effect_law_found(tmp_path, cid, outside):
    prop, prob, beyond = lc.propose_on("forklift", tmp_path, cid, outside)
    assert beyond, "the effect must put a channel beyond its tolerance"
    site, truth, tau = EXPECT[cid]
    assert prop["laws"], prop
    law = prop["laws"][0]
    assert law["site"] == site, law["formula"]
    got = {_strip_tau(t["term"]): t for t in law["terms"]}
    assert set(got) == set(truth), law["formula"]
    for name, c in truth.items():
        assert abs(got[name]["coefficient"] / c - 1.0) <= 0.15, (name, got[name]["coefficient"], c)
        lo, hi = got[name]["ci95"]
        assert lo <= got[name]["coefficient"] <= hi
    if tau is not None:
        fitted = float(law["terms"][0]["term"].split("(1-exp(-t/")[1].split(" s")[0])
        assert abs(fitted / tau - 1.0) <= 0.15, fitted
    # held out (the last third): every channel within its tolerance, the beyond ones improved
    assert law["generalises"] and law["status"] == "generalises"
    for c in beyond:
        d = law["held_out_systematic_rms"][c]
        assert d["after"] <= d["tolerance"] < d["before"], (c, d)
    assert all(prop["channels"][c] == 0 for c in beyond)


def test_wheel_loader_sensor_law_found(tmp_path):
    """A wheel loader session: the cylinder stroke's draw-wire sensor reads dl + a dl^2."""
    outside = sy.TransducerNonlinearity("dl", a=0.05)
    prop, prob, beyond = lc.propose_on("wheel_loader", tmp_path, "wl_nonlin", outside)
    assert beyond == ["dl"], beyond
    law = prop["laws"][0]
    assert law["site"] == "sensor.dl", law["formula"]
    terms = {t["term"]: t["coefficient"] for t in law["terms"]}
    assert set(terms) == {"dl^2"}, law["formula"]
    assert abs(terms["dl^2"] / 0.05 - 1.0) <= 0.15, terms
    assert law["generalises"]
    d = law["held_out_systematic_rms"]["dl"]
    assert d["after"] <= d["tolerance"] < d["before"]


def test_control_gets_no_proposal(tmp_path):
    """A session without any effect: nothing beyond tolerance, no law; and through the whole
    calibration, no ``proposed`` section."""
    prop, prob, beyond = lc.propose_on("forklift", tmp_path, "ctrl", None, seed=3)
    assert beyond == [] and prop["laws"] == []
    rep, _ = cc.run_case("forklift", tmp_path, "ctrl_cal", None, {}, seed=3)
    assert rep["verdict"] == "no_missing_effect" and rep["proposed"] is None


def test_stlsq_recovers_a_sparse_law_and_thresholds_the_rest():
    rng = np.random.default_rng(1)
    n = 2000
    X = rng.normal(size=(n, 5))
    X[:, 3] = X[:, 0] + 0.05 * rng.normal(size=n)        # a near copy of the true term
    y = 2.0 * X[:, 0] - 0.7 * X[:, 2] + 0.05 * rng.normal(size=n)
    G, g = X.T @ X, X.T @ y
    xi = laws.stlsq(G, g, 0.3, 5)
    assert np.count_nonzero(xi) == 2 and xi[1] == xi[3] == xi[4] == 0.0
    assert xi[0] == pytest.approx(2.0, rel=0.02) and xi[2] == pytest.approx(-0.7, rel=0.02)
    # a threshold above the smaller coefficient leaves only the larger
    xi = laws.stlsq(G, g, 1.0, 5)
    assert np.flatnonzero(xi).tolist() == [0]
    # cross-validation over contiguous blocks picks a law with the two true terms
    blocks = [np.arange(a, a + 400) for a in range(0, n, 400)]
    xi, lam, cv, cv0 = laws.cv_stlsq(X, y, 5, blocks)
    assert sorted(np.flatnonzero(xi).tolist()) == [0, 2] and cv < 0.01 * cv0


def test_learned_slots_act_where_they_say():
    """A constant at the DC link shifts p_el by it and nothing else; empty slots are the
    nominal model bit for bit."""
    prof = load_profile("forklift")
    m = prof.model
    C = sy.forklift_commands()
    U = np.ascontiguousarray(np.column_stack([C[u] for u in m.inputs])[:2000])

    def run(ov=None):
        p = prof.param_vector(ov)
        Y = np.zeros((U.shape[0], len(m.outputs)))
        m.simulate(m.init(p), U, p, prof.dt, int(round(2e-3 / prof.dt)), Y)
        return Y
    Y0 = run()
    assert np.array_equal(Y0, run({"learned.1.c": 5.0}))     # slot off: its coefficient is inert
    j = m.outputs.index("p_el")
    ov = {"learned.2.on": 1.0, "learned.2.site": float(m.learned_sites.index("p_el")),
          "learned.2.a": float(m.learned_signals.index("one")), "learned.2.c": 100.0}
    Y1 = run(ov)
    assert np.allclose(Y1[:, j] - Y0[:, j], 100.0, atol=1e-6)
    others = [k for k in range(6) if k != j]
    assert np.array_equal(Y1[:, others], Y0[:, others])
    # a sensor law changes that channel's reading only, by its law on the true value
    jx = m.outputs.index("x_fork")
    ov = {"learned.0.on": 1.0, "learned.0.site": float(m.learned_sites.index("sensor.x_fork")),
          "learned.0.a": float(m.learned_signals.index("x")), "learned.0.form": 1.0,
          "learned.0.c": 0.01}
    Y2 = run(ov)
    assert np.allclose(Y2[:, jx], Y0[:, jx] + 0.01 * Y0[:, jx] ** 2, rtol=0, atol=1e-12)
    assert np.array_equal(Y2[:, m.outputs.index("p_cyl")], Y0[:, m.outputs.index("p_cyl")])


def test_adopted_law_makes_the_replay_agree(tmp_path):
    """--adopt: the proposed law written into the profile (params: learned.J.*), loaded back
    and replayed: the channel that was beyond tolerance on the held-out third is within it."""
    outside = dict(lc.FORKLIFT_OUTSIDE)["nonlin"]
    prop, prob, beyond = lc.propose_on("forklift", tmp_path, "adopt", outside)
    from hil.analysis.calibrate import complete_raw
    pp = tmp_path / "forklift_without_nothing.yaml"
    raw = complete_raw(pp)
    names = laws.adopt_into(raw, prop, prob.model, "adopt")
    assert "learned.0.c" in names
    leaf = raw["params"]["learned.0.c"]
    assert "SI: m/m^2" in leaf["source"] and "sensor.x_fork" in leaf["source"]
    out = tmp_path / "adopted.yaml"
    out.write_text(yaml.safe_dump(raw, sort_keys=False))
    prof2 = load_profile(out)
    sess = load_session(tmp_path / "adopt.csv", prof2)
    prob2 = ft.Problem(prof2, sess)
    H = np.arange(int(2 * prob2.n / 3), prob2.n)
    for Y, pr in ((prob.simulate({}), prob), (prob2.simulate({}), prob2)):
        R = pr.raw_residual(Y, H)
        j = pr.channels.index("x_fork")
        pr._sys_x = ft.sys_rms(R[:, j], pr.specs[j].noise)
    assert prob._sys_x > prob.tol[prob.channels.index("x_fork")]
    assert prob2._sys_x <= prob2.tol[prob2.channels.index("x_fork")]
