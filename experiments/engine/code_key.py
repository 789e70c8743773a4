"""A key for "the code that computes the units": a hash of the project's Python sources.

A stored unit is reused only if it was made by code with the same key, so a pull or an edit
recomputes the units instead of silently mixing results of two versions. The key covers every
``.py`` file (path and bytes) of the packages below; anything else (configs, tests, docs) does
not change what a unit computes and is left out. numba's cache is keyed the same way
(``common.jit_cache``), on the packages it compiles.
"""

from __future__ import annotations

import functools
from pathlib import Path

from common.source_key import source_hash as _hash

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("cli", "common", "sim", "learn", "experiments")


def source_hash(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> str:
    """:func:`common.source_key.source_hash` of this project's packages (``cli`` included)."""
    return _hash(root, packages)


@functools.lru_cache(maxsize=1)
def current_code_key() -> str:
    """:func:`source_hash` of this checkout, computed once per process."""
    return source_hash()
