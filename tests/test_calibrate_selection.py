"""The calibration's own safeguards, each with a session built so that a plausible bug in it
changes the outcome (forklift sessions from hil.analysis.synthetic, calibrated through
hil.analysis.calibrate.calibrate as the command does):

- the error "after" is the held-out part's: a disturbance that exists only in the held-out
  part must show in the report's after error (computed on the training part it would not);
- the selection's gain threshold: an outside-catalogue residual (stick-slip) makes a
  candidate win a little on the held-out part; below the threshold it must not be selected
  (and the rule on its own, calibrate.selectable);
- no spurious extra effect: a session with one effect gets exactly that effect, not that
  effect and another one.
"""

import numpy as np
import pytest

from hil.analysis import fit as ft
from hil.analysis.calibrate import PLOT_BINS, envelope
from tests import calib_cases as cc


def _held_out_step(channel, amp, frac):
    """Outside the catalogue: a transducer knocked out of calibration late in the session,
    a step of ``amp`` on ``channel`` from ``frac`` of the session on (inside the held-out
    part, which starts at ft.TRAIN_FRAC)."""
    def disturb(t, channels, Y):
        Y = Y.copy()
        Y[t >= frac * t[-1], channels.index(channel)] += amp
        return Y
    return disturb


def test_after_error_is_measured_on_the_held_out_part(tmp_path):
    # 12 bar on p_pump over the last 20 % of the session = the second half of the held-out
    # part: the held-out mean absolute error is about 6 bar, the training part's ~0.
    frac = 1.0 - 0.5 * (1.0 - ft.TRAIN_FRAC)
    amp = 12e5
    rep, _ = cc.run_case("forklift", tmp_path, "late_step", None, {},
                         disturb=_held_out_step("p_pump", amp, frac), seed=3)
    share = (1.0 - frac) / (1.0 - ft.TRAIN_FRAC)          # part of the held-out rows hit
    for part in ("before", "after"):
        mae = rep[part]["p_pump"]["mae"]
        assert 0.8 * share * amp < mae < 1.2 * share * amp + 1e5, (part, mae)
    # the other pressure did not see it: within its transmitter's stated accuracy (3 bar;
    # before/after carry no within-accuracy re-fit, so its bias stays in)
    assert rep["after"]["p_cyl"]["mae"] < 3e5
    # a late step no candidate fitted on the training part can explain
    assert rep["verdict"] == "unexplained_residual" and rep["selected"] == []
    assert "p_pump" in rep["unexplained"]


def test_a_small_held_out_gain_selects_nothing(tmp_path):
    # stick-slip on a scored rod: a p_pump sensor offset wins about 7 % on the held-out part
    # and would lower its systematic residual by almost one tolerance; it is no effect (below
    # the threshold, and refused as 17 times the transducer's accuracy)
    rep, _ = cc.run_case("forklift", tmp_path, "stickslip", None, {},
                         disturb=cc.stick_slip_forklift())
    gains = [c["validation_gain"] for c in rep["candidates"]]
    # the session is built so that something wins a little (otherwise this tests nothing)
    assert max(gains) > 0.0, gains
    assert rep["selected"] == [] and rep["params"] == {}, rep["selected"]
    assert all(not c["selected"] for c in rep["candidates"])
    assert rep["verdict"] == "unexplained_residual"


def test_the_selection_needs_a_fifth_of_the_held_out_cost_and_half_a_tolerance():
    """The rule a round selects by (calibrate.selectable, KEEP_RULE), on its own: the
    stick-slip session's small winner (a p_pump offset, 7 % held-out gain) reads 52 bar off,
    17 times the Kobold's 3 bar, and the sensor-accuracy rule refuses it whatever the
    threshold, so that session alone does not test the threshold. Kills: GAIN_MIN set to 0
    (the 15 % candidate selected), the improvement test dropped, a refused candidate
    selected."""
    from types import SimpleNamespace as NS
    from hil.analysis.calibrate import selectable
    def res(gain, imp, **kw):
        return NS(candidate=NS(effect="pump_leakage", kind="plant"), validation_gain=gain,
                  improvement=imp, **kw)
    good, small, flat = res(0.25, 1.0), res(0.15, 3.0), res(0.9, 0.4)
    refused = res(0.9, 3.0, blocked="not a drift")
    assert selectable(None, [good, small, flat, refused]) == [good]
    assert selectable(None, [res(0.2, 0.5)]) != []        # both limits are inclusive


@pytest.mark.parametrize("case", ["pl_hi", "so_lo"])
def test_one_effect_gives_exactly_that_effect(tmp_path, case):
    cid, effect, overrides, truth = next(c for c in cc.FORKLIFT_CASES if c[0] == case)
    rep, _ = cc.run_case("forklift", tmp_path, cid, effect, overrides)
    cc.check_found(rep, effect, truth)
    assert rep["selected"] == [effect], rep["selected"]
    assert sum(c["selected"] for c in rep["candidates"]) == 1
    # the parameters reported are those of that effect only
    assert all(k.startswith(f"{effect}.") for k in rep["params"]), list(rep["params"])


def test_no_spurious_second_effect(tmp_path):
    """Cylinder leakage plus stick-slip (outside the catalogue): the leakage is found; what
    remains is structured but no catalogue effect explains it. In the second round a p_pump
    sensor offset wins about 6 % on the held-out part: it must not be added to the leakage
    (the case passed before whenever the right effect was among the selected ones)."""
    cid, effect, overrides, truth = next(c for c in cc.FORKLIFT_CASES if c[0] == "cl_hi")
    rep, _ = cc.run_case("forklift", tmp_path, "cl_stickslip", effect, overrides,
                         disturb=cc.stick_slip_forklift())
    assert rep["selected"] == [effect], rep["selected"]
    assert abs(rep["params"]["cylinder_leakage.K"]["value"] / truth["K"] - 1.0) < 0.15
    round2 = [c for c in rep["candidates"] if c["round"] == 2]
    assert round2 and max(c["validation_gain"] for c in round2) > 0.0
    assert not any(c["selected"] for c in round2)
    assert rep["verdict"] == "unexplained_residual"
    assert {"p_pump", "p_cyl"} <= set(rep["unexplained"])


def test_a_parameter_the_data_cannot_identify_is_said_so():
    """A viscous friction left at its bound with a ci95 of 1e-261 .. 1e260 is 'not
    identifiable', not a number with that interval; a well-determined one keeps its ci95."""
    from hil.analysis.calibrate import not_identifiable
    b = ft.FitParam("effects.cylinder_friction.b", 1.0, 1e7, True, 2000.0, "N*s/m")
    assert "lower bound" in not_identifiable(b, 1.0, 1e-261, 1e260)
    assert "upper bound" in not_identifiable(b, 9.9e6, 1e6, 1e7)
    assert "two decades" in not_identifiable(b, 3000.0, 10.0, 5e5)
    assert "no finite" in not_identifiable(b, 3000.0, float("nan"), float("nan"))
    assert not_identifiable(b, 3000.0, 2500.0, 3600.0) is None
    d = ft.FitParam("effects.valve_deadband.d", 0.0, 0.8, False, 0.1, "-")
    assert not_identifiable(d, 0.1, 0.095, 0.105) is None
    assert "twice the value" in not_identifiable(d, 0.1, -0.05, 0.3)
    assert "lower bound" in not_identifiable(d, 0.002, -0.1, 0.1)


def test_a_shape_part_is_kept_only_while_its_size_is_above_zero():
    """The part rule (calibrate.SHAPE_RULE) on its own: a force part needs its 95 % lower
    limit above 0; pressure_friction's viscous part, whose size is 1/v_ref, needs v_ref's
    upper limit finite and inside the fit range (1e6 m/s), since v_ref's lower limit is
    above 0 whatever the data. Kills: the inverse part tested as a force (kept whenever its
    gain passes), and the gain test dropped."""
    from types import SimpleNamespace
    from hil.analysis.calibrate import PART_GAIN_MIN, _part_kept
    fit = lambda **ci: SimpleNamespace(ci95={f"effects.{k}": v for k, v in ci.items()})  # noqa: E731
    ok = PART_GAIN_MIN + 0.05
    vref = "pressure_friction.v_ref"
    assert _part_kept("pressure_friction", "viscous", fit(**{vref: (0.5, 2.0)}), ok)
    assert not _part_kept("pressure_friction", "viscous", fit(**{vref: (0.5, float("inf"))}), ok)
    assert not _part_kept("pressure_friction", "viscous", fit(**{vref: (3e3, 2e6)}), ok)
    assert not _part_kept("pressure_friction", "viscous", fit(**{vref: (0.5, 2.0)}), PART_GAIN_MIN - 0.05)
    fc = "pressure_friction.f_c"
    assert _part_kept("pressure_friction", "coulomb", fit(**{fc: (0.008, 0.012)}), ok)
    assert not _part_kept("pressure_friction", "coulomb", fit(**{fc: (-0.001, 0.012)}), ok)
    b = "cylinder_friction.b"
    assert _part_kept("cylinder_friction", "viscous", fit(**{b: (100.0, 900.0)}), ok)
    assert not _part_kept("cylinder_friction", "viscous", fit(**{b: (-100.0, 900.0)}), ok)


def test_an_effect_the_session_cannot_tell_from_another_is_named_with_it():
    """calibrate.tied_with: on the independent generator's pump-leakage session (i_pl) a
    cylinder leakage explains the held-out part as well (held-out gains 87.02 % and 87.01 %:
    with the valve open the two drain one volume); the report names the rival beside the
    selected effect. A rival 2 % worse, a sensor effect or the same effect re-fitted is not
    a tie. Kills: the tie test dropped (the choice reads as the data's), the threshold
    inverted or widened (a 2 % rival is told apart)."""
    from types import SimpleNamespace as NS
    from hil.analysis.calibrate import tied_with
    def res(effect, cost, kind="plant"):
        return NS(candidate=NS(effect=effect, kind=kind), val_cost=cost)
    best = res("cylinder_leakage", 0.12980)
    pump = res("pump_leakage", 0.12991)
    far = res("viscosity_drift", 0.12980 * 1.02)     # the rule's 1 %: this is told apart
    sensor = res("sensor_offset", 0.12980, kind="sensor")
    again = res("cylinder_leakage", 0.12980, kind="refit")
    assert tied_with(best, [best, pump, far, sensor, again]) == [pump]
    assert tied_with(sensor, [sensor, best, pump]) == []


def test_the_plots_envelope_keeps_every_extreme_in_time_order():
    """fit.png and residual.png draw each trace's envelope (its first, smallest and largest
    sample per column): a spike, the last sample and the range stay; a short trace is kept
    whole."""
    rng = np.random.default_rng(3)
    t = np.arange(30000) * 2e-3
    y = np.sin(t) + 0.01 * rng.standard_normal(len(t))
    y[12345], y[20001] = 7.0, -6.0                 # one-sample spikes
    te, ye = envelope(t, y)
    assert len(te) <= 3 * PLOT_BINS + 1 and np.all(np.diff(te) > 0)
    assert set(zip(te, ye)) <= set(zip(t, y))       # samples of the trace, none made up
    assert ye.max() == 7.0 and ye.min() == -6.0 and t[12345] in te and t[20001] in te
    assert te[0] == t[0] and te[-1] == t[-1]
    # every column's own range is there, not only the trace's
    edges = np.linspace(0, len(t), PLOT_BINS + 1).astype(int)
    for a, b in zip(edges[:-1:97], edges[1::97]):
        sel = (te >= t[a]) & (te <= t[b - 1])
        assert ye[sel].max() == y[a:b].max() and ye[sel].min() == y[a:b].min()
    ts, ys = envelope(t[:1000], y[:1000])
    assert np.array_equal(ts, t[:1000]) and np.array_equal(ys, y[:1000])
