"""AtmoTether: a tethered atmospheric probe at Mars (Biswell & Puig-Suari, JGCD 1999).

Layout:

* :mod:`tether_env.physics`: parameters, the compiled equations of motion, integrators;
* :mod:`tether_env.analysis`: equilibria, linearisation, modes, controllability, LQR, calibration;
* :mod:`tether_env.envs`: the Gymnasium environment ``AtmoTether-v0``, registered on import, its vector
  environments, and :mod:`tether_env.envs.observation`, the one definition of what agents see;
* :mod:`tether_env.reproduction`: the paper's reproduction (``atmotether reproduce``), an application of the
  analysis that nothing else imports.
"""

import gymnasium

from tether_env import jit_cache

jit_cache.configure()  # before any kernel compiles: a cache per version of the compiled sources

from tether_env.physics.params import MarsParams, ModelOptions, TetherModel, TetherSystemParams  # noqa: E402

ENV_ID = "AtmoTether-v0"
#: Steps of the default episode (300 km tether, 0.5 s control period: 1500 s of recovery and one 6609 s orbit,
#: ``AtmoTetherTask(AtmoTetherConfig()).max_steps``, which a test checks): the registered
#: ``max_episode_steps``. The environment truncates itself at its own time limit, so ``gym.make``'s
#: ``TimeLimit`` at this count ends the default episode on the same step; an episode longer than this (a shorter
#: tether or control period, a longer ``episode_duration_s``) needs ``gym.make(..., max_episode_steps=N)``
#: (or -1, no ``TimeLimit``), as for any Gymnasium environment.
DEFAULT_EPISODE_STEPS = 16_218

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="tether_env.envs.atmotether:AtmoTetherEnv",
        vector_entry_point="tether_env.envs.vector:AtmoTetherVectorEnv",
        max_episode_steps=DEFAULT_EPISODE_STEPS,
    )

__all__ = ["DEFAULT_EPISODE_STEPS", "ENV_ID", "MarsParams", "ModelOptions", "TetherModel", "TetherSystemParams"]
__version__ = "0.1.0"
