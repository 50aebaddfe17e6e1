"""What a result was made with; moved to :mod:`agents.provenance` (the training library records it too)."""

from agents.provenance import PACKAGES, git_commit, package_versions

__all__ = ["PACKAGES", "git_commit", "package_versions"]
