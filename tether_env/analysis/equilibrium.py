"""Circular-orbit equilibria (paper Sec. III), continued in tether length and along lambda.

An equilibrium holds every LVLH quantity constant while the frame turns at ``phidot``: the generalized
accelerations vanish with ``Rdot_p = thetadot_t = thetadot_p = 0``. Two more conditions fix the family
(docs/model.md): the orbiter is at altitude ``h_o`` (its true distance from the planet centre), and
``phidot`` is the circular rate at the radius of the system's centre of mass. The thrust ``(T_x, T_y)``
closes the force balance. Unknowns: ``R_p, theta_t, theta_p, phidot, T_x, T_y``.

A cold start from a poor guess can converge to a horizontal-tether branch, so families are traced by
continuation: first in tether length at ``lambda = 0`` from a short tether above the sensible atmosphere
(:func:`trace_length`), then along lambda. Lambda itself is a poor continuation parameter: at high altitude
a tiny lambda swings the probe far, and near lambda = +1 the branch folds back (the altitude transition).
The branch is traced instead in the probe attitude ``theta_p``, with lambda an unknown
(:func:`trace_branch`); the equilibrium at a given lambda is then solved from the bracketing points
(:meth:`Branch.at`), on the low branch where it exists and on the high branch past the fold.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar, root

from tether_env.physics import core
from tether_env.physics.model import pack_params, packed_point_positions
from tether_env.physics.params import TetherModel, check_range
from tether_env.physics.state import N_STATE, PHI_DOT, THETA_P, THETA_P_DOT, THETA_T, R


class EquilibriumError(ValueError):
    """No circular-orbit equilibrium was found for the requested parameters."""


@dataclass(frozen=True)
class Equilibrium:
    """A converged circular-orbit equilibrium.

    Attributes
    ----------
    model
        The model it belongs to (bulge off: the equilibrium is that of the mean atmosphere).
    lam
        Attachment point lambda.
    x
        State (8,), SI, with ``phi = 0``.
    u
        Input (3,) ``[lambda, T_x, T_y]`` (N).
    residual
        Max-norm of the scaled residual at the solution.
    """

    model: TetherModel
    lam: float
    x: NDArray[np.float64]
    u: NDArray[np.float64]
    residual: float

    @property
    def altitude_m(self) -> float:
        """Probe c.m. altitude above the planet radius, m."""
        return float(self.x[R] - self.model.mars.R_planet)

    @property
    def orbital_rate(self) -> float:
        """``phidot``, rad/s."""
        return float(self.x[PHI_DOT])


# Scales that make the unknowns and the residual components of order one.
_Z_SCALE = np.array([1e3, 1.0, 1.0, 1e-3, 100.0, 100.0])
_TOL = 1e-10
_Solver = Callable[[float, "Equilibrium"], "Equilibrium"]
# Beyond this the probe has turned tail-first; such points are not on the branches traced here.
_MAX_ATTITUDE = np.radians(150.0)
# The largest change of the orbiter's altitude per secant step of equilibrium_at_radius, m.
_MAX_ORBITER_STEP_M = 50e3
# Branches are traced a little past |lambda| = 1 so that the end points can be bracketed.
_MAX_TRACE_LAMBDA = 1.5


def _state_from(z: NDArray) -> NDArray:
    x = np.zeros(N_STATE, dtype=z.dtype)
    x[R] = z[0]
    x[THETA_T] = z[1]
    x[THETA_P] = z[2]
    x[PHI_DOT] = z[3]
    return x


def _residual(z: NDArray, lam: float, model: TetherModel, p: NDArray) -> NDArray:
    x = _state_from(z)
    u = np.array([lam, z[4], z[5]])
    qdd = np.empty(core.N_DOF)
    core.accelerations(x, u, p, qdd)
    pos, mass = packed_point_positions(x, lam, p)
    mars = model.mars
    r_orbiter = np.hypot(*pos[core.PT_O])
    r_cm = np.hypot(*(mass @ pos)) / mass.sum()
    w2 = mars.mu / r_cm**3
    return np.array(
        [
            qdd[core.Q_R] / (x[R] * w2),
            qdd[core.Q_PHI] / w2,
            qdd[core.Q_THETA_T] / w2,
            qdd[core.Q_THETA_P] / _pitch_stiffness(x, lam, model, p, w2),
            (r_orbiter - mars.R_planet - model.system.h_o) / 1e3,
            z[3] ** 2 / w2 - 1.0,
        ]
    )


def _pitch_stiffness(x: NDArray, lam: float, model: TetherModel, p: NDArray, w2: float) -> float:
    """Order of magnitude of d(thetaddot_p)/d(theta_p), s^-2: the plate's aerodynamic stiffness plus the
    tension's, so that the pitch residual is well scaled from vacuum-like altitudes to the deep atmosphere."""
    s = model.system
    q = core.dynamic_pressure(x, p)
    weight = s.m_p * model.mars.mu / x[R] ** 2
    return w2 + s.r_cp * (s.C_Dp * s.A_p * q + abs(lam) * weight) / s.I_p


def _cold_guess(model: TetherModel) -> NDArray:
    s, mars = model.system, model.mars
    r_o = mars.R_planet + s.h_o
    r_p = r_o - s.l_t
    r_cm = (s.m_o * r_o + s.eta * s.l_t * (r_o - s.l_t / 2) + s.m_p * r_p) / model.total_mass
    return np.array([r_p, 0.0, 0.0, np.sqrt(mars.mu / r_cm**3), 0.0, 0.0])


def _solve(model: TetherModel, lam: float | None, theta_p: float | None, z0: NDArray, tol: float) -> Equilibrium:
    """Solve with either ``lam`` or ``theta_p`` fixed; ``z0`` = [R_p, theta_t, free, phidot, T_x, T_y], where
    ``free`` is theta_p when lambda is fixed and lambda when theta_p is fixed."""
    p = pack_params(model)

    def unpack(y: NDArray) -> tuple[NDArray, float]:
        z = y * _Z_SCALE
        if lam is None:
            return np.array([z[0], z[1], theta_p, z[3], z[4], z[5]]), float(z[2])
        return z, lam

    def scaled(y: NDArray) -> NDArray:
        z, lam_y = unpack(y)
        return _residual(z, lam_y, model, p)

    sol = root(scaled, z0 / _Z_SCALE, method="hybr", options={"xtol": 1e-14, "maxfev": 4000})
    z, lam_sol = unpack(sol.x)
    residual = float(np.max(np.abs(scaled(sol.x))))
    altitude = z[0] - model.mars.R_planet
    fixed = f"lambda = {lam:g}" if lam is not None else f"theta_p = {np.degrees(theta_p):g} deg"
    where = f"l_t = {model.system.l_t / 1e3:g} km, {fixed}"
    if not np.all(np.isfinite(z)) or residual > tol:
        raise EquilibriumError(
            f"no equilibrium found at {where}: the solver stopped with residual {residual:.2e} ({sol.message})"
        )
    if (
        altitude <= 0.0
        or abs(z[1]) >= np.pi / 2
        or abs(z[2]) >= _MAX_ATTITUDE
        or z[3] <= 0.0
        or abs(lam_sol) > _MAX_TRACE_LAMBDA
    ):
        raise EquilibriumError(
            f"no physical equilibrium at {where}: the solver converged to probe altitude {altitude / 1e3:.1f} km, "
            f"theta_t = {np.degrees(z[1]):.1f} deg, theta_p = {np.degrees(z[2]):.1f} deg, "
            f"lambda = {lam_sol:.3f}, phidot = {z[3]:.3g} rad/s"
        )
    return Equilibrium(model=model, lam=lam_sol, x=_state_from(z), u=np.array([lam_sol, z[4], z[5]]), residual=residual)


def _unknowns(eq: Equilibrium, free: float) -> NDArray:
    return np.array([eq.x[R], eq.x[THETA_T], free, eq.x[PHI_DOT], eq.u[1], eq.u[2]])


def solve_equilibrium(
    model: TetherModel, lam: float, guess: Equilibrium | None = None, tol: float = _TOL
) -> Equilibrium:
    """The equilibrium at attachment point ``lam`` from the start ``guess`` (cold start if None).

    Raises
    ------
    ValueError
        If ``lam`` is outside [-1, 1].
    EquilibriumError
        If the solver did not converge, or converged to a point that is not physical (probe below the surface, a
        tether or probe flipped past 90 degrees). Use :func:`equilibrium_at` for a good start.
    """
    check_range("lambda", lam, -1.0, 1.0)
    model = model.replace(bulge_amplitude=0.0)
    z0 = _cold_guess(model) if guess is None else _unknowns(guess, guess.x[THETA_P])
    return _solve(model, float(lam), None, z0, tol)


def solve_equilibrium_at_attitude(
    model: TetherModel, theta_p: float, guess: Equilibrium, tol: float = _TOL
) -> Equilibrium:
    """The equilibrium whose probe attitude is ``theta_p`` (rad), lambda being the unknown.

    The branch is single-valued in ``theta_p`` but folds in lambda near lambda = +1 (the altitude
    transition), so this is how the branch is followed through the fold.
    """
    check_range("theta_p", theta_p, -_MAX_ATTITUDE, _MAX_ATTITUDE, low_open=True, high_open=True)
    return _solve(guess.model, None, float(theta_p), _unknowns(guess, guess.lam), tol)


def _walk(current: Equilibrium, last: float, target: float, solve: _Solver, halvings: int = 6) -> Equilibrium:
    """``solve(target, current)``, splitting the step from ``last`` in two when it fails."""
    try:
        return solve(target, current)
    except EquilibriumError:
        if halvings == 0:
            raise
    mid = 0.5 * (last + target)
    half = _walk(current, last, mid, solve, halvings - 1)
    return _walk(half, mid, target, solve, halvings - 1)


def trace_length(model: TetherModel, step_m: float = 10e3) -> list[Equilibrium]:
    """Equilibria at ``lambda = 0`` for tether lengths growing up to ``model``'s ``l_t``.

    The walk starts from a tether short enough for the probe to sit 200 km below the orbiter at most,
    above the sensible atmosphere, where the cold start (vertical tether, zero thrust) is close.
    Returns the equilibria at the intermediate lengths, the last one at ``l_t``.

    Raises :class:`EquilibriumError` when the branch is lost before ``l_t``.
    """
    s = model.system
    l_end = s.l_t
    l_start = min(l_end, max(1e3, s.h_o - 200e3))
    lengths = [*np.arange(l_start, l_end, step_m).tolist(), l_end]
    where = f"l_t = {l_end / 1e3:g} km with the orbiter at h_o = {s.h_o / 1e3:g} km"
    try:
        curve = [solve_equilibrium(model.replace(l_t=lengths[0]), 0.0)]
    except EquilibriumError as err:
        raise EquilibriumError(
            f"no equilibrium for {where}: the solver found none even for a {l_start / 1e3:g} km tether ({err})"
        ) from err

    def solve(length: float, guess: Equilibrium) -> Equilibrium:
        return solve_equilibrium(model.replace(l_t=length), 0.0, guess)

    for last, target in itertools.pairwise(lengths):
        try:
            curve.append(_walk(curve[-1], last, target, solve))
        except EquilibriumError as err:
            raise EquilibriumError(
                f"no equilibrium for {where}: the lambda = 0 branch exists up to l_t = {last / 1e3:g} km and "
                f"cannot be continued past it ({err})"
            ) from err
    return curve


@dataclass(frozen=True)
class Branch:
    """The equilibrium branch of one tether length, traced in theta_p from lambda = -1 to lambda = +1.

    The branch is single-valued in theta_p but not in lambda: near lambda = +1 (long tethers) it folds,
    the altitude transition. ``curve`` runs by increasing theta_p; ``fold`` is the low branch's last point
    (largest lambda) and ``return_fold`` the high branch's first (smallest lambda), both None without a
    transition. Between the folds three equilibria coexist.
    """

    curve: list[Equilibrium]
    fold: Equilibrium | None
    return_fold: Equilibrium | None

    def transition_start(self) -> Equilibrium | None:
        """Where the altitude transition starts: the fold if the branch folds, else the point of steepest
        altitude rise with lambda on the lambda > 0 side (None if the altitude never rises there)."""
        if self.fold is not None:
            return self.fold
        pos = [e for e in self.curve if e.lam > 0.0]
        slopes = [(b.altitude_m - a.altitude_m) / (b.lam - a.lam) for a, b in itertools.pairwise(pos)]
        if not slopes or max(slopes) <= 0.0:
            return None
        return pos[int(np.argmax(slopes))]

    def at(self, lam: float) -> tuple[Equilibrium, str]:
        """The equilibrium at ``lam`` continued from lambda = 0, and its branch: "low" or, past the fold
        where the low branch no longer exists, "high"."""
        check_range("lambda", lam, -1.0, 1.0)
        lams = np.array([e.lam for e in self.curve])
        i0 = int(np.argmin(np.abs(lams)))
        order = range(i0, len(self.curve) - 1) if lam >= lams[i0] else range(i0, 0, -1)
        for i in order:
            j = i + 1 if lam >= lams[i0] else i - 1
            if (lams[i] - lam) * (lams[j] - lam) <= 0.0:
                a, b = self.curve[i], self.curve[j]
                w = 0.0 if lams[j] == lams[i] else (lam - lams[i]) / (lams[j] - lams[i])
                guess = _blend(a, b, w)
                branch = "high" if self.fold is not None and a.x[THETA_P] >= self.fold.x[THETA_P] else "low"
                return solve_equilibrium(a.model, lam, guess), branch
        raise EquilibriumError(
            f"no equilibrium at l_t = {self.curve[0].model.system.l_t / 1e3:g} km, lambda = {lam:g}: "
            f"the branch covers lambda in [{lams.min():.3f}, {lams.max():.3f}]"
        )


def _blend(a: Equilibrium, b: Equilibrium, w: float) -> Equilibrium:
    return Equilibrium(
        model=a.model,
        lam=(1 - w) * a.lam + w * b.lam,
        x=(1 - w) * a.x + w * b.x,
        u=(1 - w) * a.u + w * b.u,
        residual=np.inf,
    )


def trace_branch(base: Equilibrium, step_rad: float = np.radians(1.0), until: float | None = None) -> Branch:
    """Follow the branch through ``base`` in theta_p both ways until lambda reaches -1 and +1, and locate
    the folds of lambda(theta_p) (the altitude transition) to 1e-6 rad.

    With ``until``, only the side towards that lambda is traced, and only until the branch first crosses
    it: enough for :meth:`Branch.at` at that lambda, at a fraction of the cost.
    """
    # theta_p and lambda share their sign along the low branch, which starts at lambda = 0
    directions = (-1.0, 1.0) if not until else (float(np.sign(until)),)
    sides = [[base], [base]]
    for direction in directions:
        side = sides[0 if direction < 0 else 1]
        th = base.x[THETA_P]
        while abs(side[-1].lam) < 1.0 and abs(th) < _MAX_ATTITUDE - step_rad:
            if until is not None and len(side) > 1 and (side[-2].lam - until) * (side[-1].lam - until) <= 0.0:
                break
            th_next = th + direction * step_rad

            def solve(theta: float, guess: Equilibrium) -> Equilibrium:
                return solve_equilibrium_at_attitude(base.model, theta, guess)

            try:
                side.append(_walk(side[-1], th, th_next, solve))
            except EquilibriumError:  # lambda would leave [-1, 1]: the branch ends here
                break
            th = th_next
    curve = sides[0][::-1] + sides[1][1:]

    lams = np.array([e.lam for e in curve])
    interior = [i for i in range(1, len(curve) - 1) if curve[i].lam > 0.0]
    maxima = [i for i in interior if lams[i - 1] < lams[i] > lams[i + 1]]
    if not maxima:
        return Branch(curve=curve, fold=None, return_fold=None)
    i_fold = maxima[0]
    i_return = i_fold + int(np.argmin(lams[i_fold:]))
    if i_return == len(curve) - 1:
        raise EquilibriumError(
            f"the branch at l_t = {base.model.system.l_t / 1e3:g} km folds at lambda = {lams[i_fold]:.3f} but "
            "its high part could not be traced"
        )

    def refine(i: int, sign: float) -> Equilibrium:
        res = minimize_scalar(
            lambda th: -sign * solve_equilibrium_at_attitude(base.model, th, curve[i]).lam,
            bounds=(curve[i - 1].x[THETA_P], curve[i + 1].x[THETA_P]),
            method="bounded",
            options={"xatol": 1e-6},
        )
        return solve_equilibrium_at_attitude(base.model, float(res.x), curve[i])

    fold, return_fold = refine(i_fold, 1.0), refine(i_return, -1.0)
    curve = sorted([*curve, fold, return_fold], key=lambda e: e.x[THETA_P])
    return Branch(curve=curve, fold=fold, return_fold=return_fold)


def equilibrium_at(model: TetherModel, lam: float) -> Equilibrium:
    """The equilibrium of ``model`` at ``lam`` on the branch continued from lambda = 0 (the low branch,
    or past the altitude transition the high one). Raises :class:`EquilibriumError` when there is none."""
    check_range("lambda", lam, -1.0, 1.0)
    base = trace_length(model)[-1]
    if lam == 0.0:
        return base
    return trace_branch(base, until=lam).at(lam)[0]


def equilibrium_at_radius(
    base: Equilibrium, radius_m: float, model: TetherModel | None = None, tol_m: float = 1e-3, max_iter: int = 20
) -> Equilibrium:
    """The equilibrium at ``base``'s lambda whose probe c.m. sits at ``radius_m`` (m from the planet centre)
    instead of hanging below an orbiter at ``h_o``: the orbiter's altitude is the unknown, and the thrust
    that closes the force balance is what an orbiter holding the probe there must apply (the
    station-keeping law's steady state, :mod:`tether_env.physics.thrust`).

    Parameters
    ----------
    base
        An equilibrium near the one sought (its model, unless ``model`` is given, and its lambda).
    radius_m
        The probe's radius, m, > 0.
    model
        The model to solve in (e.g. ``base.model.replace(density_scale=1.3)``); ``base.model`` if None.
    tol_m, max_iter
        The secant iteration on ``h_o`` stops when the radius is within ``tol_m`` (m), after at most
        ``max_iter`` solves.

    Raises
    ------
    EquilibriumError
        If an equilibrium solve fails or the radius is not reached in ``max_iter`` solves.
    """
    check_range("radius_m", radius_m, 0.0, low_open=True)
    model = base.model if model is None else model
    h_o = model.system.h_o
    eq = solve_equilibrium(model, base.lam, guess=base)
    h_prev, miss_prev = None, None
    for _ in range(max_iter):
        miss = radius_m - float(eq.x[R])
        if abs(miss) <= tol_m:
            return eq
        # The probe hangs almost rigidly below the orbiter: dR_p/dh_o ~ 1, refined by the secant.
        slope = 1.0 if h_prev is None or miss == miss_prev else (h_o - h_prev) / (miss_prev - miss)
        h_prev, miss_prev = h_o, miss
        # A bounded step: far from the solution the secant can overshoot the orbiter below the surface.
        h_o = h_o + float(np.clip(slope * miss, -_MAX_ORBITER_STEP_M, _MAX_ORBITER_STEP_M))
        if h_o <= 0.0:
            break
        model = model.replace(h_o=h_o)
        eq = solve_equilibrium(model, base.lam, guess=eq)
    raise EquilibriumError(
        f"no equilibrium at radius_m = {radius_m:g} within {tol_m:g} m after {max_iter} solves "
        f"(last radius {float(eq.x[R]):.1f} m)"
    )


def equilibrium_grid(
    model: TetherModel, lengths_m: Sequence[float], lambdas: Sequence[float]
) -> dict[float, tuple[Branch, list[tuple[Equilibrium, str] | None]]]:
    """Equilibria for every tether length and lambda: ``{length: (branch, [(equilibrium, "low"/"high")
    or None for each lambda])}``, None where no equilibrium was found."""
    grid = {}
    for length in lengths_m:
        branch = trace_branch(trace_length(model.replace(l_t=float(length)))[-1])
        row: list[tuple[Equilibrium, str] | None] = []
        for lam in lambdas:
            try:
                row.append(branch.at(float(lam)))
            except EquilibriumError:
                row.append(None)
        grid[float(length)] = (branch, row)
    return grid


@njit(cache=True)
def _pitch_balance(x, u, p, tol, max_iter):
    """Newton's method on thetaddot_p(theta_p) with the exact (complex-step) derivative; NaN if it fails."""
    y = x.astype(np.complex128)
    uc = u.astype(np.complex128)
    out = np.empty(N_STATE, np.complex128)
    theta = x[THETA_P]
    for _ in range(max_iter):
        y[THETA_P] = theta + 1e-30j
        core.derivatives(y, uc, p, out)
        f = out[THETA_P_DOT].real
        slope = out[THETA_P_DOT].imag / 1e-30
        if slope == 0.0 or not np.isfinite(slope):
            return np.nan
        step = f / slope
        theta -= step
        if abs(step) < tol:
            return theta
    return np.nan


def trim_attitude(x: NDArray[np.float64], u: NDArray[np.float64], p: NDArray[np.float64]) -> float:
    """The probe attitude theta_p (rad) near ``x``'s at which the probe is in pitch balance,
    ``thetaddot_p = 0``, all other states and the input ``u`` held; ``p`` is a packed parameter vector.

    Raises :class:`EquilibriumError` if there is no such attitude within 60 degrees of ``x``'s.
    """
    start = float(x[THETA_P])
    theta = float(_pitch_balance(np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64), p, 1e-12, 50))
    if not np.isfinite(theta) or abs(theta - start) > np.radians(60.0):
        raise EquilibriumError(f"no pitch balance within 60 deg of theta_p = {np.degrees(start):.1f} deg")
    return theta
