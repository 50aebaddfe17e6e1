"""Every code block of the README and the docs runs as written, and the docs link to files that exist.

Python blocks run in a fresh interpreter from the repository root. Shell blocks run from a temporary folder
(their commands are the installed ``atmotether``, which works from anywhere), unless the line before the
block says ``<!-- not run by the tests: REASON -->`` (a virtual environment to build, a 25-minute training).
"""

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_BLOCK = re.compile(r"(?:<!-- (not run by the tests: [^>]*) -->\n)?```(python|bash)\n(.*?)```", re.S)


def _blocks():
    for page in PAGES:
        for i, match in enumerate(_BLOCK.finditer(page.read_text())):
            skip, language, code = match.groups()
            yield pytest.param(language, code, skip, id=f"{page.relative_to(ROOT)}#{i}-{language}")


@pytest.fixture(scope="session")
def kernel_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One numba cache for every block of this session (``$XDG_CACHE_HOME``): each block runs with a fresh
    ``$HOME``, and without a shared cache every one of them would compile the kernels again."""
    return tmp_path_factory.mktemp("xdg_cache")


@pytest.mark.parametrize(("language", "code", "skip"), list(_blocks()))
def test_code_block_runs_as_written(language, code, skip, tmp_path, kernel_cache):
    if skip:
        pytest.skip(skip)
    if language == "python":
        cmd, cwd = [sys.executable, "-c", code], ROOT
    else:
        cmd, cwd = ["bash", "-euo", "pipefail", "-c", code], tmp_path
    bin_dir = str(Path(sys.executable).parent)
    env = {
        "PATH": f"{bin_dir}:/usr/bin:/bin",
        "MPLBACKEND": "Agg",
        "HOME": str(tmp_path),
        "XDG_CACHE_HOME": str(kernel_cache),
    }
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]


def test_pages_link_to_files_that_exist():
    for page in PAGES:
        for target in re.findall(r"\]\(([^)#:]+)\)", page.read_text()):
            assert (page.parent / target).exists(), f"{page.name} links to {target}, which does not exist"


def test_citation_and_license_match_the_package():
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert citation["cff-version"] == "1.2.0"
    assert citation["preferred-citation"]["journal"] == "Journal of Guidance, Control, and Dynamics"
    pyproject = (ROOT / "pyproject.toml").read_text()
    version = re.search(r'^version = "([^"]+)"', pyproject, re.M).group(1)
    assert str(citation["version"]) == version
    assert citation["license"] == "MIT" and "MIT" in pyproject
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
