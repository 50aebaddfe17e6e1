"""Writing files so that a reader never sees half of one: written beside the target, then renamed over it."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` with a path beside ``path``, then rename ``tmp`` over ``path``.

    Parameters
    ----------
    path
        The file to replace.
    write
        Writes the whole file to the path it is given (SB3's ``save``, which appends ``.zip`` to a model path,
        is accepted as it is).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    if not tmp.exists() and tmp.with_name(tmp.name + ".zip").exists():
        tmp = tmp.with_name(tmp.name + ".zip")
    os.replace(tmp, path)


def write_text(path: Path, text: str) -> None:
    """Replace ``path`` with ``text``, atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda tmp: tmp.write_text(text))
