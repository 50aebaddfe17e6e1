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

Forces (paper Sec. II, with the readings of MODELING.md):

* point-mass gravity (Eq. 1) on P, the two rod nodes and the orbiter;
* sphere drag (Eq. 5) at P and the plate's Newtonian normal force (Eq. 6) at the c.p. C, both with the
  velocity of P relative to the co-rotating atmosphere (so no aerodynamic pitch damping);
* tether drag, the approximation of Eq. 2-4 or the exact normal-drag integral by quadrature, applied as a
  force at A plus a moment about A;
* thrust ``(T_x, T_y)`` at the orbiter.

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
from numba import njit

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

# Packed parameter vector layout.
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
    P_N_QUAD,
) = range(21)
P_QUAD = 21  # then N_QUAD quadrature nodes (m from A) and N_QUAD weights (m)

# Material points, rows of the kinematics arrays.
PT_P, PT_C, PT_A, PT_G1, PT_G2, PT_O = range(6)
N_POINTS = 6

# Generalized coordinates, columns of the partial-velocity matrices.
Q_R, Q_PHI, Q_THETA_T, Q_THETA_P = range(4)
N_DOF = 4

_SERIES_TERMS = 30


@njit(cache=True)
def _sabs(x):
    """|x| for real x, extended analytically for the complex step."""
    return x if x.real >= 0.0 else -x


@njit(cache=True)
def density(r, phi, p):
    """Atmospheric density at radius ``r`` (m) and inertial longitude ``phi`` (rad), kg/m^3."""
    bulge = 1.0 + p[P_BULGE_EPS] * np.cos(phi - p[P_BULGE_PHI])
    return p[P_RHO0] * np.exp(-(r - p[P_R_REF]) / p[P_H]) * bulge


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
def _tether_drag(x, pos, vel, p):
    """Tether drag force at A (N, LVLH) and moment about A (N m) on the tether body."""
    ct = np.cos(x[THETA_T])
    st = np.sin(x[THETA_T])
    om = p[P_OMEGA_P]
    ax = pos[PT_A, 0]
    ay = pos[PT_A, 1]
    k = 0.5 * p[P_C_DT] * p[P_D]
    if p[P_EXACT_TETHER_DRAG] != 0.0:
        # Exact normal drag: -1/2 C d rho |v_n| v_n per unit length, integrated along the tether.
        w_t = x[PHI_DOT] + x[THETA_T_DOT]
        n_quad = int(p[P_N_QUAD])
        fx = 0.0 * ax
        fy = 0.0 * ax
        mz = 0.0 * ax
        for i in range(n_quad):
            xi = p[P_QUAD + i]
            wq = p[P_QUAD + n_quad + i]
            rx = ax + xi * ct
            ry = ay + xi * st
            vx = vel[PT_A, 0] - w_t * xi * st + om * ry
            vy = vel[PT_A, 1] + w_t * xi * ct - om * rx
            along = vx * ct + vy * st
            nx = vx - along * ct
            ny = vy - along * st
            speed = np.sqrt(nx * nx + ny * ny)
            rho = density(np.sqrt(rx * rx + ry * ry), x[PHI], p)
            dfx = -k * rho * speed * nx * wq
            dfy = -k * rho * speed * ny * wq
            fx += dfx
            fy += dfy
            mz += xi * (ct * dfy - st * dfx)
        return fx, fy, mz
    # Paper Eq. 2-4: wind = (phidot - Omega_P) z x r, density decaying from A as exp(-xi cos(theta_t)/H),
    # magnitude factor |v_c x b1| from the rod's centre.
    l_t = p[P_L_T]
    rho_a = density(np.sqrt(ax * ax + ay * ay), x[PHI], p)
    g0, g1, g2 = exponential_moments(l_t * ct / p[P_H])
    i0 = l_t * g0
    i1 = l_t * l_t * g1
    i2 = l_t * l_t * l_t * g2
    mx = 0.5 * (pos[PT_G1, 0] + pos[PT_G2, 0])
    my = 0.5 * (pos[PT_G1, 1] + pos[PT_G2, 1])
    vcx = 0.5 * (vel[PT_G1, 0] + vel[PT_G2, 0]) + om * my
    vcy = 0.5 * (vel[PT_G1, 1] + vel[PT_G2, 1]) - om * mx
    normal_speed = _sabs(vcx * st - vcy * ct)
    omega = x[PHI_DOT] - om
    c = -k * rho_a * normal_speed * omega
    fx = c * (-i0 * ay - i1 * st)
    fy = c * (i0 * ax + i1 * ct)
    mz = c * (i1 * (ct * ax + st * ay) + i2)
    return fx, fy, mz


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
def _probe_aero(x, p, rho):
    """Sphere drag at P and plate normal force at C (N, LVLH)."""
    vx, vy = probe_air_velocity(x, p)
    speed = np.sqrt(vx * vx + vy * vy)
    ks = 0.5 * p[P_C_DS] * p[P_A_S] * rho
    nx = np.cos(x[THETA_P])
    ny = np.sin(x[THETA_P])
    vn = vx * nx + vy * ny
    kp = 0.5 * p[P_C_DP] * p[P_A_P] * rho * vn * _sabs(vn)
    return -ks * speed * vx, -ks * speed * vy, -kp * nx, -kp * ny


@njit(cache=True)
def _solve4(M, f, out):
    """Solve the symmetric positive-definite 4x4 system ``M out = f`` by Cholesky, in place of ``out``."""
    L = M  # overwritten
    for j in range(N_DOF):
        s = L[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, N_DOF):
            s = L[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    for i in range(N_DOF):
        s = f[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(N_DOF - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, N_DOF):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@njit(cache=True)
def accelerations(x, u, p, qdd):
    """Generalized accelerations ``qdd = (Rddot, phiddot, thetaddot_t, thetaddot_p)`` into ``qdd``.

    Returns the force of the tether on the probe at A, ``(T_x, T_y)`` in N (LVLH).
    """
    dt = x.dtype
    pos = np.empty((N_POINTS, 2), dt)
    vel = np.empty((N_POINTS, 2), dt)
    V = np.empty((N_POINTS, 2, N_DOF), dt)
    arest = np.empty((N_POINTS, 2), dt)
    kinematics(x, u[LAMBDA], p, pos, vel, V, arest)
    mass = point_masses(p)

    # Applied forces on each point, then inertia forces of the point masses.
    force = np.zeros((N_POINTS, 2), dt)
    mu = p[P_MU]
    for i in range(N_POINTS):
        if mass[i] > 0.0:
            r2 = pos[i, 0] * pos[i, 0] + pos[i, 1] * pos[i, 1]
            g = -mu * mass[i] / (r2 * np.sqrt(r2))
            force[i, 0] = g * pos[i, 0]
            force[i, 1] = g * pos[i, 1]
    force[PT_O, 0] += u[THRUST_X]
    force[PT_O, 1] += u[THRUST_Y]
    tether_moment = 0.0 * x[R]
    if p[P_RHO0] > 0.0:
        rho = density(x[R], x[PHI], p)
        sx, sy, plx, ply = _probe_aero(x, p, rho)
        force[PT_P, 0] += sx
        force[PT_P, 1] += sy
        force[PT_C, 0] += plx
        force[PT_C, 1] += ply
        tx, ty, tether_moment = _tether_drag(x, pos, vel, p)
        force[PT_A, 0] += tx
        force[PT_A, 1] += ty
    probe_external_x = force[PT_P, 0] + force[PT_C, 0]
    probe_external_y = force[PT_P, 1] + force[PT_C, 1]
    for i in range(N_POINTS):
        force[i, 0] -= mass[i] * arest[i, 0]
        force[i, 1] -= mass[i] * arest[i, 1]

    # Kane: M = sum m V^T V + I_p w w^T, f = sum V^T F + moments along the angular partials.
    M = np.zeros((N_DOF, N_DOF), dt)
    f = np.zeros(N_DOF, dt)
    for i in range(N_POINTS):
        for a in range(N_DOF):
            f[a] += V[i, 0, a] * force[i, 0] + V[i, 1, a] * force[i, 1]
            if mass[i] > 0.0:
                for b in range(N_DOF):
                    M[a, b] += mass[i] * (V[i, 0, a] * V[i, 0, b] + V[i, 1, a] * V[i, 1, b])
    I_p = p[P_I_P]
    M[Q_PHI, Q_PHI] += I_p
    M[Q_PHI, Q_THETA_P] += I_p
    M[Q_THETA_P, Q_PHI] += I_p
    M[Q_THETA_P, Q_THETA_P] += I_p
    f[Q_PHI] += tether_moment
    f[Q_THETA_T] += tether_moment
    _solve4(M, f, qdd)

    # Tension from the probe's Eq. 9: m_p a_P = F_external + T.
    m_p = p[P_M_P]
    ax = arest[PT_P, 0]
    ay = arest[PT_P, 1]
    for j in range(N_DOF):
        ax += V[PT_P, 0, j] * qdd[j]
        ay += V[PT_P, 1, j] * qdd[j]
    return m_p * ax - probe_external_x, m_p * ay - probe_external_y


@njit(cache=True)
def derivatives(x, u, p, out):
    """State derivative ``dx/dt`` of the 8-state system into ``out``; returns the tether tension (N).

    The tension is the component of the tether's force on the probe along ``b1`` (positive: taut).
    """
    qdd = np.empty(N_DOF, x.dtype)
    tx, ty = accelerations(x, u, p, qdd)
    out[R] = x[R_DOT]
    out[THETA_T] = x[THETA_T_DOT]
    out[THETA_P] = x[THETA_P_DOT]
    out[PHI] = x[PHI_DOT]
    out[R_DOT] = qdd[Q_R]
    out[PHI_DOT] = qdd[Q_PHI]
    out[THETA_T_DOT] = qdd[Q_THETA_T]
    out[THETA_P_DOT] = qdd[Q_THETA_P]
    return tx * np.cos(x[THETA_T]) + ty * np.sin(x[THETA_T])


@njit(cache=True)
def rk4(x, u, p, dt, n_steps, out):
    """``n_steps`` classical RK4 steps of ``dt`` seconds with the input held; the result into ``out``.

    Returns the tension (N) at the final state.
    """
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    tmp = np.empty(N_STATE)
    for i in range(N_STATE):
        out[i] = x[i]
    for _ in range(n_steps):
        derivatives(out, u, p, k1)
        for i in range(N_STATE):
            tmp[i] = out[i] + 0.5 * dt * k1[i]
        derivatives(tmp, u, p, k2)
        for i in range(N_STATE):
            tmp[i] = out[i] + 0.5 * dt * k2[i]
        derivatives(tmp, u, p, k3)
        for i in range(N_STATE):
            tmp[i] = out[i] + dt * k3[i]
        derivatives(tmp, u, p, k4)
        for i in range(N_STATE):
            out[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return derivatives(out, u, p, k1)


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
