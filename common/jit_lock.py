"""One process compiles a function; the others wait for its cache file and load it.

On a cold cache every worker of a pool (and every pytest-xdist worker) met the same kernels at
once and compiled each of them itself: observe's first two units took 46 and 52 s, each doing
the same minute of compiling. numba has no lock across processes, so :func:`install_compile_lock`
wraps its dispatcher's ``compile`` (called on a signature's first call in a process, before
numba looks in its disk cache) in a file lock per function under the cache folder: a second
process waits while the first compiles and saves, then finds the saved code.

Locks are taken in call order (a caller's before its callees', a DAG), under numba's own
in-process compiler lock, so neither processes nor threads can wait on each other in a circle.
Where no lock file can be made (a read-only cache) or one is held past ``WAIT_S``, a process
compiles as before: the lock only ever saves work.
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

import numba
from numba.core import dispatcher, sigutils
from numba.core.caching import NullCache
from numba.core.compiler_lock import global_compiler_lock

WAIT_S = 600.0  # longer than any compile of ours (the agent's kernels: about a minute)
_held: set[str] = set()  # lock files this process holds (a function compiled again inside)


def _lock_path(disp) -> Path:
    func = disp.py_func
    return Path(numba.config.CACHE_DIR) / "locks" / f"{func.__module__}.{func.__qualname__}"


def _acquire(path: Path):
    """An open, locked file, or None (no lock to be had: compile anyway)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        return None
    deadline = time.monotonic() + WAIT_S
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd
        except BlockingIOError:
            if time.monotonic() > deadline:
                os.close(fd)
                return None
            time.sleep(0.05)
        except OSError:
            os.close(fd)
            return None


def install_compile_lock() -> None:
    """Wrap numba's ``Dispatcher.compile`` once per process (idempotent)."""
    original = dispatcher.Dispatcher.compile
    if getattr(original, "_lfo_locked", False):
        return

    def compile(self, sig):
        if isinstance(self._cache, NullCache):  # not cached: nothing to share
            return original(self, sig)
        args, _ = sigutils.normalize_signature(sig)
        if tuple(args) in self.overloads:  # typing a caller asks again: nothing to compile
            return original(self, sig)
        with global_compiler_lock:
            key = str(_lock_path(self))
            if key in _held:
                return original(self, sig)
            fd = _acquire(Path(key))
            _held.add(key)
            try:
                return original(self, sig)
            finally:
                _held.discard(key)
                if fd is not None:
                    os.close(fd)  # closing releases the lock

    compile._lfo_locked = True
    dispatcher.Dispatcher.compile = compile
