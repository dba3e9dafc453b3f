"""Learned terms (their declaration; no numba: the kernel is plant.learned): a small fixed set of slots, each one term of a law found by calibration
(hil.analysis.laws) and adopted into a profile, evaluated inside the compiled step where
the law acts (a rig's sites: the electric power, the shaft torque, a volume's flow balance,
the piston's force balance, a sensor's reading).

A slot ``learned.J`` (J = 0 .. N_SLOTS-1) is data in the parameter vector:

    on      0 = empty, 1 = in use
    site    the rig's site code (its ``SITES`` tuple: where the term is added)
    a       the rig's signal code of the term's variable s (its ``SIGNALS`` tuple)
    form    f(s): 0 s, 1 s^2, 2 |s|^n, 3 tanh(s/eps) (a regularised sign), 4 s|s|,
            5 sqrt(|s|) sign(s)
    n       the exponent of form 2
    eps     the regularisation of form 3, in s's unit
    b       a second signal code multiplying f(s) (-1: none)
    drift   0 none, 1 times t, 2 times (1 - exp(-t/tau)) (t from the session's start)
    tau     the drift's time constant [s]
    c       the coefficient, SI: the term's value is c f(s) [s_b] [drift] in the site's unit

The rig builds its signal vector from its own state and calls :func:`at_site`; with every
slot empty (the default) nothing is evaluated and the step is the nominal one bit for bit.
"""

from __future__ import annotations

from plant.params import Param

N_SLOTS = 4
FIELDS = ("on", "site", "a", "form", "n", "eps", "b", "drift", "tau", "c")
N_FIELDS = len(FIELDS)
FORMS = ("s", "s^2", "|s|^n", "sign(s)", "s|s|", "sqrt(|s|)sign(s)")
DRIFTS = ("none", "t", "1-exp(-t/tau)")
F_ON, F_SITE, F_A, F_FORM, F_N, F_EPS, F_B, F_DRIFT, F_TAU, F_C = range(N_FIELDS)


def declare(sites: tuple[str, ...], signals: tuple[str, ...]) -> list[Param]:
    """The slots' Params for a rig with these sites and signals (contiguous, slot by slot,
    in FIELDS order: the step finds slot J's fields from the first one's index)."""
    out = []
    site_s = ", ".join(f"{i} = {s}" for i, s in enumerate(sites))
    sig_s = ", ".join(f"{i} = {s}" for i, s in enumerate(signals))
    for j in range(N_SLOTS):
        k = f"learned.{j}"
        out += [
            Param(f"{k}.on", "-", f"learned term {j}: 0 = empty, 1 = in use", min=0.0, max=1.0,
                  default=0.0),
            Param(f"{k}.site", "-", f"where it acts: {site_s}", min=0.0,
                  max=float(len(sites) - 1), default=0.0),
            Param(f"{k}.a", "-", f"its variable s: {sig_s}", min=0.0,
                  max=float(len(signals) - 1), default=0.0),
            Param(f"{k}.form", "-", "f(s): " + ", ".join(f"{i} = {f}" for i, f in enumerate(FORMS)),
                  min=0.0, max=float(len(FORMS) - 1), default=0.0),
            Param(f"{k}.n", "-", "exponent of |s|^n", min=0.0, max=4.0, default=1.0),
            Param(f"{k}.eps", "SI", "regularisation of sign(s), in s's unit", min=1e-12,
                  default=1e-3),
            Param(f"{k}.b", "-", f"a second factor (-1 = none): {sig_s}", min=-1.0,
                  max=float(len(signals) - 1), default=-1.0),
            Param(f"{k}.drift", "-", "times: " + ", ".join(f"{i} = {d}" for i, d in enumerate(DRIFTS)),
                  min=0.0, max=float(len(DRIFTS) - 1), default=0.0),
            Param(f"{k}.tau", "s", "time constant of the drift 1 - exp(-t/tau)", min=1e-3,
                  default=1.0),
            Param(f"{k}.c", "SI", "coefficient: the term in the site's unit per unit of "
                  "f(s) [s_b] [drift]", default=0.0),
        ]
    return out
