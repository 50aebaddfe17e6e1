"""Calibration of the two parameters the paper does not give: ``r_cp`` and ``I_p``.

They are fitted so that the fast plate mode at ``l_t = 300 km, lambda = 0.5`` equals the paper's
``6.86e-4 +/- 2.22j`` (Sec. V): two real unknowns for one complex eigenvalue. The plate's frequency is set
mostly by ``r_cp / I_p`` (aerodynamic and tension stiffness over inertia) and its small growth rate by the
coupling with the tether, so the fit is well posed. Run ``python -m tether_env.analysis.calibration`` to
redo it; the defaults of :class:`tether_env.physics.params.TetherSystemParams` are its result, rounded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

from tether_env.analysis.equilibrium import Equilibrium, equilibrium_at, solve_equilibrium
from tether_env.analysis.linearize import linearize
from tether_env.analysis.modes import modal_analysis
from tether_env.physics.params import TetherModel

PAPER_PLATE_EIGENVALUE = 6.86e-4 + 2.22j
CALIBRATION_LENGTH_M = 300e3
CALIBRATION_LAMBDA = 0.5


@dataclass(frozen=True)
class Calibration:
    """The fitted ``r_cp`` (m) and ``I_p`` (kg m^2), and the plate eigenvalue they give."""

    r_cp: float
    I_p: float
    plate_eigenvalue: complex
    equilibrium: Equilibrium


def plate_eigenvalue(eq: Equilibrium) -> complex:
    """The plate mode's eigenvalue with positive imaginary part at ``eq``."""
    return modal_analysis(linearize(eq).A).representative("plate")


def calibrate_probe(
    model: TetherModel | None = None, target: complex = PAPER_PLATE_EIGENVALUE, tol: float = 1e-10
) -> Calibration:
    """Fit ``r_cp`` and ``I_p`` of ``model`` (default: the nominal model) to the plate eigenvalue ``target``.

    Raises ``RuntimeError`` when the fit does not converge.
    """
    model = TetherModel() if model is None else model
    model = model.replace(l_t=CALIBRATION_LENGTH_M)
    eq0 = equilibrium_at(model, CALIBRATION_LAMBDA)
    cache: dict[tuple[float, float], Equilibrium] = {}

    def equilibrium(log_params: np.ndarray) -> Equilibrium:
        r_cp, I_p = np.exp(log_params)
        key = (float(r_cp), float(I_p))
        if key not in cache:
            cache[key] = solve_equilibrium(model.replace(r_cp=r_cp, I_p=I_p), CALIBRATION_LAMBDA, eq0)
        return cache[key]

    def residual(log_params: np.ndarray) -> np.ndarray:
        ev = plate_eigenvalue(equilibrium(log_params))
        return np.array([ev.real / target.real - 1.0, ev.imag / target.imag - 1.0])

    start = np.log([model.system.r_cp, model.system.I_p])
    sol = root(residual, start, method="hybr", options={"xtol": 1e-12})
    if not sol.success or np.max(np.abs(residual(sol.x))) > tol:
        raise RuntimeError(f"calibration of r_cp and I_p did not converge: {sol.message}")
    eq = equilibrium(sol.x)
    r_cp, I_p = np.exp(sol.x)
    return Calibration(r_cp=float(r_cp), I_p=float(I_p), plate_eigenvalue=plate_eigenvalue(eq), equilibrium=eq)


if __name__ == "__main__":
    cal = calibrate_probe()
    print(f"r_cp = {cal.r_cp:.6g} m, I_p = {cal.I_p:.6g} kg m^2, plate eigenvalue = {cal.plate_eigenvalue:.6g}")
