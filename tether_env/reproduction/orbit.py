"""Through the whole orbit: the paper's LQR at every bulge phase, and the quasi-static trim under the bulge.

The diurnal bulge ``rho (1 + eps cos(phi - phi_b))`` (docs/model.md) passes the probe once per orbit
(``2 pi / phidot_eq``, about 6,600 s at 300 km). The paper's Fig. 11 shows one apex phase ``phi_b``;
:func:`phase_sweep` runs the paper's continuous design (:func:`paper_design`: ``design_lqr(linearize(
equilibrium_at(model, 0.5)))``, unchanged) from every apex phase and initial altitude offset asked for, with
the orbiter's thrust held (the paper's case) or following the bulge (``thrust_law = "bulge_tracking"``, see
:class:`tether_env.physics.params.ModelOptions`). The probe starts at longitude ``phi = 0``, so the apex
phase is the apex's longitude ahead of the start, and the bulge factor at the probe is
``f(t) = 1 + eps cos(phi(t) - phi_b)``.

:func:`quasi_static_trim` asks the static question behind it: with the probe held at the equilibrium's
``R_p`` and the density scaled by ``f``, is there a lambda (and a tether angle, probe attitude and orbital
rate) with every generalized acceleration zero? One input must then both set the plate's lift, which holds
the altitude, and keep the drag in balance with the thrust; with the thrust held, the tether angle and the
orbital rate absorb the difference, until they cannot: the branch continued from ``f = 1`` folds
(:func:`trim_fold`), and beyond the fold no trim exists (:func:`min_trim_residual` shows how far from zero
the residual stays). With ``bulge_tracking`` the thrust follows the drag but the lift and gravity do not
follow each other, so the trim moves too, but it exists over the whole sweep.

What these give on the default model (300 km tether, lambda_eq = 0.5, eps = 0.25, two orbits, offsets 0 and
+10 km, 8 phases), for each thrust law: how many runs hold and when the others lose the tether, where the trim
branch folds and how far from zero the residual stays beyond it, and how long a run takes, is measured in
docs/orbit.md (from ``atmotether reproduce``: "Feasibility with the thrust held", items 1 and 2, for the held
thrust; "The task: the orbiter's thrust follows the bulge" for the bulge-tracking thrust).

Units: SI inside (m, s, rad, N, W); ``_km`` names are kilometres. Shapes are given per function.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares, minimize_scalar, root

from tether_env.analysis.equilibrium import Equilibrium, EquilibriumError, equilibrium_at
from tether_env.analysis.linearize import linearize
from tether_env.analysis.lqr import (
    ClosedLoopRun,
    LQRDesign,
    altitude_metrics,
    design_lqr,
    simulate_nonlinear,
)
from tether_env.analysis.timing import RECOVERY_S, orbital_period_s
from tether_env.physics import core
from tether_env.physics.model import DENSITY_FACTOR_RANGE, pack_params, with_density_factor
from tether_env.physics.params import TetherModel, check_range
from tether_env.physics.state import N_STATE, PHI, PHI_DOT, THETA_P, THETA_P_DOT, THETA_T, R
from tether_env.physics.thrust import OPEN_LOOP_THRUST_LAWS, ThrustLaw

#: The paper's controlled case (Sec. VII).
PAPER_LAMBDA = 0.5
#: The paper's bulge amplitude for Fig. 11.
PAPER_BULGE = 0.25
#: The paper's claim for Fig. 11: within +/-1 km, km.
HOLD_TOLERANCE_KM = 1.0
#: Names of the four trim residuals (generalized accelerations), in order.
TRIM_RESIDUALS = ("Rddot_p", "phiddot", "thetaddot_t", "thetaddot_p")
#: The region searched by :func:`min_trim_residual`: theta_t, theta_p (rad), phidot / phidot_eq - 1, lambda.
TRIM_SEARCH_BOX = ((-1.4, 1.4), (-1.4, 1.4), (-0.2, 0.2), (-1.0, 1.0))
_TRIM_TOL = 1e-10
_TRIM_MIN_STEP = 1e-7
_TRIM_MAX_JUMP = 0.05  # largest change of any unknown in one continuation step (rad, -, -)


# ---------------------------------------------------------------------------------------------- design


def paper_design(model: TetherModel | None = None, lam: float = PAPER_LAMBDA) -> LQRDesign:
    """The paper's continuous LQR (Eq. 16, lambda alone) at the equilibrium of ``model`` (default
    :class:`TetherModel`) at attachment point ``lam``; the bulge and thrust law of ``model`` do not enter
    (the equilibrium is that of the mean atmosphere)."""
    return design_lqr(linearize(equilibrium_at(TetherModel() if model is None else model, lam)))


def evenly_spaced_phases(n: int) -> NDArray[np.float64]:
    """``n`` apex phases ``2 pi k / n``, k = 0 .. n-1, rad; shape (n,)."""
    check_range("n", n, 1, 4096)
    if int(n) != n:
        raise ValueError(f"n = {n!r} must be an integer; allowed range [1, 4096]")
    return 2.0 * np.pi * np.arange(int(n)) / int(n)


def orbit_plant(
    model: TetherModel, thrust_law: ThrustLaw, apex_phase_rad: float, bulge_amplitude: float = PAPER_BULGE
) -> TetherModel:
    """``model`` with the bulge of amplitude ``bulge_amplitude`` (-) at apex longitude ``apex_phase_rad``
    (rad) and the orbiter's ``thrust_law`` ("held" or "bulge_tracking")."""
    return model.replace(
        thrust_law=ThrustLaw.parse(thrust_law),
        bulge_amplitude=float(bulge_amplitude),
        bulge_apex_longitude_rad=float(apex_phase_rad),
    )


# ---------------------------------------------------------------------------------------------- phase sweep


@dataclass(frozen=True)
class OrbitRun:
    """One whole-orbit closed-loop run and its summary.

    Attributes
    ----------
    thrust_law
        "held" or "bulge_tracking".
    apex_phase_rad
        The bulge apex's longitude ahead of the probe's start, rad.
    offset_m
        Initial probe altitude offset from the equilibrium, m.
    termination
        "" when the run reached its end, else the reason (:attr:`ClosedLoopRun.termination`).
    termination_time_s
        When it stopped, s; NaN when it ran to the end.
    max_error_after_recovery_km
        Max |dh| from ``recovery_s`` to the end (or the stop), km; NaN when it stopped before ``recovery_s``.
    residual_oscillation_km
        Half the peak-to-peak dh over the last orbit (the paper's Fig. 11 number), km; NaN when it stopped early.
    wall_time_s
        The integration's wall-clock time, s.
    run
        The time history.
    """

    thrust_law: str
    apex_phase_rad: float
    offset_m: float
    termination: str
    termination_time_s: float
    max_error_after_recovery_km: float
    residual_oscillation_km: float
    wall_time_s: float
    run: ClosedLoopRun = field(repr=False)

    def holds(self, tolerance_km: float = HOLD_TOLERANCE_KM) -> bool:
        """Whether the run reached its end with |dh| within ``tolerance_km`` after the recovery."""
        return not self.termination and bool(self.max_error_after_recovery_km <= tolerance_km)

    def as_dict(self) -> dict[str, float | str | None]:
        """The summary as JSON-ready values (NaN as None), without the time history."""
        return {
            "thrust_law": self.thrust_law,
            "apex_phase_rad": self.apex_phase_rad,
            "offset_km": self.offset_m / 1e3,
            "termination": self.termination,
            "termination_time_s": _json_float(self.termination_time_s),
            "max_error_after_recovery_km": _json_float(self.max_error_after_recovery_km),
            "residual_oscillation_km": _json_float(self.residual_oscillation_km),
            "holds_within_1km": self.holds(),
            "wall_time_s": self.wall_time_s,
        }


def _json_float(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def orbit_run(
    design: LQRDesign,
    apex_phase_rad: float,
    offset_m: float,
    thrust_law: ThrustLaw = ThrustLaw.HELD,
    bulge_amplitude: float = PAPER_BULGE,
    orbits: float = 2.0,
    recovery_s: float = RECOVERY_S,
    points_per_orbit: int = 2000,
) -> OrbitRun:
    """The design's continuous feedback (:func:`tether_env.analysis.lqr.simulate_nonlinear`) on the plant
    with the bulge at ``apex_phase_rad`` (rad) and the given ``thrust_law``.

    Parameters
    ----------
    design
        The gain and its equilibrium; the run starts there, the probe ``offset_m`` higher.
    apex_phase_rad
        The apex's longitude ahead of the probe's start (any finite value), rad.
    offset_m
        Initial altitude offset, m, in [-30, 30] km (inside the 40 km termination bound).
    thrust_law
        "held" (the paper's case) or "bulge_tracking".
    bulge_amplitude
        The bulge amplitude eps, in :data:`~tether_env.physics.params.BULGE_AMPLITUDE_RANGE`.
    orbits
        Length, in orbital periods ``2 pi / phidot_eq``, (0, 100].
    recovery_s
        The error after the recovery is taken from this time on, s, in [0, the run's length).
    points_per_orbit
        Samples of the time history per orbit, [10, 1e6].

    Returns
    -------
    OrbitRun
        The run's summary and time history.

    Raises
    ------
    ValueError
        If ``orbits``, ``offset_m``, ``points_per_orbit``, ``recovery_s`` or ``bulge_amplitude`` is outside its
        range, or ``thrust_law`` is not one of the laws.
    """
    check_range("orbits", orbits, 0.0, 100.0, low_open=True)
    check_range("offset_m", offset_m, -30e3, 30e3)
    check_range("points_per_orbit", points_per_orbit, 10, 1e6)
    eq = design.linear_model.equilibrium
    period = orbital_period_s(eq)
    duration = orbits * period
    check_range("recovery_s", recovery_s, 0.0, duration, high_open=True)
    plant = orbit_plant(eq.model, thrust_law, apex_phase_rad, bulge_amplitude)
    x0 = eq.x.copy()
    x0[R] += offset_m
    start = time.perf_counter()
    run = simulate_nonlinear(design, x0, duration, plant=plant, n_points=int(points_per_orbit * orbits) + 1)
    wall = time.perf_counter() - start
    metrics = altitude_metrics(run, period)
    late = run.t >= recovery_s
    max_late = float(np.max(np.abs(run.altitude_error_m[late]))) / 1e3 if np.any(late) else math.nan
    return OrbitRun(
        thrust_law=thrust_law,
        apex_phase_rad=float(apex_phase_rad),
        offset_m=float(offset_m),
        termination=run.termination,
        termination_time_s=float(metrics["termination_time_s"]),
        max_error_after_recovery_km=max_late,
        residual_oscillation_km=float(metrics["residual_altitude_oscillation_km"]),
        wall_time_s=wall,
        run=run,
    )


def phase_sweep(
    design: LQRDesign,
    phases_rad: Sequence[float],
    offsets_m: Sequence[float] = (0.0, 10e3),
    thrust_law: ThrustLaw = ThrustLaw.HELD,
    bulge_amplitude: float = PAPER_BULGE,
    orbits: float = 2.0,
    recovery_s: float = RECOVERY_S,
    points_per_orbit: int = 2000,
) -> list[OrbitRun]:
    """:func:`orbit_run` for every offset (m) and apex phase (rad), offsets outer: ``len(offsets_m) *
    len(phases_rad)`` runs (the time one takes: docs/orbit.md)."""
    return [
        orbit_run(design, phase, offset, thrust_law, bulge_amplitude, orbits, recovery_s, points_per_orbit)
        for offset in offsets_m
        for phase in phases_rad
    ]


def sweep_summary(runs: Sequence[OrbitRun], tolerance_km: float = HOLD_TOLERANCE_KM) -> dict[str, object]:
    """Counts and the worst case of a sweep.

    Returns ``runs``, ``hold`` (ran to the end within ``tolerance_km`` after the recovery), ``terminated``,
    ``reasons`` ({reason: count}), ``max_error_after_recovery_km`` over the runs that held (None if none
    did), ``failing_phases_rad`` (sorted, distinct), ``worst`` (the earliest termination, else the largest
    error after the recovery: its thrust law, phase, offset, termination and numbers), and
    ``wall_time_s`` (total).
    """
    if not runs:
        raise ValueError("runs is empty: a summary needs at least one run")
    stopped = [r for r in runs if r.termination]
    held = [r for r in runs if r.holds(tolerance_km)]
    reasons: dict[str, int] = {}
    for r in stopped:
        reasons[r.termination] = reasons.get(r.termination, 0) + 1
    if stopped:
        worst = min(stopped, key=lambda r: r.termination_time_s)
    else:
        worst = max(runs, key=lambda r: r.max_error_after_recovery_km)
    finished = [r.max_error_after_recovery_km for r in runs if not r.termination]
    return {
        "runs": len(runs),
        "hold": len(held),
        "tolerance_km": tolerance_km,
        "terminated": len(stopped),
        "reasons": reasons,
        "max_error_after_recovery_km": _json_float(max(finished)) if finished else None,
        "failing_phases_rad": sorted({r.apex_phase_rad for r in runs if not r.holds(tolerance_km)}),
        "worst": worst.as_dict(),
        "wall_time_s": float(sum(r.wall_time_s for r in runs)),
    }


# ---------------------------------------------------------------------------------------------- diagnostics


@dataclass(frozen=True)
class RunDiagnostics:
    """Quantities along a closed-loop run that show the mechanism, each of shape (n,) like ``run.t``.

    Attributes
    ----------
    t
        Times, s.
    bulge_factor
        ``1 + eps cos(phi - phi_b)`` at the probe, -.
    tension_N
        Tether tension at the probe, N.
    theta_t_deviation_rad
        ``theta_t - theta_t_eq``, rad.
    orbiter_altitude_m
        The orbiter's altitude above the planet radius, m.
    thrust_power_W
        The thrust's power, ``T . v_orbiter`` (inertial), W.
    energy_rate_W
        ``dE/dt`` of the total energy (:func:`tether_env.physics.core.invariants`) along the motion at the applied
        lambda: the power of every non-conservative force, W.
    aero_power_W
        ``energy_rate_W - thrust_power_W``: the aerodynamic forces' power (negative: drag), W.
    """

    t: NDArray[np.float64]
    bulge_factor: NDArray[np.float64]
    tension_N: NDArray[np.float64]
    theta_t_deviation_rad: NDArray[np.float64]
    orbiter_altitude_m: NDArray[np.float64]
    thrust_power_W: NDArray[np.float64]
    energy_rate_W: NDArray[np.float64]
    aero_power_W: NDArray[np.float64]


def run_diagnostics(
    run: ClosedLoopRun, design: LQRDesign, plant: TetherModel, energy_step_s: float = 0.5
) -> RunDiagnostics:
    """:class:`RunDiagnostics` of ``run`` (made by ``design`` on ``plant``).

    The energy rate is the central difference of the energy along the state derivative,
    ``(E(x + h f) - E(x - h f)) / 2h`` with ``h = energy_step_s`` (s) and lambda fixed: the rate of the
    equations of motion themselves, free of the sampling of the run and of lambda's jumps (which move the
    attachment point, not work done by a force).
    """
    check_range("energy_step_s", energy_step_s, 0.0, 10.0, low_open=True)
    eq = design.linear_model.equilibrium
    p = pack_params(plant)
    n = len(run.t)
    out = {k: np.full(n, np.nan) for k in ("f", "T", "alt", "P_t", "E_dot")}
    deriv = np.empty(N_STATE)
    pos = np.empty((core.N_POINTS, 2))
    vel = np.empty((core.N_POINTS, 2))
    V = np.empty((core.N_POINTS, 2, core.N_DOF))
    arest = np.empty((core.N_POINTS, 2))
    h = float(energy_step_s)
    for i in range(n):
        x = run.x[i]
        lam = float(run.lam[i])
        if not (np.all(np.isfinite(x)) and math.isfinite(lam)):
            continue
        u = np.array([lam, eq.u[1], eq.u[2]])
        out["f"][i] = core.bulge_factor(x[PHI], p)
        out["T"][i] = core.derivatives(x, u, p, deriv)
        core.kinematics(x, lam, p, pos, vel, V, arest)
        out["alt"][i] = math.hypot(pos[core.PT_O, 0], pos[core.PT_O, 1]) - plant.mars.R_planet
        t_x, t_y = core.thrust(x, u, p)
        out["P_t"][i] = t_x * vel[core.PT_O, 0] + t_y * vel[core.PT_O, 1]
        e_plus, _ = core.invariants(x + h * deriv, lam, p)
        e_minus, _ = core.invariants(x - h * deriv, lam, p)
        out["E_dot"][i] = (e_plus - e_minus) / (2.0 * h)
    return RunDiagnostics(
        t=run.t,
        bulge_factor=out["f"],
        tension_N=out["T"],
        theta_t_deviation_rad=run.x[:, THETA_T] - eq.x[THETA_T],
        orbiter_altitude_m=out["alt"],
        thrust_power_W=out["P_t"],
        energy_rate_W=out["E_dot"],
        aero_power_W=out["E_dot"] - out["P_t"],
    )


# ---------------------------------------------------------------------------------------------- trim


@dataclass(frozen=True)
class Trim:
    """A quasi-static trim: the probe at the equilibrium's ``R_p`` (``Rdot_p = thetadot_t = thetadot_p = 0``)
    with every generalized acceleration zero, the density scaled by ``density_factor`` and the thrust
    commanded at the equilibrium's (applied according to ``thrust_law``).

    Attributes
    ----------
    density_factor
        ``f``, the bulge factor at the probe, -.
    thrust_law
        "held" or "bulge_tracking".
    theta_t, theta_p
        Tether angle and probe attitude, rad.
    phidot
        Orbital rate, rad/s.
    lam
        Attachment point lambda, -.
    residual
        Max-norm of the scaled residual (:data:`TRIM_RESIDUALS` over their scales), -.
    equilibrium
        The equilibrium it was continued from (f = 1).
    """

    density_factor: float
    thrust_law: str
    theta_t: float
    theta_p: float
    phidot: float
    lam: float
    residual: float
    equilibrium: Equilibrium = field(repr=False)

    @property
    def x(self) -> NDArray[np.float64]:
        """The trim state (8,), SI, at longitude 0."""
        x = self.equilibrium.x.copy()
        x[THETA_T], x[THETA_P], x[PHI_DOT] = self.theta_t, self.theta_p, self.phidot
        return x

    @property
    def u(self) -> NDArray[np.float64]:
        """The input (3,) ``[lambda, T_x, T_y]`` as commanded (N)."""
        return np.array([self.lam, self.equilibrium.u[1], self.equilibrium.u[2]])

    def as_dict(self) -> dict[str, float | str]:
        """JSON-ready values, with the deviations from the equilibrium."""
        eq = self.equilibrium
        return {
            "density_factor": self.density_factor,
            "thrust_law": self.thrust_law,
            "lambda": self.lam,
            "theta_t_rad": self.theta_t,
            "theta_t_deviation_rad": self.theta_t - float(eq.x[THETA_T]),
            "theta_p_rad": self.theta_p,
            "phidot_rad_s": self.phidot,
            "phidot_relative_change": self.phidot / eq.orbital_rate - 1.0,
            "residual": self.residual,
        }


class _TrimProblem:
    """The scaled trim residual of one equilibrium and thrust law.

    Unknowns ``z = (theta_t, theta_p, phidot / phidot_eq - 1, lambda)``; residuals the generalized
    accelerations of :func:`tether_env.physics.core.accelerations` over ``(R_p w^2, w^2, w^2, k_p)``, with
    ``w`` the equilibrium's orbital rate and ``k_p = |d thetaddot_p / d theta_p|`` its plate stiffness, so
    each is of order one for an O(1) change of its unknown. The density factor enters as a bulge of
    amplitude ``|f - 1|`` with its apex (f > 1) or its trough (f < 1) at the probe's longitude 0.
    """

    def __init__(self, eq: Equilibrium, thrust_law: ThrustLaw) -> None:
        thrust_law = ThrustLaw.parse(thrust_law)
        if thrust_law not in OPEN_LOOP_THRUST_LAWS:
            raise ValueError(
                f"thrust_law = {thrust_law.value!r} is not one of {OPEN_LOOP_THRUST_LAWS}: a trim holds the thrust "
                "fixed; the station-keeping steady state is tether_env.analysis.equilibrium.equilibrium_at_radius"
            )
        self.eq = eq
        self.thrust_law = thrust_law
        self.p_mean = pack_params(eq.model.replace(thrust_law=thrust_law, bulge_amplitude=0.0))
        w = eq.orbital_rate
        k_p = abs(linearize(eq).A[THETA_P_DOT, THETA_P])
        self.scale = np.array([eq.x[R] * w * w, w * w, w * w, k_p])
        self.qdd = np.empty(core.N_DOF)

    def packed(self, f: float) -> NDArray[np.float64]:
        return with_density_factor(self.p_mean, f)

    def z_eq(self) -> NDArray[np.float64]:
        return np.array([self.eq.x[THETA_T], self.eq.x[THETA_P], 0.0, self.eq.lam])

    def residual(self, z: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
        x = self.eq.x.copy()
        x[THETA_T], x[THETA_P], x[PHI_DOT] = z[0], z[1], self.eq.orbital_rate * (1.0 + z[2])
        x[PHI] = 0.0
        core.accelerations(x, np.array([z[3], self.eq.u[1], self.eq.u[2]]), p, self.qdd)
        return self.qdd / self.scale

    def trim(self, f: float, z: NDArray[np.float64], residual: float) -> Trim:
        return Trim(
            density_factor=float(f),
            thrust_law=self.thrust_law,
            theta_t=float(z[0]),
            theta_p=float(z[1]),
            phidot=float(self.eq.orbital_rate * (1.0 + z[2])),
            lam=float(z[3]),
            residual=float(residual),
            equilibrium=self.eq,
        )

    def solve(self, f: float, guess: NDArray[np.float64]) -> tuple[NDArray[np.float64], float] | None:
        """Newton-like solve (MINPACK hybr) from ``guess``; None unless it converges to a physical trim
        within :data:`_TRIM_MAX_JUMP` of the guess."""
        p = self.packed(f)
        sol = root(self.residual, guess, args=(p,), method="hybr", options={"xtol": 1e-13, "maxfev": 2000})
        if not np.all(np.isfinite(sol.x)):
            return None
        res = float(np.max(np.abs(self.residual(sol.x, p))))
        physical = abs(sol.x[0]) < 0.5 * math.pi and abs(sol.x[1]) < 0.5 * math.pi and abs(sol.x[3]) <= 1.0
        if res > _TRIM_TOL or not physical or np.max(np.abs(sol.x - guess)) > _TRIM_MAX_JUMP:
            return None
        return sol.x, res

    def condition(self, f: float, z: NDArray[np.float64]) -> float:
        """Condition number of the scaled Jacobian at ``z`` (central differences): it grows without bound
        at a fold."""
        p = self.packed(f)
        h = 1e-7
        J = np.column_stack([(self.residual(z + h * e, p) - self.residual(z - h * e, p)) / (2 * h) for e in np.eye(4)])
        return float(np.linalg.cond(J))


class _BranchLostError(EquilibriumError):
    """The trim branch was lost; ``f`` and ``z`` are the last point reached."""

    def __init__(self, message: str, f: float, z: NDArray[np.float64]) -> None:
        super().__init__(message)
        self.f = f
        self.z = z


def _continue(
    problem: _TrimProblem, targets: Sequence[float], step: float
) -> Iterator[tuple[float, NDArray[np.float64], float]]:
    """Natural continuation in f from the equilibrium (f = 1) through ``targets`` (monotonic, all on one side
    of 1), at most ``step`` apart, halving the step down to :data:`_TRIM_MIN_STEP` where the solver fails.
    Yields ``(f, z, residual)`` per target; raises :class:`_BranchLostError` (an :class:`EquilibriumError`) where
    the branch is lost."""
    z, f = problem.z_eq(), 1.0
    for target in targets:
        while f != target:
            h = min(step, abs(target - f))
            while True:
                f_next = target if h >= abs(target - f) else f + math.copysign(h, target - f)
                found = problem.solve(f_next, z)
                if found is not None:
                    z = found[0]
                    f = f_next
                    break
                h *= 0.5
                if h < _TRIM_MIN_STEP:
                    cond = problem.condition(f, z)
                    raise _BranchLostError(
                        f"no quasi-static trim at density factor f = {target:g} ({problem.thrust_law} thrust, "
                        f"probe at the equilibrium's R_p): the branch continued from f = 1 ends at f = {f:.7g} "
                        f"(lambda = {z[3]:.4f}, theta_t = {z[0]:.4f} rad, Jacobian condition number {cond:.2e}"
                        f"{': a fold' if cond > 1e5 else ''})",
                        f,
                        z,
                    )
        yield f, z, float(np.max(np.abs(problem.residual(z, problem.packed(f)))))


def quasi_static_trim(
    eq: Equilibrium, density_factor: float, thrust_law: ThrustLaw = ThrustLaw.HELD, step: float = 0.005
) -> Trim:
    """The quasi-static trim (see :class:`Trim`) at density factor ``density_factor`` (-), continued from
    the equilibrium ``eq`` (f = 1) in steps of at most ``step``.

    Raises
    ------
    ValueError
        If ``density_factor`` is outside (0, 2) or ``step`` outside (0, 0.1], or for an unknown ``thrust_law``.
    EquilibriumError
        If the branch from f = 1 is lost before ``density_factor`` (the message names f, where the branch ends, and
        whether it folds there).
    """
    check_range("density_factor", density_factor, *DENSITY_FACTOR_RANGE, low_open=True, high_open=True)
    check_range("step", step, 0.0, 0.1, low_open=True)
    problem = _TrimProblem(eq, thrust_law)
    f, z, res = list(_continue(problem, [float(density_factor)], step))[-1]
    return problem.trim(f, z, res)


def trim_sweep(
    eq: Equilibrium, factors: Sequence[float], thrust_law: ThrustLaw = ThrustLaw.HELD, step: float = 0.005
) -> list[Trim | None]:
    """:func:`quasi_static_trim` for every density factor of ``factors`` (each in (0, 2)), continued once
    outward from f = 1 on each side; None from the first factor on a side where the branch is lost (no trim
    on the branch continued from the equilibrium). Same order as ``factors``."""
    check_range("step", step, 0.0, 0.1, low_open=True)
    for f in factors:
        check_range("density_factor", f, *DENSITY_FACTOR_RANGE, low_open=True, high_open=True)
    problem = _TrimProblem(eq, thrust_law)
    found: dict[float, Trim] = {}
    for side in (sorted({float(f) for f in factors if f >= 1.0}), sorted({float(f) for f in factors if f < 1.0})[::-1]):
        try:
            for f, z, res in _continue(problem, side, step):
                found[f] = problem.trim(f, z, res)
        except EquilibriumError:
            pass
    return [found.get(float(f)) for f in factors]


def _lambda_solve(
    problem: _TrimProblem, lam: float, guess: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float] | None:
    """The trim at fixed ``lam`` with the density factor as the unknown: ``guess`` = (theta_t, theta_p,
    phidot / phidot_eq - 1, f). This parameterisation is regular through the fold in f."""

    def residual(y: NDArray[np.float64]) -> NDArray[np.float64]:
        if not 0.0 < y[3] < 2.0:
            return np.full(4, 1e3)
        return problem.residual(np.array([y[0], y[1], y[2], lam]), problem.packed(float(y[3])))

    sol = root(residual, guess, method="hybr", options={"xtol": 1e-13, "maxfev": 2000})
    res = float(np.max(np.abs(residual(sol.x))))
    if res > _TRIM_TOL or np.max(np.abs(sol.x - guess)) > _TRIM_MAX_JUMP:
        return None
    return sol.x, res


def trim_lambda_curve(
    eq: Equilibrium, lambdas: Sequence[float], thrust_law: ThrustLaw = ThrustLaw.HELD, step: float = 0.005
) -> list[Trim | None]:
    """Trims at prescribed lambdas (each in [-1, 1]), the density factor being the unknown, continued from
    the equilibrium (f = 1, lambda_eq) in lambda steps of at most ``step``: the whole branch, through the
    fold in f. None from the first lambda on a side where the branch is lost (or f leaves (0, 2)). Same
    order as ``lambdas``."""
    check_range("step", step, 0.0, 0.1, low_open=True)
    for lam in lambdas:
        check_range("lambda", lam, -1.0, 1.0)
    problem = _TrimProblem(eq, thrust_law)
    found: dict[float, Trim] = {}
    lam_eq = float(eq.lam)
    up = sorted({float(v) for v in lambdas if v >= lam_eq})
    down = sorted({float(v) for v in lambdas if v < lam_eq}, reverse=True)
    for side in (up, down):
        y, lam = np.array([eq.x[THETA_T], eq.x[THETA_P], 0.0, 1.0]), lam_eq
        slope = np.zeros(4)  # dy/dlambda of the last step: the secant predictor (it carries theta_p across
        # lambda = 0, where the edge-on plate's zero force slope makes the corrector's Jacobian singular)
        for target in side:
            for lam_next in _steps(lam, target, step):
                hit = _lambda_solve(problem, lam_next, y + slope * (lam_next - lam))
                if hit is None:
                    break
                slope = (hit[0] - y) / (lam_next - lam)
                y, lam = hit[0], lam_next
            if lam != target:
                break  # lost on this side
            res = float(np.max(np.abs(problem.residual(np.array([y[0], y[1], y[2], target]), problem.packed(y[3])))))
            found[target] = problem.trim(y[3], np.array([y[0], y[1], y[2], target]), res)
    return [found.get(float(v)) for v in lambdas]


def _steps(start: float, target: float, step: float) -> list[float]:
    """Points from ``start`` (excluded) to ``target`` (included) at most ``step`` apart."""
    if target == start:
        return []
    n = max(1, math.ceil(abs(target - start) / step - 1e-12))
    return [start + (target - start) * (k + 1) / n for k in range(n - 1)] + [target]


def trim_fold(
    eq: Equilibrium, thrust_law: ThrustLaw = ThrustLaw.HELD, f_max: float = 1.4, step: float = 0.005
) -> Trim | None:
    """The largest density factor (up to ``f_max``) with a trim on the branch from f = 1: the fold where
    that branch and a second one (for held thrust: the tether swung further back, lambda smaller) merge
    and end.

    Found in two stages: natural continuation in f until the solver loses the branch, then a bounded
    maximisation of f(lambda) along the lambda-parameterised branch (:func:`trim_lambda_curve`), which is
    regular at the fold. Returns the trim at the fold, or None when the branch reaches ``f_max``.

    Raises :class:`EquilibriumError` when the branch is lost without a maximum of f(lambda) (not a fold).
    """
    check_range("f_max", f_max, 1.0, 2.0, low_open=True, high_open=True)
    problem = _TrimProblem(eq, thrust_law)
    try:
        for _ in _continue(problem, [f_max], step):
            pass
        return None
    except _BranchLostError as lost:
        f_last, lam_last = lost.f, float(lost.z[3])
    side = -1.0 if lam_last < eq.lam else 1.0
    grid = [v for v in (lam_last + side * 0.005 * k for k in range(-4, 41)) if -1.0 <= v <= 1.0]
    pts = [(v, c) for v, c in zip(grid, trim_lambda_curve(eq, grid, thrust_law, step), strict=True) if c is not None]
    i = int(np.argmax([c.density_factor for _, c in pts])) if pts else 0
    if i in (0, len(pts) - 1):
        raise EquilibriumError(
            f"the trim branch ({thrust_law} thrust) is lost near f = {f_last:.6g} but f(lambda) has no interior "
            "maximum there: not a fold"
        )
    guesses = {v: np.array([c.theta_t, c.theta_p, c.phidot / eq.orbital_rate - 1.0, c.density_factor]) for v, c in pts}

    def nearest(lam: float) -> NDArray[np.float64]:
        return guesses[min(guesses, key=lambda v: abs(v - lam))]

    def minus_f(lam: float) -> float:
        hit = _lambda_solve(problem, lam, nearest(lam))
        return -float(hit[0][3]) if hit is not None else 0.0

    lo, hi = sorted((pts[i - 1][0], pts[i + 1][0]))
    lam_fold = float(minimize_scalar(minus_f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-8}).x)
    hit = _lambda_solve(problem, lam_fold, nearest(lam_fold))
    if hit is None:
        raise EquilibriumError(f"the trim fold ({thrust_law} thrust) near lambda = {lam_fold:.4f} could not be solved")
    y, res = hit
    return problem.trim(y[3], np.array([y[0], y[1], y[2], lam_fold]), res)


def min_trim_residual(
    eq: Equilibrium, density_factor: float, thrust_law: ThrustLaw = ThrustLaw.HELD, n_starts: int = 24, seed: int = 0
) -> dict[str, object]:
    """The smallest trim residual anywhere in :data:`TRIM_SEARCH_BOX` at ``density_factor``: bounded
    least squares (trust-region reflective) from ``n_starts`` uniformly random starts (``seed``).

    Zero (to ~1e-12) where a trim exists; clearly positive beyond the boundary of existence, for every
    branch in the box. Returns ``min_residual`` (max-norm, scaled), ``residuals`` (4,) at the minimiser,
    by :data:`TRIM_RESIDUALS`), ``at`` (the minimiser as a trim dict) and ``roots`` (distinct solutions
    found, with residual < 1e-9, as trim dicts).
    """
    check_range("n_starts", n_starts, 1, 10_000)
    problem = _TrimProblem(eq, thrust_law)
    p = problem.packed(float(density_factor))
    lo = np.array([b[0] for b in TRIM_SEARCH_BOX])
    hi = np.array([b[1] for b in TRIM_SEARCH_BOX])
    rng = np.random.default_rng(seed)
    best: tuple[float, NDArray[np.float64]] | None = None
    roots: list[NDArray[np.float64]] = []
    for _ in range(int(n_starts)):
        z0 = lo + (hi - lo) * rng.random(4)
        fit = least_squares(
            problem.residual,
            z0,
            args=(p,),
            bounds=(lo, hi),
            x_scale=np.array([0.3, 0.3, 0.01, 0.3]),
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
            max_nfev=400,
        )
        value = float(np.max(np.abs(fit.fun)))
        if best is None or value < best[0]:
            best = (value, fit.x)
        if value < 1e-9 and all(np.max(np.abs(fit.x - r)) > 1e-4 for r in roots):
            roots.append(fit.x)
    assert best is not None
    return {
        "density_factor": float(density_factor),
        "thrust_law": thrust_law,
        "min_residual": best[0],
        "residuals": dict(zip(TRIM_RESIDUALS, problem.residual(best[1], p).tolist(), strict=True)),
        "at": problem.trim(density_factor, best[1], best[0]).as_dict(),
        "roots": [
            problem.trim(density_factor, r, float(np.max(np.abs(problem.residual(r, p))))).as_dict() for r in roots
        ],
        "n_starts": int(n_starts),
    }
