"""Hashes of the project's Python sources: what keys numba's cache (``common.jit_cache``) and
the run engine's stored units (``experiments.engine.code_key``). No numba import here."""

from __future__ import annotations

import ast
import hashlib
from collections.abc import Iterable
from pathlib import Path


def source_hash(root: Path, packages: tuple[str, ...]) -> str:
    """sha256 (16 hex digits) of every ``.py`` file under *root*/<package>, in sorted order."""
    return files_hash(root, py_files(root, packages))


def files_hash(root: Path, paths: Iterable[Path]) -> str:
    """sha256 (16 hex digits) of the given files' paths (relative to *root*) and contents."""
    h = hashlib.sha256()
    for path in sorted(paths):
        rel = path.relative_to(root).as_posix().encode()
        # Length-prefixed so that moving bytes between path and content changes the hash.
        h.update(len(rel).to_bytes(4, "little") + rel)
        data = path.read_bytes()
        h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()[:16]


def stat_stamp(paths: Iterable[Path]) -> str:
    """sha256 (16 hex digits) of the files' absolute paths, sizes and modification times: a
    cheap "nothing was edited here" check (``os.stat`` only), not a content hash."""
    h = hashlib.sha256()
    for path in sorted(paths):
        st = path.stat()
        h.update(f"{path.resolve().as_posix()}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def py_files(root: Path, packages: tuple[str, ...]) -> list[Path]:
    """Every ``.py`` file under *root*/<package>."""
    return [p for pkg in packages for p in sorted((root / pkg).rglob("*.py"))
            if "__pycache__" not in p.parts]


def _module(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_closure(root: Path, packages: tuple[str, ...], uses: str) -> list[Path]:
    """The project's files that import the top-level package *uses* (anywhere in the file),
    with every project module they import, directly or not, and the packages' ``__init__``
    files on the way: the sources whose edits can change what those files compute."""
    files = {_module(root, p): p for p in py_files(root, packages)}
    needs: dict[str, set[str]] = {}
    seeds = set()
    for name, path in files.items():
        deps, is_pkg = set(), path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_bytes(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = name.split(".")[: None if is_pkg else -1] if node.level else []
                base = base[: len(base) - max(node.level - 1, 0)]
                mod = ".".join([*base, *([node.module] if node.module else [])])
                targets = [mod, *(f"{mod}.{a.name}" for a in node.names)]
            else:
                continue
            if any(t.split(".")[0] == uses for t in targets):
                seeds.add(name)
            deps.update(t for t in targets if t in files)
        parts = name.split(".")
        parents = (".".join(parts[:k]) for k in range(1, len(parts)))  # their __init__ runs
        needs[name] = deps | {m for m in parents if m in files}
    seen, todo = set(), list(seeds)
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo.extend(needs[name] - seen)
    return [files[n] for n in sorted(seen)]
