"""The bulge's periodic orbit of the nonlinear model with the altitude held: the reference the LQR and the NMPC
track when ``reference="periodic"``.

The linear regulator (:func:`tether_env.analysis.disturbance.bulge_regulator`) gives the periodic steady state
``x_eq + Pi w``, ``lambda_eq + Gamma w`` along which the *linear* model holds the altitude exactly. A 25% bulge
is not a small disturbance: on the nonlinear plant with the thrust held, the reference LQR that tracks the
linear steady state, started at the equilibrium without an offset, settles to a periodic altitude error of
0.77 km half-range, and the NMPC with ``lqr_held``'s weights to 1.40 km (docs/nmpc.md, "A periodic reference").
The nonlinear model does have a periodic orbit with the altitude held to within a micrometre, but its
lambda and tether angle carry harmonics and a mean shift that the linear steady state has not (on the held
thrust at 25%, lambda over the orbit spans 0.12 to 0.69 against the linear 0.31 to 0.69).

This module finds that orbit by direct multiple shooting on the CasADi twin of the physics
(:mod:`tether_env.physics.symbolic`):

* **Nodes**: one per control period, ``N = round(T_eq / control_period_s)`` over one orbit, the interval the
  environment's RK4 substeps with lambda held (what the environment applies); the period ``T`` is a variable
  (the orbit with the altitude held turns at a rate slightly off the equilibrium's: 6,609.9 s against
  6,608.6 s on the held thrust at 25%), each interval ``T / N``.
* **Constraints**: every interval's defect; periodicity, the last node's successor the first node with the
  longitude advanced by 2 pi; the first node's longitude (the bulge phase psi, the model's apex at 0) zero.
* **Objective**: the mean of ``(dR / 1 km)^2`` with ``rho`` times the mean of ``(lambda - lambda_eq)^2``,
  which selects one orbit among those that hold the altitude (``rho`` small: the altitude comes first).
* **Solver**: IPOPT with a limited-memory Hessian, from the linear steady state; the node function compiled
  with its Jacobian as the NMPC's model is (:func:`agents.controllers.nmpc.compiled`). On the held thrust
  at 25%: 7 iterations to IPOPT's tolerance, 30 s here beside two training runs (and 20 s to compile the
  model the first time); the result is cached on disk under the problem's hash (:data:`DEFAULT_CACHE`), so
  that an agent built twice solves once.

It lives beside the controllers that use it, not in :mod:`tether_env.analysis`, because it needs CasADi and
the NMPC's compiled-function cache.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.controllers.nmpc import DEFAULT_CACHE, _casadi, compiled, planner_params
from tether_env.analysis.disturbance import bulge_regulator
from tether_env.analysis.linearize import linearize
from tether_env.physics.params import check_integer, check_range
from tether_env.physics.state import N_LINEAR_STATE, N_STATE, PHI, R

#: The objective's weight on lambda's deviation against the altitude's (both squared, lambda unitless, the
#: altitude in km): small, so the altitude is held first.
DEFAULT_LAMBDA_WEIGHT = 1e-3
#: The defects' scale per state (SI), so that IPOPT sees them of order one.
_DEFECT_SCALE = np.array([1e2, 1e-3, 1e-2, 0.1, 1e-7, 1e-6, 1e-3, 1e-3])
#: Bump when the problem's formulation changes, so that cached orbits of the old one are not reused.
_FORMULATION = 1


@dataclass(frozen=True)
class PeriodicOrbit:
    """The nonlinear model's periodic orbit under the bulge, with the altitude held.

    Attributes
    ----------
    psi
        (N,) the bulge phase at the nodes, rad, from 0, increasing (the state's longitude: the model's apex
        is at 0).
    x
        (N, 8) the state at the nodes, SI.
    lam
        (N,) lambda over the interval from each node.
    period_s
        The orbit's period, s.
    x_eq, lam_eq
        The equilibrium the deviations are taken from.
    bulge_amplitude
        The bulge amplitude the orbit is for.
    status
        IPOPT's return status.
    """

    psi: NDArray[np.float64]
    x: NDArray[np.float64]
    lam: NDArray[np.float64]
    period_s: float
    x_eq: NDArray[np.float64]
    lam_eq: float
    bulge_amplitude: float
    status: str
    _table: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # The lookup table: the deviations resampled on a uniform grid of phases (one more point closes the
        # cycle), so that a lookup is an index and a weight, not a search.
        n = self.psi.size
        grid = 2.0 * math.pi * np.arange(n + 1) / n
        deviations = np.column_stack([self.x[:, :N_LINEAR_STATE] - self.x_eq[:N_LINEAR_STATE], self.lam - self.lam_eq])
        table = np.stack(
            [np.interp(grid, self.psi, deviations[:, i], period=2.0 * math.pi) for i in range(deviations.shape[1])],
            axis=-1,
        )
        object.__setattr__(self, "_table", table)

    def steady_state(
        self, bulge_amplitude: float, sin_psi: NDArray, cos_psi: NDArray
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(dx (..., 7), dlambda (...))`` at bulge phases given by their sines and cosines: the deviations of
        the orbit from the equilibrium, linear between nodes (the interface of
        :meth:`tether_env.analysis.disturbance.BulgeRegulator.steady_state`).

        Raises
        ------
        ValueError
            If ``bulge_amplitude`` is not the amplitude the orbit was solved for.
        """
        if not math.isclose(float(bulge_amplitude), self.bulge_amplitude, rel_tol=1e-12, abs_tol=1e-15):
            raise ValueError(
                f"bulge_amplitude = {bulge_amplitude!r}: this periodic orbit was solved for {self.bulge_amplitude}"
            )
        table = self._table
        n = table.shape[0] - 1
        psi = np.arctan2(np.asarray(sin_psi, dtype=float), np.asarray(cos_psi, dtype=float))
        position = np.mod(psi, 2.0 * math.pi) * (n / (2.0 * math.pi))
        index = np.minimum(position.astype(np.int64), n - 1)
        weight = (position - index)[..., None]
        values = (1.0 - weight) * table[index] + weight * table[index + 1]
        return values[..., :N_LINEAR_STATE], values[..., N_LINEAR_STATE]


def _node_function(task: Any, p: NDArray[np.float64], cache_dir: Path) -> Any:
    """``pnode(x (8), lam, h) -> x_next (8)``: ``task.substeps`` RK4 steps of ``h`` s with lambda held and the
    thrust at the equilibrium's command, compiled with its Jacobian."""
    casadi = _casadi()
    from tether_env.physics import symbolic

    x = casadi.SX.sym("x", N_STATE)
    lam = casadi.SX.sym("lam")
    h = casadi.SX.sym("h")
    u = casadi.vertcat(lam, float(task.equilibrium.u[1]), float(task.equilibrium.u[2]))
    x_next, _ = symbolic.rk4_step(x, u, casadi.DM(p), h, task.substeps, symbolic.n_quad_of(p))
    node = casadi.Function("pnode", [x, lam, h], [x_next], ["x", "lam", "h"], ["o"])
    out = casadi.SX.sym("o", N_STATE)
    jac = casadi.Function(
        "jac_pnode",
        [x, lam, h, out],
        [casadi.jacobian(x_next, x), casadi.jacobian(x_next, lam), casadi.jacobian(x_next, h)],
        ["x", "lam", "h", "out_o"],
        ["jac_o_x", "jac_o_lam", "jac_o_h"],
    )
    return compiled(node, cache_dir, jacobian=jac)


def _cache_key(task: Any, p: NDArray[np.float64], lambda_weight: float) -> str:
    parts = [
        np.asarray(p, dtype=float).tobytes(),
        np.asarray(task.x_eq, dtype=float).tobytes(),
        np.asarray(task.equilibrium.u, dtype=float).tobytes(),
        np.array([task.lam_eq, task.control_period_s, task.substeps, lambda_weight, _FORMULATION]).tobytes(),
    ]
    return hashlib.sha256(b"".join(parts)).hexdigest()[:20]


def periodic_orbit(
    task: Any,
    lambda_weight: float = DEFAULT_LAMBDA_WEIGHT,
    cache_dir: str | Path = DEFAULT_CACHE,
    max_iterations: int = 200,
    refresh: bool = False,
) -> PeriodicOrbit:
    """The planner's model's periodic orbit with the altitude held (see the module docstring).

    Parameters
    ----------
    task
        The :class:`~tether_env.envs.atmotether.AtmoTetherTask`: its nominal model, configured bulge amplitude,
        thrust law (station keeping as bulge tracking, as the NMPC predicts it), control period and substeps.
    lambda_weight
        ``rho``, the objective's weight on lambda's squared deviation, > 0.
    cache_dir
        Where the compiled node function and the solved orbit are kept.
    max_iterations
        IPOPT's iteration budget.
    refresh
        Solve even where the cache holds this orbit (and replace it there).

    Raises
    ------
    ValueError
        If the bulge amplitude is zero (the orbit is then the equilibrium: use the linear reference),
        ``lambda_weight`` is not positive or ``max_iterations`` not an integer in [1, 10000].
    RuntimeError
        If IPOPT does not converge (the message gives its status).
    """
    check_range("lambda_weight", lambda_weight, 0.0, low_open=True)
    check_integer("max_iterations", max_iterations, 1, 10_000)
    amplitude = float(task.config.resolved("bulge_amplitude"))
    if amplitude <= 0.0:
        raise ValueError("bulge_amplitude = 0: there is no bulge cycle; the periodic orbit is the equilibrium")
    p = planner_params(task)
    cache_dir = Path(cache_dir)
    cached = cache_dir / f"periodic_{_cache_key(task, p, float(lambda_weight))}.npz"
    if cached.exists() and not refresh:
        with np.load(cached) as d:
            return PeriodicOrbit(
                psi=d["psi"], x=d["x"], lam=d["lam"], period_s=float(d["period_s"]), x_eq=task.x_eq.copy(),
                lam_eq=float(task.lam_eq), bulge_amplitude=amplitude, status=str(d["status"]),
            )  # fmt: skip

    casadi = _casadi()
    node = _node_function(task, p, cache_dir)
    omega = float(task.equilibrium.orbital_rate)
    period_eq = 2.0 * math.pi / omega
    n = round(period_eq / task.control_period_s)
    x_eq, lam_eq = np.asarray(task.x_eq, dtype=float), float(task.lam_eq)

    X = casadi.MX.sym("X", N_STATE, n)
    L = casadi.MX.sym("L", n)
    T = casadi.MX.sym("T")
    advance = np.zeros(N_STATE)
    advance[PHI] = 2.0 * math.pi
    successor = casadi.horzcat(X[:, 1:], X[:, 0] + casadi.DM(advance))
    out = node.map(n, "serial")(X, L.T, casadi.repmat(T / (n * task.substeps), 1, n))
    g = casadi.vertcat(
        casadi.vec(casadi.mtimes(casadi.diag(casadi.DM(1.0 / _DEFECT_SCALE)), out - successor)), X[PHI, 0]
    )
    dh = (X[R, :].T - x_eq[R]) / 1e3
    f = (casadi.sumsqr(dh) + float(lambda_weight) * casadi.sumsqr(L - lam_eq)) / n
    w = casadi.vertcat(casadi.vec(X), L, T)
    solver = casadi.nlpsol(
        "periodic_orbit",
        "ipopt",
        {"x": w, "f": f, "g": g},
        {
            "print_time": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_iter": int(max_iterations),
                # The dual infeasibility settles at 1e-8 to 1e-9 once the defects are closed (to 1e-11 scaled):
                # at 1e-9 IPOPT iterated 14 more times to no change and stopped at its acceptable level.
                "tol": 1e-8,
                "hessian_approximation": "limited-memory",
                "linear_solver": "mumps",
            },
        },
    )

    # The guess: the linear steady state along the equilibrium's orbit.
    psi0 = omega * task.control_period_s * np.arange(n)
    dx, dlam = bulge_regulator(linearize(task.equilibrium)).steady_state(amplitude, np.sin(psi0), np.cos(psi0))
    X0 = np.tile(x_eq, (n, 1))
    X0[:, :N_LINEAR_STATE] += dx
    X0[:, PHI] = psi0
    w0 = np.concatenate([X0.ravel(), lam_eq + dlam, [period_eq]])
    sol = solver(x0=w0, lbg=0.0, ubg=0.0)
    status = str(solver.stats().get("return_status", ""))
    if not solver.stats().get("success", False):
        raise RuntimeError(f"the periodic orbit's solve did not converge: IPOPT {status}")
    wopt = np.asarray(sol["x"]).ravel()
    x = wopt[: N_STATE * n].reshape(n, N_STATE)
    lam = wopt[N_STATE * n : N_STATE * n + n]
    orbit = PeriodicOrbit(
        psi=x[:, PHI].copy(), x=x, lam=lam, period_s=float(wopt[-1]), x_eq=x_eq.copy(), lam_eq=lam_eq,
        bulge_amplitude=amplitude, status=status,
    )  # fmt: skip
    _save(cached, orbit)
    return orbit


def _save(path: Path, orbit: PeriodicOrbit) -> None:
    """Write the orbit's arrays atomically (a concurrent reader finds a whole file or none)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as tmp:
        np.savez(tmp, psi=orbit.psi, x=orbit.x, lam=orbit.lam, period_s=orbit.period_s, status=orbit.status)
    os.replace(tmp.name, path)


def steady_oscillation_km(agent: Any, env_kwargs: dict[str, Any], orbits: float = 3.0) -> dict[str, float]:
    """Run ``agent`` from the equilibrium itself (no offset, no perturbation, the bulge apex at longitude 0)
    for ``orbits`` orbital periods and return the altitude error over the last one: its mean and half its
    range, km, and whether the tether held (``held``: 1 or 0). What the reference leaves once every transient
    has gone. ``orbits`` >= 1 (the last orbit is the one measured).

    Raises
    ------
    ValueError
        If ``orbits`` is below 1.
    """
    import gymnasium as gym

    from tether_env.envs.observation import OBSERVATION_SCALE

    check_range("orbits", orbits, 1.0)
    period = 2.0 * math.pi / float(agent.equilibrium.orbital_rate)
    env = gym.make(
        "AtmoTether-v0",
        **{
            **env_kwargs,
            "altitude_offset_km": 0.0,
            "attitude_perturbation_rad": 0.0,
            "pitch_rate_perturbation_rad_s": 0.0,
            "bulge_apex_longitude_rad": 0.0,
            "episode_duration_s": orbits * period,
        },
        max_episode_steps=-1,
    )
    obs, _ = env.reset(seed=0)
    errors, done, terminated = [], False, False
    while not done:
        action, _ = agent.predict(obs[None], deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action[0])
        errors.append(float(obs[R]) * OBSERVATION_SCALE[R] / 1e3)
        done = terminated or truncated
    env.close()
    last = np.asarray(errors[-round(period / float(env.unwrapped.task.control_period_s)) :])
    return {"held": float(not terminated), "mean_km": float(last.mean()), "half_range_km": 0.5 * float(np.ptp(last))}


def main(argv: list[str] | None = None) -> None:
    """``python -m agents.controllers.periodic``: the periodic orbit of the model (its period and lambda's
    range beside the linear steady state's), and the altitude oscillation each registered agent leaves from
    the equilibrium with the linear and the periodic reference (the measurements of docs/nmpc.md, "A periodic
    reference")."""
    import argparse
    import json

    import gymnasium as gym

    import tether_env  # noqa: F401 - registers the environment
    from agents.controllers.base import task_of
    from agents.controllers.lqr import REFERENCES
    from agents.controllers.registry import agent_spec

    parser = argparse.ArgumentParser(prog="python -m agents.controllers.periodic", description=main.__doc__)
    parser.add_argument("--thrust-law", default="held", help="the environment's thrust_law (default: held)")
    parser.add_argument("--bulge-amplitude", type=float, default=0.25)
    parser.add_argument("--orbits", type=float, default=3.0, help="orbital periods from the equilibrium")
    parser.add_argument(
        "--agents",
        default="lqr,lqr_periodic,lqr_held,lqr_held_periodic",
        help="registered agents, comma-separated (nmpc and nmpc_held take about a minute an orbit)",
    )
    parser.add_argument(
        "--nmpc", action="store_true", help="also nmpc_held's design with each reference (NMPCAgent(reference=...))"
    )
    args = parser.parse_args(argv)
    if not args.orbits >= 1.0:  # before the solve, not after it
        parser.error(f"--orbits = {args.orbits}: at least 1 (the last orbit is the one measured)")
    env_kwargs = {"thrust_law": args.thrust_law, "bulge_amplitude": args.bulge_amplitude}
    env = gym.make("AtmoTether-v0", **env_kwargs)
    task = task_of(env, "periodic")
    orbit = periodic_orbit(task)
    linear = bulge_regulator(linearize(task.equilibrium))
    _, dlam_linear = linear.steady_state(orbit.bulge_amplitude, np.sin(orbit.psi), np.cos(orbit.psi))
    summary = {
        "period_s": orbit.period_s,
        "equilibrium_period_s": 2.0 * math.pi / float(task.equilibrium.orbital_rate),
        "lambda_range": [float(orbit.lam.min()), float(orbit.lam.max())],
        "linear_lambda_range": [float(orbit.lam_eq + dlam_linear.min()), float(orbit.lam_eq + dlam_linear.max())],
        "max_altitude_error_m": float(np.abs(orbit.x[:, R] - orbit.x_eq[R]).max()),
        "status": orbit.status,
    }
    print(json.dumps({"orbit": summary}), flush=True)
    for name in args.agents.split(","):
        result = steady_oscillation_km(agent_spec(name).build(env), env_kwargs, args.orbits)
        print(json.dumps({"agent": name, **result}), flush=True)
    if args.nmpc:
        from agents.controllers.nmpc import HELD_THRUST_Q, NMPCAgent

        for reference in REFERENCES:
            agent = NMPCAgent(env, Q=HELD_THRUST_Q, reference=reference)
            result = steady_oscillation_km(agent, env_kwargs, args.orbits)
            print(json.dumps({"agent": f"NMPCAgent(Q=HELD_THRUST_Q, reference={reference!r})", **result}), flush=True)


if __name__ == "__main__":
    main()
