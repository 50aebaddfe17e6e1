"""The flexible (bead) tether, tether_env.physics.bead: invariants, convergence, its stiff limit against the
rigid rod, the slack rule, the mesh and the conversions to and from the rigid model's state."""

import numpy as np
import pytest

from tether_env.analysis.equilibrium import equilibrium_at
from tether_env.physics import bead, core
from tether_env.physics.model import pack_params
from tether_env.physics.params import FlexibleTetherParams, TetherModel
from tether_env.physics.state import PHI, THETA_P, THETA_T, R

MODEL = TetherModel()


def _setup(model, tether, lam=0.5, strain=None, perturb=None):
    """The bead state on the rigid model's equilibrium (perturbed by ``perturb``: {index: offset}), its mesh,
    packed parameters and the equilibrium (of the model with its atmosphere, or of the paper's model if it
    has none)."""
    try:
        eq = equilibrium_at(model.replace(atmosphere=True), lam)
    except ValueError:
        eq = equilibrium_at(MODEL, lam)
    p = pack_params(model)
    lengths = tether.segment_lengths(model.system.l_t)
    masses = bead.bead_masses(lengths, model.system.eta, model.system.m_o)
    x = eq.x.copy()
    for index, offset in (perturb or {}).items():
        x[index] += offset
    if strain is None:
        strain = core.derivatives(eq.x, eq.u, pack_params(model.replace(atmosphere=True)), np.empty(8)) / tether.EA
    y = np.empty(bead.state_size(tether.n_segments))
    bead.from_rigid(x, lam, p, lengths, np.full(tether.n_segments, strain), y)
    return y, p, lengths, masses, eq


def _run(y, u, p, lengths, masses, tether, dt, seconds, every=None):
    """Integrate in place; the states every ``every`` seconds."""
    work = np.empty((5, y.size))
    tension = np.empty(lengths.size)
    every = every or seconds
    states = []
    for _ in range(round(seconds / every)):
        bead.rk4_inplace(
            y, u, p, lengths, masses, tether.EA, tether.damping_time_s, dt, round(every / dt), work, tension
        )
        states.append(y.copy())
    return states, tension


def test_vacuum_conserves_energy_and_angular_momentum():
    tether = FlexibleTetherParams(n_segments=10, damping_time_s=0.0)
    model = MODEL.replace(atmosphere=False)
    y, p, lengths, masses, _ = _setup(model, tether, strain=0.01, perturb={THETA_T: 0.1, THETA_P: 0.05})
    e0, h0 = bead.invariants(y, p, lengths, masses, tether.EA)
    states, _ = _run(y, np.zeros(3), p, lengths, masses, tether, dt=0.02, seconds=600.0, every=30.0)
    for state in states:
        e, h = bead.invariants(state, p, lengths, masses, tether.EA)
        assert abs(e - e0) < 1e-9 * abs(e0)  # RK4's 1.5 J at 0.02 s (0.2 J at 0.01 s), of 1e10
        assert abs(h - h0) < 1e-13 * abs(h0)  # rounding
    assert abs(bead.to_rigid(states[-1], p, np.empty(8))[THETA_T] - 0.62) > 0.01  # it did move


def test_damping_only_dissipates_and_keeps_the_angular_momentum():
    tether = FlexibleTetherParams(n_segments=10, damping_time_s=0.5)
    model = MODEL.replace(atmosphere=False)
    y, p, lengths, masses, _ = _setup(model, tether, strain=0.02, perturb={THETA_T: 0.1})
    e0, h0 = bead.invariants(y, p, lengths, masses, tether.EA)
    energies = [e0]
    for state in _run(y, np.zeros(3), p, lengths, masses, tether, dt=0.02, seconds=300.0, every=5.0)[0]:
        e, h = bead.invariants(state, p, lengths, masses, tether.EA)
        energies.append(e)
        assert abs(h - h0) < 1e-13 * abs(h0)
    assert np.all(np.diff(energies) <= 1e-9 * abs(e0))
    assert energies[0] - energies[-1] > 1e3  # it dissipates joules, not rounding


def test_rk4_converges_at_fourth_order():
    tether = FlexibleTetherParams(n_segments=6, damping_time_s=0.05)
    y0, p, lengths, masses, eq = _setup(MODEL, tether, perturb={R: 500.0, THETA_T: 0.05})
    u = np.array([0.02, eq.u[1], eq.u[2]])  # the attachment point moving too
    finals = {}
    for dt in (0.1, 0.05, 0.0125):
        y = y0.copy()
        _run(y, u, p, lengths, masses, tether, dt=dt, seconds=20.0)
        finals[dt] = y
    scale = np.abs(finals[0.0125]) + 1.0
    coarse = np.max(np.abs(finals[0.1] - finals[0.0125]) / scale)
    fine = np.max(np.abs(finals[0.05] - finals[0.0125]) / scale)
    assert 12.0 < coarse / fine * (1 - 1 / 16) / (1 - 1 / 256) < 20.0  # 16 for fourth order


def test_a_stiff_tether_without_its_drag_is_the_rigid_rod():
    # The rod and a string differ only where a distributed load bows the string: without the tether's
    # drag, a stiff string follows the rod (the probe's aerodynamics and the thrust kept).
    model = MODEL.replace(C_Dt=0.0)
    tether = FlexibleTetherParams(EA=1e9, n_segments=20, damping_time_s=0.01, bottom_segment_m=300e3)
    y, p, lengths, masses, eq = _setup(model, tether, perturb={R: 1000.0})
    x = eq.x.copy()
    x[R] += 1000.0
    u = np.array([0.0, eq.u[1], eq.u[2]])
    work = np.empty((5, 8))
    shown = np.empty(8)
    moved = 0.0
    for state in _run(y, u, p, lengths, masses, tether, dt=0.004, seconds=600.0, every=20.0)[0]:
        core.rk4_inplace(x, eq.u, p, 0.02, 1000, work)
        bead.to_rigid(state, p, shown)
        assert abs(shown[R] - x[R]) < 50.0  # m, on a motion of hundreds
        assert abs(shown[THETA_T] - x[THETA_T]) < 1e-3
        moved = max(moved, abs(x[R] - eq.x[R] - 1000.0))
    assert moved > 300.0


def test_a_slack_segment_pulls_with_nothing_and_the_tension_is_never_negative():
    tether = FlexibleTetherParams(n_segments=4, damping_time_s=1.0)
    y, p, lengths, masses, _ = _setup(MODEL, tether)
    tension = np.empty(4)
    out = np.empty(y.size)
    v0 = bead.BEADS + 8
    y[bead.BEADS + 2] -= 0.9 * (y[bead.BEADS + 2] - y[bead.BEADS])  # bead 1 pulled back towards bead 0
    y[bead.BEADS + 3] -= 0.9 * (y[bead.BEADS + 3] - y[bead.BEADS + 1])
    bead.derivatives(y, np.zeros(3), p, lengths, masses, tether.EA, tether.damping_time_s, out, tension)
    assert tension[1] == 0.0 and tension[0] > 0.0
    y, *_ = _setup(MODEL, tether, strain=1e-4)
    y[v0 + 2 : v0 + 4] -= 5.0 * (y[v0 + 2 : v0 + 4] - y[v0 : v0 + 2]) + 1.0  # closing fast: damping > strain
    bead.derivatives(y, np.zeros(3), p, lengths, masses, tether.EA, tether.damping_time_s, out, tension)
    assert np.all(tension >= 0.0)


def test_the_batch_is_the_single_step_row_by_row():
    tether = FlexibleTetherParams(n_segments=5)
    y, p, lengths, masses, eq = _setup(MODEL, tether)
    Y = np.stack([y, y, y])
    Y[1, bead.PSI] += 0.01
    Y[2, bead.PVX] += 1.0
    U = np.array([[0.0, *eq.u[1:]], [0.01, *eq.u[1:]], [-0.01, *eq.u[1:]]])
    P = np.stack([p] * 3)
    expected = Y.copy()
    tension = np.empty((3, 5))
    for b in range(3):
        bead.rk4_inplace(
            expected[b], U[b], p, lengths, masses, tether.EA, 0.1, 0.02, 50, np.empty((5, y.size)), tension[b]
        )
    bead.rk4_batch(Y, U, P, lengths, masses, tether.EA, 0.1, 0.02, 50, np.empty((3, 5, y.size)), tension)
    np.testing.assert_array_equal(Y, expected)


def test_the_rigid_state_round_trips_and_the_attachment_point_slides():
    tether = FlexibleTetherParams(n_segments=8)
    x = equilibrium_at(MODEL, 0.3).x.copy()
    x[PHI] = 2.5
    x[THETA_T] += 0.02
    x[5] = 1e-4  # thetadot_t
    x[6] = -2e-3  # thetadot_p
    p = pack_params(MODEL)
    lengths = tether.segment_lengths(MODEL.system.l_t)
    y = np.empty(bead.state_size(8))
    bead.from_rigid(x, 0.3, p, lengths, np.zeros(8), y)
    np.testing.assert_allclose(bead.to_rigid(y, p, np.empty(8)), x, rtol=1e-12, atol=1e-12)
    out = np.empty(y.size)
    bead.derivatives(y, np.array([0.1, 0.0, 0.0]), p, lengths, np.ones(8), tether.EA, 0.0, out, np.empty(8))
    assert out[bead.LAM] == 0.1


def test_the_mesh_is_graded_from_the_probe_and_keeps_the_mass():
    tether = FlexibleTetherParams(n_segments=20, bottom_segment_m=1000.0)
    lengths = tether.segment_lengths(300e3)
    assert lengths.sum() == pytest.approx(300e3, rel=1e-12)
    assert lengths[0] == pytest.approx(1000.0, rel=1e-9) and np.all(np.diff(lengths) > 0)
    np.testing.assert_allclose(FlexibleTetherParams(n_segments=10, bottom_segment_m=50e3).segment_lengths(300e3), 30e3)
    masses = bead.bead_masses(lengths, 0.3e-3, 1000.0)
    assert masses.sum() == pytest.approx(0.3e-3 * 300e3 + 1000.0, rel=1e-12)
    assert masses[0] == pytest.approx(0.3e-3 * (lengths[0] + 0.5 * lengths[1]))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"EA": 0.0}, r"EA = 0.0 is outside the allowed range \[1000, 1e\+11\]"),
        ({"n_segments": 2.5}, r"n_segments = 2.5 must be an integer in \[1, 200\]"),
        ({"n_segments": 0}, r"n_segments = 0 must be an integer in \[1, 200\]"),
        ({"damping_time_s": -1.0}, r"damping_time_s = -1.0 is outside"),
        ({"bottom_segment_m": float("nan")}, r"bottom_segment_m = nan is outside"),
    ],
)
def test_bad_parameters_name_themselves(changes, message):
    with pytest.raises(ValueError, match=message):
        FlexibleTetherParams(**changes)


def test_the_drag_on_a_straight_tether_is_the_rigid_models_exact_integral():
    # A straight, unstretched tether moving as the rod: its beads' drag summed is the rod's exact
    # normal-drag integral (core's quadrature), force and moment about the attachment point.
    model = MODEL.replace(tether_drag="exact", A_p=0.0, A_s=0.0)
    tether = FlexibleTetherParams(n_segments=60, bottom_segment_m=500.0)
    eq = equilibrium_at(MODEL, 0.5)
    x = eq.x.copy()
    x[5] = 2e-4  # thetadot_t: a swinging tether, so the drag is not only along-track
    y, p, lengths, masses, _ = _setup(model, tether, strain=0.0, perturb={5: 2e-4})
    out = np.empty(y.size)
    bead.derivatives(y, np.zeros(3), p, lengths, masses, tether.EA, 0.0, out, np.empty(60))
    n, v0 = 60, bead.BEADS + 120
    ax, ay, _, _ = bead.attachment(y, p)
    force = np.zeros(2)
    moment = 0.0
    # Each point: where gravity acts, where the rest acts, its mass and acceleration. The probe's drag
    # share acts at the attachment point.
    points = [((y[bead.PX], y[bead.PY]), (ax, ay), p[core.P_M_P], (out[bead.PVX], out[bead.PVY]))]
    for i in range(n):
        r = (y[bead.BEADS + 2 * i], y[bead.BEADS + 2 * i + 1])
        points.append((r, r, masses[i], (out[v0 + 2 * i], out[v0 + 2 * i + 1])))
    for (gx, gy), (qx, qy), m, (accx, accy) in points:
        r3 = np.hypot(gx, gy) ** 3
        f = m * np.array([accx + p[core.P_MU] * gx / r3, accy + p[core.P_MU] * gy / r3])  # all but gravity
        force += f
        moment += (qx - ax) * f[1] - (qy - ay) * f[0]
    pos, vel = np.empty((6, 2)), np.empty((6, 2))
    core.kinematics(x, 0.5, p, pos, vel, np.empty((6, 2, 4)), np.empty((6, 2)))
    fx, fy, mz = core.tether_drag(x, pos, vel, p)
    c, s = np.cos(x[PHI]), np.sin(x[PHI])  # the rigid model's LVLH at phi, into the inertial frame
    expected = np.array([c * fx - s * fy, s * fx + c * fy])
    np.testing.assert_allclose(force, expected, rtol=2e-3)
    assert moment == pytest.approx(mz, rel=2e-3)


def test_the_sliding_attachment_point_stretches_the_first_segment_at_its_rate():
    tether = FlexibleTetherParams(n_segments=4, damping_time_s=2.0)
    y, p, lengths, masses, _ = _setup(MODEL, tether)
    out = np.empty(y.size)
    still, sliding = np.empty(4), np.empty(4)
    rate = 0.1
    bead.derivatives(y, np.zeros(3), p, lengths, masses, tether.EA, 2.0, out, still)
    bead.derivatives(y, np.array([rate, 0.0, 0.0]), p, lengths, masses, tether.EA, 2.0, out, sliding)
    ax, ay, _, _ = bead.attachment(y, p)
    e = np.array([y[bead.BEADS] - ax, y[bead.BEADS + 1] - ay])
    e /= np.linalg.norm(e)
    e_cp = np.array([np.sin(y[bead.PSI]), -np.cos(y[bead.PSI])])
    # A moving at rate r_cp e_cp shortens the first segment at rate r_cp (e_cp . e).
    expected = -tether.EA * 2.0 * rate * p[core.P_R_CP] * (e_cp @ e) / lengths[0]
    assert sliding[0] - still[0] == pytest.approx(expected, rel=1e-9)
    assert abs(expected) > 1.0
    np.testing.assert_array_equal(sliding[1:], still[1:])
