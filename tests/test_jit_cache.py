"""The compiled kernels' cache follows their sources (tether_env/jit_cache.py)."""

import shutil

import numba

import tether_env
from tether_env import jit_cache


def test_numba_caches_in_a_folder_named_after_the_sources():
    assert numba.config.CACHE_DIR == str(jit_cache.cache_dir())
    assert jit_cache.source_hash() in numba.config.CACHE_DIR


def test_editing_any_module_changes_the_folder(tmp_path, monkeypatch):
    package = tmp_path / "tether_env"
    shutil.copytree(jit_cache.__file__.rsplit("/", 1)[0], package, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(jit_cache, "__file__", str(package / "jit_cache.py"))
    before = jit_cache.source_hash()
    assert before == jit_cache.source_hash()
    core = package / "physics" / "core.py"
    core.write_text(core.read_text() + "\n# an edit of a function the kernels call\n")
    assert jit_cache.source_hash() != before


def test_the_cache_folder_honours_numba_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert jit_cache.cache_dir() == tmp_path / f"atmotether-{jit_cache.source_hash()}"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jit_cache.cache_dir() == tmp_path / "xdg" / "atmotether" / f"numba-{jit_cache.source_hash()}"
    assert tether_env.ENV_ID == "AtmoTether-v0"
