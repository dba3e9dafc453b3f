"""The profile ``hil calibrate`` writes (calibrate.write_profile) is complete and loads from
any folder, for every shipped profile, those with ``base:`` (forklift_ecu, forklift_fd,
wheel_loader_j1939) included: every parameter the fit ran with is in it (the base's effects
too, not only the selected ones), the contract file resolves from elsewhere, and a fitted
tunable is written with its unit.

The fit results are made by hand (the writer's input: which effects were selected, with
which values), on a real fit.Problem of a short in-memory session, so each profile costs a
fraction of a second and no plant fit."""

import os
import shutil

import numpy as np
import pytest
import yaml

from hil.analysis import calibrate as cal
from hil.analysis import fit as ft
from hil.analysis import known as kn
from hil.profiles import PROFILE_DIR, load_profile
from hil.io.session import Session
from hil.profiles import shipped_profiles

# the rig profiles (an FMU plant's profile, crane, has no effects to fit: docs/fmu.md)
SHIPPED = [n for n in shipped_profiles() if load_profile(n).raw.get("rig")]


def _problem(profile):
    model = profile.model
    n = 400
    t = np.arange(n) / 100.0
    return ft.Problem(profile, Session(
        name="s", t=t, commands={u: np.zeros(n) for u in model.inputs},
        measurements={c: np.full(n, 1.0) for c in model.channels}))


def _result(cand, values):
    return ft.FitResult(cand, {f"effects.{cand.effect}.on": 1.0, **cand.fixed, **values},
                        {k: (0.9 * v, 1.1 * v) for k, v in values.items()}, 1.0, 0.5, 1.0,
                        0.5, 3, 0.0, [], None, None)


def _selected(prob):
    """A new plant effect, a re-fit of one the profile has on (if any), a sensor offset."""
    prof = prob.profile
    out = []
    new = ft.plant_candidates(prof, 4.0)[0]
    out.append(_result(new, {fp.name: fp.probe for fp in new.params}))
    old = kn.refit_candidates(prof, set())
    if old:
        c = old[0]
        out.append(_result(c, {fp.name: 1.5 * fp.probe if fp.probe else 1.0 for fp in c.params}))
    s = next(c for c in ft.sensor_candidates(prob, prob.simulate({}))
             if c.effect == "sensor_offset")
    out.append(_result(s, {s.params[0].name: 0.01 * prob.specs[0].full_scale,
                           s.params[1].name: 1.01}))
    return out


def _write(profile_path, tmp_path):
    prof = load_profile(profile_path)
    prob = _problem(prof)
    sel = _selected(prob)
    out = tmp_path / "out"
    out.mkdir()
    rep = {"verdict": "effect_found", "_internal": {"prob": prob, "selected": sel}}
    path = cal.write_profile(prof.path, rep, "s", out)
    fitted = {}
    for r in sel:
        fitted.update({k: v for k, v in r.values.items()})
    return prof, path, fitted, sel


def _load_elsewhere(path, tmp_path):
    """The written profile copied to another folder and loaded from a third as the working
    directory: nothing in it may depend on where it was written."""
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.copy(path, other / "calibrated.yaml")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        return load_profile(other / "calibrated.yaml")
    finally:
        os.chdir(cwd)


@pytest.mark.parametrize("name", SHIPPED)
def test_written_profile_is_complete_and_loads_from_elsewhere(tmp_path, name):
    prof, path, fitted, sel = _write(PROFILE_DIR / f"{name}.yaml", tmp_path)
    raw = yaml.safe_load(path.read_text())
    assert "base" not in raw
    got = _load_elsewhere(path, tmp_path)
    # every value the fit ran with: the profile's own (its base's included) and the fitted
    # ones (a sensor effect of a rig without its own under sensor_effects:)
    have = {**got.values, **got.sensor_effects}
    for k, v in {**prof.values, **prof.sensor_effects, **fitted}.items():
        assert have.get(k) == pytest.approx(v, rel=1e-9, abs=1e-12), (name, k, have.get(k), v)
    assert set(prof.enabled_effects()) <= set(got.enabled_effects())
    for r in sel:
        if r.candidate.kind != "sensor":
            assert r.candidate.effect in got.enabled_effects(), (name, r.candidate.effect)
    # the contract the profile speaks, resolved from the other folder
    if prof.contract is not None:
        assert got.contract is not None
        assert got.contract.file.resolve() == prof.contract.file.resolve()
        assert set(got.contract.frames) == set(prof.contract.frames)
    assert got.name == prof.name


def test_tunable_of_a_base_is_written_with_its_unit(tmp_path):
    """A tunable declared in the base (here a copy of forklift with ``load.payload``
    tunable) and a child with a relative contract: the fitted tunable keeps its unit."""
    base = yaml.safe_load((PROFILE_DIR / "forklift.yaml").read_text())
    base["params"]["load"]["payload"]["tunable"] = True
    src = tmp_path / "src"
    src.mkdir()
    (src / "mybase.yaml").write_text(yaml.safe_dump(base, sort_keys=False))
    child = yaml.safe_load((PROFILE_DIR / "forklift_ecu.yaml").read_text())
    child["base"] = "mybase.yaml"
    shutil.copy(PROFILE_DIR / child["contract"]["file"], src / child["contract"]["file"])
    (src / "child.yaml").write_text(yaml.safe_dump(child, sort_keys=False))
    prof = load_profile(src / "child.yaml")
    assert prof.tunables
    prob = _problem(prof)
    new = ft.plant_candidates(prof, 4.0)[0]
    tun = cal.tunables(prof)[0]
    r = _result(new, {**{fp.name: fp.probe for fp in new.params}, tun.name: 1.2 * tun.probe})
    out = tmp_path / "out"
    out.mkdir()
    path = cal.write_profile(prof.path, {"verdict": "effect_found",
                                         "_internal": {"prob": prob, "selected": [r]}}, "s", out)
    got = _load_elsewhere(path, tmp_path)
    assert got.values[tun.name] == pytest.approx(1.2 * tun.probe)
    assert got.sources[tun.name].startswith("calibrated: hil calibrate on s")
    assert set(prof.enabled_effects()) | {new.effect} == set(got.enabled_effects())
    assert got.contract is not None and got.contract.file.resolve() == (src / child["contract"]["file"]).resolve()
