"""The wheel-loader attachment (boom, links, bucket, load) reduced to one coordinate.

Rudzki 2025 sec. 2.2 models the half attachment in Adams: seven rigid bodies (Table 6 masses
and inertias), g = 9.81 m/s^2, the base massless. Figure 6's link dimensions are not in the
text; every dimension here is an assumption stated in profiles/wheel_loader.yaml with its
reason. The model is the *whole* attachment: both halves (Table 6 values x 2) and both lift
cylinders.

Kinematics (planar; boom angle theta from horizontal, + up). The cylinder's base pivot B is
on the frame at distance a from the boom pivot O, its rod eye C on the boom at distance rc;
the angle BOC is phi = theta + phi_off, so the cylinder length is

    l^2 = a^2 + rc^2 - 2 a rc cos(phi),      h = dl/dtheta = a rc sin(phi) / l

(h is the cylinder force's lever arm about O). Every body's centre of mass is taken on the
boom line at radius r_i (assumption: the parallel tilt linkage moves with the boom), so the
attachment is described by its mass m, first moment M1 = sum m_i r_i and inertia about O
J = sum (I_i + m_i r_i^2); the bucket load m_L at radius R_L adds m_L, m_L R_L, m_L R_L^2.

Reduced to the cylinder coordinate (virtual work): the load force and effective mass are

    F_load(l) = g M1 cos(theta) / h(theta),      m_eff(l) = J / h(theta)^2

The rig integrates theta (the same dynamics, no 1/h^2 singularity in the code) and reports
l, dl and the cylinder velocity h * dtheta/dt.

Base compliance (effect ``base_compliance``): the frame (boom pivot and cylinder base) moves
vertically by y on the tyres, a spring k and damper c carrying the body mass m_b. Lagrange's
equations for (y, theta), with S = M1 cos(theta):

    [m_all  S] [y'']   [ -g m_all - k y - c y' + M1 sin(theta) theta'^2 ]
    [S      J] [th''] = [ tau_cyl - g M1 cos(theta)                    ]

m_all = m_b + m + m_L. With the effect off, y = y' = 0 and J th'' = tau_cyl - g M1 cos(theta).
"""

import math

from numba import njit


@njit(cache=True)
def length(theta, a, rc, phi_off):
    """Cylinder pin-to-pin length l [m] at boom angle theta."""
    phi = theta + phi_off
    return math.sqrt(a * a + rc * rc - 2.0 * a * rc * math.cos(phi))


@njit(cache=True)
def angle(l, a, rc, phi_off):
    """Boom angle theta [rad] at cylinder length l (inverse of ``length``)."""
    c = (a * a + rc * rc - l * l) / (2.0 * a * rc)
    if c > 1.0:
        c = 1.0
    elif c < -1.0:
        c = -1.0
    return math.acos(c) - phi_off


@njit(cache=True)
def lever(theta, a, rc, phi_off):
    """h = dl/dtheta [m]: the cylinder's lever arm about the boom pivot."""
    phi = theta + phi_off
    return a * rc * math.sin(phi) / length(theta, a, rc, phi_off)


@njit(cache=True)
def load_force(l, a, rc, phi_off, g, M1):
    """Gravity load reduced to the cylinder coordinate, F_load(l) = g M1 cos(theta)/h [N]."""
    th = angle(l, a, rc, phi_off)
    return g * M1 * math.cos(th) / lever(th, a, rc, phi_off)


@njit(cache=True)
def effective_mass(l, a, rc, phi_off, J):
    """Attachment inertia reduced to the cylinder coordinate, m_eff(l) = J/h^2 [kg]."""
    th = angle(l, a, rc, phi_off)
    h = lever(th, a, rc, phi_off)
    return J / (h * h)


@njit(cache=True)
def accelerations(theta, om, vy, y, tau_cyl, g, M1, J, m_all, base_on, k, c):
    """(theta'', y'') from the equations of motion above."""
    ct = math.cos(theta)
    Qth = tau_cyl - g * M1 * ct
    if base_on > 0.5:
        S = M1 * ct
        Qy = -g * m_all - k * y - c * vy + M1 * math.sin(theta) * om * om
        det = m_all * J - S * S
        ydd = (J * Qy - S * Qth) / det
        thdd = (m_all * Qth - S * Qy) / det
        return thdd, ydd
    return Qth / J, 0.0


@njit(cache=True)
def potential(theta, y, g, M1, m_all, k, base_on):
    """Potential energy [J] of attachment + load (+ body and tyre spring with the base)."""
    E = g * M1 * math.sin(theta)
    if base_on > 0.5:
        E += g * m_all * y + 0.5 * k * y * y
    return E


@njit(cache=True)
def kinetic(theta, om, vy, M1, J, m_all, base_on):
    E = 0.5 * J * om * om
    if base_on > 0.5:
        E += 0.5 * m_all * vy * vy + M1 * math.cos(theta) * vy * om
    return E
