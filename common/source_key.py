"""A hash of the project's Python sources: what keys numba's cache (``common.jit_cache``) and
the run engine's stored units (``experiments.engine.code_key``). No numba import here."""

from __future__ import annotations

import hashlib
from pathlib import Path


def source_hash(root: Path, packages: tuple[str, ...]) -> str:
    """sha256 (16 hex digits) of every ``.py`` file under *root*/<package>, in sorted order."""
    h = hashlib.sha256()
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            rel = path.relative_to(root).as_posix().encode()
            # Length-prefixed so that moving bytes between path and content changes the hash.
            h.update(len(rel).to_bytes(4, "little") + rel)
            data = path.read_bytes()
            h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()[:16]
