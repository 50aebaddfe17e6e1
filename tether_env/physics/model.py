"""Python-facing wrappers of the compiled core: packing, derivatives, tension, integration.

These are the functions the analysis, the environment and the scripts call; they check their inputs and
hand float64 arrays to :mod:`tether_env.physics.core`.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from tether_env.physics import core
from tether_env.physics.params import BULGE_AMPLITUDE_RANGE, TetherModel, check_range
from tether_env.physics.state import LAMBDA, N_INPUT, N_STATE
from tether_env.physics.thrust import ThrustLaw

# Composite Gauss-Legendre for the exact tether drag: panels in units of H, so the nodes crowd where the
# density (which falls by e every H/cos(theta_t)) still matters; the last panel runs to the orbiter.
_QUAD_PANEL_EDGES_H = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
_QUAD_NODES_PER_PANEL = 8

#: RK4 substep the environment integrates with, s (its default control period over its default substeps).
#: The plate mode has a 2.8 s period; at this step omega h = 0.22, far inside RK4's stability region.
RK4_SUBSTEP_S = 0.1


@functools.lru_cache(maxsize=64)
def _tether_quadrature(l_t: float, H: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Nodes and weights (read-only: they are cached, keyed by the tether length and scale height)."""
    edges = [e * H for e in _QUAD_PANEL_EDGES_H if e * H < l_t] + [l_t]
    gx, gw = np.polynomial.legendre.leggauss(_QUAD_NODES_PER_PANEL)
    nodes, weights = [], []
    for a, b in itertools.pairwise(edges):
        nodes.append(0.5 * (b - a) * gx + 0.5 * (a + b))
        weights.append(0.5 * (b - a) * gw)
    nodes, weights = np.concatenate(nodes), np.concatenate(weights)
    nodes.flags.writeable = False
    weights.flags.writeable = False
    return nodes, weights


def pack_params(model: TetherModel) -> NDArray[np.float64]:
    """The packed float64 parameter vector of :mod:`tether_env.physics.core` for ``model``."""
    m, s, o = model.mars, model.system, model.options
    rho0 = m.rho0 * o.density_scale if o.atmosphere else 0.0
    nodes, weights = _tether_quadrature(s.l_t, m.H)
    head = np.zeros(core.P_QUAD)
    head[core.P_MU] = m.mu
    head[core.P_OMEGA_P] = m.Omega_P
    head[core.P_RHO0] = rho0
    head[core.P_R_REF] = m.r_ref
    head[core.P_H] = m.H
    head[core.P_M_O] = s.m_o
    head[core.P_ETA] = s.eta
    head[core.P_L_T] = s.l_t
    head[core.P_D] = s.d
    head[core.P_C_DT] = s.C_Dt
    head[core.P_M_P] = s.m_p
    head[core.P_A_P] = s.A_p
    head[core.P_C_DP] = s.C_Dp
    head[core.P_A_S] = s.A_s
    head[core.P_C_DS] = s.C_Ds
    head[core.P_R_CP] = s.r_cp
    head[core.P_I_P] = s.I_p
    head[core.P_EXACT_TETHER_DRAG] = 1.0 if o.tether_drag == "exact" else 0.0
    head[core.P_BULGE_EPS] = o.bulge_amplitude
    head[core.P_BULGE_PHI] = o.bulge_apex_longitude_rad
    head[core.P_THRUST_LAW] = ThrustLaw.parse(o.thrust_law).code
    head[core.P_SK_TIME] = o.station_keeping_time_s
    head[core.P_SK_MAX_THRUST] = o.station_keeping_max_thrust_N
    head[core.P_N_QUAD] = nodes.size
    return np.concatenate([head, nodes, weights])


def with_bulge(p: NDArray[np.float64], amplitude: float, apex_longitude_rad: float) -> NDArray[np.float64]:
    """A copy of the packed vector ``p`` with the diurnal bulge set (cheaper than packing a new model).

    ``amplitude`` must lie in :data:`~tether_env.physics.params.BULGE_AMPLITUDE_RANGE`, ``apex_longitude_rad``
    be finite (``ValueError`` naming them otherwise).
    """
    check_range("bulge_amplitude", amplitude, *BULGE_AMPLITUDE_RANGE)
    check_range("bulge_apex_longitude_rad", apex_longitude_rad)
    out = p.copy()
    out[core.P_BULGE_EPS] = amplitude
    out[core.P_BULGE_PHI] = apex_longitude_rad
    return out


#: The density factors :func:`with_density_factor` accepts.
DENSITY_FACTOR_RANGE = (0.0, 2.0)


def with_density_factor(p: NDArray[np.float64], factor: float) -> NDArray[np.float64]:
    """A copy of the packed vector ``p`` whose density at longitude ``phi = 0`` is ``factor`` times the mean
    atmosphere's: a bulge of amplitude ``|factor - 1|`` with its apex (``factor >= 1``) or its trough at
    ``phi = 0``, so that a bulge-tracking thrust follows the factor too. For the static questions of
    :mod:`tether_env.reproduction.orbit` (a trim at a density factor); ``factor`` in the open range
    :data:`DENSITY_FACTOR_RANGE` (``ValueError`` naming ``density_factor`` otherwise), which reaches past
    the bulge amplitudes a simulated bulge may have (:data:`~tether_env.physics.params.BULGE_AMPLITUDE_RANGE`).
    """
    check_range("density_factor", factor, *DENSITY_FACTOR_RANGE, low_open=True, high_open=True)
    out = p.copy()
    out[core.P_BULGE_EPS] = abs(factor - 1.0)
    out[core.P_BULGE_PHI] = 0.0 if factor >= 1.0 else np.pi
    return out


def with_thrust_law(p: NDArray[np.float64], law: ThrustLaw | str) -> NDArray[np.float64]:
    """A copy of the packed vector ``p`` with the orbiter's thrust law set (a :class:`ThrustLaw` or its
    keyword, one of :data:`~tether_env.physics.thrust.THRUST_LAWS`; ``ValueError`` naming ``thrust_law``
    otherwise)."""
    code = ThrustLaw.parse(law).code
    out = p.copy()
    out[core.P_THRUST_LAW] = code
    return out


def thrust_law_of(p: NDArray[np.float64]) -> ThrustLaw:
    """The thrust law that the packed vector ``p`` applies."""
    return ThrustLaw.from_code(float(p[core.P_THRUST_LAW]))


def _as_state(x: ArrayLike, dtype: type = np.float64) -> NDArray:
    arr = np.asarray(x, dtype=dtype)
    if arr.shape != (N_STATE,):
        raise ValueError(f"state must have shape ({N_STATE},), got {arr.shape}")
    return arr


def check_input(u: ArrayLike) -> NDArray[np.float64]:
    """``u`` as a float64 ``[lambda, T_x, T_y]``; raises ``ValueError`` on a bad shape, NaN or |lambda| > 1."""
    arr = np.asarray(u, dtype=np.float64)
    if arr.shape != (N_INPUT,):
        raise ValueError(f"input u must have shape ({N_INPUT},) = [lambda, T_x, T_y], got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"input u = {arr.tolist()} must be finite")
    check_range("lambda", arr[LAMBDA], -1.0, 1.0)
    return arr


def state_derivative(model: TetherModel, x: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """``dx/dt`` (8,) of the nonlinear equations of motion at state ``x`` (8,) and input ``u`` (3,)."""
    out = np.empty(N_STATE)
    core.derivatives(_as_state(x), check_input(u), pack_params(model), out)
    return out


def tension(model: TetherModel, x: ArrayLike, u: ArrayLike) -> float:
    """Tether tension at the probe, N (positive: taut; zero or below: the tether would go slack)."""
    out = np.empty(N_STATE)
    return float(core.derivatives(_as_state(x), check_input(u), pack_params(model), out))


def invariants(model: TetherModel, x: ArrayLike, lam: float) -> tuple[float, float]:
    """Total energy (J) and angular momentum about the planet centre (kg m^2/s) at state ``x``."""
    energy, momentum = core.invariants(_as_state(x), float(lam), pack_params(model))
    return float(energy), float(momentum)


def simulate_rk4(
    model: TetherModel,
    x0: ArrayLike,
    u: ArrayLike,
    duration_s: float,
    dt: float = RK4_SUBSTEP_S,
    record_every: int = 1,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fixed-step RK4 with a constant input: times (n,) s and states (n, 8), every ``record_every`` steps."""
    p = pack_params(model)
    u_arr = check_input(u)
    n_records = round(duration_s / (dt * record_every))
    states = np.empty((n_records + 1, N_STATE))
    states[0] = _as_state(x0)
    for i in range(n_records):
        core.rk4(states[i], u_arr, p, dt, record_every, states[i + 1])
    return np.arange(n_records + 1) * dt * record_every, states


def simulate_ivp(
    model: TetherModel,
    x0: ArrayLike,
    control: Callable[[float, NDArray[np.float64]], Sequence[float]] | ArrayLike,
    duration_s: float,
    t_eval: ArrayLike | None = None,
    method: str = "DOP853",
    rtol: float = 1e-10,
    atol: float | ArrayLike | None = None,
    **kwargs: object,
):
    """Reference integration with ``scipy.integrate.solve_ivp``.

    ``control`` is a fixed input ``[lambda, T_x, T_y]`` or a function ``u(t, x)``; a function's lambda is
    saturated at +/-1 by the caller (see :func:`tether_env.analysis.lqr.simulate_nonlinear`). ``atol`` defaults to a
    per-state tolerance scaled to the state's magnitude. Returns scipy's ``OdeResult``.
    """
    p = pack_params(model)
    x0 = _as_state(x0)
    if callable(control):
        law = control
    else:
        fixed = check_input(control)

        def law(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
            return fixed

    def rhs(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.empty(N_STATE)
        core.derivatives(x, np.asarray(law(t, x), dtype=np.float64), p, out)
        return out

    if atol is None:
        atol = rtol * np.array([x0[0], 1.0, 1.0, x0[0] * 1e-3, 1e-3, 1e-3, 1.0, 1.0])
    return solve_ivp(rhs, (0.0, duration_s), x0, method=method, rtol=rtol, atol=atol, t_eval=t_eval, **kwargs)


def point_positions(model: TetherModel, x: ArrayLike, lam: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions (6, 2) in m, LVLH, of the points P, C, A, G1, G2, O (see :mod:`core`) and their masses (6,)."""
    return packed_point_positions(_as_state(x), float(lam), pack_params(model))


def packed_point_positions(
    x: NDArray[np.float64], lam: float, p: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`point_positions` for an already packed parameter vector (no checks: for inner loops)."""
    pos = np.empty((core.N_POINTS, 2))
    vel = np.empty((core.N_POINTS, 2))
    V = np.empty((core.N_POINTS, 2, core.N_DOF))
    arest = np.empty((core.N_POINTS, 2))
    core.kinematics(x, lam, p, pos, vel, V, arest)
    return pos, core.point_masses(p)
