"""The task's time scales, defined once for the analysis (:mod:`tether_env.reproduction.orbit`) and the environment
(:mod:`tether_env.envs.atmotether`): the recovery time allowed after an initial offset, and an equilibrium's
orbital period, the bulge's period as the probe sees it.

The default episode of AtmoTether-v0 is the recovery followed by one whole orbit
(:func:`default_episode_s`): the recovery allows three times what the reference LQR takes to settle a +10 km
offset to within 1 km (measured in docs/environment.md, "Timing"), and the bulge acts once per orbit.
"""

from __future__ import annotations

import math

from tether_env.analysis.equilibrium import Equilibrium

#: Time allowed for the recovery from an initial offset before the altitude error is judged, s: three times
#: what the reference LQR needs to settle a +10 km offset to within 1 km (docs/environment.md, "Timing").
RECOVERY_S = 1500.0


def orbital_period_s(eq: Equilibrium) -> float:
    """``2 pi / phidot_eq``, s: the time between two passes of the bulge apex over the probe."""
    return 2.0 * math.pi / eq.orbital_rate


def default_episode_s(eq: Equilibrium) -> float:
    """``RECOVERY_S`` plus one orbital period of ``eq``, s: the default episode's duration."""
    return RECOVERY_S + orbital_period_s(eq)
