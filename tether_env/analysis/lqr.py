"""The LQR design of paper Sec. VII.A, and the closed-loop runs of Sec. VII.B-C (Fig. 10 and 11).

The design uses python-control on the normalised system with lambda as the only input,
``Q = diag(1e8, 1e-1, 10, 1, 1, 1, 1)`` and ``R = 10`` (Eq. 16). The feedback is
``lambda = lambda_eq - K (x - x_eq)`` with ``K = K_n diag(S)^-1`` the gain for the unscaled SI state (the
paper prints K for the unscaled system too). In the nonlinear runs lambda is saturated at +/-1 and the
thrust held at its equilibrium value.

This design is stiff: its fastest closed-loop pole lies at a few hundred rad/s, so the nonlinear runs
use continuous feedback inside an implicit integrator (LSODA by default). Sampled at a practical
control period it is unstable; the environment's reference controller is designed for its own period
(see ``agents.lqr``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from tether_env.analysis.linearize import LinearModel
from tether_env.physics.model import simulate_ivp
from tether_env.physics.params import TetherModel
from tether_env.physics.state import LAMBDA, N_LINEAR_STATE, N_STATE, PHI, PHI_DOT, R

PAPER_Q = (1e8, 1e-1, 10.0, 1.0, 1.0, 1.0, 1.0)
PAPER_R = 10.0


@dataclass(frozen=True)
class LQRDesign:
    """A state-feedback gain on lambda.

    Attributes
    ----------
    K: (7,) gain for the SI state deviation, ``delta_lambda = -K @ (x - x_eq)``.
    K_n: (7,) the same gain for the normalised state.
    closed_loop_eigenvalues: (7,) of ``A - B_lambda K``, 1/s.
    """

    K: NDArray[np.float64]
    K_n: NDArray[np.float64]
    closed_loop_eigenvalues: NDArray[np.complex128]
    linear_model: LinearModel


def design_lqr(lm: LinearModel, Q: Sequence[float] = PAPER_Q, R: float = PAPER_R) -> LQRDesign:
    """Continuous LQR on the normalised system with lambda alone (paper Eq. 16-17).

    Parameters
    ----------
    lm: the linearisation to design for.
    Q: the 7 diagonal state weights, normalised units.
    R: the weight on lambda.
    """
    Q = np.asarray(Q, dtype=float)
    if Q.shape != (N_LINEAR_STATE,) or np.any(Q < 0) or not np.all(np.isfinite(Q)):
        raise ValueError(f"Q must be 7 finite non-negative weights, got {Q.tolist()}")
    if not (np.isfinite(R) and R > 0):
        raise ValueError(f"R = {R!r} is outside the allowed range (0, inf)")
    K_n, _, poles = control.lqr(lm.A_n, lm.B_n[:, [LAMBDA]], np.diag(Q), np.array([[R]]))
    K_n = np.asarray(K_n).ravel()
    return LQRDesign(K=K_n / lm.S, K_n=K_n, closed_loop_eigenvalues=np.asarray(poles), linear_model=lm)


@dataclass(frozen=True)
class ClosedLoopRun:
    """A closed-loop time history.

    Attributes
    ----------
    t: (n,) s.
    x: (n, 8) states, SI (the linear run fills phi by integrating phidot).
    lam: (n,) lambda applied (saturated in the nonlinear run).
    altitude_error_m: (n,) probe altitude minus the equilibrium's.
    """

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    lam: NDArray[np.float64]
    altitude_error_m: NDArray[np.float64]


def _feedback(design: LQRDesign):
    eq = design.linear_model.equilibrium

    def law(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        lam = eq.lam - design.K @ (x[:N_LINEAR_STATE] - eq.x[:N_LINEAR_STATE])
        return np.array([np.clip(lam, -1.0, 1.0), eq.u[1], eq.u[2]])

    return law


def simulate_nonlinear(
    design: LQRDesign,
    x0: NDArray[np.float64],
    duration_s: float,
    plant: TetherModel | None = None,
    n_points: int = 4001,
    method: str = "LSODA",
    rtol: float = 1e-8,
) -> ClosedLoopRun:
    """The nonlinear plant (default: the design's model) under continuous saturated LQR feedback.

    ``x0`` is the full 8-state initial condition. The solver is implicit because the loop is stiff.
    """
    eq = design.linear_model.equilibrium
    plant = eq.model if plant is None else plant
    law = _feedback(design)
    t_eval = np.linspace(0.0, duration_s, n_points)
    sol = simulate_ivp(plant, x0, law, duration_s, t_eval=t_eval, method=method, rtol=rtol)
    if sol.status != 0:
        raise RuntimeError(f"closed-loop integration failed: {sol.message}")
    x = sol.y.T
    lam = np.array([law(t, xi)[LAMBDA] for t, xi in zip(sol.t, x, strict=True)])
    return ClosedLoopRun(t=sol.t, x=x, lam=lam, altitude_error_m=x[:, R] - eq.x[R])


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


def altitude_metrics(run: ClosedLoopRun, orbit_period_s: float) -> dict[str, float]:
    """``duration_s``, ``max_altitude_error_km``, ``final_altitude_error_km``,
    ``residual_altitude_oscillation_km`` (half the peak-to-peak error over the last orbit) and
    ``settling_time_s`` (the last time the error is outside +/-1 km; NaN if it never comes inside)."""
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
        "residual_altitude_oscillation_km": float(0.5 * np.ptp(err_km[last])),
    }
