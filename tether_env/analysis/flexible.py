"""The flexible tether's circular-orbit equilibrium and its modes (the bead model of
:mod:`tether_env.physics.bead`), beside the rigid rod's (:mod:`tether_env.analysis.equilibrium`).

An equilibrium is a relative equilibrium: the probe and every bead turn rigidly about the planet at the
orbital rate ``omega``, so that in the frame turning with them nothing moves. The same two conditions as
the rigid model's fix the family: the orbiter at altitude ``h_o`` and ``omega`` the circular rate at the
radius of the system's centre of mass; the thrust ``(T_x, T_y)`` closes the force balance. Unknowns: the
probe's radius and attitude, ``omega``, the thrust and the beads' positions (``2 N + 5``); equations: every
bead's and the probe's force balance, the probe's moment and the two conditions. It is solved by Newton's
method (SciPy's ``hybr``) from the rigid equilibrium's straight tether, stretched by its tension.

The modes are the eigenvalues of the bead model linearised in that turning frame (a finite-difference
Jacobian of :func:`tether_env.physics.bead.derivatives` with the frame's Coriolis and centrifugal terms):
``4 N + 6`` of them, one of which is zero (the whole configuration's angle about the planet, which the
rigid model's state leaves out as ``phi``).

::

    from tether_env.analysis.flexible import flexible_equilibrium, flexible_modes
    eq = flexible_equilibrium(TetherModel(), FlexibleTetherParams(), lam=0.5)
    eq.altitude_m, eq.thrust, eq.bow_m, flexible_modes(eq)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from scipy.optimize import root

from tether_env.analysis.equilibrium import Equilibrium, EquilibriumError, equilibrium_at
from tether_env.physics import bead, core
from tether_env.physics.model import pack_params
from tether_env.physics.params import TETHER_STRENGTH_N, FlexibleTetherParams, TetherModel, check_range
from tether_env.physics.state import N_STATE, PHI_DOT, THETA_P, THETA_T, R
from tether_env.physics.thrust import ThrustLaw


@dataclass(frozen=True)
class FlexibleEquilibrium:
    """A converged flexible equilibrium.

    Attributes
    ----------
    model, tether
        The rigid model's parameters (the bulge off) and the bead tether's.
    lam
        Attachment point lambda.
    y
        The bead state (:mod:`tether_env.physics.bead`) at ``phi = 0``, every point moving with the frame.
    thrust
        ``(T_x, T_y)``, N, in the probe's LVLH axes.
    omega
        The orbital rate, rad/s.
    tensions
        Each segment's tension, N, from the probe up.
    residual
        Max-norm of the scaled residual at the solution.
    rigid
        The rigid model's equilibrium at the same lambda, the start.
    """

    model: TetherModel
    tether: FlexibleTetherParams
    lam: float
    y: NDArray[np.float64]
    thrust: NDArray[np.float64]
    omega: float
    tensions: NDArray[np.float64]
    residual: float
    rigid: Equilibrium

    @property
    def altitude_m(self) -> float:
        """The probe c.m.'s altitude above the planet radius, m."""
        return float(np.hypot(self.y[bead.PX], self.y[bead.PY]) - self.model.mars.R_planet)

    @property
    def rigid_state(self) -> NDArray[np.float64]:
        """The rigid model's state that this equilibrium shows (the chord's angle as theta_t)."""
        return bead.to_rigid(self.y, pack_params(self.model), np.empty(N_STATE))

    @property
    def bow_m(self) -> float:
        """The largest distance of a bead from the chord between the attachment point and the orbiter, m."""
        return float(bead.bow(self.y, pack_params(self.model)))

    @property
    def departure_angle(self) -> float:
        """The first segment's angle from the probe's local vertical, rad (the rod's is theta_t)."""
        ax, ay, _, _ = bead.attachment(self.y, pack_params(self.model))
        d = self.y[bead.BEADS : bead.BEADS + 2] - (ax, ay)
        r = np.array([self.y[bead.PX], self.y[bead.PY]])
        return float(np.arctan2(r[0] * d[1] - r[1] * d[0], r @ d))

    @property
    def tension_margin(self) -> float:
        """Kevlar 49's breaking tension over the largest tension
        (:data:`tether_env.physics.params.TETHER_STRENGTH_N`)."""
        return float(TETHER_STRENGTH_N / self.tensions.max())


def _mesh(model: TetherModel, tether: FlexibleTetherParams) -> tuple[NDArray, NDArray]:
    lengths = tether.segment_lengths(model.system.l_t)
    return lengths, bead.bead_masses(lengths, model.system.eta, model.system.m_o)


def _rotating(y: NDArray, omega: float) -> None:
    """Give every point of ``y`` the velocity of the frame turning at ``omega`` (in place)."""
    n = bead.bead_count(y)
    v0 = bead.BEADS + 2 * n
    y[bead.PVX], y[bead.PVY] = -omega * y[bead.PY], omega * y[bead.PX]
    y[bead.PSI_DOT] = omega
    y[v0:] = (omega * _perp(y[bead.BEADS : v0].reshape(n, 2))).ravel()


def _state(z: NDArray, lam: float, p: NDArray, lengths: NDArray, ea: float) -> tuple[NDArray, float, NDArray]:
    """The state, omega and the thrust input of the unknowns ``z = [R_p, theta_p, omega, T_x, T_y, tensions,
    angles]``: segment ``j`` carries the tension ``z[5 + j]`` (it is stretched by that over ``EA``) and
    points at the inertial angle ``z[5 + N + j]``. Tensions rather than positions keep Newton's steps well
    scaled however stiff the tether."""
    n = lengths.size
    y = np.zeros(bead.state_size(n))
    y[bead.PX] = z[0]
    y[bead.PSI] = z[1]
    y[bead.LAM] = lam
    ax, ay, _, _ = bead.attachment(y, p)
    stretched = lengths * (1.0 + z[5 : 5 + n] / ea)
    angles = z[5 + n :]
    y[bead.BEADS : bead.BEADS + 2 * n : 2] = ax + np.cumsum(stretched * np.cos(angles))
    y[bead.BEADS + 1 : bead.BEADS + 2 * n : 2] = ay + np.cumsum(stretched * np.sin(angles))
    _rotating(y, z[2])
    return y, float(z[2]), np.array([0.0, z[3], z[4]])


def flexible_equilibrium(
    model: TetherModel, tether: FlexibleTetherParams, lam: float, tol: float | None = None
) -> FlexibleEquilibrium:
    """The flexible tether's equilibrium at attachment point ``lam`` (the bulge off, the thrust held).

    Parameters
    ----------
    model
        The rigid model's parameters: the planet, the probe and the tether's length, density and drag.
    tether
        The bead tether's stiffness, mesh and damping.
    lam
        Attachment point, in [-1, 1].
    tol
        The largest scaled residual accepted (forces over the probe's weight at 100 km); by default 1e-9 plus
        the floor that the positions' rounding puts on a stiff tether's forces, ``1e-12 EA`` over that weight.

    Raises
    ------
    EquilibriumError
        If the rigid model has no equilibrium there to start from, or Newton's method does not converge.
    """
    check_range("lambda", lam, -1.0, 1.0)
    model = model.replace(bulge_amplitude=0.0, thrust_law=ThrustLaw.HELD)
    rigid = equilibrium_at(model, lam)
    p = pack_params(model)
    lengths, masses = _mesh(model, tether)
    n = tether.n_segments
    mars, system = model.mars, model.system
    tension = core.derivatives(rigid.x, rigid.u, p, np.empty(N_STATE))
    weight = system.m_p * mars.mu / (mars.R_planet + 100e3) ** 2  # forces over the probe's weight
    x = rigid.x
    z0 = np.concatenate(
        [
            [x[R], x[THETA_P], x[PHI_DOT], *rigid.u[1:]],
            np.full(n, max(tension, 1.0)),
            np.full(n, x[THETA_T]),
        ]  # the rod's, at phi = 0
    )
    scale = np.concatenate([[1e3, 1.0, 1e-6, 100.0, 100.0], np.full(n, 100.0), np.full(n, 0.1)])
    # The solver's difference step must stretch a segment by more than the rounding of the beads' positions
    # of 3.4e6 m (a strain of about 1e-13): at least 1e-11 of strain, in the tension's scaled unit.
    step = max(1e-11 * tether.EA / 100.0, np.sqrt(np.finfo(float).eps))
    if tol is None:  # the kernel resolves a strain to about 1e-13 from those positions: EA * 1e-13 newtons
        tol = 1e-9 + 1e-12 * tether.EA / weight
    out = np.empty(bead.state_size(n))
    tensions = np.empty(n)
    total = system.m_p + masses.sum()
    v0 = bead.BEADS + 2 * n

    def residual(dz: NDArray) -> NDArray:
        y, omega, u = _state(z0 + dz * scale, lam, p, lengths, tether.EA)
        bead.derivatives(y, u, p, lengths, masses, tether.EA, tether.damping_time_s, out, tensions)
        w2 = omega * omega
        beads = y[bead.BEADS : v0].reshape(n, 2)
        # In the turning frame every point's acceleration is the centripetal one: a + omega^2 r = 0.
        bead_force = masses[:, None] * (out[v0:].reshape(n, 2) + w2 * beads)
        probe_force = system.m_p * (out[bead.PVX : bead.PVY + 1] + w2 * y[bead.PX : bead.PY + 1])
        r_cm = np.hypot(*(system.m_p * y[bead.PX : bead.PY + 1] + masses @ beads)) / total
        return np.concatenate(
            [
                bead_force.ravel() / weight,
                probe_force / weight,
                [out[bead.PSI_DOT] * system.I_p / (weight * system.r_cp)],
                [(np.hypot(*beads[-1]) - mars.R_planet - system.h_o) / 1e3],
                [w2 * r_cm**3 / mars.mu - 1.0],
            ]
        )

    options = {"xtol": 1e-13, "maxfev": 200 * z0.size, "eps": step**2}
    sol = root(residual, np.zeros(z0.size), method="hybr", options=options)
    worst = float(np.max(np.abs(residual(sol.x))))
    if not np.all(np.isfinite(sol.x)) or worst > tol:
        raise EquilibriumError(
            f"no flexible equilibrium found at l_t = {system.l_t / 1e3:g} km, lambda = {lam:g}, EA = {tether.EA:g} N, "
            f"{n} segments: Newton's method stopped with residual {worst:.2e} ({sol.message})"
        )
    y, omega, u = _state(z0 + sol.x * scale, lam, p, lengths, tether.EA)
    angles = (z0 + sol.x * scale)[5 + n :]
    if np.hypot(y[bead.PX], y[bead.PY]) <= mars.R_planet or np.any(np.abs(angles) >= np.pi / 2):
        raise EquilibriumError(
            f"no physical flexible equilibrium at l_t = {system.l_t / 1e3:g} km, lambda = {lam:g}, EA = "
            f"{tether.EA:g} N: Newton's method converged to the probe at altitude "
            f"{(np.hypot(y[bead.PX], y[bead.PY]) - mars.R_planet) / 1e3:.1f} km with segments at up to "
            f"{np.degrees(np.abs(angles).max()):.0f} deg from the vertical"
        )
    bead.derivatives(y, u, p, lengths, masses, tether.EA, tether.damping_time_s, out, tensions)
    return FlexibleEquilibrium(model, tether, float(lam), y, u[1:].copy(), omega, tensions.copy(), worst, rigid)


def _perp(v: NDArray) -> NDArray:
    """``z x v`` for rows ``v`` of (x, y) components."""
    return np.stack([-v[:, 1], v[:, 0]], axis=1)


def flexible_jacobian(eq: FlexibleEquilibrium) -> NDArray[np.float64]:
    """The bead model linearised about ``eq`` in the frame turning at ``eq.omega``: ``A`` of
    ``dz/dt = A z``, ``(4 N + 6, 4 N + 6)``, over the bead state without lambda (held), with the velocities
    and the probe's rate relative to the frame (m, m/s, rad, rad/s); central differences. The position step
    is a thousandth of the smallest static stretch, so a tether stiffer than about 1e8 N (a stretch of
    millimetres) is differenced near the rounding of the beads' positions and its modes lose accuracy."""
    p = pack_params(eq.model)
    lengths, masses = _mesh(eq.model, eq.tether)
    n = eq.tether.n_segments
    omega = eq.omega
    size = bead.state_size(n)
    position = np.array([bead.PX, bead.PY, *range(bead.BEADS, bead.BEADS + 2 * n)])
    velocity = np.array([bead.PVX, bead.PVY, *range(bead.BEADS + 2 * n, size)])
    keep = np.array([i for i in range(size) if i != bead.LAM])
    u = np.array([0.0, *eq.thrust])
    out = np.empty(size)
    tensions = np.empty(n)

    def field(relative: NDArray) -> NDArray:
        # At t = 0 the turning frame coincides with the inertial one: r' = r, v' = v - omega z x r.
        y = eq.y.copy()
        y[keep] = relative
        r = y[position].reshape(-1, 2)
        v_rel = y[velocity].reshape(-1, 2)
        inertial = y.copy()
        inertial[velocity] = (v_rel + omega * _perp(r)).ravel()
        inertial[bead.PSI_DOT] += omega
        bead.derivatives(inertial, u, p, lengths, masses, eq.tether.EA, eq.tether.damping_time_s, out, tensions)
        d = np.zeros(size)
        d[position] = v_rel.ravel()
        d[velocity] = (out[velocity].reshape(-1, 2) - 2.0 * omega * _perp(v_rel) + omega**2 * r).ravel()
        d[bead.PSI] = y[bead.PSI_DOT]
        d[bead.PSI_DOT] = out[bead.PSI_DOT]
        return d[keep]

    still = eq.y.copy()
    still[velocity] = 0.0
    still[bead.PSI_DOT] = 0.0
    z0 = still[keep]
    steps = np.full(size, 1e-5)  # m/s
    # A position step well inside every segment's static stretch, so that none goes slack in the difference
    # (the tension-only kink), and above the rounding of positions of 3.4e6 m (about 1e-9 m).
    stretch = float(np.min(eq.tensions * lengths / eq.tether.EA))
    steps[position] = min(1e-2, 1e-3 * stretch)  # m
    steps[bead.PSI] = 1e-7  # rad
    steps[bead.PSI_DOT] = 1e-8  # rad/s
    steps = steps[keep]
    jac = np.empty((z0.size, z0.size))
    for j in range(z0.size):
        up, down = z0.copy(), z0.copy()
        up[j] += steps[j]
        down[j] -= steps[j]
        jac[:, j] = (field(up) - field(down)) / (2.0 * steps[j])
    return jac


def flexible_modes(eq: FlexibleEquilibrium, jacobian: NDArray | None = None) -> NDArray[np.complex128]:
    """The eigenvalues (1/s) of :func:`flexible_jacobian` (or of ``jacobian``, that matrix computed already),
    sorted by their imaginary part's size."""
    values = np.linalg.eigvals(flexible_jacobian(eq) if jacobian is None else jacobian)
    return values[np.argsort(np.abs(values.imag) + 1e-12 * np.abs(values.real))]


def displaced(
    eq: FlexibleEquilibrium, offset_m: float, d_theta_t: float = 0.0, d_theta_p: float = 0.0, d_rate: float = 0.0
) -> NDArray[np.float64]:
    """A start near ``eq`` as the rigid model's episodes start
    (:meth:`tether_env.envs.atmotether.AtmoTetherTask.start`): the whole configuration moved ``offset_m`` up
    along the probe's vertical, the tether's shape turned by ``d_theta_t`` about the attachment point, the
    probe's attitude changed by ``d_theta_p`` (rad) and its rate by ``d_rate`` (rad/s); every point moving
    with the frame turning at the equilibrium's rate, as the rigid start keeps ``phidot``. A new bead state
    at ``phi = 0``."""
    p = pack_params(eq.model)
    n = eq.tether.n_segments
    y = eq.y.copy()
    ax, ay, _, _ = bead.attachment(y, p)
    beads = y[bead.BEADS : bead.BEADS + 2 * n].reshape(n, 2) - (ax, ay)
    c, s = np.cos(d_theta_t), np.sin(d_theta_t)
    beads = beads @ np.array([[c, s], [-s, c]])  # each row turned by d_theta_t
    y[bead.PX] += offset_m  # the probe at phi = 0: its vertical is x
    y[bead.PSI] += d_theta_p
    ax, ay, _, _ = bead.attachment(y, p)
    y[bead.BEADS : bead.BEADS + 2 * n] = (beads + np.array([ax, ay])).ravel()
    _rotating(y, eq.omega)
    y[bead.PSI_DOT] += d_rate
    return y


def flexible_plate_mode(eq: FlexibleEquilibrium, jacobian: NDArray | None = None) -> complex:
    """The plate's mode of :func:`flexible_jacobian` (or of ``jacobian``, that matrix computed already): the
    eigenvalue (upper half-plane) in which the probe's attitude and rate take the largest part, by
    participation factors ``|v_ki w_ik|`` (right and left eigenvectors; invariant to the states' scaling), as
    :mod:`tether_env.analysis.modes` labels the rod's."""
    matrix = flexible_jacobian(eq) if jacobian is None else jacobian
    values, left, right = scipy.linalg.eig(matrix, left=True, right=True)
    keep = [i for i in range(bead.state_size(eq.tether.n_segments)) if i != bead.LAM]
    rows = [keep.index(bead.PSI), keep.index(bead.PSI_DOT)]
    participation = np.abs(right * left.conj())
    participation /= participation.sum(axis=0)
    share = participation[rows].sum(axis=0) * (values.imag >= 0)
    return complex(values[np.argmax(share)])
