"""Gymnasium environments: :mod:`.atmotether` (``AtmoTether-v0``), :mod:`.vector` (its native vector
environment), :mod:`.sb3` (a Stable-Baselines3 VecEnv), :mod:`.observation` (what agents see: the
observation's layout and the slew limit), :mod:`.validation` (checks of actions, seeds and options),
:mod:`.kernels` (the compiled step) and :mod:`.rendering`."""
