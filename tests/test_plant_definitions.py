"""One definition for each plant concept: the thrust laws, the packed parameter layout, the task's time
scales, the termination rules and the bulge amplitude's range, each defined once and used everywhere."""

import ast
import math
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import tether_env
from tether_env.analysis import timing
from tether_env.envs import atmotether
from tether_env.physics import core
from tether_env.physics.model import (
    DENSITY_FACTOR_RANGE,
    pack_params,
    thrust_law_of,
    with_bulge,
    with_density_factor,
    with_thrust_law,
)
from tether_env.physics.params import BULGE_AMPLITUDE_RANGE, ModelOptions, TetherModel
from tether_env.physics.thrust import BULGE_TRACKING_CODE, HELD_CODE, STATION_KEEPING_CODE, THRUST_LAWS, ThrustLaw
from tether_env.reproduction import orbit

PACKAGE = Path(tether_env.__file__).parent


def _code_strings(path: Path) -> list[tuple[int, str]]:
    """The string constants of a module's code (docstrings left out), with their lines."""
    tree = ast.parse(path.read_text())
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
    ]


# ---------------------------------------------------------------------------------------------- thrust laws


def test_the_thrust_law_table_maps_each_keyword_to_its_kernel_code():
    assert THRUST_LAWS == ("held", "bulge_tracking", "station_keeping")
    assert [law.code for law in ThrustLaw] == [HELD_CODE, BULGE_TRACKING_CODE, STATION_KEEPING_CODE] == [0, 1, 2]
    for law in ThrustLaw:
        assert ThrustLaw.parse(law.value) is law and ThrustLaw.from_code(float(law.code)) is law
        assert law == law.value and str(law) == f"{law}" == law.value  # a str, printed as its keyword
        p = pack_params(TetherModel().replace(thrust_law=law.value))
        assert p[core.P_THRUST_LAW] == law.code and thrust_law_of(p) is law
    assert TetherModel().replace(thrust_law="bulge_tracking").options.thrust_law is ThrustLaw.BULGE_TRACKING


@pytest.mark.parametrize("bad", ["drag", "HELD", ["held"], None, 1])
def test_a_bad_thrust_law_is_named_everywhere_alike(bad):
    pattern = re.escape(f"thrust_law = {bad!r} is not one of ('held', 'bulge_tracking', 'station_keeping')")
    with pytest.raises(ValueError, match=pattern):
        ModelOptions(thrust_law=bad)
    with pytest.raises(ValueError, match=pattern):
        with_thrust_law(pack_params(TetherModel()), bad)
    if bad is not None:  # None is the environment's "the default"
        with pytest.raises(ValueError, match=pattern + re.escape(" or None")):
            gym.make("AtmoTether-v0", thrust_law=bad)
    with pytest.raises(ValueError, match=r"thrust law code = 3\.0 is not one of"):
        ThrustLaw.from_code(3.0)


def test_the_setter_copies_and_sets_only_the_thrust_law():
    p = pack_params(TetherModel().replace(bulge_amplitude=0.25))
    q = with_thrust_law(p, ThrustLaw.BULGE_TRACKING)
    assert thrust_law_of(p) is ThrustLaw.HELD and thrust_law_of(q) is ThrustLaw.BULGE_TRACKING
    assert np.flatnonzero(p != q).tolist() == [core.P_THRUST_LAW]


def test_the_episode_s_thrust_law_reaches_the_plant_through_the_setter():
    tracking = gym.make("AtmoTether-v0").unwrapped
    held = gym.make("AtmoTether-v0", scenario="paper-fig11").unwrapped
    drawn = gym.make("AtmoTether-v0", held_thrust_probability=1.0).unwrapped
    for env, law in ((tracking, ThrustLaw.BULGE_TRACKING), (held, ThrustLaw.HELD), (drawn, ThrustLaw.HELD)):
        env.reset(seed=0)
        assert thrust_law_of(env._p) is law


def test_no_module_spells_out_the_thrust_laws_or_the_termination_reasons():
    """The keywords appear as code only in their table (physics/thrust.py, physics/termination.py)."""
    owners = {"held": "thrust.py", "bulge_tracking": "thrust.py"}
    owners.update(dict.fromkeys(("non_finite", "altitude_error", "slack_tether", "flipped_probe"), "termination.py"))
    found = [
        f"{path.relative_to(PACKAGE)}:{line}: {text!r}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for line, text in _code_strings(path)
        if text in owners and path.name != owners[text]
    ]
    assert not found, found


def test_nothing_outside_the_physics_writes_into_a_packed_parameter_vector():
    write = re.compile(r"\[\s*core\.P_[A-Z_]+\s*\]\s*=[^=]")
    found = [
        f"{path.relative_to(PACKAGE)}:{i}"
        for path in sorted(PACKAGE.rglob("*.py"))
        if "physics" not in path.parts
        for i, line in enumerate(path.read_text().splitlines(), 1)
        if write.search(line)
    ]
    assert not found, found


# ---------------------------------------------------------------------------------------------- layout


def test_the_parameter_layout_s_length_is_derived_from_its_names():
    assert core.P_QUAD == len(core.PARAM_NAMES) == core.P_N_QUAD + 1
    indices = [getattr(core, "P_" + name.upper()) for name in core.PARAM_NAMES]
    assert indices == list(range(core.P_QUAD))
    assert (core.N_POINTS, core.N_DOF) == (len(core.POINT_NAMES), len(core.DOF_NAMES))


def test_pack_params_fills_every_named_slot_from_the_model():
    model = TetherModel().replace(
        bulge_amplitude=0.3,
        bulge_apex_longitude_rad=1.25,
        thrust_law="bulge_tracking",
        tether_drag="exact",
        density_scale=1.5,
        station_keeping_time_s=123.0,
        station_keeping_max_thrust_N=456.0,
    )
    p = pack_params(model)
    m, s = model.mars, model.system
    expected = {name: getattr(m, name, getattr(s, name, None)) for name in core.PARAM_NAMES}
    expected.update(
        rho0=m.rho0 * 1.5,
        exact_tether_drag=1.0,
        bulge_eps=0.3,
        bulge_phi=1.25,
        thrust_law=BULGE_TRACKING_CODE,
        sk_time=123.0,
        sk_max_thrust=456.0,
        n_quad=(p.size - core.P_QUAD) / 2,
    )
    assert {name: p[i] for i, name in enumerate(core.PARAM_NAMES)} == expected
    assert int(p[core.P_N_QUAD]) == p[core.P_N_QUAD] > 0


# ---------------------------------------------------------------------------------------------- time scales


def test_recovery_and_orbital_period_are_defined_once(nominal):
    assert atmotether.RECOVERY_S is timing.RECOVERY_S is orbit.RECOVERY_S
    assert orbit.orbital_period_s is timing.orbital_period_s
    period = timing.orbital_period_s(nominal)
    assert period == 2 * math.pi / nominal.orbital_rate and 6500.0 < period < 6700.0
    task = atmotether.AtmoTetherTask(atmotether.AtmoTetherConfig())
    assert task.orbit_period_s == period and task.episode_duration_s == timing.default_episode_s(nominal)
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name != "timing.py":
            assert not re.search(r"^RECOVERY_S\s*=", path.read_text(), re.M), path


# ---------------------------------------------------------------------------------------------- bulge amplitude


def test_one_bulge_amplitude_range_everywhere():
    low, high = BULGE_AMPLITUDE_RANGE
    assert (low, high) == (0.0, 0.9)
    p = pack_params(TetherModel())
    allowed = re.escape("is outside the allowed range [0, 0.9]")
    refusals = {
        "ModelOptions": lambda a: ModelOptions(bulge_amplitude=a),
        "with_bulge": lambda a: with_bulge(p, a, 0.0),
        "keyword": lambda a: atmotether.AtmoTetherConfig(bulge_amplitude=a),
        "reset option": lambda a: gym.make("AtmoTether-v0").reset(seed=0, options={"bulge_amplitude": a}),
        "randomisation": lambda a: atmotether.AtmoTetherConfig(bulge_amplitude_range=(0.0, a)),
    }
    for name, use in refusals.items():
        use(high)  # the end itself is allowed
        with pytest.raises(ValueError, match=allowed):
            use(0.95)  # was allowed by the model and with_bulge ([0, 1)), refused by the environment
        with pytest.raises(ValueError, match=allowed):
            use(-0.1)
        assert name


def test_the_density_factor_reaches_past_the_bulge_range_for_the_trim_analysis():
    p = pack_params(TetherModel().replace(thrust_law="bulge_tracking"))
    for f in (0.05, 0.5, 1.0, 1.4, 1.95):
        q = with_density_factor(p, f)
        assert core.bulge_factor(0.0, q) == pytest.approx(f, rel=1e-15)
    for bad in DENSITY_FACTOR_RANGE:
        with pytest.raises(ValueError, match=rf"density_factor = {bad:g}(\.0)? is outside the allowed range \(0, 2\)"):
            with_density_factor(p, bad)
