"""Where numba caches the compiled kernels: a folder per version of their sources.

Numba's on-disk cache (``@njit(cache=True)``) is invalidated when the source file of a cached function
changes, but not when a function it calls in another module does: after an edit of
:mod:`tether_env.physics.core`, the kernels of :mod:`tether_env.envs.kernels` would go on running the old
equations of motion from the cache, silently (what that did once in this project: docs/performance.md).
:func:`configure` therefore points numba's cache at a folder named after a hash of every module that holds
compiled code (every module of the package, to be safe and simple), so that a change to any of them
compiles everything afresh. It runs once, on importing
:mod:`tether_env`, before any kernel is compiled. The folder is ``$NUMBA_CACHE_DIR/atmotether-<hash>`` if
that variable is set, else ``<user cache dir>/atmotether/numba-<hash>`` (``$XDG_CACHE_HOME`` or
``~/.cache``); numba falls back to its own locations if it cannot write there.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def source_hash() -> str:
    """A short hash of the package's sources (every ``.py`` file of :mod:`tether_env`, by relative path)."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir() -> Path:
    """The cache folder for the current sources (see the module docstring)."""
    key = source_hash()
    base = os.environ.get("NUMBA_CACHE_DIR")
    if base:
        return Path(base) / f"atmotether-{key}"
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return home / "atmotether" / f"numba-{key}"


def configure() -> Path:
    """Point numba's cache at :func:`cache_dir` (before any kernel is compiled); the folder."""
    import numba

    folder = cache_dir()
    numba.config.CACHE_DIR = str(folder)
    return folder
