"""AtmoTether: a tethered atmospheric probe at Mars (Biswell & Puig-Suari, JGCD 1999).

Layout:

* :mod:`tether_env.physics`: parameters, the compiled equations of motion, integrators;
* :mod:`tether_env.analysis`: equilibria, linearisation, modes, controllability, LQR, calibration.
"""

from tether_env.physics.params import MarsParams, ModelOptions, TetherModel, TetherSystemParams

__all__ = ["MarsParams", "ModelOptions", "TetherModel", "TetherSystemParams"]
__version__ = "0.1.0"
