"""AtmoTether: a tethered atmospheric probe at Mars (Biswell & Puig-Suari, JGCD 1999).

Layout:

* :mod:`tether_env.physics`: parameters, the compiled equations of motion, integrators;
* :mod:`tether_env.analysis`: equilibria, linearisation, modes, controllability, LQR, calibration;
* :mod:`tether_env.envs`: the Gymnasium environment ``AtmoTether-v0``, registered on import, its vector
  environments, and :mod:`tether_env.envs.observation`, the one definition of what agents see.
"""

import gymnasium

from tether_env import jit_cache

jit_cache.configure()  # before any kernel compiles: a cache per version of the compiled sources

from tether_env.physics.params import MarsParams, ModelOptions, TetherModel, TetherSystemParams  # noqa: E402

ENV_ID = "AtmoTether-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="tether_env.envs.atmotether:AtmoTetherEnv",
        vector_entry_point="tether_env.envs.vector:AtmoTetherVectorEnv",
    )

__all__ = ["ENV_ID", "MarsParams", "ModelOptions", "TetherModel", "TetherSystemParams"]
__version__ = "0.1.0"
