"""numba's cache folder follows every edit to the project's sources (common.jit_cache)."""

import os
from pathlib import Path

import numba

from common import jit_cache


def _tree(root: Path) -> None:
    for pkg in jit_cache.PACKAGES:
        (root / pkg / "sub").mkdir(parents=True)
        (root / pkg / "a.py").write_text("X = 1\n")
        (root / pkg / "sub" / "b.py").write_text("def f():\n    return 2\n")


def test_key_changes_with_any_source_file(tmp_path):
    _tree(tmp_path)
    key = jit_cache.source_key(tmp_path)
    assert jit_cache.source_key(tmp_path) == key  # stable
    # An edit in a file no cached function lives in (a callee, a constant) changes it too.
    (tmp_path / "sim" / "sub" / "b.py").write_text("def f():\n    return 3\n")
    edited = jit_cache.source_key(tmp_path)
    assert edited != key
    (tmp_path / "experiments" / "c.py").write_text("")  # a new file
    assert jit_cache.source_key(tmp_path) != edited
    assert jit_cache.cache_dir(tmp_path).name == jit_cache.source_key(tmp_path)


def test_numba_uses_the_keyed_folder():
    if os.environ.get("NUMBA_CACHE_DIR"):  # the user's folder: numba read it itself
        assert numba.config.CACHE_DIR == os.environ["NUMBA_CACHE_DIR"]
    else:
        assert Path(numba.config.CACHE_DIR) == jit_cache.cache_dir()
