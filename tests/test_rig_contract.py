"""The rig contract (plant/rig.py): the numba-free spec, validate, index constants derived from
the names, initial outputs with one signature, simulate equal to the step repeated, effects'
options, and numba's cache keyed on the parameter layout."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hil.profiles import ProfileError, load_profile
from plant.effects import CATALOGUE
from plant.rig import indices
from hil.profiles import PROFILE_DIR
from plant.rigs import get_rig, get_spec

ROOT = Path(__file__).resolve().parent.parent


def _run_python(code: str, cwd=ROOT, env_extra=None) -> str:
    env = dict(os.environ, **(env_extra or {}))
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_spec_and_profile_load_without_numba():
    """The ECU side loads a profile and its rig's spec without importing numba."""
    out = _run_python("""
        import sys
        from plant.rigs import get_spec
        from hil.profiles import load_profile
        for name in ("forklift", "wheel_loader"):
            s = get_spec(name)
            pr = load_profile(name)
            pr.model.validate(pr.param_vector(), pr.dt)
            assert pr.model.inputs == s.inputs and len(pr.model.outputs) > 6
        import hil.ecu.controller
        print("numba" in sys.modules)
    """)
    assert out == "False"


@pytest.mark.parametrize("rig", ["forklift", "wheel_loader"])   # the shipped rigs (RIGS also holds the test rigs other files register)
def test_model_is_the_spec_plus_its_compiled_step(rig):
    spec, model = get_spec(rig), get_rig(rig)
    assert model.spec is spec and model.params is spec.params
    assert model.index("init.x0") == spec.params.names.index("init.x0")
    with pytest.raises(KeyError, match="has no parameter 'no.such'"):
        spec.index("no.such")
    mod = __import__(spec.module, fromlist=["MODEL"])
    assert mod.MODEL is model and model.simulate is mod.simulate
    # index constants come from the names, whatever the order of the tables
    assert indices(spec.outputs, spec.channels[0]) == 0
    assert indices(spec.states, "t") == spec.states.index("t")


@pytest.mark.parametrize("rig", ["forklift", "wheel_loader"])   # the shipped rigs (RIGS also holds the test rigs other files register)
def test_simulate_is_the_step_repeated_and_initial_outputs_one_signature(rig):
    pr = load_profile(rig)
    m = pr.model
    p = pr.param_vector()
    rng = np.random.default_rng(3)
    lo = np.array(m.safe_inputs)
    U = np.clip(lo + rng.uniform(0.0, 1.0, (40, len(m.inputs))), 0.0, 1.0)
    if rig == "forklift":
        U[:, 0] *= 150.0                          # speed reference, rad/s
    n_sub = 5
    x1 = m.init(p)
    Y1 = np.zeros((len(U), len(m.outputs)))
    m.simulate(x1, U, p, pr.dt, n_sub, Y1)
    x2 = m.init(p)
    Y2 = np.zeros_like(Y1)
    y = np.zeros(len(m.outputs))
    # the forklift's converter channels are the means over the row's steps (a converter's
    # report), every other output the last step's
    mean_of = [m.output_index(c) for c in ("torque", "p_el")] if rig == "forklift" else []
    for k in range(len(U)):
        acc = np.zeros(len(m.outputs))
        for _ in range(n_sub):
            m.step(x2, U[k], p, pr.dt, y)
            acc += y
        Y2[k] = y
        Y2[k, mean_of] = acc[mean_of] / n_sub
    assert np.allclose(Y1[:, mean_of], Y2[:, mean_of], rtol=1e-12, atol=1e-9)
    keep = [i for i in range(len(m.outputs)) if i not in mean_of]
    assert np.array_equal(Y1[:, keep], Y2[:, keep]) and np.array_equal(x1, x2)
    assert np.abs(Y1[-1] - Y1[0]).max() > 0.0            # it moved
    y0 = m.initial_outputs(p)
    assert np.array_equal(y0, m.initial_outputs(p, m.safe_inputs))
    assert y0.shape == (len(m.outputs),)


def test_validate_refuses_bad_vectors_options_and_steps():
    pr = load_profile("wheel_loader")
    s = pr.model.spec
    p = pr.param_vector()
    s.validate(p, pr.dt)
    with pytest.raises(ValueError, match="step dt must be > 0"):
        s.validate(p, 0.0)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        s.validate(p[:3], pr.dt)
    q = p.copy()
    q[s.index("cyl.D")] = -0.1
    with pytest.raises(ValueError, match="cyl.D: value -0.1 m must be > 0"):
        s.validate(q, pr.dt)
    q = p.copy()
    q[s.index("effects.pressure_friction.form")] = 0.5
    with pytest.raises(ValueError, match="effects.pressure_friction.form: code 0.5 is none of "
                                         "0 = both_chambers | 1 = cap_only"):
        s.validate(q, pr.dt)
    # nominal = replaced excludes the cylinder_friction effect (the profile has it on)
    q = p.copy()
    q[s.index("effects.pressure_friction.on")] = 1.0
    q[s.index("effects.pressure_friction.nominal")] = s.option_code("pressure_friction", "nominal", "replaced")
    assert q[s.index("effects.cylinder_friction.on")] == 1.0
    with pytest.raises(ValueError, match="nominal = replaced excludes effect 'cylinder_friction'"):
        s.validate(q, pr.dt)
    q[s.index("effects.cylinder_friction.on")] = 0.0
    s.validate(q, pr.dt)
    f = load_profile("forklift")
    with pytest.raises(ValueError, match="must divide conv.T_mod"):
        f.model.validate(f.param_vector(), 7e-6)


def test_bridge_validates_the_plant_at_start():
    from hil.errors import HilError
    from hil.runtime.bridge import Bridge
    from hil.runtime.spec import RunSpec
    f = load_profile("forklift")
    plant = f.make_plant(dt=7e-6)
    cfg = RunSpec.from_section(f.section("bridge") or {}, str(f.path))
    with pytest.raises(HilError, match="rig forklift: solver.dt = 7e-06 s must divide"):
        Bridge(None, plant, cfg, None)


def _with_effect(tmp_path, text):
    src = (PROFILE_DIR / "wheel_loader.yaml").read_text()
    old = "  pressure_friction: none"
    assert old in src
    path = tmp_path / "wl.yaml"
    path.write_text(src.replace(old, text))
    return path


def test_profile_options_by_name(tmp_path):
    path = _with_effect(tmp_path, "  pressure_friction: {form: cap_only, v_ref: {value: 1.2, "
                                  "unit: m/s, source: test}}")
    pr = load_profile(path)
    s = pr.model.spec
    p = pr.param_vector()
    assert p[s.index("effects.pressure_friction.on")] == 1.0
    assert p[s.index("effects.pressure_friction.form")] == CATALOGUE["pressure_friction"].code("form", "cap_only") == 1
    assert p[s.index("effects.pressure_friction.nominal")] == 0.0           # default: first choice
    bad = _with_effect(tmp_path, "  pressure_friction: {form: rod_only}")
    with pytest.raises(ProfileError, match=r"effects.pressure_friction.form: unknown choice "
                                           r"'rod_only' of option 'form' \(choices: both_chambers, cap_only\)"):
        load_profile(bad)


def test_cap_only_drops_the_rod_chamber_from_the_pressure_friction():
    """The option reaches the compiled step: with a rod-side pressure, cap_only gives less
    friction than both_chambers, and nominal = replaced removes the nominal friction."""
    import plant.rigs.wheel_loader as wl
    pr = load_profile("wheel_loader")
    s = wl.SPEC
    p = pr.param_vector({"effects.cylinder_friction.on": 0.0, "effects.pressure_friction.on": 1.0,
                         "effects.pressure_friction.v_ref": 1.0})
    code = lambda o, c: s.option_code("pressure_friction", o, c)
    n = 2.0
    F_both = wl._friction(0.1, 100e5, 20e5, n, 1e-3, 5e-4, p)
    p[s.index("effects.pressure_friction.form")] = code("form", "cap_only")
    F_cap = wl._friction(0.1, 100e5, 20e5, n, 1e-3, 5e-4, p)
    F_nom = wl._nominal_friction(0.1, n, p)
    assert F_nom > 0.0
    assert F_both - F_cap == pytest.approx(n * 20e5 * 5e-4 * 0.1, rel=1e-12)
    p[s.index("effects.pressure_friction.nominal")] = code("nominal", "replaced")
    assert wl._friction(0.1, 100e5, 20e5, n, 1e-3, 5e-4, p) == pytest.approx(F_cap - F_nom, rel=1e-12)


def test_numba_cache_is_keyed_on_the_layout(tmp_path):
    """A compiled function reads an index from a spec in another file: when the spec's
    layout changes and the compiled file does not, the cached function must not be reused."""
    (tmp_path / "spec_t.py").write_text("NAMES = ('a', 'b', 'c')\n")
    (tmp_path / "comp_t.py").write_text(textwrap.dedent("""
        from numba import njit
        from plant.jit import key_cache_on_layout
        from spec_t import NAMES
        key_cache_on_layout(__name__, "|".join(NAMES))
        I_C = NAMES.index("c")

        @njit(cache=True)
        def where_c():
            return I_C
    """))
    code = """
        import comp_t
        print(comp_t.where_c(), sum(comp_t.where_c.stats.cache_hits.values()))
    """
    env = {"PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    assert _run_python(code, cwd=tmp_path, env_extra=env) == "2 0"     # compiled
    assert _run_python(code, cwd=tmp_path, env_extra=env) == "2 1"     # from the cache
    (tmp_path / "spec_t.py").write_text("NAMES = ('new', 'a', 'b', 'c')\n")
    assert _run_python(code, cwd=tmp_path, env_extra=env) == "3 0"     # recompiled
