"""Bring your own policy: any callable ``observation -> action``, or any object with SB3's ``predict``, as an
agent of the evaluation harness, paired with the LQR on the same episodes.

A policy trained with another library (CleanRL, RLlib, a JAX network) is named on the command line as
``--agents NAME=package.module:attribute``: the module is imported from ``sys.path`` with the current
directory first (as ``python -m`` and uvicorn do), and the attribute is used as it is:

* an object with ``predict(observation, state, episode_start, deterministic)`` (SB3's interface) is the agent;
* any other callable is called as ``policy(observations)`` on a batch, shape (n, 10) float32, and must return
  the commanded lambda for each row, shape (n,) or (n, 1); a callable that returns a single action when given
  a batch is called row by row instead, on shape (10,).

The raw observation is what the policy sees (:mod:`tether_env.envs.observation`): a policy trained with
normalised observations must carry its own normaliser. Actions must be finite; the environment saturates them
at +/-1.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable
from importlib import import_module
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.errors import UserError

#: ``package.module:attribute`` (the attribute may be dotted: ``module:Class.policy``).
_REFERENCE = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")


class PolicyImportError(UserError, ImportError):
    """A ``module:attribute`` that does not import or is not a policy; the message names it."""


def is_reference(text: str) -> bool:
    """Whether ``text`` is a ``package.module:attribute`` reference (not a folder path)."""
    return bool(_REFERENCE.match(text))


def import_policy(reference: str) -> Any:
    """The object that ``package.module:attribute`` names.

    Raises
    ------
    PolicyImportError
        If the text is not such a reference, the module does not import, or it has no such attribute.
    """
    if not is_reference(reference):
        raise PolicyImportError(f"policy {reference!r} is not of the form package.module:attribute")
    module_name, _, attribute = reference.partition(":")
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        obj: Any = import_module(module_name)
    except ImportError as err:
        raise PolicyImportError(f"policy {reference!r}: module {module_name!r} does not import ({err})") from None
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise PolicyImportError(f"policy {reference!r}: {module_name!r} has no attribute {attribute!r}")
        obj = getattr(obj, part)
    if not (callable(obj) or hasattr(obj, "predict")):
        raise PolicyImportError(f"policy {reference!r} is a {type(obj).__name__}: neither callable nor a predictor")
    return obj


class CallablePolicy:
    """A callable ``observation -> action`` behind SB3's ``predict``.

    Parameters
    ----------
    policy
        Called on a batch of observations (n, 10); returns (n,) or (n, 1) actions, or one action per call, in
        which case it is called row by row.
    name
        How it is named in errors.
    """

    def __init__(self, policy: Callable[[NDArray[np.float32]], Any], name: str = "policy") -> None:
        if not callable(policy):
            raise TypeError(f"{name} = {policy!r} is not callable")
        self.policy = policy
        self.name = name
        self._row_by_row = False

    def predict(
        self,
        observation: NDArray[Any],
        state: Any = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """The policy's actions for one observation (10,) or a batch (n, 10), shape (1,) or (n, 1)."""
        obs = np.asarray(observation, dtype=np.float32)
        batch = obs.reshape(-1, obs.shape[-1])
        actions = None if self._row_by_row else self._call(batch)
        if actions is None or actions.size != batch.shape[0]:
            # Not vectorised: from now on row by row, without first calling it on the batch every step.
            self._row_by_row = batch.shape[0] > 1 or self._row_by_row
            actions = np.concatenate([self._call(row).reshape(-1)[:1] for row in batch])
            if actions.size != batch.shape[0]:
                raise ValueError(f"{self.name} returned {actions.size} actions for {batch.shape[0]} observations")
        if not np.all(np.isfinite(actions)):
            raise ValueError(
                f"{self.name} returned a non-finite action {actions.ravel()[~np.isfinite(actions.ravel())][0]}"
            )
        return actions.reshape(*obs.shape[:-1], 1), state

    def _call(self, observations: NDArray[np.float32]) -> NDArray[np.float32]:
        result = self.policy(observations)
        if isinstance(result, tuple):  # an SB3-like (action, state) pair
            result = result[0]
        return np.asarray(result, dtype=np.float32)


def as_agent(policy: Any, name: str = "policy") -> Any:
    """``policy`` as an agent: itself if it has ``predict``, else a :class:`CallablePolicy`."""
    if hasattr(policy, "predict"):
        return policy
    return CallablePolicy(policy, name)
