"""The engine's errors, split by who can fix them.

:class:`RunRefused` and its subclasses are the user's to fix (a bad ``--out`` or
``--scheduler``, a folder in use): the CLI prints one line and exits with status 2, and the
engine raises them before it creates or changes anything in the output folder.
:class:`EngineError` is a runtime failure (no scheduler, no workers, workers that keep dying):
one line, exit status 1.
"""

from __future__ import annotations

from pathlib import Path


class RunRefused(Exception):
    """A run the engine will not start, for a reason the user can fix; nothing was touched."""


class OutDirError(RunRefused):
    """The output folder cannot be created or written."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"output folder {self.path}: {reason}")


class OutDirInUse(RunRefused):
    """Another run holds the output folder's lock."""

    def __init__(self, path: str | Path, pid: int | None = None) -> None:
        self.path = Path(path)
        self.pid = pid
        by = f" (pid {pid})" if pid else ""
        self.reason = f"in use by another run{by}; wait for it to finish or use another --out"
        super().__init__(f"output folder {self.path} is {self.reason}")


class SchedulerAddressError(RunRefused):
    """The scheduler address is not of the form ``[PROTOCOL://]HOST:PORT``."""

    def __init__(self, address: str, reason: str) -> None:
        self.address = address
        super().__init__(f"scheduler address {address!r}: {reason} "
                         "(expected e.g. tcp://127.0.0.1:8786)")


class EngineError(RuntimeError):
    """A runtime failure of the run as a whole (not of one unit)."""


def one_line(text: str, limit: int = 300) -> str:
    """*text* with its whitespace collapsed, cut to *limit* characters (ending ``...``)."""
    line = " ".join(text.split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def exception_line(exc: BaseException) -> str:
    """``Type: message`` of *exc* on one line (see :func:`one_line`)."""
    return one_line(f"{type(exc).__name__}: {exc}")


def ended_by(exc: BaseException) -> tuple[str, str]:
    """The state and one-line error recorded for a run that *exc* ended."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", "KeyboardInterrupt"
    return "failed", exception_line(exc)
