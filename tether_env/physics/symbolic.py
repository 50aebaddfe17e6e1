"""The equations of motion on CasADi: a symbolic mirror of :mod:`tether_env.physics.core`, for optimisation.

Model-predictive control and trajectory optimisation need the right-hand side and the RK4 step as expression
graphs, with exact derivatives of any order (:func:`casadi.jacobian`, :func:`casadi.hessian`) and C code
generation. This module builds them as :class:`casadi.Function` objects of the same inputs as the compiled
core: the state ``x`` (8,), the input ``u = [lambda, T_x, T_y]`` (3,) and the packed parameter vector ``p`` of
:func:`tether_env.physics.model.pack_params`, which stays a symbolic input, so that one function serves
every plant, density scale, bulge and thrust law of the same quadrature size.

:mod:`tether_env.physics.core` is the source of truth: this file repeats its formulas one for one, in the
same order of operations (the functions below carry the names of the core's), with its branches as
:func:`casadi.if_else`, and ``tests/test_symbolic.py`` checks it against the compiled kernels (the
derivatives, the tension and the RK4 step to 1e-10 relative on thousands of random states, inputs and
parameters; the Jacobians against the complex-step linearisation of :mod:`tether_env.analysis.linearize`).
A change of the physics is made in ``core.py`` first and then here; that test says whether the two agree.

Not mirrored: ``core.station_keeping``, the station-keeping law's update of the thrust level between control
periods (an input update, outside the right-hand side and the RK4 step; the rhs sees that law's code as
the core does).

The one thing fixed at build time is the number of tether-drag quadrature nodes, ``n_quad``, which sets the
length of ``p`` (``core.P_QUAD + 2 * n_quad``; :func:`n_quad_of` reads it from a packed vector): the core
loops over ``int(p[P_N_QUAD])`` nodes, and an expression graph cannot.

casadi is an optional dependency (the ``nmpc`` extra): nothing else in :mod:`tether_env` imports this module,
so the package imports without it, and importing this module without casadi raises an ``ImportError`` that
says how to install it.

Examples
--------
>>> from tether_env.physics.model import pack_params
>>> from tether_env.physics.params import TetherModel
>>> from tether_env.physics.symbolic import n_quad_of, rhs_function, rk4_function
>>> p = pack_params(TetherModel())
>>> rhs = rhs_function(n_quad_of(p))
>>> step = rk4_function(0.1, 5, n_quad_of(p))  # one 0.5 s control period of five 0.1 s substeps
>>> xdot, tension = rhs(x, u, p)  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

try:
    import casadi
except ImportError as error:  # pragma: no cover - exercised by tests/test_symbolic.py with casadi hidden
    raise ImportError(
        "tether_env.physics.symbolic needs casadi, an optional dependency of AtmoTether: install it with "
        '`pip install -c constraints.txt -e ".[nmpc]"`'
    ) from error

from tether_env.physics.core import (
    _SERIES_TERMS,
    P_A_P,
    P_A_S,
    P_BULGE_EPS,
    P_BULGE_PHI,
    P_C_DP,
    P_C_DS,
    P_C_DT,
    P_D,
    P_ETA,
    P_EXACT_TETHER_DRAG,
    P_H,
    P_I_P,
    P_L_T,
    P_M_O,
    P_M_P,
    P_MU,
    P_N_QUAD,
    P_OMEGA_P,
    P_QUAD,
    P_R_CP,
    P_R_REF,
    P_RHO0,
    P_THRUST_LAW,
)
from tether_env.physics.state import (
    LAMBDA,
    N_INPUT,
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
from tether_env.physics.thrust import BULGE_TRACKING_CODE, HELD_CODE, STATION_KEEPING_CODE, ThrustLaw

#: A symbolic scalar or vector: ``casadi.SX`` (what the builders use) or ``casadi.MX``.
Symbolic = casadi.SX | casadi.MX

# The rod's Gauss nodes, as the core computes them (np.sqrt(3.0) is correctly rounded in both).
_NODE = 0.5 / float(np.sqrt(3.0))


def n_params(n_quad: int) -> int:
    """The length of a packed parameter vector with ``n_quad`` quadrature nodes: ``core.P_QUAD + 2 n_quad``."""
    return P_QUAD + 2 * _check_n_quad(n_quad)


def n_quad_of(p: NDArray[np.float64]) -> int:
    """The number of tether-drag quadrature nodes of the packed vector ``p`` (``ValueError`` if its length does
    not match the count it carries)."""
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 1 or p.size <= P_N_QUAD:
        raise ValueError(f"a packed parameter vector is 1-d with more than {P_N_QUAD} entries, got shape {p.shape}")
    n_quad = int(p[P_N_QUAD])
    if n_quad != p[P_N_QUAD] or p.size != n_params(n_quad):
        raise ValueError(
            f"packed parameter vector of length {p.size} does not hold the {p[P_N_QUAD]!r} quadrature nodes and "
            f"weights it declares (length {P_QUAD} + 2 n_quad)"
        )
    return n_quad


def _check_n_quad(n_quad: int) -> int:
    if isinstance(n_quad, bool) or not isinstance(n_quad, (int, np.integer)) or n_quad < 1:
        raise ValueError(f"n_quad = {n_quad!r} must be a positive integer")
    return int(n_quad)


#: What :func:`thrust` does in the right-hand side for each code of the thrust-law table, as ``core.thrust`` does:
#: the held code keeps the input; every other code scales its along-track part by the bulge factor (the
#: station-keeping law moves that level between control periods, ``core.station_keeping``, outside the rhs).
_RHS_THRUST = {
    HELD_CODE: "as input",
    BULGE_TRACKING_CODE: "times the bulge factor",
    STATION_KEEPING_CODE: "times the bulge factor",
}


def _check_thrust_table() -> None:
    """The thrust laws :func:`thrust` knows are those of :mod:`tether_env.physics.thrust`'s table, or a law has
    been added there and not here (nor, then, perhaps in ``core.thrust``): an error at build time."""
    codes = sorted(law.code for law in ThrustLaw)
    if codes != sorted(_RHS_THRUST):
        raise NotImplementedError(
            f"the thrust-law table has codes {codes}; tether_env.physics.symbolic.thrust mirrors core.thrust for "
            f"{sorted(_RHS_THRUST)} only ({_RHS_THRUST})"
        )


# --- the core's functions, one for one -------------------------------------------------------------------


def _sabs(x: Symbolic) -> Symbolic:
    """``core._sabs``: ``x if x >= 0 else -x`` (so its derivative at 0 is +1, as the core's complex step)."""
    return casadi.if_else(x >= 0.0, x, -x)


def bulge_factor(phi: Symbolic, p: Symbolic) -> Symbolic:
    """``core.bulge_factor``: ``1 + eps cos(phi - phi_b)``."""
    return 1.0 + p[P_BULGE_EPS] * casadi.cos(phi - p[P_BULGE_PHI])


def thrust(x: Symbolic, u: Symbolic, p: Symbolic) -> tuple[Symbolic, Symbolic]:
    """``core.thrust``: ``(T_x, T_y)`` of the thrust law whose code is ``p[P_THRUST_LAW]``.

    As in the core, the code :data:`~tether_env.physics.thrust.HELD_CODE` holds the input as it is and every
    other code scales its along-track component by the bulge factor.
    """
    t_y = casadi.if_else(
        p[P_THRUST_LAW] != HELD_CODE,
        u[THRUST_Y] * bulge_factor(x[PHI], p),
        u[THRUST_Y],
    )
    return u[THRUST_X], t_y


def altitude_decay(r: Symbolic, p: Symbolic) -> Symbolic:
    """``core.altitude_decay``: ``exp(-(r - r_ref) / H)``."""
    return casadi.exp(-(r - p[P_R_REF]) / p[P_H])


def density(r: Symbolic, phi: Symbolic, p: Symbolic) -> Symbolic:
    """``core.density``, kg/m^3."""
    return p[P_RHO0] * altitude_decay(r, p) * bulge_factor(phi, p)


def exponential_moments(kappa: Symbolic) -> tuple[Symbolic, Symbolic, Symbolic]:
    """``core.exponential_moments``: the power series for ``|kappa| < 1``, the upward recursion otherwise."""
    g0s = 0.0
    g1s = 0.0
    g2s = 0.0
    term = 1.0  # (-kappa)^k / k!
    for k in range(_SERIES_TERMS):
        g0s = g0s + term / (k + 1)
        g1s = g1s + term / (k + 2)
        g2s = g2s + term / (k + 3)
        term = -term * kappa / (k + 1)
    e = casadi.exp(-kappa)
    g0r = (1.0 - e) / kappa
    g1r = (g0r - e) / kappa
    g2r = (2.0 * g1r - e) / kappa
    series = _sabs(kappa) < 1.0
    return (
        casadi.if_else(series, g0s, g0r),
        casadi.if_else(series, g1s, g1r),
        casadi.if_else(series, g2s, g2r),
    )


def _tether_drag(
    x: Symbolic,
    ct: Symbolic,
    st: Symbolic,
    ax: Symbolic,
    ay: Symbolic,
    vax: Symbolic,
    vay: Symbolic,
    p: Symbolic,
    bulge: Symbolic,
    n_quad: int,
) -> tuple[Symbolic, Symbolic, Symbolic]:
    """``core._tether_drag``: force at A (N) and moment about A (N m); the exact quadrature of ``n_quad`` nodes
    where ``p[P_EXACT_TETHER_DRAG] != 0``, the paper's Eq. 2-4 otherwise."""
    om = p[P_OMEGA_P]
    w_t = x[PHI_DOT] + x[THETA_T_DOT]
    k = 0.5 * p[P_C_DT] * p[P_D]
    rho0 = p[P_RHO0] * bulge

    # Exact normal drag: -1/2 C d rho |v_n| v_n per unit length, integrated along the tether.
    efx = 0.0
    efy = 0.0
    emz = 0.0
    for i in range(n_quad):
        xi = p[P_QUAD + i]
        wq = p[P_QUAD + n_quad + i]
        rx = ax + xi * ct
        ry = ay + xi * st
        vx = vax - w_t * xi * st + om * ry
        vy = vay + w_t * xi * ct - om * rx
        along = vx * ct + vy * st
        nx = vx - along * ct
        ny = vy - along * st
        speed = casadi.sqrt(nx * nx + ny * ny)
        rho = rho0 * altitude_decay(casadi.sqrt(rx * rx + ry * ry), p)
        dfx = -k * rho * speed * nx * wq
        dfy = -k * rho * speed * ny * wq
        efx = efx + dfx
        efy = efy + dfy
        emz = emz + xi * (ct * dfy - st * dfx)

    # Paper Eq. 2-4.
    l_t = p[P_L_T]
    rho_a = rho0 * altitude_decay(casadi.sqrt(ax * ax + ay * ay), p)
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
    pfx = c * (-i0 * ay - i1 * st)
    pfy = c * (i0 * ax + i1 * ct)
    pmz = c * (i1 * (ct * ax + st * ay) + i2)

    exact = p[P_EXACT_TETHER_DRAG] != 0.0
    return casadi.if_else(exact, efx, pfx), casadi.if_else(exact, efy, pfy), casadi.if_else(exact, emz, pmz)


def probe_air_velocity(x: Symbolic, p: Symbolic) -> tuple[Symbolic, Symbolic]:
    """``core.probe_air_velocity``: the probe's velocity relative to the co-rotating atmosphere, m/s."""
    return x[R_DOT], x[R] * (x[PHI_DOT] - p[P_OMEGA_P])


def _gravity(mu: Symbolic, m: Symbolic, rx: Symbolic, ry: Symbolic) -> tuple[Symbolic, Symbolic]:
    r2 = rx * rx + ry * ry
    g = -mu * m / (r2 * casadi.sqrt(r2))
    return g * rx, g * ry


def _solve_spd4(
    m00: Symbolic,
    m01: Symbolic,
    m02: Symbolic,
    m03: Symbolic,
    m11: Symbolic,
    m12: Symbolic,
    m13: Symbolic,
    m22: Symbolic,
    m23: Symbolic,
    m33: Symbolic,
    f0: Symbolic,
    f1: Symbolic,
    f2: Symbolic,
    f3: Symbolic,
) -> tuple[Symbolic, Symbolic, Symbolic, Symbolic]:
    """``core._solve_spd4``: the same unrolled LDL^T elimination."""
    d0 = m00
    l10 = m01 / d0
    l20 = m02 / d0
    l30 = m03 / d0
    d1 = m11 - l10 * m01
    e21 = m12 - l20 * m01
    e31 = m13 - l30 * m01
    l21 = e21 / d1
    l31 = e31 / d1
    d2 = m22 - l20 * m02 - l21 * e21
    e32 = m23 - l30 * m02 - l31 * e21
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


def _kane(x: Symbolic, u: Symbolic, p: Symbolic, n_quad: int) -> tuple[Symbolic, ...]:
    """``core._kane``: ``(Rddot, phiddot, thetaddot_t, thetaddot_p, T_x, T_y, T)``."""
    Rp = x[R]
    Rd = x[R_DOT]
    pd = x[PHI_DOT]
    ct = casadi.cos(x[THETA_T])
    st = casadi.sin(x[THETA_T])
    cp = casadi.cos(x[THETA_P])
    sp = casadi.sin(x[THETA_P])
    w_p = pd + x[THETA_P_DOT]
    w_t = pd + x[THETA_T_DOT]
    mu = p[P_MU]
    r_cp = p[P_R_CP]
    a = u[LAMBDA] * r_cp
    l_t = p[P_L_T]
    m_p = p[P_M_P]
    I_p = p[P_I_P]
    m_g = 0.5 * p[P_ETA] * l_t
    m_o = p[P_M_O]
    xi1 = (0.5 - _NODE) * l_t
    xi2 = (0.5 + _NODE) * l_t
    m_t = 2.0 * m_g + m_o
    S1 = m_g * (xi1 + xi2) + m_o * l_t
    S2 = m_g * (xi1 * xi1 + xi2 * xi2) + m_o * l_t * l_t
    nb = sp * ct - cp * st

    ax = Rp + a * sp
    ay = -a * cp
    vax = Rd + w_p * a * cp
    vay = Rp * pd + w_p * a * sp
    apx = -Rp * pd * pd
    apy = 2.0 * Rd * pd
    aax = apx - w_p * w_p * a * sp
    aay = apy + w_p * w_p * a * cp

    fpx, fpy = _gravity(mu, m_p, Rp, 0.0)
    ftx, fty = thrust(x, u, p)
    fxix = l_t * ftx
    fxiy = l_t * fty
    gx, gy = _gravity(mu, m_g, ax + xi1 * ct, ay + xi1 * st)
    ftx = ftx + gx
    fty = fty + gy
    fxix = fxix + xi1 * gx
    fxiy = fxiy + xi1 * gy
    gx, gy = _gravity(mu, m_g, ax + xi2 * ct, ay + xi2 * st)
    ftx = ftx + gx
    fty = fty + gy
    fxix = fxix + xi2 * gx
    fxiy = fxiy + xi2 * gy
    gx, gy = _gravity(mu, m_o, ax + l_t * ct, ay + l_t * st)
    ftx = ftx + gx
    fty = fty + gy
    fxix = fxix + l_t * gx
    fxiy = fxiy + l_t * gy

    # The aerodynamic forces, where the core's `if p[P_RHO0] > 0.0` takes them.
    bulge = bulge_factor(x[PHI], p)
    rho = density(Rp, x[PHI], p)
    vx, vy = probe_air_velocity(x, p)
    ks = 0.5 * p[P_C_DS] * p[P_A_S] * rho * casadi.sqrt(vx * vx + vy * vy)
    vn = vx * cp + vy * sp
    kp = 0.5 * p[P_C_DP] * p[P_A_P] * rho * vn * _sabs(vn)
    dx, dy, drag_moment = _tether_drag(x, ct, st, ax, ay, vax, vay, p, bulge, n_quad)
    air = p[P_RHO0] > 0.0
    fpx = casadi.if_else(air, fpx - ks * vx, fpx)
    fpy = casadi.if_else(air, fpy - ks * vy, fpy)
    fcx = casadi.if_else(air, -kp * cp, 0.0)
    fcy = casadi.if_else(air, -kp * sp, 0.0)
    ftx = casadi.if_else(air, ftx + dx, ftx)
    fty = casadi.if_else(air, fty + dy, fty)
    m_drag = casadi.if_else(air, drag_moment, 0.0)

    probe_x = fpx + fcx
    probe_y = fpy + fcy
    fpx = fpx - m_p * apx
    fpy = fpy - m_p * apy
    ftx = ftx - (m_t * aax - w_t * w_t * S1 * ct)
    fty = fty - (m_t * aay - w_t * w_t * S1 * st)
    fxix = fxix - (S1 * aax - w_t * w_t * S2 * ct)
    fxiy = fxiy - (S1 * aay - w_t * w_t * S2 * st)

    n_fc = cp * fcx + sp * fcy
    n_ft = cp * ftx + sp * fty
    b2_fxi = ct * fxiy - st * fxix
    f0 = fpx + fcx + ftx
    f1 = Rp * (fpy + fcy + fty) + r_cp * n_fc + a * n_ft + b2_fxi + m_drag
    f2 = b2_fxi + m_drag
    f3 = r_cp * n_fc + a * n_ft

    m00 = m_p + m_t
    m01 = m_t * a * cp - S1 * st
    m02 = -S1 * st
    m03 = m_t * a * cp
    m11 = m_p * Rp * Rp + I_p + m_t * (Rp * Rp + a * a + 2.0 * Rp * a * sp) + 2.0 * S1 * (Rp * ct + a * nb) + S2
    m12 = S1 * (Rp * ct + a * nb) + S2
    m13 = I_p + m_t * (a * Rp * sp + a * a) + S1 * a * nb
    m22 = S2
    m23 = S1 * a * nb
    m33 = I_p + m_t * a * a
    q0, q1, q2, q3 = _solve_spd4(m00, m01, m02, m03, m11, m12, m13, m22, m23, m33, f0, f1, f2, f3)

    tx = m_p * (q0 + apx) - probe_x
    ty = m_p * (Rp * q1 + apy) - probe_y
    return q0, q1, q2, q3, tx, ty, tx * ct + ty * st


def derivatives(x: Symbolic, u: Symbolic, p: Symbolic, n_quad: int) -> tuple[Symbolic, Symbolic]:
    """``core.derivatives`` as expressions: ``(dx/dt (8,), tension)`` for symbolic ``x`` (8,),
    ``u`` (3,) and the packed ``p`` of ``n_quad`` quadrature nodes (SX gives the flattest graph)."""
    q0, q1, q2, q3, _, _, tension = _kane(x, u, p, _check_n_quad(n_quad))
    out = [None] * N_STATE
    out[R] = x[R_DOT]
    out[THETA_T] = x[THETA_T_DOT]
    out[THETA_P] = x[THETA_P_DOT]
    out[PHI] = x[PHI_DOT]
    out[R_DOT] = q0
    out[PHI_DOT] = q1
    out[THETA_T_DOT] = q2
    out[THETA_P_DOT] = q3
    return casadi.vertcat(*out), tension


def rk4_step(x: Symbolic, u: Symbolic, p: Symbolic, dt: float, n_steps: int, n_quad: int) -> tuple[Symbolic, Symbolic]:
    """``core.rk4_inplace`` as expressions: ``n_steps`` RK4 steps of ``dt`` s with ``u`` held; returns the final
    state and the tension there. Each stage calls :func:`rhs_function`'s function (on SX it expands inline, on
    MX it stays a call)."""
    rhs = rhs_function(n_quad)
    for _ in range(n_steps):
        k1 = rhs(x, u, p)[0]
        k2 = rhs(x + 0.5 * dt * k1, u, p)[0]
        k3 = rhs(x + 0.5 * dt * k2, u, p)[0]
        k4 = rhs(x + dt * k3, u, p)[0]
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x, rhs(x, u, p)[1]


# --- the functions ---------------------------------------------------------------------------------------


def _symbols(n_quad: int) -> tuple[casadi.SX, casadi.SX, casadi.SX]:
    _check_thrust_table()
    return casadi.SX.sym("x", N_STATE), casadi.SX.sym("u", N_INPUT), casadi.SX.sym("p", n_params(n_quad))


def rhs_function(n_quad: int) -> casadi.Function:
    """``casadi.Function("rhs", [x (8), u (3), p (n_params(n_quad))], [xdot (8), tension])``: the right-hand side
    and the tether tension (N) of :func:`tether_env.physics.core.derivatives`."""
    x, u, p = _symbols(n_quad)
    xdot, tension = derivatives(x, u, p, n_quad)
    return casadi.Function("rhs", [x, u, p], [xdot, tension], ["x", "u", "p"], ["xdot", "tension"])


def rk4_function(dt: float, n_steps: int, n_quad: int) -> casadi.Function:
    """``casadi.Function("rk4", [x (8), u (3), p (n_params(n_quad))], [x_next (8), tension])``: ``n_steps``
    classical RK4 steps of ``dt`` seconds with the input held, and the tension at the final state, as
    :func:`tether_env.physics.core.rk4_inplace` (the same stages and sub-steps, unrolled)."""
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps = {n_steps!r} must be a positive integer")
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt = {dt!r} must be a positive number of seconds")
    x, u, p = _symbols(n_quad)
    x_next, tension = rk4_step(x, u, p, dt, int(n_steps), n_quad)
    return casadi.Function("rk4", [x, u, p], [x_next, tension], ["x", "u", "p"], ["x_next", "tension"])


__all__ = [
    "derivatives",
    "n_params",
    "n_quad_of",
    "rhs_function",
    "rk4_function",
    "rk4_step",
]
