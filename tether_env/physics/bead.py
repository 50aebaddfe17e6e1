"""The flexible tether: a lumped-mass (bead) model, the truth model beside the rigid rod of :mod:`.core`.

The paper's rod is replaced by ``N`` tension-only segments joining ``N`` beads, the last of which is the
orbiter; the probe stays a rigid body. Everything is in the planet-centred inertial frame of the orbit plane
(``z`` the orbit normal), so gravity is the only field and nothing rotates. The atmosphere, the bulge, the
probe's aerodynamics, the tether's normal drag and the thrust laws are :mod:`.core`'s functions, the same
formula for both plants.

State ``y`` (float64, length ``7 + 4 N``):

| index              | symbol          | meaning                                                      | unit  |
|--------------------|-----------------|--------------------------------------------------------------|-------|
| PX, PY             | r_p             | probe c.m. position                                          | m     |
| PVX, PVY           | v_p             | probe c.m. velocity                                          | m/s   |
| PSI                | psi             | probe attitude, absolute: ``phi + theta_p``                  | rad   |
| PSI_DOT            | psidot          | probe rate, absolute: ``phidot + thetadot_p``                | rad/s |
| LAM                | lambda          | the attachment point, which moves at the commanded rate      | -     |
| BEADS + 2 i, + 1   | r_i             | bead i's position, i = 0 .. N - 1 (bead N - 1: the orbiter)  | m     |
| BEADS + 2 N + 2 i  | v_i             | bead i's velocity                                            | m/s   |

Input ``u = [lambda_rate, T_x, T_y]``: the attachment point's rate (1/s) and the commanded thrust at the
orbiter in the probe's LVLH axes (N), as the rigid model's ``u`` with the attachment point's rate in place
of its value: the attachment point slides, and its motion ``lambda_rate r_cp e_cp`` enters the first segment.

Forces and masses:

* the probe: gravity, sphere drag and plate force as in :mod:`.core`; the first segment's tension and half
  its drag at the attachment point ``A = r_p + lambda r_cp e_cp`` (a force and a moment about the c.m.),
  ``e_cp = (sin psi, -cos psi)``, the plate normal ``n = z x e_cp = (cos psi, sin psi)``;
* a segment of unstretched length ``l_j`` pulls its two ends together with the tension
  ``T = EA (strain + tau strain_rate)`` while it is stretched, and with nothing while it is not: the damping
  acts only on a taut segment (a slack one is a loose string: no force of either sign), and the tension is
  never negative;
* its drag is :func:`.core.normal_drag` on its midpoint's air velocity (relative to the atmosphere that
  co-rotates at ``Omega_P``) and its stretched length, at its midpoint's density and the bulge at the probe's
  longitude (the rigid model's reading), half to each end;
* the beads carry the tether's mass lumped: bead ``i`` half of each segment beside it, except that the first
  bead also takes the half of the first segment that would sit at the attachment point (the probe's mass
  stays the paper's), and the orbiter is the last bead with its own mass;
* point gravity on every bead; the thrust at the orbiter in the probe's LVLH axes, by the thrust law
  (:func:`.core.thrust_at`; the station-keeping law is not built for this plant).

All functions are ``numba.njit``; the mesh (the segments' lengths and the beads' masses) arrives as arrays,
the rigid model's packed parameters ``p`` as they are.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from tether_env.physics.core import (
    P_C_DT,
    P_D,
    P_I_P,
    P_M_P,
    P_MU,
    P_OMEGA_P,
    P_R_CP,
    P_RHO0,
    altitude_decay,
    bulge_factor,
    density,
    normal_drag,
    probe_aerodynamics,
    thrust_at,
)
from tether_env.physics.state import (
    LAMBDA,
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

PX, PY, PVX, PVY, PSI, PSI_DOT, LAM = range(7)
#: Where the beads' positions start; their velocities follow at ``BEADS + 2 N``.
BEADS = 7
#: The input: the attachment point's rate, then the thrust as in the rigid model's input.
LAMBDA_RATE = LAMBDA


def state_size(n_beads: int) -> int:
    """The length of the state with ``n_beads`` beads."""
    return BEADS + 4 * n_beads


@njit(cache=True)
def bead_count(y):
    """The number of beads of the state ``y``."""
    return (y.shape[0] - BEADS) // 4


@njit(cache=True)
def attachment(y, p):
    """The attachment point's position and velocity, ``(ax, ay, vax, vay)`` (m, m/s), with the state's
    lambda held (its rate is the input's: :func:`derivatives` adds it)."""
    s = np.sin(y[PSI])
    c = np.cos(y[PSI])
    a = y[LAM] * p[P_R_CP]
    return y[PX] + a * s, y[PY] - a * c, y[PVX] + y[PSI_DOT] * a * c, y[PVY] + y[PSI_DOT] * a * s


@njit(cache=True)
def _node(y, j, n, ax, ay, vax, vay):
    """Node ``j`` of the tether: the attachment point for ``j = 0``, bead ``j - 1`` after it."""
    if j == 0:
        return ax, ay, vax, vay
    i = BEADS + 2 * (j - 1)
    return y[i], y[i + 1], y[i + 2 * n], y[i + 1 + 2 * n]


@njit(cache=True)
def derivatives(y, u, p, lengths, masses, ea, tau, out, tension):
    """``dy/dt`` into ``out`` and each segment's tension (N, from the probe up) into ``tension``.

    Parameters
    ----------
    y
        The state (``7 + 4 N``,).
    u
        ``[lambda_rate, T_x, T_y]``.
    p
        The rigid model's packed parameters (:func:`tether_env.physics.model.pack_params`).
    lengths, masses
        The segments' unstretched lengths (m) and the beads' masses (kg), ``(N,)`` each
        (:func:`mesh`).
    ea, tau
        The axial stiffness (N) and the strain-rate damping's time (s).
    out, tension
        Receive ``dy/dt`` (``7 + 4 N``,) and the tensions (``N``,).
    """
    n = lengths.shape[0]
    v0 = BEADS + 2 * n
    s = np.sin(y[PSI])
    c = np.cos(y[PSI])
    r_cp = p[P_R_CP]
    rate = u[LAMBDA_RATE]
    ax, ay, vax, vay = attachment(y, p)
    vax += rate * r_cp * s  # the attachment point slides along e_cp
    vay -= rate * r_cp * c
    rp = np.sqrt(y[PX] * y[PX] + y[PY] * y[PY])
    phi = np.arctan2(y[PY], y[PX])
    mu = p[P_MU]
    om = p[P_OMEGA_P]
    air = p[P_RHO0] > 0.0
    k = 0.5 * p[P_C_DT] * p[P_D]
    bulge = bulge_factor(phi, p)

    # Bead forces accumulate in the acceleration slots; gravity first.
    for i in range(n):
        x = y[BEADS + 2 * i]
        z = y[BEADS + 2 * i + 1]
        r2 = x * x + z * z
        g = -mu / (r2 * np.sqrt(r2))
        out[BEADS + 2 * i] = y[v0 + 2 * i]
        out[BEADS + 2 * i + 1] = y[v0 + 2 * i + 1]
        out[v0 + 2 * i] = g * x * masses[i]
        out[v0 + 2 * i + 1] = g * z * masses[i]
    fax = 0.0  # the tether's force on the probe at A
    fay = 0.0
    for j in range(n):
        x0, z0, vx0, vz0 = _node(y, j, n, ax, ay, vax, vay)
        x1, z1, vx1, vz1 = _node(y, j + 1, n, ax, ay, vax, vay)
        dx = x1 - x0
        dz = z1 - z0
        length = np.sqrt(dx * dx + dz * dz)
        ex = dx / length
        ez = dz / length
        strain = length / lengths[j] - 1.0
        t = 0.0
        if strain > 0.0:
            strain_rate = ((vx1 - vx0) * ex + (vz1 - vz0) * ez) / lengths[j]
            t = max(ea * (strain + tau * strain_rate), 0.0)
        tension[j] = t
        fx0 = t * ex  # on node j; node j + 1 gets its opposite
        fz0 = t * ez
        if air:
            mx = 0.5 * (x0 + x1)
            mz = 0.5 * (z0 + z1)
            wx = 0.5 * (vx0 + vx1) + om * mz  # the air velocity: v - Omega_P z x r
            wz = 0.5 * (vz0 + vz1) - om * mx
            rho = p[P_RHO0] * bulge * altitude_decay(np.sqrt(mx * mx + mz * mz), p)
            dfx, dfz = normal_drag(wx, wz, ex, ez, k * rho * length)
            fx0 += 0.5 * dfx
            fz0 += 0.5 * dfz
            out[v0 + 2 * j] += 0.5 * dfx
            out[v0 + 2 * j + 1] += 0.5 * dfz
        out[v0 + 2 * j] -= t * ex
        out[v0 + 2 * j + 1] -= t * ez
        if j == 0:
            fax = fx0
            fay = fz0
        else:
            out[v0 + 2 * (j - 1)] += fx0
            out[v0 + 2 * (j - 1) + 1] += fz0
    # The thrust at the orbiter, in the probe's LVLH axes.
    t_x, t_y = thrust_at(u[THRUST_X], u[THRUST_Y], phi, p)
    cf = y[PX] / rp
    sf = y[PY] / rp
    out[v0 + 2 * (n - 1)] += t_x * cf - t_y * sf
    out[v0 + 2 * (n - 1) + 1] += t_x * sf + t_y * cf
    for i in range(n):
        out[v0 + 2 * i] /= masses[i]
        out[v0 + 2 * i + 1] /= masses[i]

    # The probe: gravity, aerodynamics, and the tether at A.
    m_p = p[P_M_P]
    g = -mu * m_p / (rp * rp * rp)
    fx = g * y[PX] + fax
    fz = g * y[PY] + fay
    a = y[LAM] * r_cp
    moment = a * (s * fay + c * fax)  # (a e_cp) x F_A
    if air:
        vx = y[PVX] + om * y[PY]
        vz = y[PVY] - om * y[PX]
        fsx, fsz, fcx, fcz = probe_aerodynamics(density(rp, phi, p), vx, vz, c, s, p)
        fx += fsx + fcx
        fz += fsz + fcz
        moment += r_cp * (s * fcz + c * fcx)
    out[PX] = y[PVX]
    out[PY] = y[PVY]
    out[PVX] = fx / m_p
    out[PVY] = fz / m_p
    out[PSI] = y[PSI_DOT]
    out[PSI_DOT] = moment / p[P_I_P]
    out[LAM] = rate


@njit(cache=True)
def rk4_inplace(y, u, p, lengths, masses, ea, tau, dt, n_steps, work, tension):
    """``n_steps`` classical RK4 steps of ``dt`` seconds on ``y`` in place, the input held; ``work`` is a
    ``(5, len(y))`` scratch array. The segments' tensions at the final state go into ``tension``."""
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    m = y.shape[0]
    for _ in range(n_steps):
        derivatives(y, u, p, lengths, masses, ea, tau, k1, tension)
        for i in range(m):
            tmp[i] = y[i] + 0.5 * dt * k1[i]
        derivatives(tmp, u, p, lengths, masses, ea, tau, k2, tension)
        for i in range(m):
            tmp[i] = y[i] + 0.5 * dt * k2[i]
        derivatives(tmp, u, p, lengths, masses, ea, tau, k3, tension)
        for i in range(m):
            tmp[i] = y[i] + dt * k3[i]
        derivatives(tmp, u, p, lengths, masses, ea, tau, k4, tension)
        for i in range(m):
            y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    derivatives(y, u, p, lengths, masses, ea, tau, k1, tension)


@njit(cache=True, parallel=True)
def rk4_batch(Y, U, P, lengths, masses, ea, tau, dt, n_steps, work, tension):
    """:func:`rk4_inplace` for a batch, rows in parallel: states ``Y`` (B, 7 + 4 N) in place, inputs ``U``
    (B, 3), packed parameters ``P`` (B, n_p), one mesh for all, scratch ``work`` (B, 5, 7 + 4 N), tensions
    into ``tension`` (B, N)."""
    for b in prange(Y.shape[0]):
        rk4_inplace(Y[b], U[b], P[b], lengths, masses, ea, tau, dt, n_steps, work[b], tension[b])


@njit(cache=True)
def invariants(y, p, lengths, masses, ea):
    """Total energy (J: kinetic, gravity and the segments' strain energy) and angular momentum about the
    planet centre (kg m^2/s); both conserved without air, thrust, damping or a moving attachment point."""
    n = lengths.shape[0]
    v0 = BEADS + 2 * n
    mu = p[P_MU]
    m_p = p[P_M_P]
    w = y[PSI_DOT]
    energy = 0.5 * m_p * (y[PVX] ** 2 + y[PVY] ** 2) + 0.5 * p[P_I_P] * w * w
    energy -= mu * m_p / np.sqrt(y[PX] ** 2 + y[PY] ** 2)
    momentum = m_p * (y[PX] * y[PVY] - y[PY] * y[PVX]) + p[P_I_P] * w
    for i in range(n):
        x = y[BEADS + 2 * i]
        z = y[BEADS + 2 * i + 1]
        vx = y[v0 + 2 * i]
        vz = y[v0 + 2 * i + 1]
        energy += 0.5 * masses[i] * (vx * vx + vz * vz) - mu * masses[i] / np.sqrt(x * x + z * z)
        momentum += masses[i] * (x * vz - z * vx)
    ax, ay, vax, vay = attachment(y, p)
    for j in range(n):
        x0, z0, _, _ = _node(y, j, n, ax, ay, vax, vay)
        x1, z1, _, _ = _node(y, j + 1, n, ax, ay, vax, vay)
        strain = np.sqrt((x1 - x0) ** 2 + (z1 - z0) ** 2) / lengths[j] - 1.0
        if strain > 0.0:
            energy += 0.5 * ea * strain * strain * lengths[j]
    return energy, momentum


@njit(cache=True)
def from_rigid(x, lam, p, lengths, strains, out):
    """The bead state (into ``out``) of the rigid model's state ``x`` (8,) with the attachment point at
    ``lam``: the beads on the straight tether from the attachment point, segment ``j`` stretched by
    ``strains[j]``, every point moving as the rod's; the probe as the rigid probe."""
    n = lengths.shape[0]
    v0 = BEADS + 2 * n
    phi = x[PHI]
    cf = np.cos(phi)
    sf = np.sin(phi)
    out[PX] = x[R] * cf
    out[PY] = x[R] * sf
    out[PVX] = x[R_DOT] * cf - x[R] * x[PHI_DOT] * sf
    out[PVY] = x[R_DOT] * sf + x[R] * x[PHI_DOT] * cf
    out[PSI] = phi + x[THETA_P]
    out[PSI_DOT] = x[PHI_DOT] + x[THETA_P_DOT]
    out[LAM] = lam
    ax, ay, vax, vay = attachment(out, p)
    angle = phi + x[THETA_T]
    bx = np.cos(angle)
    by = np.sin(angle)
    w = x[PHI_DOT] + x[THETA_T_DOT]
    xi = 0.0
    for i in range(n):
        xi += lengths[i] * (1.0 + strains[i])
        out[BEADS + 2 * i] = ax + xi * bx
        out[BEADS + 2 * i + 1] = ay + xi * by
        out[v0 + 2 * i] = vax - w * xi * by
        out[v0 + 2 * i + 1] = vay + w * xi * bx


@njit(cache=True)
def to_rigid(y, p, out):
    """The rigid model's state (into ``out``, (8,)) that the bead state ``y`` shows: the probe's as it is,
    and the tether angle and rate of the chord from the attachment point to the orbiter (what a rigid-model
    controller reads). ``phi`` is in (-pi, pi] and ``theta_p`` is wrapped to it."""
    n = bead_count(y)
    rp2 = y[PX] * y[PX] + y[PY] * y[PY]
    rp = np.sqrt(rp2)
    phi = np.arctan2(y[PY], y[PX])
    phidot = (y[PX] * y[PVY] - y[PY] * y[PVX]) / rp2
    out[R] = rp
    out[PHI] = phi
    out[R_DOT] = (y[PX] * y[PVX] + y[PY] * y[PVY]) / rp
    out[PHI_DOT] = phidot
    out[THETA_P] = np.arctan2(np.sin(y[PSI] - phi), np.cos(y[PSI] - phi))
    out[THETA_P_DOT] = y[PSI_DOT] - phidot
    ax, ay, vax, vay = attachment(y, p)
    i = BEADS + 2 * (n - 1)
    dx = y[i] - ax
    dz = y[i + 1] - ay
    dvx = y[i + 2 * n] - vax
    dvz = y[i + 1 + 2 * n] - vay
    chord = np.arctan2(dz, dx)
    out[THETA_T] = np.arctan2(np.sin(chord - phi), np.cos(chord - phi))
    out[THETA_T_DOT] = (dx * dvz - dz * dvx) / (dx * dx + dz * dz) - phidot
    return out


def bead_masses(lengths: np.ndarray, eta: float, m_o: float) -> np.ndarray:
    """The beads' masses (kg, ``(N,)``) for segments of ``lengths`` (m, from the probe up) of a tether of
    linear density ``eta`` (kg/m) carrying the orbiter of mass ``m_o`` (kg): bead ``i`` takes half of each
    segment beside it, the first bead also the half at the attachment point, the orbiter (the last bead)
    its own mass besides. They sum to ``eta * sum(lengths) + m_o``."""
    lengths = np.asarray(lengths, dtype=np.float64)
    masses = 0.5 * eta * lengths
    masses[:-1] += 0.5 * eta * lengths[1:]
    masses[0] += 0.5 * eta * lengths[0]
    masses[-1] += m_o
    return masses


@njit(cache=True)
def bow(y, p):
    """The largest distance of a bead from the chord between the attachment point and the orbiter, m."""
    n = bead_count(y)
    ax, ay, _, _ = attachment(y, p)
    cx = y[BEADS + 2 * (n - 1)] - ax
    cy = y[BEADS + 2 * (n - 1) + 1] - ay
    chord = np.sqrt(cx * cx + cy * cy)
    largest = 0.0
    for i in range(n - 1):
        d = abs((y[BEADS + 2 * i] - ax) * cy - (y[BEADS + 2 * i + 1] - ay) * cx) / chord
        largest = max(largest, d)
    return largest


@njit(cache=True)
def bows(Y, P, out):
    """:func:`bow` of every row of a batch ``Y`` (B, 7 + 4 N) with parameters ``P`` into ``out`` (B,)."""
    for b in range(Y.shape[0]):
        out[b] = bow(Y[b], P[b])
