"""numba's on-disk cache, keyed by the project's source code.

numba checks a cached function against its own file only. An edit to a function it calls in
another file, or to a constant it imported from one, leaves the old machine code in use: the
run then silently computes what the old code did. So every compiled module imports this first,
and the cache lives in a folder named by a hash of the compiled sources: every project module
that imports numba, with every project module it imports, directly or not
(``common.source_key.import_closure``). An edit there starts from a fresh folder; an edit to a
plot, a report or a protocol does not recompile. ``NUMBA_CACHE_DIR``, when set, is used as it is.

The key parses every project module (~0.7 s), and each spawned worker would pay it again. So
the folder found is left in the environment (``INHERITED``) beside a stamp of the sources'
sizes and modification times, and a child process whose stamp still matches takes the folder
from there; after any edit it finds its own.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

import numba

from common import jit_typeof
from common.jit_lock import install_compile_lock
from common.source_key import files_hash, import_closure, py_files, stat_stamp

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "learn", "sim", "experiments")
INHERITED = "LFO_LAB_JIT_CACHE"  # "<stat stamp> <folder>", for child processes


def source_key(root: Path = ROOT) -> str:
    """A hash of the compiled sources (paths and contents; module doc)."""
    return files_hash(root, import_closure(root, PACKAGES, "numba"))


def cache_dir(root: Path = ROOT, stamp: str | None = None) -> Path:
    """``.numba_cache/<source key>`` in the checkout (or the user's cache if read-only);
    *stamp*: the sources' stat stamp, if the caller has it."""
    base = root / ".numba_cache"
    if not os.access(root, os.W_OK):
        base = Path.home() / ".cache" / "lfo-lab" / "numba"
    return base / _memo_key(base, root, stamp or stat_stamp(py_files(root, PACKAGES)))


def _memo_key(base: Path, root: Path, stamp: str) -> str:
    """:func:`source_key`, remembered under *base* by the sources' stat stamp: parsing every
    module costs most of a second per command, the stamp a few milliseconds (the stamp is the
    same check a child process trusts, ``INHERITED``)."""
    memo = base / "keys" / stamp
    try:
        return memo.read_text().strip()
    except OSError:
        pass
    key = source_key(root)
    try:
        memo.parent.mkdir(parents=True, exist_ok=True)
        tmp = memo.with_name(f"{memo.name}.{os.getpid()}.tmp")
        tmp.write_text(key)
        os.replace(tmp, memo)
    except OSError:  # a read-only cache only costs the parse next time
        pass
    return key


def keyed_dir(environ: MutableMapping[str, str], root: Path = ROOT) -> str:
    """:func:`cache_dir`, or the folder a parent process left in *environ* if the sources'
    stamp is unchanged since; leaves the folder found there for this process's children."""
    stamp = stat_stamp(py_files(root, PACKAGES))
    found, _, folder = environ.get(INHERITED, "").partition(" ")
    if found == stamp and folder:
        return folder
    folder = str(cache_dir(root, stamp))
    environ[INHERITED] = f"{stamp} {folder}"
    return folder


def is_cold() -> bool:
    """Whether this process's numba cache folder holds no compiled code yet (the first run
    after install or an edit to compiled code compiles for about a minute)."""
    folder = Path(numba.config.CACHE_DIR)
    return not folder.is_dir() or not any(folder.rglob("*.nbi"))


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = keyed_dir(os.environ)
install_compile_lock()
jit_typeof.install()
