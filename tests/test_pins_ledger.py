"""Energy-ledger closures bounded at what the numerics give, so that one unbooked term of
0.1 % (the end-stop loss of either rig is 0.07-0.09 % of the cycle's input) turns a test red.

How the bounds were set: each closure was measured at the profile's step and at half of it.

- forklift (linearly implicit / semi-implicit Euler, energies booked per step): relative
  residual -1.39e-7 (dt) and -6.95e-8 (dt/2) over the Table I lift, -1.33e-7 and -6.6e-8 over
  a lift into the top stop: first order in dt, an integration error. Bound 1e-6, about 7 times
  the error at dt; the top-stop loss it must see is 7.4e-4 of the input.
- wheel loader, Figure 11 ERS cycle at 1400 kg: relative residual 1.09e-4 at dt, 1.12e-4 at
  dt/2, 1.15e-4 at dt/4, i.e. not an integration error. The rig books the oil's compression
  as the work p (V/Be) dp (state W_dV: the state function V p^2/(2 Be) less int p^2/(2 Be) dV,
  which the cylinders' strokes make 2444 J over this cycle, 0.85 % of the input). Of what is
  left (31 J), 23 J come from the cavitation clamp at the start of the cycle (they vanish with
  fluid.p_min out of reach: the clamp holds a pressure the linearised flows did not see); the
  rest sits at the valve's opening and at the stops, not identified here. Bound 3e-4, about 3
  times the closure; the end-stop loss it must see is 8.8e-4 of the input, the compression
  term 8.5e-3.
"""


import numpy as np
import pytest

from hil.analysis.cycles import forklift_lift_cycle
from hil.analysis.cycles_wheel_loader import figure_11_cycle
from hil.profiles import load_profile
from plant.ledger import closure
from plant.rigs import forklift as F
from plant.rigs import wheel_loader as wl

from forklift_helpers import O as OF
from forklift_helpers import run as run_forklift

FORKLIFT_BOUND = 1e-6
WHEEL_LOADER_BOUND = 3e-4


def test_forklift_ledger_closes_at_the_integration_error_over_the_table_i_lift():
    t, U = forklift_lift_cycle(t_const=6.56, t_post=0.05)
    Y, p, y0 = run_forklift(U)
    c = closure(F.LEDGER, F.OUTPUTS, y0, Y[-1])
    assert c["inputs"] > 7e4
    assert abs(c["relative"]) < FORKLIFT_BOUND, c


def test_forklift_ledger_books_the_top_end_stop():
    """A 3000 rpm lift held against the top stop: the piston's impact is a loss (E_stop), the
    pump's flow then goes over the relief. Closure at the integration error."""
    pr = load_profile("forklift")
    t, U = forklift_lift_cycle(speed_rpm=3000, t_acc=0.5, t_const=9.5, t_dec=0.5)
    Y, p, y0 = run_forklift(U, pr=pr)
    assert Y[:, OF["x_fork"]].max() == pytest.approx(pr.values["cyl.L"], abs=1e-9)   # on the stop
    c = closure(F.LEDGER, F.OUTPUTS, y0, Y[-1])
    assert abs(c["relative"]) < FORKLIFT_BOUND, c
    assert c["terms"]["E_stop"] > 10 * FORKLIFT_BOUND * c["inputs"]      # the term matters here


def test_wheel_loader_ledger_closes_over_the_ers_cycle():
    prof = load_profile("wheel_loader")
    p = prof.param_vector({"load.m": 1400.0, "init.x0": prof.values["cyl.stroke"]})
    U, phase = figure_11_cycle(34 / 64, 1000.0)
    n_sub = int(round(1e-3 / prof.dt))
    x = wl.init(p)
    Y = np.zeros((len(U), wl.N_OUT))
    wl.simulate(x, U, p, 1e-3 / n_sub, n_sub, Y)
    y0 = wl.initial_outputs(p, U[0])
    c = closure(wl.LEDGER, wl.OUTPUTS, y0, Y[-1])
    o = {nm: i for i, nm in enumerate(wl.OUTPUTS)}
    assert Y[:, o["dl"]].min() < 1e-3 and Y[-1, o["dl"]] > prof.values["cyl.stroke"] - 1e-3
    assert abs(c["relative"]) < WHEEL_LOADER_BOUND, c
    assert c["terms"]["E_stop"] > 2 * WHEEL_LOADER_BOUND * c["inputs"]   # both stops are hit
