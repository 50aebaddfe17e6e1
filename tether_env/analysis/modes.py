"""Eigenvalues with their modes labelled (paper Sec. V), and controllability (Sec. VI).

Modes are labelled by participation factors ``p_ki = |v_ki w_ik|`` (right eigenvector ``v``, left ``w``;
they are invariant to the state scaling), summed over the states that define each mode:

| mode                    | states                  | eigenvalues |
|-------------------------|-------------------------|-------------|
| plate                   | theta_p, thetadot_p     | 2           |
| libration               | theta_t, thetadot_t     | 2           |
| orbital-rate coupling   | phidot                  | 2           |
| radial                  | R_p, Rdot_p             | 1           |

and the eigenvalues are assigned to modes with those slot counts, conjugate pairs together, so the labels
stay a partition of the seven eigenvalues even where two modes mix (past the altitude transition the plate
pair turns into two real roots; both stay "plate").
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from tether_env.analysis.linearize import LinearModel
from tether_env.physics.state import PHI_DOT, R_DOT, THETA_P, THETA_P_DOT, THETA_T, THETA_T_DOT, R

MODE_STATES = {
    "plate": (THETA_P, THETA_P_DOT),
    "libration": (THETA_T, THETA_T_DOT),
    "orbital_rate_coupling": (PHI_DOT,),
    "radial": (R, R_DOT),
}
MODE_SLOTS = {"plate": 2, "libration": 2, "orbital_rate_coupling": 2, "radial": 1}
MODES = tuple(MODE_STATES)


@dataclass(frozen=True)
class ModalAnalysis:
    """Eigenvalues (7,) complex, 1/s, and the mode label of each."""

    eigenvalues: NDArray[np.complex128]
    labels: tuple[str, ...]

    def of(self, mode: str) -> NDArray[np.complex128]:
        """The eigenvalues labelled ``mode``, imaginary part descending."""
        if mode not in MODE_STATES:
            raise ValueError(f"mode = {mode!r} is not one of {MODES}")
        ev = np.array([e for e, lab in zip(self.eigenvalues, self.labels, strict=True) if lab == mode])
        return ev[np.argsort(-ev.imag)]

    def representative(self, mode: str) -> complex:
        """One eigenvalue of ``mode``: the one with the largest imaginary part (or real part if real)."""
        ev = self.of(mode)
        return complex(ev[np.lexsort((-ev.real, -ev.imag))][0])


def _units(eigenvalues: NDArray[np.complex128]) -> list[list[int]]:
    """Indices grouped into conjugate pairs and single real eigenvalues."""
    left = list(range(len(eigenvalues)))
    units = []
    while left:
        i = left.pop(0)
        if abs(eigenvalues[i].imag) > 1e-12 * max(abs(eigenvalues[i]), 1e-300):
            j = min(left, key=lambda k: abs(eigenvalues[k] - eigenvalues[i].conjugate()))
            left.remove(j)
            units.append([i, j])
        else:
            units.append([i])
    return units


def modal_analysis(A: NDArray[np.float64]) -> ModalAnalysis:
    """Eigenvalues of ``A`` (7, 7) labelled by participation (see the module docstring).

    A conjugate pair always shares one label; the labelling maximises the total participation subject to
    the slot counts (two eigenvalues per oscillatory mode, one for the radial mode), searched exhaustively
    over the few possible assignments.
    """
    eigenvalues, w, v = scipy.linalg.eig(A, left=True, right=True)
    participation = np.abs(v * w.conj())  # p[k, i]: state k in mode i
    participation /= participation.sum(axis=0, keepdims=True)
    units = _units(eigenvalues)
    score = np.array([[participation[list(MODE_STATES[m])][:, u].sum() for m in MODES] for u in units])
    best, best_score = None, -np.inf
    for choice in itertools.product(range(len(MODES)), repeat=len(units)):
        used = [0] * len(MODES)
        for u, m in zip(units, choice, strict=True):
            used[m] += len(u)
        if any(used[k] > MODE_SLOTS[mode] for k, mode in enumerate(MODES)):
            continue
        total = sum(score[k, m] for k, m in enumerate(choice))
        if total > best_score:
            best, best_score = choice, total
    labels = [""] * len(eigenvalues)
    for u, m in zip(units, best, strict=True):
        for i in u:
            labels[i] = MODES[m]
    return ModalAnalysis(eigenvalues=eigenvalues, labels=tuple(labels))


def pbh_margin(A: NDArray[np.float64], B: NDArray[np.float64]) -> float:
    """The Popov-Belevitch-Hautus controllability margin of ``(A, B)``, after balancing.

    ``min_i sigma_min([A - l_i I, B]) / sigma_max([A, B])`` over the eigenvalues ``l_i``: zero for an
    uncontrollable pair, and a relative distance to one otherwise. ``A`` is first balanced by a diagonal
    similarity (which changes no eigenvalue and no controllability) because the system's rows span more
    than ten orders of magnitude even in normalised units; the Kalman matrix ``Q_c`` is then numerically
    rank-deficient while PBH on the balanced pair is well conditioned.
    """
    A_bal, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    B_bal = B / scale[:, None]
    norm = np.linalg.norm(np.hstack([A_bal, B_bal]), 2)
    n = A.shape[0]
    margins = [
        np.linalg.svd(np.hstack([A_bal - lam * np.eye(n), B_bal]), compute_uv=False)[-1]
        for lam in np.linalg.eigvals(A_bal)
    ]
    return float(min(margins) / norm)


#: Margin below which a pair counts as uncontrollable: far above rounding (~1e-16) and far below the
#: margins of the paper's equilibria.
CONTROLLABILITY_TOL = 1e-10

INPUT_SETS = {"all": (0, 1, 2), "lambda": (0,), "thrust_radial": (1,), "thrust_along": (2,)}


def controllability(lm: LinearModel) -> dict[str, dict[str, float | bool]]:
    """PBH margins on the normalised system for all inputs and each alone.

    Returns ``{input_set: {"margin": float, "controllable": bool}}`` for the sets of :data:`INPUT_SETS`.
    """
    out = {}
    for name, cols in INPUT_SETS.items():
        margin = pbh_margin(lm.A_n, lm.B_n[:, list(cols)])
        out[name] = {"margin": margin, "controllable": bool(margin > CONTROLLABILITY_TOL)}
    return out
