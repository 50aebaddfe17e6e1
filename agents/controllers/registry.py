"""The controller registry: every named agent once, with what it is (:class:`AgentKind`) and how it is built.

Adding a controller is one new module with its class and one :class:`AgentSpec` in :data:`AGENT_SPECS`.
Whatever needs to know what an agent is asks its spec: the evaluation pairs every agent with the
:attr:`AgentKind.REFERENCE`, the normalised score is anchored on the reference and the
:attr:`AgentKind.BASELINE`, ``ship`` accepts only the kinds that are trained (:attr:`AgentSpec.shippable`),
and the policy analysis only those with a model folder.

Besides the registered names, :func:`make_agent` accepts ``LABEL=SOURCE``: ``SOURCE`` a trained model folder
(``mine=runs/ppo_s1``) or a policy in any importable module (``mine=package.module:attribute``,
:mod:`agents.controllers.external`).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import gymnasium as gym

from agents.controllers.base import Agent
from agents.controllers.external import as_agent, import_policy, is_reference
from agents.errors import MissingFileError, UnknownNameError

#: Where the shipped models live: ``MODELS_DIR / name`` for every shippable agent.
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"


class AgentKind(enum.Enum):
    """What an agent is."""

    #: The designed controller every other one is paired against (the LQR); the score's 100.
    REFERENCE = "reference"
    #: A fixed law that anchors the normalised score at 0 (lambda held at trim).
    BASELINE = "baseline"
    #: A trained network that commands lambda itself.
    LEARNED = "learned"
    #: A trained correction on the reference's command.
    RESIDUAL = "residual"
    #: A controller that optimises at run time (a model-predictive controller): neither trained nor shipped.
    PLANNER = "planner"
    #: Another designed control law beside the reference (the adaptive LQR): neither trained nor shipped.
    DESIGNED = "designed"
    #: A policy brought from outside the project (``LABEL=module:attribute``).
    EXTERNAL = "external"


#: The kinds whose agents are trained and shipped as model folders.
TRAINED_KINDS = frozenset({AgentKind.LEARNED, AgentKind.RESIDUAL})


@dataclass(frozen=True)
class AgentSpec:
    """One registered agent.

    Parameters
    ----------
    name
        Its name on the command line and in tables.
    kind
        What it is.
    description
        One line for ``--help`` and the docs.
    factory
        Builds the agent for an environment; ``None`` for a trained agent, which loads
        ``MODELS_DIR / name``.
    algorithm
        For a trained agent, the algorithm of the configs it is trained from (``ppo``, ``sac``, ``tqc``).
    """

    name: str
    kind: AgentKind
    description: str
    factory: Callable[[gym.Env], Agent] | None = None
    algorithm: str | None = None

    def __post_init__(self) -> None:
        trained = self.kind in TRAINED_KINDS
        if trained != (self.factory is None) or trained != (self.algorithm is not None):
            raise ValueError(f"agent {self.name!r}: a trained agent has an algorithm and no factory, others a factory")

    @property
    def shippable(self) -> bool:
        """Whether a trained model can be shipped as this agent."""
        return self.kind in TRAINED_KINDS

    @property
    def model_dir(self) -> Path:
        """Where its shipped model folder is (only for :attr:`shippable` agents)."""
        if not self.shippable:
            raise ValueError(f"agent {self.name!r} is a {self.kind.value} agent: it has no model folder")
        return MODELS_DIR / self.name

    def build(self, env: gym.Env) -> Agent:
        """The agent for ``env``."""
        if self.factory is not None:
            return self.factory(env)
        folder = self.model_dir
        if not (folder / "model.zip").exists():
            raise MissingFileError(
                f"agent {self.name!r}: no trained model is shipped in {folder}; train one with "
                f"`atmotether train --config configs/{self.name}.yaml` and ship it with "
                f"`atmotether ship RUN_DIR --as {self.name}`"
            )
        from agents.controllers.sb3 import load_policy_agent

        return load_policy_agent(folder, env)


def _lqr(env: gym.Env) -> Agent:
    from agents.controllers.lqr import LQRAgent

    return LQRAgent(env)


def _lqr_held(env: gym.Env) -> Agent:
    from agents.controllers.lqr import HELD_THRUST_Q_SLOW, LQRAgent

    return LQRAgent(env, Q_slow=HELD_THRUST_Q_SLOW)


def _lqr_periodic(env: gym.Env) -> Agent:
    from agents.controllers.lqr import PERIODIC_BLEND_KM, LQRAgent

    return LQRAgent(env, reference="periodic", reference_blend_km=PERIODIC_BLEND_KM)


def _lqr_held_periodic(env: gym.Env) -> Agent:
    from agents.controllers.lqr import HELD_THRUST_Q_SLOW, PERIODIC_BLEND_KM, LQRAgent

    return LQRAgent(env, Q_slow=HELD_THRUST_Q_SLOW, reference="periodic", reference_blend_km=PERIODIC_BLEND_KM)


def _lqr_adaptive(env: gym.Env) -> Agent:
    from agents.controllers.adaptive import LQRAdaptiveAgent

    return LQRAdaptiveAgent(env)


def _nmpc(env: gym.Env) -> Agent:
    from agents.controllers.nmpc import NMPCAgent

    return NMPCAgent(env)


def _nmpc_held(env: gym.Env) -> Agent:
    from agents.controllers.nmpc import HELD_THRUST_Q, NMPCAgent

    return NMPCAgent(env, Q=HELD_THRUST_Q)


def _nmpc_held_periodic(env: gym.Env) -> Agent:
    from agents.controllers.nmpc import HELD_THRUST_Q, NMPCAgent

    return NMPCAgent(env, Q=HELD_THRUST_Q, reference="periodic", fallback="lqr")


def _nmpc_filter(env: gym.Env, tension_ceiling_N: float | None = None) -> Agent:
    from agents.controllers.lqr import HELD_THRUST_Q_SLOW, PERIODIC_BLEND_KM
    from agents.controllers.nmpc import FILTER_BLOCKS, NMPCAgent

    return NMPCAgent(
        env,
        blocks=FILTER_BLOCKS,
        cost="lqr_filter",
        lqr_Q_slow=HELD_THRUST_Q_SLOW,
        reference="periodic",
        reference_blend_km=PERIODIC_BLEND_KM,
        fallback="lqr",
        tension_ceiling_N=tension_ceiling_N,
    )


def _nmpc_filter_strength(env: gym.Env) -> Agent:
    from tether_env.physics.params import TETHER_STRENGTH_N

    return _nmpc_filter(env, tension_ceiling_N=TETHER_STRENGTH_N)


def _trim(env: gym.Env) -> Agent:
    from agents.controllers.trim import TrimAgent

    return TrimAgent(env)


AGENT_SPECS: MappingProxyType[str, AgentSpec] = MappingProxyType(
    {
        spec.name: spec
        for spec in (
            AgentSpec("lqr", AgentKind.REFERENCE, "the LQR built from the environment's linearisation", _lqr),
            AgentSpec("trim", AgentKind.BASELINE, "lambda held at the equilibrium's lambda_eq", _trim),
            AgentSpec(
                "lqr_held",
                AgentKind.DESIGNED,
                "the LQR with the tether angle weighted for the held thrust (1000, not 300)",
                _lqr_held,
            ),
            AgentSpec(
                "lqr_periodic",
                AgentKind.DESIGNED,
                "the LQR tracking the nonlinear model's periodic orbit near the equilibrium (needs casadi)",
                _lqr_periodic,
            ),
            AgentSpec(
                "lqr_held_periodic",
                AgentKind.DESIGNED,
                "lqr_held tracking the nonlinear model's periodic orbit (needs casadi)",
                _lqr_held_periodic,
            ),
            AgentSpec(
                "lqr_adaptive",
                AgentKind.DESIGNED,
                "the LQR with the density scale estimated online and its trim following it",
                _lqr_adaptive,
            ),
            AgentSpec("nmpc", AgentKind.PLANNER, "nonlinear MPC on the CasADi model (needs casadi)", _nmpc),
            AgentSpec(
                "nmpc_held",
                AgentKind.PLANNER,
                "the nonlinear MPC with lqr_held's tether-angle weighting (needs casadi)",
                _nmpc_held,
            ),
            AgentSpec(
                "nmpc_held_periodic",
                AgentKind.PLANNER,
                "nmpc_held tracking the nonlinear model's periodic orbit, the LQR its fallback (needs casadi)",
                _nmpc_held_periodic,
            ),
            AgentSpec(
                "nmpc_filter",
                AgentKind.PLANNER,
                "lqr_held_periodic under the NMPC's constraints: a predictive safety filter (needs casadi)",
                _nmpc_filter,
            ),
            AgentSpec(
                "nmpc_filter_strength",
                AgentKind.PLANNER,
                "nmpc_filter with the tether's strength (707 N) as a ceiling on its tension (needs casadi)",
                _nmpc_filter_strength,
            ),
            AgentSpec("ppo", AgentKind.LEARNED, "PPO policy cloned from the LQR (configs/ppo.yaml)", algorithm="ppo"),
            AgentSpec(
                "ppo_scratch",
                AgentKind.LEARNED,
                "PPO from scratch, no expert, with a curriculum (configs/ppo_scratch.yaml)",
                algorithm="ppo",
            ),
            AgentSpec(
                "ppo_held",
                AgentKind.LEARNED,
                "PPO cloned from the LQR, then fine-tuned on held-thrust orbits (configs/ppo_held.yaml)",
                algorithm="ppo",
            ),
            AgentSpec(
                "ppo_held_mixed",
                AgentKind.LEARNED,
                "PPO cloned as ppo is, then fine-tuned on held-thrust orbits (configs/ppo_held_mixed.yaml)",
                algorithm="ppo",
            ),
            AgentSpec(
                "ppo_held_mixed_decay",
                AgentKind.LEARNED,
                "ppo_held_mixed with a decaying exploration noise (configs/ppo_held_mixed_decay.yaml)",
                algorithm="ppo",
            ),
            AgentSpec(
                "ppo_stress",
                AgentKind.LEARNED,
                "PPO cloned from the LQR, then fine-tuned on the stress plant (configs/ppo_stress.yaml)",
                algorithm="ppo",
            ),
            AgentSpec("sac", AgentKind.LEARNED, "SAC policy (configs/sac.yaml)", algorithm="sac"),
            AgentSpec("tqc", AgentKind.LEARNED, "sb3-contrib TQC policy (configs/tqc.yaml)", algorithm="tqc"),
            AgentSpec(
                "ppo_residual",
                AgentKind.RESIDUAL,
                "PPO correction on the LQR (configs/ppo_residual.yaml)",
                algorithm="ppo",
            ),
            AgentSpec(
                "sac_residual",
                AgentKind.RESIDUAL,
                "SAC correction on the LQR (configs/sac_residual.yaml)",
                algorithm="sac",
            ),
        )
    }
)
#: The name of the reference agent (the one :attr:`AgentKind.REFERENCE` spec).
REFERENCE = next(name for name, spec in AGENT_SPECS.items() if spec.kind is AgentKind.REFERENCE)
#: The name of the score's zero (the one :attr:`AgentKind.BASELINE` spec).
BASELINE = next(name for name, spec in AGENT_SPECS.items() if spec.kind is AgentKind.BASELINE)
#: The registered agents that are trained and shipped as model folders (:attr:`AgentSpec.shippable`).
TRAINED = tuple(name for name, spec in AGENT_SPECS.items() if spec.shippable)


def agent_spec(name: str) -> AgentSpec:
    """The registered spec called ``name``; a :class:`~agents.errors.UserError` naming the registered ones otherwise."""
    if name not in AGENT_SPECS:
        raise UnknownNameError(
            f"agent = {name!r} is not one of {tuple(AGENT_SPECS)} or LABEL=MODEL_DIR / LABEL=module:attr"
        )
    return AGENT_SPECS[name]


def shipped_agents() -> list[str]:
    """The shippable agents whose model is shipped (``MODELS_DIR / name / model.zip`` exists)."""
    return [name for name in TRAINED if (AGENT_SPECS[name].model_dir / "model.zip").exists()]


@dataclass(frozen=True)
class AgentRef:
    """An agent as named on the command line: a registered name, or ``LABEL=SOURCE``.

    Parameters
    ----------
    text
        As given.
    label
        How it is shown in tables.
    kind
        The registered spec's kind; :attr:`AgentKind.LEARNED` for a model folder (its kind is read when it
        loads), :attr:`AgentKind.EXTERNAL` for ``module:attribute``.
    source
        The model folder or the ``module:attribute``; ``""`` for a registered name.
    """

    text: str
    label: str
    kind: AgentKind
    source: str = ""

    @property
    def is_folder(self) -> bool:
        """Whether it names a model folder."""
        return bool(self.source) and self.kind is not AgentKind.EXTERNAL


def parse_agent(text: str) -> AgentRef:
    """Read an agent's name: a registered one, ``LABEL=MODEL_DIR`` or ``LABEL=package.module:attribute``.

    Raises
    ------
    UserError
        For an unknown name, or a label that is empty or a registered name.
    """
    if "=" not in text:
        return AgentRef(text, text, agent_spec(text).kind)
    label, source = text.split("=", 1)
    if not label or not source or label in AGENT_SPECS:
        raise UnknownNameError(
            f"agent = {text!r}: write LABEL=MODEL_DIR or LABEL=module:attr with a label other than {tuple(AGENT_SPECS)}"
        )
    kind = AgentKind.EXTERNAL if is_reference(source) and not Path(source).exists() else AgentKind.LEARNED
    return AgentRef(text, label, kind, source)


def agent_label(text: str) -> str:
    """How an agent is shown in tables: its name, or the ``LABEL`` of ``LABEL=SOURCE``."""
    return parse_agent(text).label


def make_agent(name: str, env: gym.Env) -> Agent:
    """The agent ``name`` for ``env``: a registered name (:data:`AGENT_SPECS`), ``LABEL=MODEL_DIR`` (a
    trained model folder, its algorithm read from its ``run.json``) or ``LABEL=package.module:attribute`` (a
    callable or predictor, :mod:`agents.controllers.external`).

    Raises
    ------
    UserError
        For an unknown name, a missing model, or a reference that does not import.
    """
    ref = parse_agent(name)
    if not ref.source:
        return agent_spec(name).build(env)
    if ref.kind is AgentKind.EXTERNAL:
        return as_agent(import_policy(ref.source), ref.label)
    from agents.controllers.sb3 import load_policy_agent

    return load_policy_agent(ref.source, env)
