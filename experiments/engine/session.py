"""Output-folder locks, held by a process for as long as it uses the folder.

A lock is an ``flock`` on ``<out>/.lock``: the kernel drops it when the process dies, so a
killed run never leaves a folder locked. flock locks belong to an open file, so two opens in
one process would lock each other out; the registry below counts the holders instead.

Inside :func:`run_session` (what every CLI command runs in) a folder stays locked from the
first :func:`hold_out_dir` until the session ends, i.e. also while the command writes its
CSVs and figures after the units. For the command's own output folder the session also runs
the callback that marks the run complete (or failed) once the command is over; a run on
another folder (e.g. the teacher database a command generates first) is complete when its
units are. Outside a session the lock is held only for the ``with hold_out_dir(...)`` block.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from .errors import OutDirError, OutDirInUse, ended_by

try:  # POSIX only; elsewhere concurrent runs on one folder are simply not detected.
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

LOCK_FILE = ".lock"
Finalizer = Callable[[str, "str | None"], None]

_registry_lock = threading.Lock()
_held: dict[str, tuple[IO[str], int]] = {}  # real path of the folder -> (lock file, holders)
_sessions: list[RunSession] = []


def _key(out_dir: Path) -> str:
    return os.path.realpath(out_dir)


def _acquire(out_dir: Path) -> None:
    """Lock *out_dir* (which must exist) for this process, or raise OutDirInUse."""
    key = _key(out_dir)
    with _registry_lock:
        if key in _held:
            fh, count = _held[key]
            _held[key] = (fh, count + 1)
            return
        try:
            # "a" creates the file if needed and never truncates or changes an existing one.
            fh = open(out_dir / LOCK_FILE, "a")  # noqa: SIM115 -- kept open while locked
        except OSError as exc:
            raise OutDirError(out_dir, f"cannot write in it ({exc.strerror or exc})") from None
        if fcntl is not None:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                raise OutDirInUse(out_dir, _holder(out_dir)) from None
            # Who holds it, for the message a refused run prints (only the holder writes).
            with contextlib.suppress(OSError):
                fh.truncate(0)
                fh.write(f"{os.getpid()}\n")
                fh.flush()
        _held[key] = (fh, 1)


def _holder(out_dir: Path) -> int | None:
    try:
        return int((out_dir / LOCK_FILE).read_text().strip())
    except (OSError, ValueError):
        return None


def _release(out_dir: Path) -> None:
    key = _key(out_dir)
    with _registry_lock:
        fh, count = _held[key]
        if count > 1:
            _held[key] = (fh, count - 1)
            return
        del _held[key]
        fh.close()  # closing the file drops the flock


def holds(out_dir: str | Path) -> bool:
    """True if this process holds *out_dir*'s lock."""
    with _registry_lock:
        return _key(Path(out_dir)) in _held


def in_use(out_dir: str | Path) -> bool:
    """True if some run (this process included) holds *out_dir*'s lock; changes nothing
    (a check that must leave a refused run's folder as it was cannot take the lock)."""
    if holds(out_dir):
        return True
    if fcntl is None:
        return False
    try:
        fh = open(Path(out_dir) / LOCK_FILE)  # noqa: SIM115 -- closed below
    except OSError:
        return False  # every run creates the file before locking it
    with fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        return False


class RunSession:
    """Folders locked until the end of the session, and what to do when it ends."""

    def __init__(self, out_dir: str | Path | None = None) -> None:
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self._locked: list[Path] = []
        self._finalizers: dict[str, Finalizer] = {}

    def is_output(self, out_dir: Path) -> bool:
        """True if *out_dir* is the command's output folder (its run ends with the session)."""
        return self.out_dir is not None and _key(out_dir) == _key(self.out_dir)

    def lock(self, out_dir: Path) -> None:
        """Lock *out_dir* until the session ends (once per folder)."""
        if any(_key(p) == _key(out_dir) for p in self._locked):
            return
        _acquire(out_dir)
        self._locked.append(out_dir)

    def try_lock(self, out_dir: Path) -> bool:
        """Lock an existing *out_dir* unless another process holds it; never creates it."""
        if not out_dir.is_dir():
            return False
        if holds(out_dir):
            return True
        try:
            self.lock(out_dir)
        except (OutDirInUse, OutDirError):
            return False
        return True

    def on_close(self, out_dir: Path, finalizer: Finalizer) -> None:
        """Call ``finalizer(state, error)`` when the session ends; one per folder, last wins."""
        self._finalizers[_key(out_dir)] = finalizer

    def close(self, exc: BaseException | None) -> None:
        """Run the finalizers (state from *exc*), then release the locks."""
        state, error = ("complete", None) if exc is None else ended_by(exc)
        try:
            first_error: BaseException | None = None
            for finalizer in self._finalizers.values():
                try:
                    finalizer(state, error)
                except Exception as err:  # finish the others, then report the first
                    first_error = first_error or err
            if first_error is not None and exc is None:
                raise first_error
        finally:
            self._finalizers.clear()
            while self._locked:
                _release(self._locked.pop())


def current_session() -> RunSession | None:
    """The innermost active :func:`run_session`, if any."""
    return _sessions[-1] if _sessions else None


@contextlib.contextmanager
def run_session(out_dir: str | Path | None = None) -> Iterator[RunSession]:
    """Hold every folder a run locks until the block ends, then finalize *out_dir*'s run."""
    session = RunSession(out_dir)
    _sessions.append(session)
    try:
        yield session
    except BaseException as exc:
        _sessions.remove(session)
        session.close(exc)
        raise
    _sessions.remove(session)
    session.close(None)


@contextlib.contextmanager
def hold_out_dir(out_dir: Path) -> Iterator[None]:
    """Lock *out_dir* for the block, or for the whole session when one is active."""
    session = current_session()
    if session is not None:
        session.lock(out_dir)
        yield
        return
    _acquire(out_dir)
    try:
        yield
    finally:
        _release(out_dir)
