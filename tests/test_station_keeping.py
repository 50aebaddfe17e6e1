"""The station-keeping thrust law (issue 19 item 3): its target (the tether's pull on the orbiter, checked
against finite differences of the orbiter's motion), its lag and limit, its place in the packed vector, the
environment's use of it, and that it holds the probe where a fixed thrust cannot.

The law is documented in :mod:`tether_env.physics.thrust`; its steady state at the reference altitude is
:func:`tether_env.analysis.equilibrium.equilibrium_at_radius`.
"""

from __future__ import annotations

import math
import re

import gymnasium as gym
import numpy as np
import pytest

from agents.controllers.lqr import LQRAgent
from agents.workbench.suites import suite_episodes
from agents.workbench.tolerance import (
    STRESS_FACTORS,
    run_stress,
    station_keeping_level,
    steady_states,
    stress_split,
    with_env_kwargs,
)
from tether_env.analysis.equilibrium import equilibrium_at_radius
from tether_env.envs.atmotether import AtmoTetherConfig, AtmoTetherTask
from tether_env.physics import core
from tether_env.physics.model import pack_params, packed_point_positions, with_thrust_law
from tether_env.physics.params import ModelOptions, TetherModel
from tether_env.physics.state import N_STATE, PHI, THETA_T, THRUST_Y, R
from tether_env.physics.thrust import ThrustLaw


@pytest.fixture(scope="module")
def task() -> AtmoTetherTask:
    return AtmoTetherTask(AtmoTetherConfig(thrust_law="station_keeping"))


def _packed(task: AtmoTetherTask, law: str = "station_keeping", **options: float) -> np.ndarray:
    return with_thrust_law(pack_params(task.model.replace(**options)), law)


def _orbiter_force(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The tether's force on the orbiter, N (LVLH), from its motion, by finite differences of its position
    along the trajectory (independent of the kinematics' partial velocities the law uses)."""
    h = 1e-2
    positions = []
    for step in (-h, 0.0, h):
        y = np.empty(N_STATE)
        if step == 0.0:
            y[:] = x
        else:
            core.rk4(x, u, p, step, 1, y)
        pos, _ = packed_point_positions(y, u[0], p)
        positions.append(pos[core.PT_O])
    # The positions are in the LVLH frame of each instant: rotate them to the frame at x (angle phi).
    positions = [_to_frame(q, dphi) for q, dphi in zip(positions, _frame_angles(x, u, p, h), strict=True)]
    acceleration = (positions[0] - 2.0 * positions[1] + positions[2]) / h**2
    r = positions[1]
    gravity = -p[core.P_MU] * p[core.P_M_O] * r / np.linalg.norm(r) ** 3
    return p[core.P_M_O] * acceleration - gravity - np.array(core.thrust(x, u, p))


def _frame_angles(x: np.ndarray, u: np.ndarray, p: np.ndarray, h: float) -> list[float]:
    angles = []
    for step in (-h, 0.0, h):
        y = np.empty(N_STATE)
        if step == 0.0:
            y[:] = x
        else:
            core.rk4(x, u, p, step, 1, y)
        angles.append(float(y[PHI] - x[PHI]))
    return angles


def _to_frame(q: np.ndarray, dphi: float) -> np.ndarray:
    c, s = math.cos(dphi), math.sin(dphi)
    return np.array([c * q[0] - s * q[1], s * q[0] + c * q[1]])


# ------------------------------------------------------------------------------------------ the update


def test_at_the_equilibrium_the_target_is_the_equilibrium_thrust(task):
    p = _packed(task)
    target = core.station_keeping_target(task.x_eq, task.inputs(task.lam_eq), p)
    assert target == pytest.approx(task.equilibrium.u[THRUST_Y], rel=1e-12)


def test_the_target_cancels_the_tethers_pull_along_the_orbiters_orbit(task):
    """The law's target, from the kinematics' partial velocities, against the tether force measured by
    finite differences of the orbiter's trajectory under the same inputs: the target's thrust and that pull
    have no component along the orbiter's prograde horizontal."""
    rng = np.random.default_rng(7)
    p = _packed(task, bulge_amplitude=0.25, density_scale=1.3)
    for _ in range(5):
        x = task.x_eq.copy()
        x[R] += rng.uniform(-3e3, 3e3)
        x[THETA_T] += rng.uniform(-0.05, 0.05)
        x[PHI] = rng.uniform(0.0, 2.0 * math.pi)
        u = task.inputs(task.lam_eq)
        u[THRUST_Y] *= rng.uniform(0.8, 1.2)
        force = _orbiter_force(x, u, p)
        pos, _ = packed_point_positions(x, u[0], p)
        r = pos[core.PT_O]
        prograde = np.array([-r[1], r[0]]) / np.linalg.norm(r)
        target_thrust = np.array([u[1], core.station_keeping_target(x, u, p) * core.bulge_factor(x[PHI], p)])
        # To the finite differences' O(h^2) truncation (about 0.01 N of 700 N at h = 0.01 s).
        assert abs((force + target_thrust) @ prograde) < 1e-4 * np.linalg.norm(force)


def test_the_level_lags_the_target_with_the_time_constant(task):
    p = _packed(task, station_keeping_time_s=200.0)
    x = task.x_eq.copy()
    x[R] -= 2e3  # deeper, more drag: a larger pull
    u = task.inputs(task.lam_eq)
    start = u[THRUST_Y]
    target = core.station_keeping_target(x, u, p)
    core.station_keeping(x, u, p, 0.5)
    assert u[THRUST_Y] == pytest.approx(start + (1.0 - math.exp(-0.5 / 200.0)) * (target - start), rel=1e-12)
    assert target > start


def test_the_applied_thrust_is_clipped_to_the_propulsion_limit(task):
    p = _packed(task, station_keeping_time_s=1.0, station_keeping_max_thrust_N=400.0, bulge_amplitude=0.25)
    x = task.x_eq.copy()
    x[R] -= 8e3
    u = task.inputs(task.lam_eq)
    core.station_keeping(x, u, p, 50.0)
    assert u[THRUST_Y] * core.bulge_factor(x[PHI], p) == pytest.approx(400.0, rel=1e-12)


@pytest.mark.parametrize("law", ["held", "bulge_tracking"])
def test_the_other_laws_leave_the_level_alone(task, law):
    x = task.x_eq.copy()
    x[R] += 5e3
    u = task.inputs(task.lam_eq)
    core.station_keeping(x, u, _packed(task, law), 0.5)
    assert u[THRUST_Y] == task.equilibrium.u[THRUST_Y]


def test_a_non_finite_state_leaves_the_level_alone(task):
    x = task.x_eq.copy()
    x[R] = math.nan
    u = task.inputs(task.lam_eq)
    core.station_keeping(x, u, _packed(task), 0.5)
    assert u[THRUST_Y] == task.equilibrium.u[THRUST_Y]


def test_within_a_control_period_it_applies_what_bulge_tracking_applies(task):
    """The right-hand side sees the level as an input: station keeping and bulge tracking give the same
    derivative for the same level, with a bulge (the level times the bulge factor)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = task.x_eq.copy()
        x[R] += rng.uniform(-5e3, 5e3)
        x[PHI] = rng.uniform(0.0, 2.0 * math.pi)
        u = task.inputs(rng.uniform(-1.0, 1.0))
        u[THRUST_Y] *= rng.uniform(0.5, 1.5)
        out = {}
        for law in ("bulge_tracking", "station_keeping"):
            out[law] = np.empty(N_STATE)
            core.derivatives(x, u, _packed(task, law, bulge_amplitude=0.25), out[law])
        np.testing.assert_array_equal(out["bulge_tracking"], out["station_keeping"])


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [("station_keeping_time_s", 0.5, "[1, 100000]"), ("station_keeping_max_thrust_N", 0.0, "(0, 10000]")],
)
def test_bad_settings_are_named_with_their_range(field, value, allowed):
    with pytest.raises(ValueError, match=re.escape(f"{field} = {value!r} is outside the allowed range {allowed}")):
        ModelOptions(**{field: value})


def test_the_settings_are_plant_overrides_of_the_packed_vector():
    p = pack_params(TetherModel().replace(station_keeping_time_s=1234.0, station_keeping_max_thrust_N=600.0))
    assert p[core.P_SK_TIME] == 1234.0 and p[core.P_SK_MAX_THRUST] == 600.0
    env = gym.make("AtmoTether-v0", thrust_law="station_keeping", plant_overrides={"station_keeping_time_s": 50.0})
    env.reset(seed=0)
    assert env.unwrapped._p[core.P_SK_TIME] == 50.0


# ------------------------------------------------------------------------------------- the environment


def test_at_the_equilibrium_the_level_stays_put():
    """No error, no bulge, no density error: the level is the equilibrium's every step (to the drift of the
    integration from an equilibrium that is unstable without control)."""
    env = gym.make(
        "AtmoTether-v0",
        thrust_law="station_keeping",
        bulge_amplitude=0.0,
        altitude_offset_km=0.0,
        attitude_perturbation_rad=0.0,
        pitch_rate_perturbation_rad_s=0.0,
    ).unwrapped
    env.reset(seed=0)
    t_ref = env.equilibrium.u[THRUST_Y]
    for _ in range(200):
        env.step(np.array([env.equilibrium.lam], dtype=np.float32))
        assert abs(env._u[THRUST_Y] / t_ref - 1.0) < 1e-9


def test_the_vector_environment_steps_the_orbiter_alike():
    kwargs = {"thrust_law": "station_keeping", "plant_overrides": {"density_scale": 1.3}}
    single = gym.make("AtmoTether-v0", **kwargs)
    vector = gym.make_vec("AtmoTether-v0", num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    obs_single, _ = single.reset(seed=5)
    obs_vector, _ = vector.reset(seed=[5, 6])
    np.testing.assert_array_equal(obs_vector[0], obs_single)
    agent = LQRAgent(single)
    for _ in range(400):
        action = agent.predict(obs_single)[0]
        obs_single, *_ = single.step(action)
        obs_vector, *_ = vector.step(np.stack([action, action]))
        np.testing.assert_array_equal(obs_vector[0], obs_single)


def test_it_holds_a_whole_orbit_in_air_30_percent_denser_where_the_bulge_tracking_thrust_loses_it():
    """The reference LQR, one whole-orbit episode (8,109 s) at density scale 1.3, the same seed: with the
    bulge-tracking thrust the tether goes slack; with station keeping the probe ends within 1 km and the
    level above the model's."""
    finals = {}
    for law in ("bulge_tracking", "station_keeping"):
        env = gym.make("AtmoTether-v0", thrust_law=law).unwrapped
        agent = LQRAgent(env)
        obs, _ = env.reset(seed=101, options={"plant_overrides": {"density_scale": 1.3}})
        terminated = truncated = False
        while not (terminated or truncated):
            obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        finals[law] = (terminated, info, env._u[THRUST_Y] / env.equilibrium.u[THRUST_Y])
    assert finals["bulge_tracking"][0] and finals["bulge_tracking"][1]["termination"] == "slack_tether"
    terminated, info, level = finals["station_keeping"]
    assert not terminated and abs(info["altitude_error_km"]) < 1.0
    assert 1.0 < level < 1.6  # the level follows the drag (the analysis' steady state: 1.295 at lambda_eq)


# ----------------------------------------------------------------------------------------- the analysis


def test_the_steady_state_thrust_scales_with_the_density(task):
    eq = task.equilibrium
    assert station_keeping_level(eq, 1.0) == (pytest.approx(1.0, abs=1e-9), eq.lam)
    (low, lam_low), (high, lam_high) = station_keeping_level(eq, 0.7), station_keeping_level(eq, 1.3)
    assert 0.7 < low < 0.8 and 1.25 < high < 1.35  # the drag at the pinned radius, with the tether's swing
    assert lam_low == lam_high == eq.lam
    assert station_keeping_level(eq, 1.3, max_ratio=1.2) != station_keeping_level(eq, 1.3)  # past the limit
    trim = equilibrium_at_radius(eq, float(eq.x[R]), eq.model.replace(density_scale=1.3))
    assert trim.x[R] == pytest.approx(eq.x[R], abs=1e-3)
    residual = np.empty(N_STATE)
    core.derivatives(trim.x, trim.u, pack_params(trim.model), residual)
    assert np.max(np.abs(residual[3:7] / np.array([1.0, 1e-6, 1e-6, 1e-6]))) < 1e-3  # a true equilibrium


def test_the_steady_state_table_says_where_the_propulsion_runs_out():
    rows = steady_states([1.3, 2.5], thrust_laws=["station_keeping"], bulge_amplitude=0.25, n_phases=4)
    by_scale = {r["density_scale"]: r for r in rows}
    assert by_scale[1.3]["exists_over_orbit"] and by_scale[1.3]["thrust_level_ratio"] < 2.0
    assert not by_scale[2.5]["exists_at_mean_density"]  # more than twice the drag: past 800 N
    assert all(r["thrust_law"] == ThrustLaw.STATION_KEEPING for r in rows)


def test_the_stress_split_runs_under_each_thrust_law_on_the_same_episodes():
    specs = [with_env_kwargs(s, {"episode_duration_s": 20.0}) for s in suite_episodes("stress", 0, 3)]
    episodes = run_stress(["lqr"], specs, ["held", "station_keeping"], progress=False)
    assert [e.agent for e in episodes] == ["lqr [held]"] * 3 + ["lqr [station_keeping]"] * 3
    assert [e.seed for e in episodes[:3]] == [e.seed for e in episodes[3:]] == [s.seed for s in specs]
    rows = stress_split(specs, episodes, [STRESS_FACTORS["density_scale"]])
    assert {r["agent"] for r in rows} == {"lqr [held]", "lqr [station_keeping]"}
    alone = run_stress(["lqr"], specs, ["station_keeping"], progress=False)
    assert {e.agent for e in alone} == {"lqr"}  # one law: the plain label
    assert [e.episode_return for e in alone] == [e.episode_return for e in episodes[3:]]
