import math

import numpy as np
import pytest

from tether_env.analysis.equilibrium import EquilibriumError, equilibrium_at, solve_equilibrium
from tether_env.physics.model import state_derivative
from tether_env.physics.params import MarsParams, ModelOptions, TetherModel, TetherSystemParams


@pytest.mark.parametrize(
    ("cls", "name", "value", "allowed"),
    [
        (TetherSystemParams, "m_p", -1.0, "(0, inf)"),
        (TetherSystemParams, "l_t", 0.0, "(0, inf)"),
        (TetherSystemParams, "I_p", math.nan, "(0, inf)"),
        (TetherSystemParams, "C_Dp", -4.0, "[0, inf)"),
        (MarsParams, "H", 0.0, "(0, inf)"),
        (MarsParams, "rho0", -5.5e-8, "[0, inf)"),
        (ModelOptions, "bulge_amplitude", 1.5, "[0, 0.9]"),
        (ModelOptions, "density_scale", 0.0, "(0, 100]"),
    ],
)
def test_bad_parameter_names_value_and_range(cls, name, value, allowed):
    with pytest.raises(ValueError) as err:
        cls(**{name: value})
    message = str(err.value)
    assert name in message
    assert repr(value) in message
    assert allowed in message


def test_non_numeric_parameter_is_rejected():
    with pytest.raises(ValueError, match="m_o = 'heavy' is not a number"):
        TetherSystemParams(m_o="heavy")


def test_unknown_option_values_are_rejected():
    with pytest.raises(ValueError, match="tether_drag = 'fast'"):
        ModelOptions(tether_drag="fast")
    with pytest.raises(ValueError, match="atmosphere"):
        ModelOptions(atmosphere=1)


def test_replace_routes_fields_and_rejects_unknown_keys():
    model = TetherModel().replace(l_t=210e3, H=9e3, bulge_amplitude=0.25)
    assert model.system.l_t == 210e3
    assert model.mars.H == 9e3
    assert model.options.bulge_amplitude == 0.25
    with pytest.raises(ValueError, match="unknown model parameter 'tether_lenght'"):
        TetherModel().replace(tether_lenght=1.0)
    with pytest.raises(ValueError, match=r"l_t = -3\.0"):
        TetherModel().replace(l_t=-3.0)


def test_lambda_outside_range(nominal):
    with pytest.raises(ValueError, match=r"lambda = 1.2 is outside the allowed range \[-1, 1\]"):
        solve_equilibrium(TetherModel(), 1.2)
    with pytest.raises(ValueError, match=r"lambda = -1.5"):
        state_derivative(TetherModel(), nominal.x, [-1.5, 0.0, 0.0])


def test_non_finite_input_and_bad_shapes(nominal):
    with pytest.raises(ValueError, match="must be finite"):
        state_derivative(TetherModel(), nominal.x, [np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        state_derivative(TetherModel(), nominal.x[:7], nominal.u)


def test_impossible_equilibrium_says_so():
    # A 1500 km tether from an orbiter at 300 km would have to lie flat: the branch ends near 1250 km.
    with pytest.raises(EquilibriumError, match=r"no equilibrium for l_t = 1500 km .* cannot be continued"):
        equilibrium_at(TetherModel().replace(l_t=1500e3), 0.5)


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"l_t": "300e3"}, r"l_t = '300e3' is not a number \(str\); allowed range \(0, inf\)"),
        ({"m_p": b"500"}, r"m_p = b'500' is not a number \(bytes\)"),
        ({"H": True}, r"H = True is not a number \(bool\)"),
        ({"I_p": np.bool_(True)}, r"I_p = np.True_ is not a number \(bool\)"),
        ({"rho0": 5.5e-8 + 0j}, r"rho0 = \(5.5e-08\+0j\) is not a number \(complex\)"),
        ({"density_scale": [1.0]}, r"density_scale = \[1.0\] is not a number \(list\)"),
        ({"r_cp": np.array([4.0])}, r"r_cp = array\(\[4.\]\) is not a number \(ndarray\)"),
        ({"bulge_amplitude": "0.25"}, r"bulge_amplitude = '0.25' is not a number"),
    ],
)
def test_strings_bools_and_containers_are_not_numbers(changes, pattern):
    with pytest.raises(ValueError, match=pattern):
        TetherModel().replace(**changes)


@pytest.mark.parametrize(
    "value", [300e3, 300_000, np.float32(300e3), np.float64(300e3), np.int64(300_000), np.array(3e5)]
)
def test_real_numbers_of_any_numeric_type_are_accepted(value):
    assert TetherModel().replace(l_t=value).system.l_t == value
