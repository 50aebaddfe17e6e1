"""The flexible tether's equilibrium and modes (tether_env.analysis.flexible) against the rigid rod's, an
independent model's numbers (issue 18), the string's wave travel time and the bead model's own dynamics."""

import numpy as np
import pytest

from tether_env.analysis.equilibrium import EquilibriumError
from tether_env.analysis.flexible import flexible_equilibrium, flexible_modes
from tether_env.physics import bead
from tether_env.physics.model import pack_params
from tether_env.physics.params import FlexibleTetherParams, TetherModel

MODEL = TetherModel()
KEVLAR = FlexibleTetherParams(n_segments=30)


@pytest.fixture(scope="module")
def kevlar():
    return flexible_equilibrium(MODEL, KEVLAR, 0.5)


def test_a_stiff_tether_without_drag_has_the_rods_equilibrium():
    eq = flexible_equilibrium(MODEL.replace(C_Dt=0.0), FlexibleTetherParams(EA=1e10, n_segments=10), 0.5)
    rigid = eq.rigid
    assert eq.altitude_m == pytest.approx(rigid.altitude_m, abs=50.0)  # 51.52 km
    np.testing.assert_allclose(eq.thrust, rigid.u[1:], rtol=1e-2)  # (264.6, 340.6) N
    assert eq.omega == pytest.approx(rigid.x[4], rel=1e-5)


def test_the_kevlar_equilibrium_is_the_independent_models(kevlar):
    # An independent scratch model (issue 18): 69.21 km, thrust (106.6, 289.9) N, tension 432-440 N,
    # a bow of about 3.8 km, the string leaving the probe near the vertical (the rod at 0.72 rad).
    assert kevlar.altitude_m / 1e3 == pytest.approx(69.21, abs=0.05)
    np.testing.assert_allclose(kevlar.thrust, [106.6, 289.9], atol=0.5)
    assert 430.0 < kevlar.tensions.min() and kevlar.tensions.max() < 445.0
    assert 3.5e3 < kevlar.bow_m < 4.2e3
    assert kevlar.departure_angle < 0.3 and kevlar.rigid.x[1] > 0.7
    assert kevlar.tension_margin == pytest.approx(1.6, abs=0.05)
    # The rod's thrust differs: it leaves tens of newtons unbalanced on the string.
    assert np.all(np.abs(kevlar.rigid.u[1:] - kevlar.thrust) > 30.0)


def test_an_inextensible_string_with_drag_sits_where_the_independent_model_put_it():
    eq = flexible_equilibrium(MODEL, FlexibleTetherParams(EA=1e8, n_segments=30), 0.5)
    assert eq.altitude_m / 1e3 == pytest.approx(69.56, abs=0.05)
    np.testing.assert_allclose(eq.thrust, [112.7, 283.0], atol=0.5)


def test_the_equilibrium_converges_with_the_mesh(kevlar):
    fine = flexible_equilibrium(MODEL, FlexibleTetherParams(n_segments=60), 0.5)
    assert abs(fine.altitude_m - kevlar.altitude_m) < 50.0
    coarse = flexible_equilibrium(MODEL, FlexibleTetherParams(n_segments=10, bottom_segment_m=1e6), 0.5)
    assert kevlar.altitude_m - coarse.altitude_m > 2e3  # a uniform coarse mesh sinks kilometres: why it is graded


def test_the_equilibrium_holds_under_the_bead_dynamics(kevlar):
    y = kevlar.y.copy()
    p = pack_params(MODEL)
    lengths = KEVLAR.segment_lengths(MODEL.system.l_t)
    masses = bead.bead_masses(lengths, MODEL.system.eta, MODEL.system.m_o)
    u = np.array([0.0, *kevlar.thrust])
    tension = np.empty(KEVLAR.n_segments)
    work = np.empty((5, y.size))
    r0 = np.hypot(y[bead.PX], y[bead.PY])
    bead.rk4_inplace(y, u, p, lengths, masses, KEVLAR.EA, KEVLAR.damping_time_s, 0.02, 5000, work, tension)
    assert abs(np.hypot(y[bead.PX], y[bead.PY]) - r0) < 1.0  # m, after 100 s
    np.testing.assert_allclose(tension, kevlar.tensions, rtol=1e-4)


def test_the_string_modes_follow_the_wave_travel_time():
    eq = flexible_equilibrium(MODEL, FlexibleTetherParams(n_segments=40, damping_time_s=0.0), 0.5)
    lengths = eq.tether.segment_lengths(MODEL.system.l_t)
    strain = eq.tensions / eq.tether.EA
    # Transverse waves at sqrt(T / mu), mu = eta / (1 + strain) per stretched metre, between heavy ends.
    travel = np.sum(lengths * np.sqrt(MODEL.system.eta * (1.0 + strain) / eq.tensions))
    frequencies = np.abs(flexible_modes(eq).imag)
    for n in (1, 2, 3):
        expected = n * np.pi / travel
        assert np.min(np.abs(frequencies - expected)) < 0.02 * expected


def test_the_plate_mode_of_the_rod_is_not_the_strings(kevlar):
    modes = flexible_modes(flexible_equilibrium(MODEL, FlexibleTetherParams(n_segments=20, damping_time_s=0.0), 0.5))
    assert np.min(np.abs(modes)) < 1e-6  # the configuration's angle about the planet
    plate = modes[np.argmin(np.abs(np.abs(modes.imag) - 5.4))]
    assert abs(abs(plate.imag) - 5.4) < 0.1 and -2e-3 < plate.real < 0.0  # the rod's: +6.9e-4 +/- 2.22j
    assert not np.any(np.abs(np.abs(modes.imag) - 2.22) < 0.2)


def test_no_equilibrium_is_a_clear_error():
    with pytest.raises(ValueError, match=r"lambda = 1.5 is outside the allowed range \[-1, 1\]"):
        flexible_equilibrium(MODEL, KEVLAR, 1.5)
    with pytest.raises(EquilibriumError):
        flexible_equilibrium(MODEL.replace(atmosphere=False), KEVLAR, 0.5)
