"""The step size: the convergence test that chose solver.dt, run again."""

from hil.analysis.convergence import forklift_convergence
from hil.profiles import load_profile


def test_profile_step_passes_the_convergence_test():
    pr = load_profile("forklift")
    r = forklift_convergence(pr)
    assert r["dt"] == pr.dt
    assert r["passed"], r
    assert set(r["deviations"]) >= {"E_el", "E_pot", "height", "trace:p_el", "trace:p_cyl"}


def test_convergence_test_can_fail():
    # the test discriminates: four times the chosen step (T_mod itself) deviates about
    # 0.05 % (the torque trace), twice the chosen step's 0.025 %; a 0.03 % tolerance fails it
    pr = load_profile("forklift")
    r = forklift_convergence(pr, dt=4 * pr.dt, tol=3e-4)
    assert not r["passed"]
    assert r["worst_value"] > r["tol"]
    assert forklift_convergence(pr, tol=3e-4)["passed"]


def test_a_step_that_does_not_divide_the_modulation_period_is_refused():
    import pytest
    from plant.rigs import forklift as F
    pr = load_profile("forklift")
    F.SPEC.validate(pr.param_vector(), pr.dt)
    with pytest.raises(ValueError, match="must divide conv.T_mod"):
        F.SPEC.validate(pr.param_vector(), 50e-6)
