"""The LQR design of paper Sec. VII.A, and the closed-loop runs of Sec. VII.B-C (Fig. 10 and 11).

The design uses python-control on the normalised system with lambda as the only input,
``Q = diag(1e8, 1e-1, 10, 1, 1, 1, 1)`` and ``R = 10`` (Eq. 16). The feedback is
``lambda = lambda_eq - K (x - x_eq)`` with ``K = K_n diag(S)^-1`` the gain for the unscaled SI state (the
paper prints K for the unscaled system too). In the nonlinear runs lambda is saturated at +/-1 and the
thrust commanded at its equilibrium value; the plant's ``thrust_law`` decides what the orbiter applies
(held, the paper's case, or its along-track part following the bulge).

This design is stiff: its fastest closed-loop pole lies at a few hundred rad/s, so the nonlinear runs
use continuous feedback inside an implicit integrator (LSODA by default; the time a two-orbit run takes is in
docs/orbit.md).
They stop at a slack tether, a flipped probe, a 40 km altitude error or a non-finite state and say which
(:attr:`ClosedLoopRun.termination`): past a slack tether the model (a rigid rod) has no meaning and the
solver would grind for minutes. Sampled at a practical control period the design is unstable; the
environment's reference controller is designed for its own period (see ``agents.controllers.lqr``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from scipy.signal import place_poles

from tether_env.analysis.linearize import LinearModel
from tether_env.physics import core
from tether_env.physics.model import pack_params, simulate_ivp
from tether_env.physics.params import TetherModel, check_range
from tether_env.physics.state import (
    LAMBDA,
    N_LINEAR_STATE,
    N_STATE,
    PHI,
    PHI_DOT,
    R_DOT,
    THETA_P,
    THETA_P_DOT,
    THETA_T,
    THETA_T_DOT,
    R,
)
from tether_env.physics.termination import (
    ALTITUDE_ERROR,
    FLIPPED_PROBE,
    MAX_ALTITUDE_ERROR_M,
    NON_FINITE,
    REASONS,
    SLACK_TETHER,
    TERMINATION_REASONS,
    altitude_margin,
    attitude_margin,
)
from tether_env.physics.thrust import OPEN_LOOP_THRUST_LAWS

PAPER_Q = (1e8, 1e-1, 10.0, 1.0, 1.0, 1.0, 1.0)
PAPER_R = 10.0


@dataclass(frozen=True)
class LQRDesign:
    """A state-feedback gain on lambda.

    Attributes
    ----------
    K
        (7,) gain for the SI state deviation, ``delta_lambda = -K @ (x - x_eq)``.
    K_n
        (7,) the same gain for the normalised state.
    closed_loop_eigenvalues
        The eigenvalues (7,) of ``A - B_lambda K``, 1/s.
    """

    K: NDArray[np.float64]
    K_n: NDArray[np.float64]
    closed_loop_eigenvalues: NDArray[np.complex128]
    linear_model: LinearModel


def design_lqr(lm: LinearModel, Q: Sequence[float] = PAPER_Q, R: float = PAPER_R) -> LQRDesign:
    """Continuous LQR on the normalised system with lambda alone (paper Eq. 16-17).

    Parameters
    ----------
    lm
        The linearisation to design for.
    Q
        The 7 diagonal state weights, normalised units.
    R
        The weight on lambda.
    """
    Q = np.asarray(Q, dtype=float)
    if Q.shape != (N_LINEAR_STATE,) or np.any(Q < 0) or not np.all(np.isfinite(Q)):
        raise ValueError(f"Q must be 7 finite non-negative weights, got {Q.tolist()}")
    check_range("R", R, 0.0, low_open=True)
    K_n, _, poles = control.lqr(lm.A_n, lm.B_n[:, [LAMBDA]], np.diag(Q), np.array([[R]]))
    K_n = np.asarray(K_n).ravel()
    return LQRDesign(K=K_n / lm.S, K_n=K_n, closed_loop_eigenvalues=np.asarray(poles), linear_model=lm)


def zoh(A: NDArray[np.float64], B: NDArray[np.float64], dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Zero-order-hold discretisation ``(Phi, Gamma)`` of ``(A, B)`` over ``dt`` seconds."""
    n, m = B.shape
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return M[:n, :n], M[:n, n:]


#: The state split of the two-time-scale design: the plate is fast, the rest slow.
SLOW_STATES = (R, THETA_T, R_DOT, PHI_DOT, THETA_T_DOT)
FAST_STATES = (THETA_P, THETA_P_DOT)


@dataclass(frozen=True)
class SampledDesign:
    """The composite two-time-scale controller for a sampled loop (see :func:`design_two_time_scale`).

    Attributes
    ----------
    K
        (7,) the equivalent linear gain for the SI state deviation (no limits), ``delta_lambda = -K dx``.
    control_period_s
        The sampling period it was designed for, s.
    closed_loop_eigenvalues
        The eigenvalues (7,) of the ZOH closed loop ``Phi - Gamma K`` on the linear model.
    slow_poles
        (5,) continuous poles of the slow design on the reduced model, 1/s.
    K_slow
        (5,) slow gain on the normalised slow states.
    K_fast
        (2,) plate gain on the normalised plate states' departure from quasi-static.
    quasi_static
        (2, 6) ``z_qs = quasi_static @ [x_slow, u_slow]``, the quasi-static plate states.
    slow_limit
        Bound on the slow command ``|u_slow|``, which keeps authority for the plate loop.
    """

    K: NDArray[np.float64]
    control_period_s: float
    closed_loop_eigenvalues: NDArray[np.complex128]
    slow_poles: NDArray[np.complex128]
    K_slow: NDArray[np.float64]
    K_fast: NDArray[np.float64]
    quasi_static: NDArray[np.float64]
    slow_limit: float
    linear_model: LinearModel

    def delta_lambda(self, dx: NDArray[np.float64]) -> NDArray[np.float64]:
        """The command ``lambda - lambda_eq`` for state deviations ``dx`` (..., 7), SI; not saturated."""
        xn = np.asarray(dx, dtype=float) / self.linear_model.S
        x_slow = xn[..., list(SLOW_STATES)]
        u_slow = np.clip(-x_slow @ self.K_slow, -self.slow_limit, self.slow_limit)
        z_qs = np.concatenate([x_slow, u_slow[..., None]], axis=-1) @ self.quasi_static.T
        return u_slow - (xn[..., list(FAST_STATES)] - z_qs) @ self.K_fast


def design_two_time_scale(
    lm: LinearModel,
    control_period_s: float,
    Q_slow: Sequence[float] = tuple(PAPER_Q[i] for i in SLOW_STATES),
    R_slow: float = PAPER_R,
    plate_frequency: float = 2.0,
    plate_damping: float = 0.5,
    slow_limit: float = 0.5,
) -> SampledDesign:
    """A composite (two-time-scale) design for lambda sampled every ``control_period_s`` seconds.

    The paper's continuous design damps the plate with a pole near -390 rad/s, which no practical sampling
    rate can follow. Here the plate is treated as the fast subsystem of a singular perturbation:

    * slow: with the plate quasi-static (``thetaddot_p = thetadot_p = 0``) the five slow states obey a
      reduced model ``(A_0, B_0)``; an LQR with the paper's weights on those states (``Q_slow``, ``R_slow``,
      normalised units) gives ``u_s = -K_s x_s``, bounded by ``slow_limit`` so that saturation of lambda
      never takes away the plate loop's authority;
    * fast: the plate's own ZOH model gets its poles placed at ``plate_frequency`` (rad/s) and
      ``plate_damping``, acting on the plate's departure from its quasi-static attitude;
    * composite: ``u = u_s - K_f (z - z_qs(x_s, u_s))`` (Kokotovic).

    Parameters
    ----------
    lm
        The linearisation (normalised units are used inside).
    control_period_s
        The sampling period, s.
    Q_slow, R_slow
        Weights of the slow LQR, on (R_p, theta_t, Rdot_p, phidot, thetadot_t) normalised.
    plate_frequency, plate_damping
        The closed-loop plate poles, rad/s and -.
    slow_limit
        Bound on the slow part of the command, in units of lambda.
    """
    check_range("control_period_s", control_period_s, 0.0, low_open=True)
    check_range("plate_frequency", plate_frequency, 0.0, np.pi / control_period_s, low_open=True, high_open=True)
    check_range("plate_damping", plate_damping, 0.0, 1.0, low_open=True, high_open=True)
    check_range("R_slow", R_slow, 0.0, low_open=True)
    check_range("slow_limit", slow_limit, 0.0, 2.0, low_open=True)
    Q_slow = np.asarray(Q_slow, dtype=float)
    if Q_slow.shape != (len(SLOW_STATES),) or np.any(Q_slow < 0) or not np.all(np.isfinite(Q_slow)):
        raise ValueError(f"Q_slow must be {len(SLOW_STATES)} finite non-negative weights, got {Q_slow.tolist()}")
    s, f = list(SLOW_STATES), list(FAST_STATES)
    A, B = lm.A_n, lm.B_n[:, [LAMBDA]]
    A11, A12, A21, A22 = A[np.ix_(s, s)], A[np.ix_(s, f)], A[np.ix_(f, s)], A[np.ix_(f, f)]
    B1, B2 = B[s], B[f]
    A22_inv = np.linalg.inv(A22)
    A0 = A11 - A12 @ A22_inv @ A21
    B0 = B1 - A12 @ A22_inv @ B2
    K_s, _, slow_poles = control.lqr(A0, B0, np.diag(Q_slow), np.array([[R_slow]]))
    K_s = np.asarray(K_s)
    Phi_f, Gamma_f = zoh(A22, B2, control_period_s)
    w, z = plate_frequency, plate_damping
    poles = np.exp(np.roots([1.0, 2.0 * z * w, w * w]) * control_period_s)
    K_f = place_poles(Phi_f, Gamma_f, poles).gain_matrix
    K_n = np.zeros((1, N_LINEAR_STATE))
    K_n[:, s] = K_s + K_f @ A22_inv @ (A21 - B2 @ K_s)
    K_n[:, f] = K_f
    Phi, Gamma = zoh(A, B, control_period_s)
    return SampledDesign(
        K=K_n.ravel() / lm.S,
        control_period_s=float(control_period_s),
        closed_loop_eigenvalues=np.linalg.eigvals(Phi - Gamma @ K_n),
        slow_poles=np.asarray(slow_poles),
        K_slow=K_s.ravel(),
        K_fast=K_f.ravel(),
        quasi_static=-A22_inv @ np.hstack([A21, B2]),
        slow_limit=float(slow_limit),
        linear_model=lm,
    )


@dataclass(frozen=True)
class ClosedLoopRun:
    """A closed-loop time history.

    Attributes
    ----------
    t
        (n,) times, s.
    x
        (n, 8) states, SI (the linear run fills phi by integrating phidot).
    lam
        (n,) lambda applied (saturated in the nonlinear run).
    altitude_error_m
        (n,) probe altitude minus the equilibrium's.
    termination
        "" when the run reached its end, else why it stopped (one of
        :data:`~tether_env.physics.termination.TERMINATION_REASONS`, the rules of
        :mod:`tether_env.physics.termination`): "slack_tether" (tension <= 0), "flipped_probe" (|theta_p| > pi/2),
        "altitude_error" (|dh| beyond the bound) or "non_finite" (the state or its derivative left the finite numbers).
        The last sample is then the state where it stopped, at ``t[-1]``.
    """

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    lam: NDArray[np.float64]
    altitude_error_m: NDArray[np.float64]
    termination: str = ""

    @property
    def terminated(self) -> bool:
        """Whether the run stopped before its end."""
        return self.termination != ""


def _feedback(design: LQRDesign) -> Callable[[float, NDArray[np.float64]], NDArray[np.float64]]:
    """The paper's law ``u(t, x) = [clip(lambda_eq - K (x - x_eq), -1, 1), T_x_eq, T_y_eq]`` (the thrust as
    commanded; the plant's thrust law decides what the orbiter applies)."""
    eq = design.linear_model.equilibrium
    K = design.K
    x_eq = eq.x[:N_LINEAR_STATE].copy()
    lam_eq, t_x, t_y = float(eq.lam), float(eq.u[1]), float(eq.u[2])

    def law(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        lam = lam_eq - float(K @ (x[:N_LINEAR_STATE] - x_eq))
        return np.array([min(max(lam, -1.0), 1.0), t_x, t_y])

    return law


def _terminal(fun: Callable[[float, NDArray[np.float64]], float]) -> Callable[[float, NDArray[np.float64]], float]:
    fun.terminal = True  # type: ignore[attr-defined]
    fun.direction = -1.0  # type: ignore[attr-defined]
    return fun


def simulate_nonlinear(
    design: LQRDesign,
    x0: NDArray[np.float64],
    duration_s: float,
    plant: TetherModel | None = None,
    n_points: int = 4001,
    method: str = "LSODA",
    rtol: float = 1e-8,
    max_altitude_error_m: float = MAX_ALTITUDE_ERROR_M,
) -> ClosedLoopRun:
    """The nonlinear plant (default: the design's model) under continuous saturated LQR feedback.

    The solver is implicit because the loop is stiff (its fastest pole is near -390 rad/s). The run stops
    (``solve_ivp`` terminal events, located to the solver's tolerance) when the tether goes slack (tension
    <= 0, the return value of :func:`tether_env.physics.core.derivatives`), the probe flips (|theta_p| >
    pi/2), the altitude error exceeds ``max_altitude_error_m``, or the state or its derivative stops being
    finite; ``termination`` names the reason, and the stopping state is the last sample. A state that
    already violates a bound at ``t = 0`` returns at once.

    Parameters
    ----------
    design
        The gain and its equilibrium (``x_eq``, ``lambda_eq``, the held thrust ``T_x, T_y``).
    x0
        (8,) the initial state, SI.
    duration_s
        Length of the run, s.
    plant
        The model integrated (a bulge, another thrust law, ...); the design's own model if None.
    n_points
        Samples on the uniform grid over ``[0, duration_s]`` (fewer if the run stops early).
    method
        The ``solve_ivp`` method.
    rtol
        Its relative tolerance (the absolute one is scaled per state by :func:`simulate_ivp`).
    max_altitude_error_m
        The altitude-error bound, m (the environment's 40 km by default).

    Raises
    ------
    ValueError
        For a bad ``duration_s``, ``n_points``, ``rtol`` or ``max_altitude_error_m``, or a plant with the
        station-keeping thrust (a discrete law: the environment steps it).
    RuntimeError
        If the integrator failed with a finite state.
    """
    check_range("duration_s", duration_s, 0.0, low_open=True)
    check_range("n_points", n_points, 2)
    check_range("rtol", rtol, 0.0, 1e-2, low_open=True)
    check_range("max_altitude_error_m", max_altitude_error_m, 0.0, low_open=True)
    eq = design.linear_model.equilibrium
    plant = eq.model if plant is None else plant
    if plant.options.thrust_law not in OPEN_LOOP_THRUST_LAWS:
        raise ValueError(
            f"plant thrust_law = {plant.options.thrust_law!r} is not one of {OPEN_LOOP_THRUST_LAWS}: the "
            "station-keeping level steps once per control period, so run it in the environment"
        )
    p = pack_params(plant)
    law = _feedback(design)
    r_eq = float(eq.x[R])
    scratch = np.empty(N_STATE)
    non_finite_seen = [False]  # per call: whether the solver ever met a non-finite state or derivative

    def guarded_law(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        if not np.all(np.isfinite(x)):
            non_finite_seen[0] = True
        return law(t, x)

    def tension(t: float, x: NDArray[np.float64]) -> float:
        return float(core.derivatives(x, law(t, x), p, scratch))

    def finite(t: float, x: NDArray[np.float64]) -> float:
        ok = np.all(np.isfinite(x)) and np.isfinite(tension(t, x)) and np.all(np.isfinite(scratch))
        if not ok:
            non_finite_seen[0] = True
        return 1.0 if ok else -1.0

    # The rules of tether_env.physics.termination, as continuous margins for the solver to locate.
    events = {
        REASONS[NON_FINITE]: _terminal(finite),
        REASONS[ALTITUDE_ERROR]: _terminal(lambda t, x: float(altitude_margin(x, r_eq, max_altitude_error_m))),
        REASONS[SLACK_TETHER]: _terminal(tension),
        REASONS[FLIPPED_PROBE]: _terminal(lambda t, x: float(attitude_margin(x))),
    }
    assert tuple(events) == TERMINATION_REASONS
    x0 = np.asarray(x0, dtype=np.float64)
    t_eval = np.linspace(0.0, duration_s, int(n_points))
    for name, event in events.items():  # already outside at the start: stop at once
        if x0.shape == (N_STATE,) and event(0.0, x0) <= 0.0:
            return _closed_loop_run(np.zeros(1), x0[None, :], law, r_eq, name)
    sol = simulate_ivp(
        plant, x0, guarded_law, duration_s, t_eval=t_eval, method=method, rtol=rtol, events=list(events.values())
    )
    t, x = sol.t, sol.y.T
    termination = ""
    if sol.status == 1:
        hit = [i for i, te in enumerate(sol.t_events) if len(te)]
        first = min(hit, key=lambda i: sol.t_events[i][0])
        termination = list(events)[first]
        t = np.append(t, sol.t_events[first][0])
        x = np.vstack([x, sol.y_events[first][:1]])
    elif sol.status != 0:
        if not non_finite_seen[0]:
            raise RuntimeError(f"closed-loop integration failed: {sol.message}")
        termination = REASONS[NON_FINITE]
    return _closed_loop_run(t, x, law, r_eq, termination)


def _closed_loop_run(
    t: NDArray[np.float64],
    x: NDArray[np.float64],
    law: Callable[[float, NDArray[np.float64]], NDArray[np.float64]],
    r_eq: float,
    termination: str,
) -> ClosedLoopRun:
    lam = np.array([law(ti, xi)[LAMBDA] if np.all(np.isfinite(xi)) else np.nan for ti, xi in zip(t, x, strict=True)])
    return ClosedLoopRun(t=t, x=x, lam=lam, altitude_error_m=x[:, R] - r_eq, termination=termination)


def simulate_linear(
    lm: LinearModel,
    x0: NDArray[np.float64],
    duration_s: float,
    K: NDArray[np.float64] | None = None,
    n_points: int = 4001,
) -> ClosedLoopRun:
    """The linear model from the deviation of ``x0`` (8-state) with fixed inputs (``K`` None, Fig. 4) or
    unsaturated feedback ``delta_lambda = -K dx`` (Fig. 10's linear curve)."""
    eq = lm.equilibrium
    dx0 = np.asarray(x0, dtype=float)[:N_LINEAR_STATE] - eq.x[:N_LINEAR_STATE]
    A = lm.A if K is None else lm.A - np.outer(lm.B[:, LAMBDA], K)
    t = np.linspace(0.0, duration_s, n_points)
    # Exact discretisation: one matrix exponential, then powers of it (the loop's fastest pole is far
    # too stiff for an explicit integrator and an implicit one is needlessly slow here).
    step = scipy.linalg.expm(A * (t[1] - t[0]))
    dx = np.empty((n_points, N_LINEAR_STATE))
    dx[0] = dx0
    for i in range(1, n_points):
        dx[i] = step @ dx[i - 1]
    x = np.zeros((len(t), N_STATE))
    x[:, :N_LINEAR_STATE] = eq.x[:N_LINEAR_STATE] + dx
    x[:, PHI] = eq.x[PHI_DOT] * t + np.concatenate(
        [[0.0], np.cumsum(0.5 * (dx[1:, PHI_DOT] + dx[:-1, PHI_DOT]) * np.diff(t))]
    )
    lam = eq.lam - (dx @ K if K is not None else 0.0 * t)
    return ClosedLoopRun(t=t, x=x, lam=lam, altitude_error_m=dx[:, R])


def altitude_metrics(run: ClosedLoopRun, orbit_period_s: float) -> dict[str, float | str]:
    """Summary numbers of a closed-loop run.

    Returns ``duration_s`` (the last sample's time, s), ``max_altitude_error_km``,
    ``final_altitude_error_km``, ``residual_altitude_oscillation_km`` (half the peak-to-peak error over the
    last ``orbit_period_s``, as the paper reports Fig. 11; NaN when the run stopped early),
    ``settling_time_s`` (the last time the error is outside +/-1 km; NaN if it never comes inside),
    ``termination`` (the run's reason, "" when it ran to the end) and ``termination_time_s`` (NaN when it
    ran to the end).
    """
    check_range("orbit_period_s", orbit_period_s, 0.0, low_open=True)
    err_km = run.altitude_error_m / 1e3
    last = run.t >= run.t[-1] - orbit_period_s
    outside = np.flatnonzero(np.abs(err_km) > 1.0)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(err_km) - 1:
        settling = float("nan")
    else:
        settling = float(run.t[outside[-1] + 1])
    return {
        "settling_time_s": settling,
        "duration_s": float(run.t[-1]),
        "max_altitude_error_km": float(np.max(np.abs(err_km))),
        "final_altitude_error_km": float(err_km[-1]),
        "residual_altitude_oscillation_km": float(0.5 * np.ptp(err_km[last])) if not run.terminated else math.nan,
        "termination": run.termination,
        "termination_time_s": float(run.t[-1]) if run.terminated else math.nan,
    }
