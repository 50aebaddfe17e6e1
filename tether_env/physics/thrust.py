"""The orbiter's thrust laws: one table from the keyword users pass to the code the compiled core reads.

The thrust ``(T_x, T_y)`` is commanded at the orbiter (the input ``u``); the law decides what the orbiter
applies (:func:`tether_env.physics.core.thrust`):

| keyword          | member                       | code | the thrust applied                                    |
|------------------|------------------------------|------|-------------------------------------------------------|
| "held"           | ``ThrustLaw.HELD``           | 0    | the commanded thrust as it is (the paper's case)      |
| "bulge_tracking" | ``ThrustLaw.BULGE_TRACKING`` | 1    | its along-track part times the bulge factor           |
|                  |                              |      | ``1 + eps cos(phi - phi_b)`` at the probe's longitude |

The packed parameter vector carries the code at ``core.P_THRUST_LAW``; set it with
:func:`tether_env.physics.model.with_thrust_law` and read it with :func:`tether_env.physics.model.thrust_law_of`,
never by index from outside the physics. Without a bulge the two laws are the same.
"""

from __future__ import annotations

from enum import Enum
from types import MappingProxyType
from typing import Any

#: Kernel code of the held thrust (the value of ``p[core.P_THRUST_LAW]``).
HELD_CODE = 0
#: Kernel code of the bulge-tracking thrust.
BULGE_TRACKING_CODE = 1


class ThrustLaw(str, Enum):
    """A thrust law, by the keyword users pass (a ``str``: ``ThrustLaw.HELD == "held"``).

    ``str()`` and f-strings give the keyword itself on every Python version.
    """

    HELD = "held"
    BULGE_TRACKING = "bulge_tracking"

    __str__ = str.__str__
    __format__ = str.__format__

    @property
    def code(self) -> int:
        """The kernel code of this law (:data:`HELD_CODE` or :data:`BULGE_TRACKING_CODE`)."""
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
_CODES = MappingProxyType({ThrustLaw.HELD: HELD_CODE, ThrustLaw.BULGE_TRACKING: BULGE_TRACKING_CODE})
#: The keywords, in order: ``("held", "bulge_tracking")``.
THRUST_LAWS = tuple(law.value for law in ThrustLaw)

__all__ = ["BULGE_TRACKING_CODE", "HELD_CODE", "THRUST_LAWS", "ThrustLaw"]
