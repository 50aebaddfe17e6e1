"""What a result was made with: the code version and the package versions, saved beside long runs.

Run from a git checkout (an editable install, or the repository itself on ``sys.path``), the code version is
the checkout's commit; run from an installed package (a wheel in ``site-packages``), it is the package's own
version, since there is no checkout to ask and a checkout around the environment says nothing about the code.
"""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("atmotether", "numpy", "scipy", "control", "numba", "gymnasium", "stable-baselines3", "torch")
DISTRIBUTION = "atmotether"


def checkout_root() -> Path | None:
    """The root of the source checkout this code is imported from, or None for an installed package."""
    root = Path(__file__).resolve().parent.parent
    return root if (root / ".git").exists() and (root / "pyproject.toml").is_file() else None


def installed_version() -> str:
    """``atmotether <version>``, from the installed distribution's metadata (or the package's ``__version__``)."""
    try:
        version = metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        from tether_env import __version__ as version
    return f"{DISTRIBUTION} {version}"


def git_commit() -> str:
    """The commit of the checkout the code runs from, with ``+dirty`` if it has uncommitted changes; outside a
    checkout, or where git cannot answer, the installed version (``atmotether 0.1.0, not a git checkout``)."""
    root = checkout_root()
    if root is None:
        return f"{installed_version()}, not a git checkout"
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True, text=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return f"{installed_version()}, git did not answer in {root}"
    return head + ("+dirty" if dirty else "")


def short_commit(version: str) -> str:
    """``version`` as shown in a report: a commit cut to 12 characters, anything else as it is."""
    head = version.split("+", 1)[0]
    is_commit = len(head) == 40 and all(c in "0123456789abcdef" for c in head)
    return version[:12] + ("+dirty" if version.endswith("+dirty") else "") if is_commit else version


def package_versions() -> dict[str, str]:
    """Python's and the project's main packages' versions."""
    out = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def run_provenance(command: str, commit: str | None = None) -> dict[str, Any]:
    """The keys every saved run's record shares: ``command`` (the command line), ``git_commit`` (the code's
    version when the run began, ``commit``; None reads it now) and ``versions`` (:func:`package_versions`)."""
    return {"command": command, "git_commit": commit or git_commit(), "versions": package_versions()}
