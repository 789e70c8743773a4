"""A key for "the code that computes the units": a hash of the project's Python sources.

A stored unit is reused only if it was made by code with the same key, so a pull or an edit
recomputes the units instead of silently mixing results of two versions. The key covers every
``.py`` file (path and bytes) of the packages below; anything else (configs, tests, docs) does
not change what a unit computes and is left out. Like ``learn.jit_cache.source_key`` but kept
here so the engine does not import the learners.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("cli", "sim", "learn", "experiments")


def source_hash(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> str:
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


@functools.lru_cache(maxsize=1)
def current_code_key() -> str:
    """:func:`source_hash` of this checkout, computed once per process."""
    return source_hash()
