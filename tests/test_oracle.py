"""The trajectory-optimisation oracle (agents/workbench/oracle.py): its pieces match the environment (the reset,
the step, the knots), a solved plan replays on the environment as planned, and on an episode the LQR holds the
oracle is no worse than the LQR's history it starts from. Skipped without casadi. The solves run CasADi's
virtual machine (``jit=False``, no compiler) on short episodes so that the file stays under a minute."""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("casadi")

import tether_env  # noqa: F401
from agents.controllers.lqr import LQRAgent
from agents.workbench.evaluation import run_episode
from agents.workbench.oracle import (
    OracleSettings,
    PlanAgent,
    episode_start,
    knot_matrix,
    lqr_guess,
    objective_value,
    solve_episode,
    step_function,
)
from agents.workbench.suites import EpisodeSpec, suite_episodes
from tether_env.envs import kernels
from tether_env.envs.atmotether import AtmoTetherConfig, AtmoTetherTask
from tether_env.envs.observation import OBSERVATION_SCALE, STATE_BOUND
from tether_env.physics.state import LAMBDA, N_STATE, R

# One test process runs the whole module (pytest-xdist): the oracle's solved episode, built once.
pytestmark = pytest.mark.xdist_group("oracle")

SHORT = {"thrust_law": "held", "episode_duration_s": 40.0}


def _task(env_kwargs: dict) -> AtmoTetherTask:
    return AtmoTetherTask(AtmoTetherConfig.from_kwargs(**env_kwargs))


def _spec(index: int = 1, **env_kwargs) -> EpisodeSpec:
    return replace(suite_episodes("orbit_held", 0)[index], env_kwargs={**SHORT, **env_kwargs})


def test_knot_matrix_interpolates_linearly_between_knots():
    A = knot_matrix(10, 4)
    assert A.shape == (10, 4)
    np.testing.assert_allclose(np.asarray(A.sum(axis=1)).ravel(), 1.0)
    knots = np.array([0.0, 1.0, 3.0, 7.0])
    np.testing.assert_allclose(A @ knots, np.interp(np.arange(10), [0, 4, 8, 12], knots))


def test_episode_start_is_the_environment_reset():
    spec = suite_episodes("stress", 0, 2)[1]
    env = gym.make("AtmoTether-v0", **spec.env_kwargs)
    obs, _ = env.reset(seed=spec.seed, options=dict(spec.options))
    start = episode_start(env.unwrapped.task, spec.seed, spec.options)
    np.testing.assert_array_equal(obs, start.observation)
    np.testing.assert_array_equal(env.unwrapped.task.start(np.random.default_rng(0)).p.shape, start.p.shape)


def test_the_step_function_is_the_lqr_closed_loop_step_on_the_episode_plant():
    """The oracle's step is the environment's step with lambda the LQR's command plus the correction."""
    spec = suite_episodes("stress", 0, 1)[0]  # a perturbed plant: density, r_cp, I_p and the bulge differ
    task = _task({**spec.env_kwargs, "thrust_law": "held"})
    start = episode_start(task, spec.seed, spec.options)
    step = step_function(task, start.p, OracleSettings(jit=False))
    lqr = LQRAgent(task)
    x, u = start.x.copy(), start.u.copy()
    work, obs = np.empty((5, N_STATE)), start.observation.copy()
    for c in (0.0, -0.1, 0.05):
        out = np.asarray(step(x, c, start.p)).ravel()
        lam = out[N_STATE + 1]
        assert lam == pytest.approx(float(lqr.command(obs)[0]) + c, abs=1e-5)  # the command reads float32
        u[LAMBDA] = lam
        tension, *_ = kernels.step_single(
            x, u, start.p, task.substep_s, task.substeps, work, task.x_eq, OBSERVATION_SCALE, STATE_BOUND,
            task.lam_eq, task.max_error_m, obs,
        )  # fmt: skip
        np.testing.assert_allclose(out[:N_STATE], x, rtol=1e-10, atol=1e-12)
        assert math.isclose(out[N_STATE], tension, rel_tol=1e-9)


def test_the_lqr_guess_is_the_lqr_episode():
    spec = _spec()
    task = _task(dict(spec.env_kwargs))
    xs, lams, ran = lqr_guess(task, episode_start(task, spec.seed, spec.options), OracleSettings())
    env = gym.make("AtmoTether-v0", **spec.env_kwargs)
    result = run_episode(env, LQRAgent(env), replace(spec, record=True))
    assert ran == result.steps == task.max_steps
    np.testing.assert_allclose((xs[:, R] - task.x_eq[R]) / 1e3, result.series["altitude_error_km"][1:], atol=1e-9)
    np.testing.assert_allclose(lams, result.series["lambda"][1:], atol=1e-6)


def test_a_plan_plays_back_in_order_and_restarts_with_the_episode():
    agent = PlanAgent(np.array([0.1, 0.2, 0.3]))
    seen = [float(agent.predict(np.zeros(10), episode_start=np.array([k == 0]))[0][0]) for k in range(5)]
    assert seen == pytest.approx([0.1, 0.2, 0.3, 0.3, 0.3])
    assert float(agent.predict(np.zeros(10), episode_start=np.array([True]))[0][0]) == pytest.approx(0.1)


@pytest.fixture(scope="module")
def solved():
    settings = OracleSettings(knot_steps=2, max_iterations=60, jit=False)
    return solve_episode(_spec(), settings), settings


def test_the_oracle_is_no_worse_than_the_lqr_history_it_starts_from(solved):
    """On an episode the LQR holds, the plan cannot come out worse than the LQR's history: the solve starts
    there (its objective is the guess's), and IPOPT's filter keeps a feasible point at most as costly."""
    result, _ = solved
    assert result.episode.success or not result.episode.terminated
    assert result.objective <= result.guess_objective + 1e-6
    spec = _spec()
    task = _task(dict(spec.env_kwargs))
    series = result.episode.series
    dh = np.asarray(series["altitude_error_km"][1:])
    xs = np.zeros((dh.size, N_STATE))
    xs[:, R] = task.x_eq[R] + 1e3 * dh
    replayed = objective_value(task, xs, np.asarray(series["lambda"][1:]))
    assert replayed <= result.guess_objective + 1e-3


def test_the_plan_replays_on_the_environment_as_planned(solved):
    result, settings = solved
    assert result.replay_deviation_km < 1e-3
    lam = result.lam
    assert np.all(np.abs(lam) <= 1.0)
    steps = np.abs(np.diff(np.concatenate([[0.5], lam])))
    assert steps.max() <= settings.slew_per_s * 0.5 + 1e-9  # the controllers' slew limit, from lambda_eq
    assert result.episode.agent == "oracle" and result.status


def test_the_oracle_refuses_what_is_outside_its_model():
    with pytest.raises(ValueError, match="station_keeping"):
        solve_episode(_spec(thrust_law="station_keeping"), OracleSettings(jit=False, max_iterations=1))
    for bad in ({"knot_steps": 0}, {"knot_steps": 2.5}, {"slew_per_s": 0.0}, {"attitude_bound_rad": 2.0},
                {"max_iterations": 0}, {"tolerance": 1.0}):  # fmt: skip
        with pytest.raises(ValueError, match=next(iter(bad))):
            OracleSettings(**bad)


def test_the_command_solves_nothing_where_the_lqr_loses_nothing(tmp_path):
    """``atmotether oracle --lost`` on the paper suite, which the LQR holds: it writes its files and says so."""
    from scripts import oracle

    out = tmp_path / "oracle"
    results = oracle.main(["--suite", "paper", "--lost", "--workers", "1", "--out", str(out)])
    assert results == {"paper": {}}
    assert "the LQR loses 0 of them" in (out / "results.md").read_text()
    assert {p.name for p in out.iterdir()} >= {"oracle.json", "episodes.csv", "results.json", "run.json"}


@pytest.mark.parametrize(
    "flags, name", [(["--knot-steps", "0"], "knot_steps"), (["--max-iterations", "0"], "max_iterations")]
)
def test_the_command_names_a_bad_setting_before_it_runs(tmp_path, flags, name):
    from agents.errors import UserError
    from scripts import oracle

    with pytest.raises(UserError, match=name):
        oracle.main([*flags, "--out", str(tmp_path / "oracle")])
    assert not (tmp_path / "oracle").exists()  # refused before anything is written
