"""The compiled equations of motion: the single source of truth for the physics.

The system has four degrees of freedom, generalized coordinates ``q = (R_p, phi, theta_t, theta_p)`` and
speeds ``qdot``. Two rigid bodies are joined by a hinge at the attachment point A:

* the probe, mass ``m_p`` at its c.m. P and pitch inertia ``I_p``;
* the tether with the orbiter: a uniform rod of mass ``eta * l_t`` carrying the orbiter as a point mass at
  its far end. The rod is represented by two equal point masses at the two-point Gauss nodes
  ``l_t / 2 * (1 -/+ 1/sqrt(3))`` from A, which reproduce its mass, first and second moments exactly, so
  they give the rod's kinetic energy exactly and its gravity to the paper's approximation (Sec. II).

Kane's method gives ``M(q) qddot = f(q, qdot, u)``, the same equations as the paper's Newton-Euler
Eq. 8-12 with the tension eliminated; the tension is recovered afterwards from the probe's Eq. 9.
Every vector is expressed in the probe's LVLH frame (see :mod:`tether_env.physics.state`).

Forces (paper Sec. II, with the readings of docs/model.md):

* point-mass gravity (Eq. 1) on P, the two rod nodes and the orbiter;
* sphere drag (Eq. 5) at P and the plate's Newtonian normal force (Eq. 6) at the c.p. C, both with the
  velocity of P relative to the co-rotating atmosphere (so no aerodynamic pitch damping);
* tether drag, the approximation of Eq. 2-4 or the exact normal-drag integral by quadrature, applied as a
  force at A plus a moment about A;
* thrust ``(T_x, T_y)`` at the orbiter, held or with its along-track part following the bulge (:func:`thrust`).

The attachment point enters as a configuration parameter: moving it changes the geometry instantly and its
sliding speed ``lambda_dot * r_cp`` (centimetres per second) is neglected, as in the paper's linear model.

All functions are ``numba.njit`` and generic in the dtype of the state: float64 for simulation and
complex128 for complex-step derivatives. That is why absolute values are written with :func:`_sabs`
(``abs`` of a complex number is its modulus, which breaks the complex step) and branches test ``.real``.
The parameters arrive packed in one float64 vector (layout below, built by
:func:`tether_env.physics.model.pack_params`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from tether_env.physics.state import (
    LAMBDA,
    N_STATE,
    PHI,
    PHI_DOT,
    R_DOT,
    THETA_P,
    THETA_P_DOT,
    THETA_T,
    THETA_T_DOT,
    THRUST_X,
    THRUST_Y,
    R,
)
from tether_env.physics.thrust import HELD_CODE, STATION_KEEPING_CODE

#: Names of the scalar slots of the packed parameter vector, in order (:func:`tether_env.physics.model.pack_params`
#: fills them): the symbols of :mod:`tether_env.physics.params`, then the model options as numbers
#: (``exact_tether_drag`` 0 or 1, the bulge's ``eps`` and ``phi_b``, the thrust law's kernel code of
#: :mod:`tether_env.physics.thrust`, the station-keeping law's time constant and thrust limit, the number of
#: quadrature nodes).
PARAM_NAMES = (
    "mu",
    "Omega_P",
    "rho0",
    "r_ref",
    "H",
    "m_o",
    "eta",
    "l_t",
    "d",
    "C_Dt",
    "m_p",
    "A_p",
    "C_Dp",
    "A_s",
    "C_Ds",
    "r_cp",
    "I_p",
    "exact_tether_drag",
    "bulge_eps",
    "bulge_phi",
    "thrust_law",
    "sk_time",
    "sk_max_thrust",
    "n_quad",
)
# Their indices (the unpacking fails at import if a name is added to one list and not the other).
(
    P_MU,
    P_OMEGA_P,
    P_RHO0,
    P_R_REF,
    P_H,
    P_M_O,
    P_ETA,
    P_L_T,
    P_D,
    P_C_DT,
    P_M_P,
    P_A_P,
    P_C_DP,
    P_A_S,
    P_C_DS,
    P_R_CP,
    P_I_P,
    P_EXACT_TETHER_DRAG,
    P_BULGE_EPS,
    P_BULGE_PHI,
    P_THRUST_LAW,
    P_SK_TIME,
    P_SK_MAX_THRUST,
    P_N_QUAD,
) = range(len(PARAM_NAMES))
#: Where the quadrature follows the scalar slots: N_QUAD nodes (m from A), then N_QUAD weights (m).
P_QUAD = len(PARAM_NAMES)

#: Material points, rows of the kinematics arrays: the probe c.m., the plate c.p., the attachment point, the
#: rod's two Gauss nodes and the orbiter.
POINT_NAMES = ("P", "C", "A", "G1", "G2", "O")
PT_P, PT_C, PT_A, PT_G1, PT_G2, PT_O = range(len(POINT_NAMES))
N_POINTS = len(POINT_NAMES)

#: Generalized coordinates, columns of the partial-velocity matrices.
DOF_NAMES = ("R_p", "phi", "theta_t", "theta_p")
Q_R, Q_PHI, Q_THETA_T, Q_THETA_P = range(len(DOF_NAMES))
N_DOF = len(DOF_NAMES)

_SERIES_TERMS = 30


@njit(cache=True)
def _sabs(x):
    """|x| for real x, extended analytically for the complex step."""
    return x if x.real >= 0.0 else -x


@njit(cache=True)
def bulge_factor(phi, p):
    """The diurnal bulge's density factor ``1 + eps cos(phi - phi_b)`` at inertial longitude ``phi`` (rad)."""
    return 1.0 + p[P_BULGE_EPS] * np.cos(phi - p[P_BULGE_PHI])


@njit(cache=True)
def thrust(x, u, p):
    """The orbiter's thrust ``(T_x, T_y)``, N, LVLH, for the commanded ``u`` (the thrust law of ``p``).

    The law is the kernel code at ``p[P_THRUST_LAW]`` (:mod:`tether_env.physics.thrust`). Held (the paper's
    case): ``u``'s components as they are. Bulge-tracking and station-keeping: the along-track component
    scaled by the bulge factor at the probe's longitude, so that it follows the diurnal change of the drag
    that it balances at the equilibrium (the orbit-averaged thrust is unchanged; without a bulge the laws
    are the same). The station-keeping law also moves the level ``u[THRUST_Y]`` itself between control
    periods (:func:`station_keeping`), not within the right-hand side.
    """
    return thrust_at(u[THRUST_X] + 0.0 * x[R], u[THRUST_Y] + 0.0 * x[R], x[PHI], p)


@njit(cache=True)
def thrust_at(t_x, t_y, phi, p):
    """:func:`thrust` for the commanded components ``(t_x, t_y)`` (N) with the probe at longitude ``phi``."""
    if p[P_THRUST_LAW] != HELD_CODE:
        return t_x, t_y * bulge_factor(phi, p)
    return t_x, t_y


@njit(cache=True)
def altitude_decay(r, p):
    """The exponential atmosphere's factor ``exp(-(r - r_ref) / H)`` at radius ``r`` (m): the density over
    ``rho0`` without the bulge (the one place the scale height enters)."""
    return np.exp(-(r - p[P_R_REF]) / p[P_H])


@njit(cache=True)
def density(r, phi, p):
    """Atmospheric density at radius ``r`` (m) and inertial longitude ``phi`` (rad), kg/m^3."""
    return p[P_RHO0] * altitude_decay(r, p) * bulge_factor(phi, p)


@njit(cache=True)
def exponential_moments(kappa):
    """``g_n = int_0^1 s^n exp(-kappa s) ds`` for n = 0, 1, 2 (so ``I_n = l^(n+1) g_n(l cos(theta_t)/H)``).

    Upward recursion ``g_n = (n g_(n-1) - exp(-kappa)) / kappa`` loses digits for small ``kappa``; a
    power series is used there instead.
    """
    if _sabs(kappa).real < 1.0:
        g0 = kappa * 0.0
        g1 = kappa * 0.0
        g2 = kappa * 0.0
        term = kappa * 0.0 + 1.0  # (-kappa)^k / k!
        for k in range(_SERIES_TERMS):
            g0 += term / (k + 1)
            g1 += term / (k + 2)
            g2 += term / (k + 3)
            term = -term * kappa / (k + 1)
        return g0, g1, g2
    e = np.exp(-kappa)
    g0 = (1.0 - e) / kappa
    g1 = (g0 - e) / kappa
    g2 = (2.0 * g1 - e) / kappa
    return g0, g1, g2


@njit(cache=True)
def _attach(base, new, rx, ry, w, col, pos, vel, V, arest):
    """Point ``new`` = point ``base`` + (rx, ry), fixed in a body of absolute rate ``w`` whose angle
    relative to LVLH is generalized coordinate ``col`` (its absolute angle being phi + that)."""
    zx = -ry  # z cross rho
    zy = rx
    pos[new, 0] = pos[base, 0] + rx
    pos[new, 1] = pos[base, 1] + ry
    vel[new, 0] = vel[base, 0] + w * zx
    vel[new, 1] = vel[base, 1] + w * zy
    for j in range(N_DOF):
        V[new, 0, j] = V[base, 0, j]
        V[new, 1, j] = V[base, 1, j]
    V[new, 0, Q_PHI] += zx
    V[new, 1, Q_PHI] += zy
    V[new, 0, col] += zx
    V[new, 1, col] += zy
    arest[new, 0] = arest[base, 0] - w * w * rx
    arest[new, 1] = arest[base, 1] - w * w * ry


@njit(cache=True)
def kinematics(x, lam, p, pos, vel, V, arest):
    """Positions, inertial velocities, partial velocities and velocity-dependent accelerations.

    Fills, for the six points P, C, A, G1, G2, O (LVLH components):
    ``pos`` (6, 2) m; ``vel`` (6, 2) m/s; ``V`` (6, 2, 4) with ``vel = V @ qdot``; ``arest`` (6, 2) m/s^2,
    the part of the inertial acceleration that does not multiply ``qddot``.
    """
    Rp = x[R]
    Rd = x[R_DOT]
    pd = x[PHI_DOT]
    ct = np.cos(x[THETA_T])
    st = np.sin(x[THETA_T])
    cp = np.cos(x[THETA_P])
    sp = np.sin(x[THETA_P])
    w_p = pd + x[THETA_P_DOT]
    w_t = pd + x[THETA_T_DOT]
    r_cp = p[P_R_CP]
    l_t = p[P_L_T]

    for i in range(N_POINTS):
        for k in range(2):
            for j in range(N_DOF):
                V[i, k, j] = 0.0
    pos[PT_P, 0] = Rp
    pos[PT_P, 1] = 0.0 * Rp
    vel[PT_P, 0] = Rd
    vel[PT_P, 1] = Rp * pd
    V[PT_P, 0, Q_R] = 1.0
    V[PT_P, 1, Q_PHI] = Rp
    arest[PT_P, 0] = -Rp * pd * pd
    arest[PT_P, 1] = 2.0 * Rd * pd

    _attach(PT_P, PT_C, r_cp * sp, -r_cp * cp, w_p, Q_THETA_P, pos, vel, V, arest)
    _attach(PT_P, PT_A, lam * r_cp * sp, -lam * r_cp * cp, w_p, Q_THETA_P, pos, vel, V, arest)
    node = 0.5 / np.sqrt(3.0)
    _attach(PT_A, PT_G1, (0.5 - node) * l_t * ct, (0.5 - node) * l_t * st, w_t, Q_THETA_T, pos, vel, V, arest)
    _attach(PT_A, PT_G2, (0.5 + node) * l_t * ct, (0.5 + node) * l_t * st, w_t, Q_THETA_T, pos, vel, V, arest)
    _attach(PT_A, PT_O, l_t * ct, l_t * st, w_t, Q_THETA_T, pos, vel, V, arest)


@njit(cache=True)
def point_masses(p):
    """Masses of the six points (kg); C and A carry none."""
    m = np.zeros(N_POINTS)
    m[PT_P] = p[P_M_P]
    m[PT_G1] = 0.5 * p[P_ETA] * p[P_L_T]
    m[PT_G2] = 0.5 * p[P_ETA] * p[P_L_T]
    m[PT_O] = p[P_M_O]
    return m


@njit(cache=True)
def _tether_drag(x, ct, st, ax, ay, vax, vay, p, bulge):
    """Tether drag force at A (N, LVLH) and moment about A (N m) on the tether body, for the tether along
    ``(ct, st) = (cos theta_t, sin theta_t)`` and the attachment point at ``(ax, ay)`` moving at
    ``(vax, vay)`` (inertial), with the bulge factor of the probe's longitude."""
    om = p[P_OMEGA_P]
    w_t = x[PHI_DOT] + x[THETA_T_DOT]
    k = 0.5 * p[P_C_DT] * p[P_D]
    rho0 = p[P_RHO0] * bulge
    if p[P_EXACT_TETHER_DRAG] != 0.0:
        # Exact normal drag: -1/2 C d rho |v_n| v_n per unit length, integrated along the tether.
        n_quad = int(p[P_N_QUAD])
        fx = 0.0 * ax
        fy = 0.0 * ax
        mz = 0.0 * ax
        for i in range(n_quad):
            xi = p[P_QUAD + i]
            wq = p[P_QUAD + n_quad + i]
            rx = ax + xi * ct
            ry = ay + xi * st
            vx = vax - w_t * xi * st + om * ry
            vy = vay + w_t * xi * ct - om * rx
            rho = rho0 * altitude_decay(np.sqrt(rx * rx + ry * ry), p)
            dfx, dfy = normal_drag(vx, vy, ct, st, k * rho * wq)
            fx += dfx
            fy += dfy
            mz += xi * (ct * dfy - st * dfx)
        return fx, fy, mz
    # Paper Eq. 2-4: wind = (phidot - Omega_P) z x r, density decaying from A as exp(-xi cos(theta_t)/H),
    # magnitude factor |v_c x b1| from the rod's centre.
    l_t = p[P_L_T]
    rho_a = rho0 * altitude_decay(np.sqrt(ax * ax + ay * ay), p)
    g0, g1, g2 = exponential_moments(l_t * ct / p[P_H])
    i0 = l_t * g0
    i1 = l_t * l_t * g1
    i2 = l_t * l_t * l_t * g2
    half = 0.5 * l_t
    mx = ax + half * ct
    my = ay + half * st
    vcx = vax - w_t * half * st + om * my
    vcy = vay + w_t * half * ct - om * mx
    normal_speed = _sabs(vcx * st - vcy * ct)
    c = -k * rho_a * normal_speed * (x[PHI_DOT] - om)
    fx = c * (-i0 * ay - i1 * st)
    fy = c * (i0 * ax + i1 * ct)
    mz = c * (i1 * (ct * ax + st * ay) + i2)
    return fx, fy, mz


@njit(cache=True)
def normal_drag(vx, vy, ex, ey, k):
    """Drag ``-k |v_n| v_n`` (N) from the air velocity ``(vx, vy)`` of a tether element along the unit vector
    ``(ex, ey)``: only the component normal to the tether, ``v_n``, drags; ``k = C_Dt d rho ds / 2``."""
    along = vx * ex + vy * ey
    nx = vx - along * ex
    ny = vy - along * ey
    speed = np.sqrt(nx * nx + ny * ny)
    return -k * speed * nx, -k * speed * ny


@njit(cache=True)
def probe_aerodynamics(rho, vx, vy, nx, ny, p):
    """The probe's aerodynamic forces (N): the sphere's drag at its c.m. (Eq. 5) and the plate's Newtonian
    normal force at the c.p. (Eq. 6), ``(fsx, fsy, fcx, fcy)``, in the frame of the c.m.'s air velocity
    ``(vx, vy)`` (m/s) and the plate normal ``(nx, ny)``; ``rho`` is the density at the c.m. (kg/m^3)."""
    ks = 0.5 * p[P_C_DS] * p[P_A_S] * rho * np.sqrt(vx * vx + vy * vy)
    vn = vx * nx + vy * ny
    kp = 0.5 * p[P_C_DP] * p[P_A_P] * rho * vn * _sabs(vn)
    return -ks * vx, -ks * vy, -kp * nx, -kp * ny


@njit(cache=True)
def tether_drag(x, pos, vel, p):
    """:func:`_tether_drag` from the point arrays of :func:`kinematics` (for tests and diagnostics)."""
    bulge = bulge_factor(x[PHI], p)
    ct = np.cos(x[THETA_T])
    st = np.sin(x[THETA_T])
    return _tether_drag(x, ct, st, pos[PT_A, 0], pos[PT_A, 1], vel[PT_A, 0], vel[PT_A, 1], p, bulge)


@njit(cache=True)
def probe_air_velocity(x, p):
    """Velocity of the probe c.m. relative to the co-rotating atmosphere, (radial, along-track) m/s."""
    return x[R_DOT], x[R] * (x[PHI_DOT] - p[P_OMEGA_P])


@njit(cache=True)
def dynamic_pressure(x, p):
    """Dynamic pressure at the probe, 1/2 rho |v_rel|^2, Pa."""
    vx, vy = probe_air_velocity(x, p)
    return 0.5 * density(x[R], x[PHI], p) * (vx * vx + vy * vy)


@njit(cache=True)
def _gravity(mu, m, rx, ry):
    r2 = rx * rx + ry * ry
    g = -mu * m / (r2 * np.sqrt(r2))
    return g * rx, g * ry


@njit(cache=True)
def _solve_spd4(m00, m01, m02, m03, m11, m12, m13, m22, m23, m33, f0, f1, f2, f3):
    """Solve the symmetric positive-definite 4x4 system by LDL^T (no square roots), unrolled on scalars."""
    d0 = m00
    l10 = m01 / d0
    l20 = m02 / d0
    l30 = m03 / d0
    d1 = m11 - l10 * m01
    e21 = m12 - l20 * m01  # d1 * l21
    e31 = m13 - l30 * m01  # d1 * l31
    l21 = e21 / d1
    l31 = e31 / d1
    d2 = m22 - l20 * m02 - l21 * e21
    e32 = m23 - l30 * m02 - l31 * e21  # d2 * l32
    l32 = e32 / d2
    d3 = m33 - l30 * m03 - l31 * e31 - l32 * e32
    y0 = f0
    y1 = f1 - l10 * y0
    y2 = f2 - l20 * y0 - l21 * y1
    y3 = f3 - l30 * y0 - l31 * y1 - l32 * y2
    x3 = y3 / d3
    x2 = y2 / d2 - l32 * x3
    x1 = y1 / d1 - l21 * x2 - l31 * x3
    x0 = y0 / d0 - l10 * x1 - l20 * x2 - l30 * x3
    return x0, x1, x2, x3


@njit(cache=True)
def _kane(x, u, p):
    """The equations of motion on scalars: ``(Rddot, phiddot, thetaddot_t, thetaddot_p, T_x, T_y, T)``, the
    generalized accelerations, the tether's force on the probe (N, LVLH) and its component along the
    tether, the tension.

    Kane's equations with the partial velocities of :func:`kinematics` written out; of the tether body only
    its mass ``m_t`` and its first and second moments about A, ``S1`` and ``S2``, enter the inertia terms.
    Unit vectors: ``n = (cos theta_p, sin theta_p)`` (plate normal, = z x e_cp), ``e_cp = (sin theta_p,
    -cos theta_p)``, ``b1 = (cos theta_t, sin theta_t)``, ``b2 = z x b1 = (-sin theta_t, cos theta_t)``.
    """
    Rp = x[R]
    Rd = x[R_DOT]
    pd = x[PHI_DOT]
    ct = np.cos(x[THETA_T])
    st = np.sin(x[THETA_T])
    cp = np.cos(x[THETA_P])
    sp = np.sin(x[THETA_P])
    w_p = pd + x[THETA_P_DOT]
    w_t = pd + x[THETA_T_DOT]
    mu = p[P_MU]
    r_cp = p[P_R_CP]
    a = u[LAMBDA] * r_cp  # attachment point, m from the c.m. along e_cp
    l_t = p[P_L_T]
    m_p = p[P_M_P]
    I_p = p[P_I_P]
    m_g = 0.5 * p[P_ETA] * l_t  # each Gauss node of the rod
    m_o = p[P_M_O]
    node = 0.5 / np.sqrt(3.0)
    xi1 = (0.5 - node) * l_t
    xi2 = (0.5 + node) * l_t
    m_t = 2.0 * m_g + m_o
    S1 = m_g * (xi1 + xi2) + m_o * l_t
    S2 = m_g * (xi1 * xi1 + xi2 * xi2) + m_o * l_t * l_t
    nb = sp * ct - cp * st  # n . b2

    # Attachment point A: position, inertial velocity; velocity-dependent accelerations of P and A.
    ax = Rp + a * sp
    ay = -a * cp
    vax = Rd + w_p * a * cp  # v_P + w_p (z x a e_cp) = v_P + w_p a n
    vay = Rp * pd + w_p * a * sp
    apx = -Rp * pd * pd
    apy = 2.0 * Rd * pd
    aax = apx - w_p * w_p * a * sp
    aay = apy + w_p * w_p * a * cp

    # Applied forces. Probe: gravity and sphere drag at P, plate force at C. Tether body: gravity at the
    # nodes and the orbiter and thrust at the orbiter (total and first moment about A), drag at A plus its
    # moment.
    fpx, fpy = _gravity(mu, m_p, Rp, 0.0 * Rp)
    fcx = 0.0 * Rp
    fcy = 0.0 * Rp
    ftx, fty = thrust(x, u, p)
    fxix = l_t * ftx
    fxiy = l_t * fty
    gx, gy = _gravity(mu, m_g, ax + xi1 * ct, ay + xi1 * st)
    ftx += gx
    fty += gy
    fxix += xi1 * gx
    fxiy += xi1 * gy
    gx, gy = _gravity(mu, m_g, ax + xi2 * ct, ay + xi2 * st)
    ftx += gx
    fty += gy
    fxix += xi2 * gx
    fxiy += xi2 * gy
    gx, gy = _gravity(mu, m_o, ax + l_t * ct, ay + l_t * st)
    ftx += gx
    fty += gy
    fxix += l_t * gx
    fxiy += l_t * gy
    m_drag = 0.0 * Rp
    if p[P_RHO0] > 0.0:
        bulge = bulge_factor(x[PHI], p)
        rho = density(Rp, x[PHI], p)  # = rho0 * altitude_decay * bulge, the same operations in the same order
        vx, vy = probe_air_velocity(x, p)
        fsx, fsy, fcx, fcy = probe_aerodynamics(rho, vx, vy, cp, sp, p)
        fpx += fsx
        fpy += fsy
        dx, dy, m_drag = _tether_drag(x, ct, st, ax, ay, vax, vay, p, bulge)
        ftx += dx
        fty += dy
    probe_x = fpx + fcx  # external force on the probe, for the tension
    probe_y = fpy + fcy
    # Inertia forces of the point masses, the part that does not multiply qddot.
    fpx -= m_p * apx
    fpy -= m_p * apy
    ftx -= m_t * aax - w_t * w_t * S1 * ct
    fty -= m_t * aay - w_t * w_t * S1 * st
    fxix -= S1 * aax - w_t * w_t * S2 * ct
    fxiy -= S1 * aay - w_t * w_t * S2 * st

    # Generalized forces along (R, phi, theta_t, theta_p).
    n_fc = cp * fcx + sp * fcy
    n_ft = cp * ftx + sp * fty
    b2_fxi = ct * fxiy - st * fxix
    f0 = fpx + fcx + ftx
    f1 = Rp * (fpy + fcy + fty) + r_cp * n_fc + a * n_ft + b2_fxi + m_drag
    f2 = b2_fxi + m_drag
    f3 = r_cp * n_fc + a * n_ft

    # Mass matrix, upper triangle.
    m00 = m_p + m_t
    m01 = m_t * a * cp - S1 * st
    m02 = -S1 * st
    m03 = m_t * a * cp
    m11 = m_p * Rp * Rp + I_p + m_t * (Rp * Rp + a * a + 2.0 * Rp * a * sp) + 2.0 * S1 * (Rp * ct + a * nb) + S2
    m12 = S1 * (Rp * ct + a * nb) + S2
    m13 = I_p + m_t * (a * Rp * sp + a * a) + S1 * a * nb
    m22 = S2 + 0.0 * Rp
    m23 = S1 * a * nb
    m33 = I_p + m_t * a * a
    q0, q1, q2, q3 = _solve_spd4(m00, m01, m02, m03, m11, m12, m13, m22, m23, m33, f0, f1, f2, f3)

    # Tension from the probe's Eq. 9: m_p a_P = F_external + T.
    tx = m_p * (q0 + apx) - probe_x
    ty = m_p * (Rp * q1 + apy) - probe_y
    return q0, q1, q2, q3, tx, ty, tx * ct + ty * st


@njit(cache=True)
def accelerations(x, u, p, qdd):
    """Generalized accelerations ``qdd = (Rddot, phiddot, thetaddot_t, thetaddot_p)`` into ``qdd``.

    Returns the force of the tether on the probe at A, ``(T_x, T_y)`` in N (LVLH).
    """
    q0, q1, q2, q3, tx, ty, _ = _kane(x, u, p)
    qdd[Q_R] = q0
    qdd[Q_PHI] = q1
    qdd[Q_THETA_T] = q2
    qdd[Q_THETA_P] = q3
    return tx, ty


@njit(cache=True)
def derivatives(x, u, p, out):
    """State derivative ``dx/dt`` of the 8-state system into ``out``; returns the tether tension (N).

    The tension is the component of the tether's force on the probe along ``b1`` (positive: taut).
    """
    q0, q1, q2, q3, _, _, tension = _kane(x, u, p)
    out[R] = x[R_DOT]
    out[THETA_T] = x[THETA_T_DOT]
    out[THETA_P] = x[THETA_P_DOT]
    out[PHI] = x[PHI_DOT]
    out[R_DOT] = q0
    out[PHI_DOT] = q1
    out[THETA_T_DOT] = q2
    out[THETA_P_DOT] = q3
    return tension


@njit(cache=True)
def station_keeping_target(x, u, p):
    """The along-track thrust ``T_y`` (N, probe LVLH) with which the orbiter would cancel the tether's pull
    along its own orbit, for state ``x`` and the inputs ``u`` applied now (the station-keeping law's target,
    :mod:`tether_env.physics.thrust`), divided by the bulge factor (the law applies its level times it).

    The tether's force on the orbiter is what its motion says: ``m_o a_O - gravity - thrust``, with the
    orbiter's inertial acceleration ``a_O`` from the generalized accelerations (what an accelerometer and the
    thrust the orbiter knows it applies measure, or a load cell at the deployer). Its component along the
    orbiter's prograde horizontal ``(-r_y, r_x) / r`` is cancelled by the thrust's, the radial thrust held.
    """
    pos = np.empty((N_POINTS, 2))
    vel = np.empty((N_POINTS, 2))
    V = np.empty((N_POINTS, 2, N_DOF))
    arest = np.empty((N_POINTS, 2))
    qdd = np.empty(N_DOF)
    kinematics(x, u[LAMBDA], p, pos, vel, V, arest)
    accelerations(x, u, p, qdd)
    ax = arest[PT_O, 0]
    ay = arest[PT_O, 1]
    for j in range(N_DOF):
        ax += V[PT_O, 0, j] * qdd[j]
        ay += V[PT_O, 1, j] * qdd[j]
    rx = pos[PT_O, 0]
    ry = pos[PT_O, 1]
    m_o = p[P_M_O]
    gx, gy = _gravity(p[P_MU], m_o, rx, ry)
    tx, ty = thrust(x, u, p)
    fx = m_o * ax - gx - tx
    fy = m_o * ay - gy - ty
    # (tx, t_y) . t = -f . t with t = (-ry, rx) / r, solved for t_y.
    return (fx * ry - fy * rx + tx * ry) / rx / bulge_factor(x[PHI], p)


@njit(cache=True)
def station_keeping(x, u, p, dt):
    """Advance the station-keeping thrust level ``u[THRUST_Y]`` (N) in place over a control period of ``dt``
    seconds, from the state ``x`` at its start (the law of :mod:`tether_env.physics.thrust`); nothing for
    the other laws.

    A first-order lag of time constant ``p[P_SK_TIME]`` towards :func:`station_keeping_target`, discretised
    exactly for a target held over the period, the applied thrust (level times the bulge factor) clipped to
    ``[0, p[P_SK_MAX_THRUST]]``; a non-finite target leaves the level as it is.
    """
    if p[P_THRUST_LAW] != STATION_KEEPING_CODE:
        return
    target = station_keeping_target(x, u, p)
    if not np.isfinite(target):
        return
    level = u[THRUST_Y] + (1.0 - np.exp(-dt / p[P_SK_TIME])) * (target - u[THRUST_Y])
    u[THRUST_Y] = min(max(level, 0.0), p[P_SK_MAX_THRUST] / bulge_factor(x[PHI], p))


@njit(cache=True)
def rk4_inplace(x, u, p, dt, n_steps, work):
    """``n_steps`` classical RK4 steps of ``dt`` seconds on ``x`` in place, the input held.

    ``work`` is a (5, 8) scratch array, so nothing is allocated here. Returns the tension (N) at the final
    state.
    """
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    for _ in range(n_steps):
        derivatives(x, u, p, k1)
        for i in range(N_STATE):
            tmp[i] = x[i] + 0.5 * dt * k1[i]
        derivatives(tmp, u, p, k2)
        for i in range(N_STATE):
            tmp[i] = x[i] + 0.5 * dt * k2[i]
        derivatives(tmp, u, p, k3)
        for i in range(N_STATE):
            tmp[i] = x[i] + dt * k3[i]
        derivatives(tmp, u, p, k4)
        for i in range(N_STATE):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return derivatives(x, u, p, k1)


@njit(cache=True)
def rk4(x, u, p, dt, n_steps, out):
    """:func:`rk4_inplace` from ``x`` into ``out`` (``x`` untouched); returns the final tension (N)."""
    for i in range(N_STATE):
        out[i] = x[i]
    return rk4_inplace(out, u, p, dt, n_steps, np.empty((5, N_STATE)))


@njit(cache=True, parallel=True)
def rk4_batch(X, U, P, dt, n_steps, tension, work):
    """:func:`rk4_inplace` for a batch, rows in parallel: states ``X`` (N, 8) in place, inputs ``U`` (N, 3),
    packed parameters ``P`` (N, n_p), final tensions into ``tension`` (N,), scratch ``work`` (N, 5, 8)."""
    for i in prange(X.shape[0]):
        tension[i] = rk4_inplace(X[i], U[i], P[i], dt, n_steps, work[i])


@njit(cache=True)
def invariants(x, lam, p):
    """Total energy (J, gravity included) and angular momentum about the planet centre (kg m^2/s).

    Conserved when the atmosphere is off and the thrust is zero.
    """
    pos = np.empty((N_POINTS, 2))
    vel = np.empty((N_POINTS, 2))
    V = np.empty((N_POINTS, 2, N_DOF))
    arest = np.empty((N_POINTS, 2))
    kinematics(x, lam, p, pos, vel, V, arest)
    mass = point_masses(p)
    w_p = x[PHI_DOT] + x[THETA_P_DOT]
    energy = 0.5 * p[P_I_P] * w_p * w_p
    momentum = p[P_I_P] * w_p
    for i in range(N_POINTS):
        if mass[i] > 0.0:
            v2 = vel[i, 0] ** 2 + vel[i, 1] ** 2
            r = np.sqrt(pos[i, 0] ** 2 + pos[i, 1] ** 2)
            energy += 0.5 * mass[i] * v2 - p[P_MU] * mass[i] / r
            momentum += mass[i] * (pos[i, 0] * vel[i, 1] - pos[i, 1] * vel[i, 0])
    return energy, momentum
