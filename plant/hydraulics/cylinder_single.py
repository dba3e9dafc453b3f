"""Single-acting lift cylinder, Minav 2011 eqs (9)-(13).

Chamber (with ``plant.hydraulics.chamber``):

    dps/dt = (Be/V)*Qin - (Be/V)*dV/dt                          (9)
    V = V0 + xp*Sp                                              (10), V0 = dead volume

Piston (Newton, eqs 11-12), with the lifted equivalent mass mt and load weight Fload = mt*g:

    mt*xp'' = ps*Sp - Ff(xp') - Fload                           (11)
    Ff(v) = sigma*v + sgn(v)*(Fco + Fso*exp(-|v|/Cs))           (13)

(the paper's sigma, Fco, Fso, Cs are the profile's cyl.b, cyl.Fc, cyl.Fs, cyl.vs: one set of
cylinder-friction names for every rig). The exponent of (13) is garbled in the extracted
text; we use exp(-|v|/Cs), the form that the text shows (-x'/Cs). sgn() is regularised as tanh(v/v_eps). The "spring-damping behaviour
with a damping coefficient of 5000 N*s/m" of sec. III.2 is read as the generic value that the
matched sigma = 5500 N*s/m replaces for the case of sec. IV (one viscous term, not two).

End stops at 0 and L (the piston length Lcyl = 1.82 m limits the stroke): the stop is rigid
and inelastic. When the piston reaches a stop moving into it, it is put on the stop and its
velocity set to zero; the mechanical energy destroyed in that step (work of the forces minus
the change of kinetic energy) is booked as the stop's loss. It leaves the stop as soon as the
net force pulls it away.
"""

import math

from numba import njit


@njit(cache=True)
def friction(v, b, Fc, Fs, vs, v_eps):
    """Cylinder friction force [N], eq (13): viscous b, Coulomb Fc, Stribeck Fs at vs."""
    return b * v + math.tanh(v / v_eps) * (Fc + Fs * math.exp(-abs(v) / vs))


@njit(cache=True)
def end_stops(x, v, L):
    """Apply the rigid inelastic end stops to a tentative (x, v). Returns (x, v, hit) with
    hit = 1.0 when the piston was stopped by a stop in this step (the caller books the
    kinetic energy destroyed there as the stop's loss)."""
    if x < 0.0:
        return 0.0, 0.0, 1.0
    if x > L:
        return L, 0.0, 1.0
    return x, v, 0.0
