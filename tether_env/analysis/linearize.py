"""Linearisation about an equilibrium (paper Sec. IV), in SI and in the paper's normalised units.

The Jacobians are taken by complex-step differentiation of the compiled equations of motion
(``df/dx_j = Im f(x + i h e_j) / h``), which is exact to rounding: no subtractive cancellation, so no step
size to tune. The tests check it against central finite differences.

Normalised units (paper Sec. VII.A): lengths are divided by ``R_p``, velocities by ``R_p phidot`` and
angular rates by ``phidot``; angles and time are kept. With ``x = S x_n``, ``S = diag(R_p, 1, 1,
R_p phidot, phidot, phidot, phidot)``, the normalised matrices are ``A_n = S^-1 A S`` and
``B_n = S^-1 B S_u``. Lambda is dimensionless already; the thrust components are divided by
``F_ref = m_total R_p phidot^2`` (N), the system's weight-like force, so that all three input columns are
of order one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tether_env.analysis.equilibrium import Equilibrium
from tether_env.physics import core
from tether_env.physics.model import pack_params
from tether_env.physics.state import N_INPUT, N_LINEAR_STATE, N_STATE, PHI_DOT, R

_COMPLEX_STEP = 1e-30


@dataclass(frozen=True)
class LinearModel:
    """``dx/dt = A x + B u`` about an equilibrium, for the 7-state deviation of Eq. 13.

    Attributes
    ----------
    A
        The state matrix (7, 7), SI.
    B
        The input matrix (7, 3), SI, columns lambda (-), T_x (N), T_y (N).
    S
        (7,) the state scales, ``x = diag(S) x_n``.
    S_u
        (3,) the input scales, ``u = diag(S_u) u_n``.
    equilibrium
        The point linearised about.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    S: NDArray[np.float64]
    S_u: NDArray[np.float64]
    equilibrium: Equilibrium

    @property
    def A_n(self) -> NDArray[np.float64]:
        """Normalised state matrix (7, 7), the paper's Eq. 14."""
        return self.A * self.S[None, :] / self.S[:, None]

    @property
    def B_n(self) -> NDArray[np.float64]:
        """Normalised input matrix (7, 3); its first column is the paper's Eq. 15."""
        return self.B * self.S_u[None, :] / self.S[:, None]


def linear_rhs(x7: NDArray, u: NDArray, p: NDArray) -> NDArray:
    """The 7-state right-hand side (phi dropped, set to zero) for any dtype, real or complex."""
    x = np.zeros(N_STATE, dtype=np.result_type(x7, u))
    x[:N_LINEAR_STATE] = x7
    out = np.empty(N_STATE, dtype=x.dtype)
    core.derivatives(x, np.asarray(u, dtype=x.dtype), p, out)
    return out[:N_LINEAR_STATE]


def jacobians(eq: Equilibrium) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(A, B)`` in SI at ``eq`` by complex step: A (7, 7), B (7, 3)."""
    p = pack_params(eq.model)
    x0 = eq.x[:N_LINEAR_STATE].astype(complex)
    u0 = eq.u.astype(complex)
    A = np.empty((N_LINEAR_STATE, N_LINEAR_STATE))
    B = np.empty((N_LINEAR_STATE, N_INPUT))
    for j in range(N_LINEAR_STATE):
        x = x0.copy()
        x[j] += 1j * _COMPLEX_STEP
        A[:, j] = linear_rhs(x, u0, p).imag / _COMPLEX_STEP
    for j in range(N_INPUT):
        u = u0.copy()
        u[j] += 1j * _COMPLEX_STEP
        B[:, j] = linear_rhs(x0, u, p).imag / _COMPLEX_STEP
    return A, B


def state_scales(eq: Equilibrium) -> NDArray[np.float64]:
    """``S`` (7,): R_p, 1, 1, R_p phidot, phidot, phidot, phidot."""
    r, w = eq.x[R], eq.x[PHI_DOT]
    return np.array([r, 1.0, 1.0, r * w, w, w, w])


def linearize(eq: Equilibrium) -> LinearModel:
    """The :class:`LinearModel` of ``eq``."""
    A, B = jacobians(eq)
    f_ref = eq.model.total_mass * eq.x[R] * eq.x[PHI_DOT] ** 2
    return LinearModel(A=A, B=B, S=state_scales(eq), S_u=np.array([1.0, f_ref, f_ref]), equilibrium=eq)
