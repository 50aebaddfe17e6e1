"""The compiled step's rules, exactly: the reward (tether_env.envs.kernels.reward) and the termination rules
(tether_env.physics.termination), shared by the environment and the analysis' closed-loop runs."""

import math
import tempfile
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from tether_env.envs import kernels
from tether_env.physics import state, termination
from tether_env.physics.state import N_STATE, PHI_DOT, R

set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "atmotether-hypothesis")
#: Run as Python (NUMBA_DISABLE_JIT: the mutation job), fixed examples and no shrinking (as in
#: tests/test_physics_properties.py).
AS_PYTHON = bool(numba.config.DISABLE_JIT)
PHASES = (Phase.explicit, Phase.reuse, Phase.generate) if AS_PYTHON else tuple(Phase)

R_EQ = 3.467e6
LAM_EQ = 0.5


def _x(dh_m: float = 0.0, **states: float) -> np.ndarray:
    x = np.zeros(N_STATE)
    x[R] = R_EQ + dh_m
    x[PHI_DOT] = 9.5e-4
    for index, value in states.items():
        x[getattr(state, index)] = value
    return x


X_EQ = _x()


@pytest.mark.parametrize(
    ("dh_m", "lam", "expected"),
    [
        (0.0, LAM_EQ, 1.0),
        (1e3, LAM_EQ, math.exp(-0.5)),
        (-2e3, LAM_EQ, math.exp(-2.0)),
        (0.0, 1.0, 1.0 - 0.1 * 0.25),
        (0.0, -1.0, 1.0 - 0.1 * 2.25),
        (3e3, 0.0, math.exp(-4.5) - 0.1 * 0.25),
    ],
)
def test_reward_is_the_documented_formula(dh_m, lam, expected):
    """exp(-(dh / 1 km)^2 / 2) - 0.1 (lambda - lambda_eq)^2."""
    assert kernels.reward(_x(dh_m), lam, X_EQ, LAM_EQ) == pytest.approx(expected, rel=1e-15, abs=1e-300)


def test_reward_reads_the_radius_alone():
    moved = _x(500.0, THETA_T=0.3, THETA_P=-0.4, R_DOT=20.0, THETA_T_DOT=1e-3, THETA_P_DOT=0.5, PHI=2.0)
    assert kernels.reward(moved, 0.7, X_EQ, LAM_EQ) == kernels.reward(_x(500.0), 0.7, X_EQ, LAM_EQ)
    assert kernels.reward(_x(1e3), LAM_EQ, _x(1e3), LAM_EQ) == 1.0  # relative to the given equilibrium


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_state_earns_no_altitude_term(bad):
    x = _x()
    x[R] = bad
    assert kernels.reward(x, 0.0, X_EQ, LAM_EQ) == pytest.approx(-0.1 * 0.25, rel=1e-15)


@settings(max_examples=50, deadline=None, database=None, derandomize=AS_PYTHON, phases=PHASES)
@given(
    st.floats(-60e3, 60e3, allow_nan=False),
    st.floats(-1.0, 1.0, allow_nan=False),
    st.floats(-0.99, 0.99, allow_nan=False),
)
def test_reward_lies_in_the_documented_range_and_falls_with_the_error(dh_m, lam, lam_eq):
    r = kernels.reward(_x(dh_m), lam, X_EQ, lam_eq)
    assert -0.1 * (1.0 + abs(lam_eq)) ** 2 <= r <= 1.0
    assert kernels.reward(_x(abs(dh_m) + 100.0), lam, X_EQ, lam_eq) <= kernels.reward(_x(dh_m), lam, X_EQ, lam_eq)
    assert kernels.reward(_x(dh_m), lam_eq, X_EQ, lam_eq) >= r  # any control away from lambda_eq costs


# ---------------------------------------------------------------------------------------------- termination


@pytest.mark.parametrize(
    ("x", "tension", "reason"),
    [
        (_x(), 100.0, ""),
        (_x(39.9e3, THETA_P=1.5), 1e-9, ""),  # inside every bound
        (_x(40.1e3), 100.0, "altitude_error"),
        (_x(-40.1e3), 100.0, "altitude_error"),
        (_x(), 0.0, "slack_tether"),
        (_x(), -5.0, "slack_tether"),
        (_x(THETA_P=1.6), 100.0, "flipped_probe"),
        (_x(THETA_P=-1.6), 100.0, "flipped_probe"),
        (_x(), math.nan, "non_finite"),
        (_x(THETA_T=math.inf), 100.0, "non_finite"),
        (_x(PHI=math.nan), 100.0, "non_finite"),
        # precedence: non-finite, then the altitude, then the tension, then the attitude
        (_x(50e3, THETA_P=2.0, PHI=math.nan), -1.0, "non_finite"),
        (_x(50e3, THETA_P=2.0), -1.0, "altitude_error"),
        (_x(THETA_P=2.0), -1.0, "slack_tether"),
    ],
)
def test_termination_rules_and_their_precedence(x, tension, reason):
    code = termination.termination_code(x, tension, R_EQ, 40e3)
    assert termination.REASONS[code] == reason
    assert (code == termination.RUNNING) == (reason == "")


def test_the_margins_cross_zero_at_the_bounds():
    assert termination.altitude_margin(_x(40e3), R_EQ, 40e3) == 0.0
    assert termination.altitude_margin(_x(-10e3), R_EQ, 40e3) == 30e3
    assert termination.attitude_margin(_x(THETA_P=-0.5 * math.pi)) == 0.0
    assert termination.attitude_margin(_x(THETA_P=0.5)) == pytest.approx(0.5 * math.pi - 0.5)
    # On the bound itself a run goes on (the rules are strict inequalities, the tension's is not).
    assert termination.termination_code(_x(40e3, THETA_P=0.5 * math.pi), 1.0, R_EQ, 40e3) == termination.RUNNING


def test_the_environment_and_the_analysis_share_the_rules():
    from tether_env.analysis import lqr

    assert kernels.REASONS is termination.REASONS and kernels.RUNNING == termination.RUNNING
    assert lqr.MAX_ALTITUDE_ERROR_M == termination.MAX_ALTITUDE_ERROR_M == 40e3
    assert termination.TERMINATION_REASONS == ("non_finite", "altitude_error", "slack_tether", "flipped_probe")
