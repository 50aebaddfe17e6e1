"""The CasADi model (:mod:`tether_env.physics.symbolic`) against the compiled core, its source of truth.

The right-hand side, the tension and the RK4 step are compared with :func:`tether_env.physics.core.derivatives`
and :func:`tether_env.physics.core.rk4` on thousands of random states (at, near and far from three equilibria of
two tether lengths), inputs and packed parameter vectors (density scale, bulge amplitude and apex, both thrust
laws, both tether-drag models, the atmosphere off, every physical constant moved). CasADi's
Jacobians are compared with the complex-step linearisation of :mod:`tether_env.analysis.linearize`. Each
comparison is shown able to fail: a parameter moved by one part in a million, a wrong step, a Jacobian taken
elsewhere, all exceed the tolerances.
"""

import functools
import importlib
import subprocess
import sys
import time
from types import MappingProxyType

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

from tether_env.analysis.equilibrium import Equilibrium, equilibrium_at  # noqa: E402
from tether_env.analysis.linearize import jacobians, state_scales  # noqa: E402
from tether_env.physics import core, symbolic, thrust  # noqa: E402
from tether_env.physics.model import RK4_SUBSTEP_S, pack_params  # noqa: E402
from tether_env.physics.params import BULGE_AMPLITUDE_RANGE, TetherModel  # noqa: E402
from tether_env.physics.state import (  # noqa: E402
    LAMBDA,
    N_INPUT,
    N_LINEAR_STATE,
    N_STATE,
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
from tether_env.physics.thrust import BULGE_TRACKING_CODE, HELD_CODE, ThrustLaw  # noqa: E402

#: The agreement required of the rhs, the tension and the RK4 step, relative (see :func:`_relative_errors`).
RTOL = 1e-10
#: The floor of the relative error's denominator, as a fraction of the component's median size over the sample:
#: at an equilibrium the accelerations are differences of forces that cancel to rounding, so their own size is
#: no scale for a rounding error; the component's typical size over the sample (mostly states away from the
#: equilibrium) is. The median, not the RMS: the far states' accelerations have a heavy tail.
FLOOR_FRACTION = 1e-3
#: Samples per equilibrium for the rhs (three equilibria) and in all for the RK4 step.
N_RHS_PER_EQUILIBRIUM = 1500
N_RK4 = 600
#: The environment's control period: five RK4 substeps of 0.1 s.
RK4_STEPS = 5

#: Half-widths of the uniform state perturbations: near the equilibrium (the observation's scales) and far from
#: it (tens of km, the tether swung by half a radian, the probe tumbling past edge-on).
NEAR = np.array([10e3, 0.05, 0.3, 50.0, 4e-6, 1e-4, 0.5, np.pi])
FAR = np.array([30e3, 0.5, 1.2, 150.0, 3e-5, 2e-3, 1.5, np.pi])
#: The physical constants moved in the random parameter vectors, each by a factor drawn from
#: ``[1 - spread, 1 + spread]``: 20% for the masses, lengths and coefficients; 1% for mu and 0.3% (10 km) for the
#: density's reference radius, which would otherwise move the probe out of its atmosphere or crash it.
PHYSICAL_SPREAD = {
    core.P_MU: 0.01,
    core.P_OMEGA_P: 0.2,
    core.P_R_REF: 0.003,
    **{getattr(core, f"P_{name.upper()}"): 0.2 for name in ("H", "m_o", "eta", "l_t", "d", "C_Dt", "m_p", "A_p")},
    **{getattr(core, f"P_{name.upper()}"): 0.2 for name in ("C_Dp", "A_s", "C_Ds", "r_cp", "I_p")},
}


@pytest.fixture(scope="module")
def equilibria() -> list[Equilibrium]:
    """Three equilibria: the paper's lambda = 0.5 and lambda = -0.3 on the 300 km tether (64 quadrature nodes),
    lambda = 0 on a 240 km one (56 nodes: a second function size)."""
    return [
        equilibrium_at(TetherModel(), 0.5),
        equilibrium_at(TetherModel(), -0.3),
        equilibrium_at(TetherModel().replace(l_t=240e3), 0.0),
    ]


def _random_params(model: TetherModel, rng: np.random.Generator) -> np.ndarray:
    """A packed vector of ``model`` with random options (and 5% of them in vacuum) and its physical constants
    moved (:data:`PHYSICAL_SPREAD`)."""
    options = {
        "density_scale": float(np.exp(rng.uniform(np.log(0.3), np.log(3.0)))),
        "bulge_amplitude": float(rng.uniform(*BULGE_AMPLITUDE_RANGE)),
        "bulge_apex_longitude_rad": float(rng.uniform(-np.pi, np.pi)),
        "thrust_law": str(rng.choice([law.value for law in ThrustLaw])),
        "tether_drag": str(rng.choice(["paper", "exact"])),
        "atmosphere": bool(rng.uniform() > 0.05),
    }
    p = pack_params(model.replace(**options))
    for slot, spread in PHYSICAL_SPREAD.items():
        p[slot] *= 1.0 + rng.uniform(-spread, spread)
    return p


def _random_case(eq: Equilibrium, rng: np.random.Generator, far: bool) -> tuple[np.ndarray, np.ndarray]:
    """A state and an input: at the equilibrium (5%), near it (45%, or 95% unless ``far``) or far from it (50%, if
    ``far``); of those, 5% have the tether within 0.03 rad of horizontal, where the paper's drag takes its power
    series."""
    x = eq.x.copy()
    u = eq.u.copy()
    draw = rng.uniform()
    if draw < 0.05:
        return x, u
    x += rng.uniform(-1.0, 1.0, N_STATE) * (FAR if far and draw >= 0.5 else NEAR)
    if rng.uniform() < 0.05:
        x[THETA_T] = rng.choice([-1.0, 1.0]) * np.pi / 2 + rng.uniform(-0.03, 0.03)
    u[LAMBDA] = rng.uniform(-1.0, 1.0)
    u[THRUST_X] *= rng.uniform(0.5, 1.5)
    u[THRUST_Y] *= rng.uniform(0.5, 1.5)
    return x, u


def _samples(equilibria: list[Equilibrium], n_per_equilibrium: int, seed: int, far: bool = True) -> list[tuple]:
    """``[(X (n, 8), U (n, 3), P (n, n_p))]``, one group per equilibrium (each has one quadrature size)."""
    rng = np.random.default_rng(seed)
    groups = []
    for eq in equilibria:
        cases = [_random_case(eq, rng, far) for _ in range(n_per_equilibrium)]
        X = np.array([c[0] for c in cases])
        U = np.array([c[1] for c in cases])
        P = np.array([_random_params(eq.model, rng) for _ in range(n_per_equilibrium)])
        groups.append((X, U, P))
    return groups


@pytest.fixture(scope="module")
def rhs_samples(equilibria) -> list[tuple]:
    return _samples(equilibria, N_RHS_PER_EQUILIBRIUM, seed=17)


@functools.lru_cache
def _rhs_function(n_quad: int) -> casadi.Function:
    return symbolic.rhs_function(n_quad)


@functools.lru_cache
def _rk4_function(dt: float, n_steps: int, n_quad: int) -> casadi.Function:
    return symbolic.rk4_function(dt, n_steps, n_quad)


@functools.lru_cache
def _jacobian_function(n_quad: int) -> casadi.Function:
    x = casadi.SX.sym("x", N_STATE)
    u = casadi.SX.sym("u", N_INPUT)
    p = casadi.SX.sym("p", symbolic.n_params(n_quad))
    xdot, _ = symbolic.derivatives(x, u, p, n_quad)
    return casadi.Function("jacobians", [x, u, p], [casadi.jacobian(xdot, x), casadi.jacobian(xdot, u)])


def _core_rhs(X: np.ndarray, U: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xdot = np.empty_like(X)
    tension = np.empty(len(X))
    for i in range(len(X)):
        tension[i] = core.derivatives(X[i], U[i], P[i], xdot[i])
    return xdot, tension


def _casadi_batch(f: casadi.Function, X: np.ndarray, U: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, ...]:
    """``f`` on the rows of ``X, U, P`` in one call of its map; its outputs, one row per sample."""
    outputs = f.map(len(X))(X.T, U.T, P.T)
    return tuple(np.array(out).T for out in outputs)


def _relative_errors(value: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``|value - reference| / max(|reference|, floor)`` per sample and component, the floor
    :data:`FLOOR_FRACTION` times the component's median size over the sample (1 where that is 0)."""
    reference = reference.reshape(len(reference), -1)
    value = value.reshape(reference.shape)
    typical = np.median(np.abs(reference), axis=0)
    floor = np.where(typical > 0.0, FLOOR_FRACTION * typical, 1.0)
    return np.abs(value - reference) / np.maximum(np.abs(reference), floor)


def _rhs_errors(groups: list[tuple], perturb=None) -> tuple[float, float]:
    """The largest relative errors of the CasADi rhs and tension against the core over ``groups``;
    ``perturb(P)`` changes the CasADi side's parameters (to show a mismatch)."""
    worst_rhs, worst_tension = 0.0, 0.0
    for X, U, P in groups:
        ref_xdot, ref_tension = _core_rhs(X, U, P)
        assert np.all(np.isfinite(ref_xdot)) and np.all(np.isfinite(ref_tension))
        f = _rhs_function(symbolic.n_quad_of(P[0]))
        xdot, tension = _casadi_batch(f, X, U, P if perturb is None else perturb(P.copy()))
        worst_rhs = max(worst_rhs, float(_relative_errors(xdot, ref_xdot).max()))
        worst_tension = max(worst_tension, float(_relative_errors(tension, ref_tension).max()))
    return worst_rhs, worst_tension


def test_rhs_and_tension_match_the_core(rhs_samples):
    n_series = sum(
        int(np.sum(np.abs(P[:, core.P_L_T] * np.cos(X[:, THETA_T]) / P[:, core.P_H]) < 1.0)) for X, _, P in rhs_samples
    )
    assert n_series >= 20  # the power-series branch of the paper's tether drag is exercised
    for _, _, P in rhs_samples:  # both thrust laws, both drag models and the vacuum are in every group
        assert set(P[:, core.P_THRUST_LAW]) == {law.code for law in ThrustLaw}
        assert set(P[:, core.P_EXACT_TETHER_DRAG]) == {0.0, 1.0}
        assert np.any(P[:, core.P_RHO0] == 0.0)
    worst_rhs, worst_tension = _rhs_errors(rhs_samples)
    assert worst_rhs <= RTOL
    assert worst_tension <= RTOL


#: The slots of the packed vector that the rhs must read (the test below also finds them read by the core).
READ_BY_THE_RHS = (
    *("mu", "Omega_P", "rho0", "r_ref", "H", "m_o", "eta", "l_t", "d", "C_Dt", "m_p", "A_p", "C_Dp", "A_s"),
    *("C_Ds", "r_cp", "I_p", "exact_tether_drag", "bulge_eps", "bulge_phi", "thrust_law"),
    *("quadrature nodes", "quadrature weights"),
)


def _perturbation(name: str):
    """A change of the packed vectors ``P`` (in place) for the slot ``name`` of ``core.PARAM_NAMES`` (or the
    quadrature nodes or weights, as a block): by one part in a million (plus 1e-6 where a slot is 0), the
    bulge's phase by a microradian, the two codes flipped (held to bulge tracking and any other to held)."""
    if name in ("quadrature nodes", "quadrature weights"):
        offset = 0 if name == "quadrature nodes" else 1

        def change(P):
            n_quad = symbolic.n_quad_of(P[0])
            start = core.P_QUAD + offset * n_quad
            P[:, start : start + n_quad] *= 1.0 + 1e-6

        return change
    index = core.PARAM_NAMES.index(name)

    def change(P):
        if index == core.P_EXACT_TETHER_DRAG:
            P[:, index] = np.where(P[:, index] == 0.0, 1.0, 0.0)
        elif index == core.P_THRUST_LAW:
            P[:, index] = np.where(P[:, index] == HELD_CODE, BULGE_TRACKING_CODE, HELD_CODE)
        elif index == core.P_BULGE_PHI:
            P[:, index] += 1e-6
        else:
            P[:, index] = P[:, index] * (1.0 + 1e-6) + np.where(P[:, index] == 0.0, 1e-6, 0.0)

    return change


# Every slot but the quadrature's count, fixed at build time (it sets the vector's length:
# test_parameter_length_is_checked).
SLOTS = [name for name in core.PARAM_NAMES if name != "n_quad"] + ["quadrature nodes", "quadrature weights"]


@pytest.mark.parametrize("name", SLOTS)
def test_every_parameter_the_core_reads_is_read(rhs_samples, name):
    """The comparison can fail: a slot that the core's rhs reads, moved by a part in a million on the CasADi side
    alone (or a code flipped), is seen far beyond the tolerance, so the symbolic model reads every slot the core
    does; and a slot the core does not read in the rhs (the station-keeping law's) the symbolic one ignores."""
    subsample = [(X[:200], U[:200], P[:200]) for X, U, P in rhs_samples]
    change = _perturbation(name)
    core_change, worst_mismatch = 0.0, 0.0
    for X, U, P in subsample:
        reference, _ = _core_rhs(X, U, P)
        moved = P.copy()
        change(moved)
        core_moved, _ = _core_rhs(X, U, moved)
        core_change = max(core_change, float(_relative_errors(core_moved, reference).max()))
        xdot, _ = _casadi_batch(_rhs_function(symbolic.n_quad_of(P[0])), X, U, moved)
        worst_mismatch = max(worst_mismatch, float(_relative_errors(xdot, reference).max()))
        assert float(_relative_errors(xdot, core_moved).max()) <= RTOL  # and the two agree on the moved vector
    if name in READ_BY_THE_RHS:
        assert core_change > 100 * RTOL, f"the core's rhs no longer reads {name}"
    if core_change > 100 * RTOL:
        assert worst_mismatch > 100 * RTOL, name
    else:
        assert worst_mismatch <= RTOL, name


def test_parameter_length_is_checked(equilibria):
    p = pack_params(equilibria[0].model)
    n_quad = symbolic.n_quad_of(p)
    assert symbolic.n_params(n_quad) == p.size
    with pytest.raises(ValueError, match="quadrature nodes"):
        symbolic.n_quad_of(p[:-1])
    short = pack_params(equilibria[2].model)
    assert symbolic.n_quad_of(short) != n_quad
    with pytest.raises(RuntimeError):  # a function of one quadrature size refuses a vector of another
        symbolic.rhs_function(n_quad)(equilibria[2].x, equilibria[2].u, short)


def test_a_changed_thrust_table_is_refused_at_build_time(monkeypatch):
    """A law added to the thrust table (here: a code changed) and not mirrored here stops the build."""
    changed = dict(thrust._CODES)
    changed[ThrustLaw.HELD] = 7
    monkeypatch.setattr(thrust, "_CODES", MappingProxyType(changed))
    with pytest.raises(NotImplementedError, match="thrust-law table"):
        symbolic.rhs_function(64)


def test_codes_outside_the_table_act_as_in_the_core(equilibria):
    """The core applies the held thrust for the held code only, the bulge factor for any other; so does the
    symbolic model, for codes outside the table too (the packed vector's setters never write them)."""
    eq = equilibria[0]
    p = pack_params(eq.model.replace(bulge_amplitude=0.5, bulge_apex_longitude_rad=1.0))
    x = eq.x.copy()
    x[PHI] = 0.3
    f = _rhs_function(symbolic.n_quad_of(p))
    for code in (*(law.code for law in ThrustLaw), -1.0, 0.5, 3.0):
        p[core.P_THRUST_LAW] = code
        ref = np.empty(N_STATE)
        core.derivatives(x, eq.u, p, ref)
        np.testing.assert_array_equal(np.array(f(x, eq.u, p)[0]).ravel(), ref)


@pytest.fixture(scope="module")
def rk4_samples(equilibria) -> list[tuple]:
    """Near the equilibria only: from the far states (a probe tumbling 30 km deep) a 0.5 s step diverges."""
    return _samples(equilibria, N_RK4 // len(equilibria), seed=18, far=False)


def _rk4_errors(groups: list[tuple], dt: float, n_steps: int, casadi_dt: float, casadi_steps: int) -> tuple:
    worst_state, worst_tension = 0.0, 0.0
    for X, U, P in groups:
        ref = np.empty_like(X)
        ref_tension = np.array([core.rk4(X[i], U[i], P[i], dt, n_steps, ref[i]) for i in range(len(X))])
        assert np.all(np.isfinite(ref))
        step = _rk4_function(casadi_dt, casadi_steps, symbolic.n_quad_of(P[0]))
        x_next, tension = _casadi_batch(step, X, U, P)
        worst_state = max(worst_state, float(_relative_errors(x_next, ref).max()))
        worst_tension = max(worst_tension, float(_relative_errors(tension, ref_tension).max()))
    return worst_state, worst_tension


def test_rk4_step_matches_the_core(rk4_samples):
    worst_state, worst_tension = _rk4_errors(rk4_samples, RK4_SUBSTEP_S, RK4_STEPS, RK4_SUBSTEP_S, RK4_STEPS)
    assert worst_state <= RTOL
    assert worst_tension <= RTOL


@pytest.mark.parametrize(("casadi_dt", "casadi_steps"), [(RK4_SUBSTEP_S * (1.0 + 1e-6), RK4_STEPS), (0.125, 4)])
def test_rk4_comparison_can_fail(rk4_samples, casadi_dt, casadi_steps):
    """A step a part in a million long, or the same period in other substeps, is seen."""
    subsample = [(X[:50], U[:50], P[:50]) for X, U, P in rk4_samples]
    worst_state, _ = _rk4_errors(subsample, RK4_SUBSTEP_S, RK4_STEPS, casadi_dt, casadi_steps)
    assert worst_state > 100 * RTOL


#: Jacobian agreement in the paper's normalised units (``A_n = S^-1 A S``, ``B_n = S^-1 B S_u``), relative to
#: the largest entry of each row. Both sides are exact derivatives evaluated in floating point, by different
#: operations (complex arithmetic against CasADi's chain rule), so they differ by rounding only: a few ulps of
#: the terms summed into each entry, and the terms are at most the row's scale times the cancellation between
#: the gravity, the centrifugal force and the aerodynamic forces (a factor of order 100 at these equilibria);
#: 1e-12 leaves room above the ~1e-14 measured and is far below what any wrong term gives (a Jacobian at a
#: state 1 m away differs by ~1e-7, test_jacobian_comparison_can_fail).
JACOBIAN_RTOL = 1e-12


def _jacobian_error(eq: Equilibrium, x: np.ndarray, at: np.ndarray | None = None) -> float:
    """The largest row-relative difference of CasADi's (A, B) at ``x`` (``at``: the complex step's state, if
    another) from :func:`tether_env.analysis.linearize.jacobians`, normalised; both with phi = 0 and dropped."""
    x = x.copy()
    x[PHI] = 0.0  # linear_rhs sets it to zero
    reference = Equilibrium(eq.model, eq.lam, x if at is None else at, eq.u, residual=np.nan)
    A_ref, B_ref = jacobians(reference)
    p = pack_params(eq.model)
    A, B = (np.array(m) for m in _jacobian_function(symbolic.n_quad_of(p))(x, eq.u, p))
    A, B = A[:N_LINEAR_STATE, :N_LINEAR_STATE], B[:N_LINEAR_STATE]
    S = state_scales(eq)
    f_ref = eq.model.total_mass * eq.x[R] * eq.x[PHI_DOT] ** 2
    S_u = np.array([1.0, f_ref, f_ref])
    worst = 0.0
    for mine, theirs, columns in ((A, A_ref, S), (B, B_ref, S_u)):
        mine_n = mine * columns[None, :] / S[:, None]
        theirs_n = theirs * columns[None, :] / S[:, None]
        row_scale = np.max(np.abs(np.hstack([A_ref * S[None, :], B_ref * S_u[None, :]])), axis=1) / S
        row_scale[row_scale == 0.0] = 1.0
        worst = max(worst, float(np.max(np.abs(mine_n - theirs_n) / row_scale[:, None])))
    return worst


JACOBIAN_PLANTS = {
    "paper drag, held": {},
    "exact drag, held": {"tether_drag": "exact"},
    "paper drag, bulge tracking": {"bulge_amplitude": 0.25, "thrust_law": "bulge_tracking"},
    "exact drag, bulge tracking, dense": {
        "tether_drag": "exact",
        "bulge_amplitude": 0.4,
        "bulge_apex_longitude_rad": 0.7,
        "thrust_law": "bulge_tracking",
        "density_scale": 1.5,
    },
}


@pytest.mark.parametrize("plant", list(JACOBIAN_PLANTS))
def test_jacobians_match_the_complex_step(equilibria, plant):
    rng = np.random.default_rng(19)
    for base in equilibria:
        eq = Equilibrium(base.model.replace(**JACOBIAN_PLANTS[plant]), base.lam, base.x, base.u, base.residual)
        states = [eq.x] + [eq.x + rng.uniform(-1.0, 1.0, N_STATE) * NEAR for _ in range(4)]
        for x in states:
            assert _jacobian_error(eq, x) <= JACOBIAN_RTOL


def test_jacobian_comparison_can_fail(equilibria):
    """The Jacobians 1 m of altitude apart differ beyond the tolerance."""
    eq = equilibria[0]
    elsewhere = eq.x.copy()
    elsewhere[R] += 1.0
    assert _jacobian_error(eq, eq.x, at=elsewhere) > 100 * JACOBIAN_RTOL


def test_jacobian_wrt_phi_and_the_thrust_law(equilibria):
    """The column the linear analysis drops: with a bulge the accelerations depend on phi, through the density
    and, under bulge tracking, the thrust; checked against central differences of the core."""
    eq = equilibria[0]
    for law in ThrustLaw:
        p = pack_params(eq.model.replace(bulge_amplitude=0.3, bulge_apex_longitude_rad=0.4, thrust_law=law))
        A, _ = _jacobian_function(symbolic.n_quad_of(p))(eq.x, eq.u, p)
        column = np.array(A)[:, PHI]
        h = 1e-5
        plus, minus = np.empty(N_STATE), np.empty(N_STATE)
        x = eq.x.copy()
        x[PHI] += h
        core.derivatives(x, eq.u, p, plus)
        x[PHI] -= 2 * h
        core.derivatives(x, eq.u, p, minus)
        np.testing.assert_allclose(column, (plus - minus) / (2 * h), rtol=1e-6, atol=1e-9 * np.abs(column).max())
        assert np.all(column[[R, THETA_T, THETA_P, PHI]] == 0.0)
        assert np.abs(column[[R_DOT, PHI_DOT, THETA_T_DOT, THETA_P_DOT]]).min() > 0.0


def test_missing_casadi_names_the_extra(monkeypatch):
    """Without casadi, importing the module says how to install it."""
    monkeypatch.setitem(sys.modules, "casadi", None)  # `import casadi` raises ImportError
    monkeypatch.delitem(sys.modules, "tether_env.physics.symbolic")
    with pytest.raises(ImportError, match=r'pip install -c constraints\.txt -e "\.\[nmpc\]"'):
        importlib.import_module("tether_env.physics.symbolic")


def test_the_package_imports_without_casadi():
    """casadi is optional: the package, the physics and the analysis import with it hidden."""
    code = (
        "import sys; sys.modules['casadi'] = None\n"
        "import tether_env, tether_env.physics.model, tether_env.analysis.linearize\n"
        "assert 'tether_env.physics.symbolic' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_builders_refuse_bad_arguments():
    with pytest.raises(ValueError, match="n_quad"):
        symbolic.rhs_function(0)
    with pytest.raises(ValueError, match="n_steps"):
        symbolic.rk4_function(0.1, 0, 64)
    with pytest.raises(ValueError, match="dt"):
        symbolic.rk4_function(-0.1, 5, 64)


def _median_time(call, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def report() -> None:
    """Print the largest errors of the comparisons above and the build and evaluation times (docs/symbolic.md):
    ``python -m tests.test_symbolic``."""
    eqs = [
        equilibrium_at(TetherModel(), 0.5),
        equilibrium_at(TetherModel(), -0.3),
        equilibrium_at(TetherModel().replace(l_t=240e3), 0.0),
    ]
    groups = _samples(eqs, N_RHS_PER_EQUILIBRIUM, seed=17)
    worst_rhs, worst_tension = _rhs_errors(groups)
    print(f"rhs, {3 * N_RHS_PER_EQUILIBRIUM} samples: max relative error {worst_rhs:.3g}, tension {worst_tension:.3g}")
    rk4_groups = _samples(eqs, N_RK4 // len(eqs), seed=18, far=False)
    worst_state, worst_tension = _rk4_errors(rk4_groups, RK4_SUBSTEP_S, RK4_STEPS, RK4_SUBSTEP_S, RK4_STEPS)
    print(f"rk4 0.5 s (5 x 0.1 s), {N_RK4} samples: max relative error {worst_state:.3g}, tension {worst_tension:.3g}")
    rng = np.random.default_rng(19)
    worst_jacobian = 0.0
    for options in JACOBIAN_PLANTS.values():
        for base in eqs:
            eq = Equilibrium(base.model.replace(**options), base.lam, base.x, base.u, base.residual)
            for x in [eq.x] + [eq.x + rng.uniform(-1.0, 1.0, N_STATE) * NEAR for _ in range(4)]:
                worst_jacobian = max(worst_jacobian, _jacobian_error(eq, x))
    print(f"Jacobians (A, B) against the complex step: max row-relative error {worst_jacobian:.3g}")

    eq = eqs[0]
    p = pack_params(eq.model)
    n_quad = symbolic.n_quad_of(p)
    print(f"times, n_quad = {n_quad} (p of {p.size}), median of repeats:")
    print(f"  build rhs_function: {_median_time(lambda: symbolic.rhs_function(n_quad), 5) * 1e3:.0f} ms")
    print(
        f"  build rk4_function(0.1, 5): {_median_time(lambda: symbolic.rk4_function(0.1, 5, n_quad), 3) * 1e3:.0f} ms"
    )
    print(
        f"  build the Jacobian function: {_median_time(lambda: _jacobian_function.__wrapped__(n_quad), 3) * 1e3:.0f} ms"
    )
    rhs = symbolic.rhs_function(n_quad)
    step = symbolic.rk4_function(0.1, 5, n_quad)
    jac = _jacobian_function(n_quad)
    out = np.empty(N_STATE)
    x, u = eq.x, eq.u
    print(
        f"  rhs, one call from Python: CasADi {_median_time(lambda: rhs(x, u, p), 2000) * 1e6:.0f} us, "
        f"numba {_median_time(lambda: core.derivatives(x, u, p, out), 2000) * 1e6:.1f} us"
    )
    print(
        f"  rk4 step, one call from Python: CasADi {_median_time(lambda: step(x, u, p), 500) * 1e6:.0f} us, "
        f"numba {_median_time(lambda: core.rk4(x, u, p, 0.1, 5, out), 2000) * 1e6:.1f} us"
    )
    print(f"  Jacobians (8x8, 8x3), one call: CasADi {_median_time(lambda: jac(x, u, p), 500) * 1e6:.0f} us")
    n = 1000
    X, U, P = np.tile(x, (n, 1)).T, np.tile(u, (n, 1)).T, np.tile(p, (n, 1)).T
    rhs_map, step_map = rhs.map(n), step.map(n)
    print(
        f"  rhs in a map of {n}: {_median_time(lambda: rhs_map(X, U, P), 5) / n * 1e6:.1f} us a sample; "
        f"rk4 step: {_median_time(lambda: step_map(X, U, P), 3) / n * 1e6:.0f} us a sample"
    )
    print(f"  instructions: rhs {rhs.n_instructions()}, rk4 step {step.n_instructions()}")


if __name__ == "__main__":
    report()
