"""The orbiter's thrust laws: one table from the keyword users pass to the code the compiled core reads.

The thrust ``(T_x, T_y)`` is commanded at the orbiter (the input ``u``); the law decides what the orbiter
applies (:func:`tether_env.physics.core.thrust`):

| keyword          | member                       | code | the thrust applied                                    |
|------------------|------------------------------|------|-------------------------------------------------------|
| "held"           | ``ThrustLaw.HELD``           | 0    | the commanded thrust as it is (the paper's case)      |
| "bulge_tracking" | ``ThrustLaw.BULGE_TRACKING`` | 1    | its along-track part times the bulge factor           |
|                  |                              |      | ``1 + eps cos(phi - phi_b)`` at the probe's longitude |
| "station_keeping"| ``ThrustLaw.STATION_KEEPING``| 2    | as bulge_tracking, with the along-track level itself  |
|                  |                              |      | a slow integral of the probe's altitude error         |
|                  |                              |      | (:func:`tether_env.physics.core.station_keeping`)     |

The packed parameter vector carries the code at ``core.P_THRUST_LAW``; set it with
:func:`tether_env.physics.model.with_thrust_law` and read it with :func:`tether_env.physics.model.thrust_law_of`,
never by index from outside the physics. Without a bulge and without a density error the three laws are
the same.

**The station-keeping law.** In any steady state the orbiter's along-track thrust equals the system's drag.
A held or bulge-tracking thrust sized for the model's atmosphere therefore has no steady state at the
reference altitude in a denser one (the held thrust's trim folds a few per cent above the model's density,
``docs/robustness.md``), and the probe's controller, which moves only lambda, loses the tether. The
station-keeping orbiter holds its own orbit instead: it measures the tether's pull on it (its accelerometer
and the thrust it knows it applies, or a load cell at the deployer) and cancels the pull's component along
its orbit, through a first-order lag of time constant ``tau`` updated once per control period::

    target  = the T_y for which the thrust cancels the tether's force along the orbiter's orbit, / b(phi)
    T_level += (1 - exp(-dt / tau)) * (target - T_level),   applied: T_level * b(phi) in [0, T_max]

(:func:`tether_env.physics.core.station_keeping_target` and :func:`~tether_env.physics.core.station_keeping`).
The orbiter needs no model of the atmosphere; it keeps the bulge-tracking feedforward of the known diurnal
cycle ``b(phi)`` (without it the lag leaves some whole-orbit episodes more than 1 km off, measured in
``docs/robustness.md``). At the equilibrium the target is the equilibrium's thrust, to rounding. ``tau``
(the model option ``station_keeping_time_s``, 300 s by default) filters the plate's and the tether's
oscillations out of the measured force; ``T_max`` (``station_keeping_max_thrust_N``, 800 N) is the
propulsion's limit. The level persists between control periods in the input vector ``u``: the environment's
kernel (:func:`tether_env.envs.kernels.step_single`) advances it; the continuous analyses, whose thrust is
an input, refuse this law.
"""

from __future__ import annotations

from enum import Enum
from types import MappingProxyType
from typing import Any

#: Kernel code of the held thrust (the value of ``p[core.P_THRUST_LAW]``).
HELD_CODE = 0
#: Kernel code of the bulge-tracking thrust.
BULGE_TRACKING_CODE = 1
#: Kernel code of the station-keeping thrust.
STATION_KEEPING_CODE = 2


class ThrustLaw(str, Enum):
    """A thrust law, by the keyword users pass (a ``str``: ``ThrustLaw.HELD == "held"``).

    ``str()`` and f-strings give the keyword itself on every Python version.
    """

    HELD = "held"
    BULGE_TRACKING = "bulge_tracking"
    STATION_KEEPING = "station_keeping"

    __str__ = str.__str__
    __format__ = str.__format__

    @property
    def code(self) -> int:
        """The kernel code of this law (:data:`HELD_CODE`, :data:`BULGE_TRACKING_CODE` or
        :data:`STATION_KEEPING_CODE`)."""
        return _CODES[self]

    @classmethod
    def parse(cls, value: Any, name: str = "thrust_law", allowed: str = "") -> ThrustLaw:
        """The law ``value`` names (a member or its keyword); ``ValueError`` naming ``name``, the value and the
        keywords allowed otherwise (``allowed`` is appended to the message, e.g. ``" or None"``)."""
        if isinstance(value, str) and value in THRUST_LAWS:
            return cls(value)
        shown = value.value if isinstance(value, ThrustLaw) else value
        raise ValueError(f"{name} = {shown!r} is not one of {THRUST_LAWS}{allowed}")

    @classmethod
    def from_code(cls, code: float) -> ThrustLaw:
        """The law of a kernel code (as read from a packed parameter vector); ``ValueError`` for another."""
        for law, c in _CODES.items():
            if code == c:
                return law
        raise ValueError(f"thrust law code = {code!r} is not one of {sorted(_CODES.values())}")


#: Keyword -> kernel code, the one table.
_CODES = MappingProxyType(
    {
        ThrustLaw.HELD: HELD_CODE,
        ThrustLaw.BULGE_TRACKING: BULGE_TRACKING_CODE,
        ThrustLaw.STATION_KEEPING: STATION_KEEPING_CODE,
    }
)
#: The keywords, in order: ``("held", "bulge_tracking", "station_keeping")``.
THRUST_LAWS = tuple(law.value for law in ThrustLaw)
#: The laws whose thrust is a fixed function of the longitude (no feedback): the ones the static trim
#: analysis of :mod:`tether_env.reproduction.orbit` and the paper report treat.
OPEN_LOOP_THRUST_LAWS = (ThrustLaw.HELD.value, ThrustLaw.BULGE_TRACKING.value)

__all__ = [
    "BULGE_TRACKING_CODE",
    "HELD_CODE",
    "OPEN_LOOP_THRUST_LAWS",
    "STATION_KEEPING_CODE",
    "THRUST_LAWS",
    "ThrustLaw",
]
