"""numba's cache folder follows every edit to the project's sources (common.jit_cache)."""

import os
from pathlib import Path

import numba

from common import jit_cache
from common.source_key import import_closure


def _tree(root: Path) -> None:
    """learn/kernel.py imports numba and sim/sub/b.py (through a relative import of a
    package); experiments/plot.py imports neither."""
    for pkg in jit_cache.PACKAGES:
        (root / pkg).mkdir(parents=True)
        (root / pkg / "__init__.py").write_text("")
    (root / "sim" / "sub").mkdir()
    (root / "sim" / "sub" / "__init__.py").write_text("from .b import f\n")
    (root / "sim" / "sub" / "b.py").write_text("def f():\n    return 2\n")
    (root / "learn" / "kernel.py").write_text("import numba\nfrom sim.sub import f\n")
    (root / "experiments" / "plot.py").write_text("X = 1\n")


def test_key_follows_the_compiled_sources_only(tmp_path):
    _tree(tmp_path)
    key = jit_cache.source_key(tmp_path)
    assert jit_cache.source_key(tmp_path) == key  # stable
    # An edit in a file no cached function lives in (a callee, a constant) changes it ...
    (tmp_path / "sim" / "sub" / "b.py").write_text("def f():\n    return 3\n")
    edited = jit_cache.source_key(tmp_path)
    assert edited != key
    (tmp_path / "learn" / "kernel.py").write_text("import numba\nfrom sim.sub import f\nY = 2\n")
    assert jit_cache.source_key(tmp_path) != edited
    edited = jit_cache.source_key(tmp_path)
    # ... an edit to a module the compiled code does not import does not, nor a new file
    (tmp_path / "experiments" / "plot.py").write_text("X = 2\n")
    (tmp_path / "experiments" / "report.py").write_text("")
    assert jit_cache.source_key(tmp_path) == edited
    # until the compiled code imports it
    (tmp_path / "learn" / "kernel.py").write_text("import numba\nfrom experiments import plot\n")
    before = jit_cache.source_key(tmp_path)
    (tmp_path / "experiments" / "plot.py").write_text("X = 3\n")
    assert jit_cache.source_key(tmp_path) != before
    assert jit_cache.cache_dir(tmp_path).name == jit_cache.source_key(tmp_path)


def test_the_real_key_covers_every_compiled_module():
    files = {p.relative_to(jit_cache.ROOT).as_posix()
             for p in import_closure(jit_cache.ROOT, jit_cache.PACKAGES, "numba")}
    assert {"sim/maze/compiled.py", "learn/lwpr_jit.py", "learn/maze/q_values.py",
            "experiments/maze/play.py", "learn/maze/agent.py", "common/jit_cache.py"} <= files
    assert "experiments/maze/plots.py" not in files


def test_numba_uses_the_keyed_folder():
    if os.environ.get("NUMBA_CACHE_DIR"):  # the user's folder: numba read it itself
        assert numba.config.CACHE_DIR == os.environ["NUMBA_CACHE_DIR"]
    else:
        assert Path(numba.config.CACHE_DIR) == jit_cache.cache_dir()


def test_child_processes_take_the_folder_until_a_source_changes(tmp_path):
    _tree(tmp_path)
    env: dict[str, str] = {}
    folder = jit_cache.keyed_dir(env, tmp_path)
    assert folder == str(jit_cache.cache_dir(tmp_path)) and env[jit_cache.INHERITED]
    # A child (the same environment) takes it as it is, even a folder it would not compute ...
    stamp = env[jit_cache.INHERITED].split(" ")[0]
    env[jit_cache.INHERITED] = f"{stamp} {tmp_path / 'parent'}"
    assert jit_cache.keyed_dir(env, tmp_path) == str(tmp_path / "parent")
    # ... but after an edit (size or time) it finds its own and hands that on.
    (tmp_path / "sim" / "sub" / "b.py").write_text("def f():\n    return 30\n")
    assert jit_cache.keyed_dir(env, tmp_path) == str(jit_cache.cache_dir(tmp_path)) != folder
    assert not env[jit_cache.INHERITED].startswith(stamp)


def test_the_folder_is_remembered_by_stamp_and_follows_edits(tmp_path):
    _tree(tmp_path)
    first = jit_cache.cache_dir(tmp_path)
    assert first.name == jit_cache.source_key(tmp_path)
    assert len(list((first.parent / "keys").iterdir())) == 1  # remembered
    assert jit_cache.cache_dir(tmp_path) == first
    # An edit of the same size: only the modification time tells the stamp.
    b = tmp_path / "sim" / "sub" / "b.py"
    b.write_text("def f():\n    return 7\n")
    st = b.stat()
    os.utime(b, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    edited = jit_cache.cache_dir(tmp_path)
    assert edited != first and edited.name == jit_cache.source_key(tmp_path)
    assert len(list((first.parent / "keys").iterdir())) == 2
