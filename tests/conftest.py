import numpy as np
import pytest
from scipy.optimize import brentq

from tether_env.analysis.equilibrium import Equilibrium, equilibrium_at
from tether_env.physics.model import state_derivative
from tether_env.physics.params import TetherModel


@pytest.fixture(scope="session", autouse=True)
def _sb3_logs_in_pytest_tmp(tmp_path_factory: pytest.TempPathFactory):
    """SB3's logger makes a folder ``$TMPDIR/SB3-<date>`` whenever a model learns without a log folder; point it
    into pytest's temporary directory instead (``$SB3_LOGDIR``), so that the tests leave nothing behind."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3_logs")))
        yield


@pytest.fixture(scope="session")
def nominal() -> Equilibrium:
    """The paper's controlled case: 300 km tether, lambda = 0.5."""
    return equilibrium_at(TetherModel(), 0.5)


def circular_vacuum_state(model: TetherModel, theta_t: float = 0.0) -> np.ndarray:
    """A radial tether with its centre of mass on a circular orbit at the orbiter's altitude minus l_t/2."""
    s, mars = model.system, model.mars
    r_o = mars.R_planet + s.h_o
    r_p = r_o - s.l_t
    r_cm = (s.m_o * r_o + s.eta * s.l_t * (r_o - s.l_t / 2) + s.m_p * r_p) / model.total_mass
    x = np.zeros(8)
    x[0] = r_p
    x[1] = theta_t
    x[4] = np.sqrt(mars.mu / r_cm**3)
    return x


def vacuum_equilibrium_state(model: TetherModel, theta_t: float = 0.0) -> np.ndarray:
    """The radial relative equilibrium in vacuum (orbital rate solved so that Rddot = 0), then tilted by
    ``theta_t``: a pure small libration, with no orbital eccentricity to force it."""
    x = circular_vacuum_state(model)
    w_cm = x[4]

    def radial_acceleration(w: float) -> float:
        x[4] = w
        return state_derivative(model, x, [0.0, 0.0, 0.0])[3]

    x[4] = brentq(radial_acceleration, 0.9 * w_cm, 1.1 * w_cm, xtol=1e-16)
    x[1] = theta_t
    return x
