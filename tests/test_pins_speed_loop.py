"""The forklift drive's speed loop against a speed step, pinned to the paper's PI gains.

Minav 2011 sec. III.4: Kp = 6 N*m/(rad/s), Ki = 5 N*m/rad, Kd = 0. With the pump unloaded
(displacement ~0) the drive is the shaft inertia J = Jm + Jp with the pump's viscous
friction Tv (the Stribeck term Tso*exp(-(w/Cs)^2) is ~exp(-25) at 5 rad/s, nothing), so
the loop with an ideal torque is linear:

    J dw/dt = Kp e + Ki int(e) - Tv w,   e = w_ref - w
    W(s)/W_ref(s) = (Kp s + Ki) / (J s^2 + (Kp + Tv) s + Ki)

computed here with scipy.signal from the paper's gains (not the profile's) and the
profile's J and Tv. Two poles: a fast one, -(Kp + Tv)/J (time constant ~0.56 ms), and a slow
one, ~ -Ki/(Kp + Tv) (1.2 s), with which the integral removes the error that the viscous
friction leaves after the fast rise. The plant (converter emulation: speed PID every T_mod,
DTC-like torque loop, PMSM) adds the torque loop's lag to the fast part only.

Measured today: the plant's speed error follows the linear loop's within 0.17 % from 20 ms
to 5 s (bound 2 %); its 63 % rise is 0.625 ms against the linear loop's 0.594 ms (bound: the
linear loop's plus two modulation periods); its overshoot is 3.2 % (bound 6 %; the linear
loop has none, the torque lag makes it). Kp halved gives an error 1.6 times the linear
loop's at 20 ms and 39 times at 5 s; Kp and Ki swapped 1.09 times at 20 ms and 5.6 times
at 5 s.
"""

import numpy as np
from scipy import signal

from forklift_helpers import O, const, profile, run

KP_PAPER, KI_PAPER = 6.0, 5.0
W_REF = 5.0                       # rad/s: Kp*5 = 30 N*m, below the torque limit (linear)
UNLOADED = {"pump.Vth": 1e-12}    # the drive on its inertia and friction


def _linear_loop(pr, t):
    v = pr.values
    J = v["pmsm.Jm"] + v["pump.Jp"]
    loop = signal.lti([KP_PAPER, KI_PAPER], [J, KP_PAPER + v["pump.Tv"], KI_PAPER])
    _, w = signal.step(loop, T=t)
    return W_REF * w


def test_speed_error_follows_the_paper_pi_loop_from_20_ms_to_5_s():
    pr = profile()
    n = 5000                                       # 5 s in 1 ms rows
    Y, _, _ = run(const(n, speed=W_REF), UNLOADED, pr=pr)
    t = (np.arange(n) + 1) * 1e-3
    e_plant = W_REF - Y[:, O["speed"]]
    e_lin = W_REF - _linear_loop(pr, np.concatenate([[0.0], t]))[1:]
    k = t >= 20e-3
    assert e_lin[k].min() > 0                      # the friction error, decaying
    assert np.max(np.abs(e_plant[k] / e_lin[k] - 1.0)) < 0.02
    # the slow pole: the error falls by exp(-Ki/(Kp+Tv) * 4.98 s) ~ 1/63 between 20 ms and 5 s
    assert e_plant[-1] / e_plant[19] < 0.03


def test_speed_step_rise_and_overshoot():
    pr = profile()
    dt = pr.dt
    n = int(round(20e-3 / dt))
    Y, _, _ = run(const(n, speed=W_REF), UNLOADED, n_sub=1, pr=pr)
    t = (np.arange(n) + 1) * dt
    w = Y[:, O["speed"]]
    w_lin = _linear_loop(pr, np.concatenate([[0.0], t]))[1:]
    t63 = t[np.argmax(w >= 0.632 * W_REF)]
    t63_lin = t[np.argmax(w_lin >= 0.632 * W_REF)]
    T_mod = pr.values["conv.T_mod"]
    assert t63_lin <= t63 <= t63_lin + 2 * T_mod, (t63, t63_lin)
    assert w.max() < 1.06 * W_REF
