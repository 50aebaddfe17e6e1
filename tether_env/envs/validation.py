"""Checks of what callers hand the AtmoTether-v0 environments: actions, seeds and reset options.

One function for each, shared by the single environment, the Gymnasium vector environment and the SB3
VecEnv. Each error is a ``ValueError`` that names the argument, the value it got and what is allowed;
numbers must be real numbers (int, float or numpy integer/floating): strings, bools and objects are refused,
not converted.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tether_env.envs.observation import LAMBDA_RANGE
from tether_env.physics.params import REAL_DTYPE_KINDS as _REAL_KINDS

_ACTION = f"a commanded lambda in [{LAMBDA_RANGE[0]:g}, {LAMBDA_RANGE[1]:g}] (saturated outside)"


def _shown(value: Any) -> str:
    text = " ".join(repr(value).split())  # one line, at most 80 characters
    return text if len(text) <= 80 else text[:77] + "..."


def _real_array(name: str, value: Any, expected: str) -> NDArray[np.float64]:
    """``value`` as a float64 array if it holds real numbers only, else ``ValueError`` naming ``name``."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting and the like
        a = None
    if a is None or a.dtype.kind not in _REAL_KINDS:
        kind = type(value).__name__ if a is None or a.dtype.kind == "O" else f"{type(value).__name__} of {a.dtype}"
        raise ValueError(f"{name} = {_shown(value)} ({kind}) is not {expected}")
    return a.astype(np.float64, copy=False)


def validated_action(action: Any) -> float:
    """The commanded lambda of one environment's ``action`` (a real number or an array of one), saturated
    to [-1, 1]; ``ValueError`` naming ``action`` for anything else or a non-finite value."""
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind in _REAL_KINDS:
        value = float(action[0])  # the common case, without a copy
    else:
        a = _real_array("action", action, f"a real number or an array of shape (1,): {_ACTION}")
        if a.size != 1:
            raise ValueError(f"action must hold one value (lambda), got shape {a.shape}: {_ACTION}")
        value = float(a.reshape(-1)[0])
    if not math.isfinite(value):
        raise ValueError(f"action = {value!r} must be finite ({_ACTION})")
    return min(max(value, LAMBDA_RANGE[0]), LAMBDA_RANGE[1])


def validated_actions(actions: Any, num_envs: int) -> NDArray[np.float64]:
    """The commanded lambdas (num_envs,) of a batch's ``actions`` ((num_envs,) or (num_envs, 1) real
    numbers), saturated to [-1, 1]; ``ValueError`` naming ``actions`` otherwise or where one is not finite."""
    expected = f"an array of shape ({num_envs}, 1) of real numbers, each {_ACTION}"
    a = _real_array("actions", actions, expected)
    if a.shape not in ((num_envs,), (num_envs, 1)):
        raise ValueError(f"actions must have shape ({num_envs}, 1), got {a.shape}: {expected}")
    a = a.reshape(num_envs)
    bad = ~np.isfinite(a)
    if bad.any():
        raise ValueError(
            f"actions must be finite; got {a[bad][:3].tolist()} at indices {np.flatnonzero(bad)[:3].tolist()}"
        )
    return np.clip(a, *LAMBDA_RANGE)


def check_seed(seed: Any, name: str = "seed") -> int:
    """``seed`` as an int if it is an integer >= 0 (Python or numpy; not a string, a bool or a float)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{name} = {_shown(seed)} must be an integer in [0, inf) or None")
    return int(seed)


def batch_seeds(seed: Any, num_envs: int) -> list[int | None]:
    """Per-environment seeds of a batch: an integer ``s`` gives environment ``i`` the seed ``s + i``, a list
    of ``num_envs`` gives each its own (None: keep its generator), None keeps them all."""
    if seed is None:
        return [None] * num_envs
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        first = check_seed(seed)
        return [first + i for i in range(num_envs)]
    if not isinstance(seed, (list, tuple, np.ndarray)):
        raise ValueError(
            f"seed = {_shown(seed)} must be an integer in [0, inf), a list of {num_envs} such integers (or None "
            f"entries), or None"
        )
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"seed must be an int or a list of {num_envs} seeds, got {len(seeds)}")
    return [None if s is None else check_seed(s, f"seed[{i}]") for i, s in enumerate(seeds)]


def check_options(options: Any, known: Collection[str]) -> dict[str, Any]:
    """``reset``'s ``options`` as a new dict (None: empty); ``ValueError`` for anything but a dict or None,
    and for keys not in ``known``."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(
            f"options = {_shown(options)} ({type(options).__name__}) must be a dict of reset options or None; "
            f"known: {list(known)}"
        )
    unknown = sorted(map(repr, set(options) - set(known)))
    if unknown:
        raise ValueError(f"unknown reset option(s) [{', '.join(unknown)}]; known: {list(known)}")
    return dict(options)
