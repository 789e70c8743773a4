"""numba's on-disk cache, keyed by the project's source code.

numba checks a cached function against its own file only. An edit to a function it calls in
another file, or to a constant it imported from one, leaves the old machine code in use: the
run then silently computes what the old code did. So every compiled module imports this first,
and the cache lives in a folder named by a hash of all the project's Python sources; any edit
starts from a fresh folder. ``NUMBA_CACHE_DIR``, when set, is used as it is.
"""

from __future__ import annotations

import os
from pathlib import Path

import numba

from common.source_key import source_hash

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "learn", "sim", "experiments")


def source_key(root: Path = ROOT) -> str:
    """A hash of every ``.py`` file in the project's packages (paths and contents)."""
    return source_hash(root, PACKAGES)


def cache_dir(root: Path = ROOT) -> Path:
    """``.numba_cache/<source key>`` in the checkout (or the user's cache if read-only)."""
    base = root / ".numba_cache"
    if not os.access(root, os.W_OK):
        base = Path.home() / ".cache" / "lfo-lab" / "numba"
    return base / source_key(root)


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = str(cache_dir())
