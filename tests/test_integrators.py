"""The fixed-step integrators converge at their order: RK4's global error falls 16 times per halving of the step.

A single-stage slip in :func:`tether_env.physics.core.rk4_inplace` (a wrong stage derivative, a wrong weight)
leaves a consistent method of lower order, whose trajectories still look right over an episode; the observed
order against an independent fine reference (scipy's DOP853 at rtol 1e-13) tells them apart. The runs are
short (4 s, less than two plate periods) from perturbed states with the atmosphere, the bulge and its
tracking thrust on, so every force term is exercised.
"""

import numpy as np
import pytest

from tether_env.envs.observation import OBSERVATION_SCALE
from tether_env.physics import core
from tether_env.physics.model import pack_params, simulate_ivp
from tether_env.physics.params import TetherModel
from tether_env.physics.state import N_STATE, PHI_DOT, R_DOT, THETA_P, R

#: Steps halved three times (omega h = 0.44 to 0.055 for the plate): each halving gives an observed order.
STEPS_S = (0.2, 0.1, 0.05, 0.025)
HORIZON_S = 4.0
SAMPLE_S = 0.2  # the error is the RMS over these samples (a single end time can sit on a zero crossing)
ORDER_RANGE = (3.6, 4.4)
#: Scales of the 8 states for the error norm: the observation's scales, and 1 mrad for phi.
SCALE = np.append(OBSERVATION_SCALE, 1e-3)
#: Perturbation half-widths of the 7 states of Eq. 13 about the equilibrium: small enough in the probe
#: attitude and pitch rate that the flow keeps hitting the plate from one side. Where the plate passes edge-on
#: its Newtonian force ``vn |vn|`` is only once differentiable and RK4 drops below its order (physics, not
#: a slip: :func:`_reference` checks that no run gets there).
SPREAD = np.array([3e3, 0.02, 0.05, 3.0, 1e-6, 5e-5, 0.05])

PLANTS = {
    "bulge_tracking, paper drag": {"bulge_amplitude": 0.25, "bulge_apex_longitude_rad": 1.0},
    "held, exact drag": {"bulge_amplitude": 0.4, "thrust_law": "held", "tether_drag": "exact"},
}


def _start(nominal, seed: int) -> np.ndarray:
    x0 = nominal.x.copy()
    x0[:7] += np.random.default_rng(seed).uniform(-1.0, 1.0, 7) * SPREAD
    return x0


def _reference(model: TetherModel, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The states at the samples (n, 8) by DOP853 at rtol 1e-13."""
    t = SAMPLE_S * np.arange(1, round(HORIZON_S / SAMPLE_S) + 1)
    atol = 1e-14 * np.maximum(np.abs(x0), 1e-3)
    sol = simulate_ivp(model, x0, u, HORIZON_S, t_eval=t, rtol=1e-13, atol=atol, method="DOP853")
    assert sol.success
    x = sol.y.T
    air_x, air_y = x[:, R_DOT], x[:, R] * (x[:, PHI_DOT] - model.mars.Omega_P)
    normal_flow = air_x * np.cos(x[:, THETA_P]) + air_y * np.sin(x[:, THETA_P])
    assert np.all(normal_flow > 50.0), normal_flow.min()  # m/s: the plate never passes edge-on
    return x


def _observed_orders(errors: np.ndarray) -> np.ndarray:
    """``log2(e(h) / e(h / 2))`` for each halving (the last axis is the step)."""
    return np.log2(errors[..., :-1] / errors[..., 1:])


def _assert_fourth_order(errors: np.ndarray) -> None:
    orders = _observed_orders(errors)
    assert np.all((orders > ORDER_RANGE[0]) & (orders < ORDER_RANGE[1])), (errors, orders)
    assert np.all(errors[..., -1] < 1e-5), errors  # and it converges to the reference, not elsewhere


@pytest.mark.parametrize("plant", list(PLANTS))
def test_single_rk4_is_fourth_order(nominal, plant):
    model = nominal.model.replace(**PLANTS[plant])
    p = pack_params(model)
    x0 = _start(nominal, seed=len(plant))
    u = np.array([0.4, nominal.u[1], nominal.u[2]])
    ref = _reference(model, x0, u)
    errors = []
    for dt in STEPS_S:
        x = x0.copy()
        work = np.empty((5, N_STATE))
        squares = 0.0
        for sample in ref:
            core.rk4_inplace(x, u, p, dt, round(SAMPLE_S / dt), work)
            squares += float(np.sum(((x - sample) / SCALE) ** 2))
        errors.append(np.sqrt(squares / ref.size))
    _assert_fourth_order(np.array(errors))


def test_out_of_place_rk4_is_the_in_place_one(nominal):
    p = pack_params(nominal.model.replace(bulge_amplitude=0.25))
    x0 = _start(nominal, seed=3)
    out = np.empty(N_STATE)
    tension = core.rk4(x0, nominal.u, p, 0.05, 20, out)
    x = x0.copy()
    assert tension == core.rk4_inplace(x, nominal.u, p, 0.05, 20, np.empty((5, N_STATE)))
    np.testing.assert_array_equal(out, x)
    assert not np.array_equal(x0, x)  # rk4 left its input alone


def test_batched_rk4_is_fourth_order_on_every_row(nominal):
    """Rows with different states, inputs and plants (thrust laws, drag models, bulges) in one batch."""
    models = [nominal.model.replace(**kw) for kw in PLANTS.values()] + [nominal.model]
    n = len(models)
    X0 = np.array([_start(nominal, seed=10 + i) for i in range(n)])
    U = np.array([[lam, nominal.u[1], nominal.u[2]] for lam in np.linspace(0.3, 0.6, n)])
    packed = [pack_params(m) for m in models]
    width = max(q.size for q in packed)
    P = np.zeros((n, width))
    for i, q in enumerate(packed):
        P[i, : q.size] = q
    refs = [_reference(models[i], X0[i], U[i]) for i in range(n)]
    errors = np.zeros((n, len(STEPS_S)))
    for k, dt in enumerate(STEPS_S):
        X = X0.copy()
        tension = np.empty(n)
        work = np.empty((n, 5, N_STATE))
        for j in range(refs[0].shape[0]):
            core.rk4_batch(X, U, P, dt, round(SAMPLE_S / dt), tension, work)
            for i in range(n):
                errors[i, k] += float(np.sum(((X[i] - refs[i][j]) / SCALE) ** 2))
        errors[:, k] = np.sqrt(errors[:, k] / refs[0].size)
        assert np.all(np.isfinite(tension)) and np.all(tension > 0.0)
    _assert_fourth_order(errors)


def test_the_order_check_sees_a_second_order_method():
    """The check itself: errors of a second-order method (ratio 4 per halving) fail it, RK4's pass."""
    fourth = 1e-3 * 16.0 ** -np.arange(4)
    second = 1e-3 * 4.0 ** -np.arange(4)
    _assert_fourth_order(fourth)
    with pytest.raises(AssertionError):
        _assert_fourth_order(second)
