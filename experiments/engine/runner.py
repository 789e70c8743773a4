"""Resumable execution of independent work units, serially, in processes or on dask.

**Storage and resume.** Each unit's tables are stored as CSVs under ``out_dir/.units/<name>/``
followed, last, by a ``done.json`` completion record. A rerun skips a unit whose record
matches the config hash, the unit's key and parameters, the code key (below) and the files'
checksums; anything else (a damaged file, another config, other code) is recomputed. Results
are always read back from the stored CSVs, so a resumed run returns exactly what a fresh run
returns, and the same config and seed give byte-identical files whatever the executor.

**Code keys.** ``done.json`` also records a hash of the project's Python sources
(:func:`~experiments.engine.code_key.current_code_key`) and the git commit that made the unit.
A unit stored by other code is recomputed, never reused silently; the manifest lists, for the
units it reused, the commit that made them (``units[].made_by`` and ``reused``).

**Locking.** A run locks ``out_dir/.lock`` (flock, dropped by the kernel if the process dies)
before it changes anything in the folder: before clearing stale temp files, before the
manifest. A second run on a folder in use raises
:class:`~experiments.engine.errors.OutDirInUse` and touches nothing.
Inside :func:`~experiments.engine.session.run_session` (every CLI command) the lock is held
until the command ends, so it also covers the CSVs and figures written after the units.

**Manifest and run record.** ``manifest.json`` describes the folder's results. It is updated
atomically as each unit finishes, so a killed run leaves ``"status": "running"`` with every
finished unit listed. A run never replaces a *finished* result's manifest with one that did
not finish: when ``manifest.json`` already says ``complete``, the run keeps its live record in
``run.json`` and moves it onto ``manifest.json`` only when it completes; a failed, interrupted
or killed run leaves the old manifest (and the old CSVs) as they were and its own status in
``run.json``. A run that finds no finished result owns ``manifest.json`` from the start and
records its failure there. For the output folder of a
:func:`~experiments.engine.session.run_session` (the CLI command's ``--out``), ``complete`` is
written only when the command has written its last file (``"phase": "outputs"`` until then).

**Failures and logs.** A unit that raises is recorded as ``failed`` (with its traceback in the
record) and the other units still run and are stored; then :class:`UnitFailed` is raised, with
a one-line message naming the failed units. The CLI prints that line, writes the full
tracebacks to ``out_dir/error.log`` (on screen with ``--debug``) and exits with status 1.
Errors the user can fix (:class:`~experiments.engine.errors.RunRefused`: an unwritable
``out_dir``, a folder in use, a malformed scheduler address) are raised before anything is
created in ``out_dir``; the CLI exits with status 2.

**Workers.** ``workers=1`` runs in this process; otherwise a spawn-context process pool whose
workers die with the main process (see :mod:`~experiments.engine.workers`). If a worker dies
(the pool breaks), the pool is recreated and the units not yet done are resubmitted, at most
*worker_restarts* times; after that the remaining units fail with one line.

**Dask.** With *scheduler* the units run on a dask cluster. The connection is made before the
folder is touched and gives up after *connect_timeout_s*; a scheduler without workers is
waited for *worker_wait_s* (also when every worker leaves mid-run), then the run fails with a
message (:class:`~experiments.engine.errors.EngineError`). Dask retries units of lost workers
itself; a lost scheduler is an EngineError too (not a failure of every unit left).

**Determinism.** Every unit draws from ``SeedSequence([seed, *key])`` and its tables go
through one CSV writer, so results are byte-identical for the same config, seed and code on
the same machine, whatever the executor or worker count. Across CPUs (numpy picks SIMD
kernels by CPU) or code versions only statistical agreement is promised.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import io
import json
import logging
import os
import platform
import re
import shutil
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from .atomic import csv_bytes, remove_stale_temps, write_bytes_atomic, write_json_atomic
from .code_key import current_code_key
from .errors import EngineError, OutDirError, ended_by, exception_line, one_line
from .progress import LABEL_ENV
from .seeds import KeyPart, seed_sequence
from .session import current_session, hold_out_dir, in_use
from .workers import (
    connect,
    hard_stop,
    make_pool,
    no_workers_message,
    worker_count,
)

Key = tuple[KeyPart, ...]
UnitFn = Callable[[dict, Any], Mapping[str, pd.DataFrame]]

DONE_FILE = "done.json"
MANIFEST_FILE = "manifest.json"
RUN_FILE = "run.json"
ERROR_LOG = "error.log"
UNITS_DIR = ".units"
CONNECT_TIMEOUT_S = 10.0
WORKER_WAIT_S = 60.0
WORKER_RESTARTS = 3
_TABLE_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
# pandas >= 3.1 always parses floats exactly and deprecates the switch; older pandas needs it.
_PD_VERSION = tuple(int(p) for p in re.findall(r"\d+", pd.__version__)[:2])
_READ_CSV_KW: dict[str, Any] = {} if _PD_VERSION >= (3, 1) else {"float_precision": "round_trip"}
_VERSIONED = ("numpy", "scipy", "pymunk", "scikit-learn", "pandas", "pydantic", "gymnasium",
              "dask", "distributed", "click", "lfo-lab")
_POLL_S = 1.0  # how often a dask run checks that the scheduler still has workers


@dataclass(frozen=True)
class Unit:
    """One independent piece of work: a key (names it, seeds it) and JSON-able params."""

    key: Key
    params: dict = field(default_factory=dict, hash=False)


class UnitFailed(RuntimeError):
    """Raised after a run in which some units failed; the other units were stored."""

    def __init__(self, message: str, failures: dict[str, str], results: dict,
                 tracebacks: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.failures = failures  # unit name -> one-line error
        self.results = results  # key -> tables, for the units that succeeded
        self.tracebacks = tracebacks or {}  # unit name -> the unit's full traceback


def unit_name(key: Key) -> str:
    """Filesystem-safe name for a unit key: ``("game", 3)`` -> ``game-0003``."""
    if not isinstance(key, tuple) or not key:
        raise ValueError(f"unit key must be a non-empty tuple, got {key!r}")
    parts = []
    for part in key:
        if isinstance(part, bool) or not isinstance(part, int | str):
            raise TypeError(f"unit key parts must be str or int, got {part!r}")
        if isinstance(part, int):
            if part < 0:
                raise ValueError(f"unit key ints must be >= 0, got {part}")
            parts.append(f"{part:04d}")
        else:
            parts.append(re.sub(r"[^A-Za-z0-9_.]", "_", part) or "_")
    name = "-".join(parts)
    # A leading dot would hide the folder or (".", "..") escape .units/.
    return "_" + name if name.startswith(".") else name


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# --------------------------------------------------------------------------- worker side


def _execute(fn: UnitFn, params: dict, seed: int, key: Key) -> dict[str, Any]:
    """Run one unit; return CSV bytes per table, or the error (exceptions may not pickle)."""
    start = time.perf_counter()
    try:
        tables = fn(params, seed_sequence(seed, key))
        if not isinstance(tables, Mapping):
            raise TypeError(f"unit function must return a dict of DataFrames, got "
                            f"{type(tables).__name__}")
        out: dict[str, bytes] = {}
        for name, df in tables.items():
            if not isinstance(name, str) or not _TABLE_RE.match(name):
                raise ValueError(f"bad table name {name!r} (use letters, digits, _ . -)")
            if not isinstance(df, pd.DataFrame):
                raise TypeError(f"table {name!r} is a {type(df).__name__}, not a DataFrame")
            out[name] = csv_bytes(df)
    except Exception as exc:
        return {"error": exception_line(exc), "traceback": traceback.format_exc(),
                "duration_s": time.perf_counter() - start}
    return {"tables": out, "duration_s": time.perf_counter() - start}


# --------------------------------------------------------------------------- storage


def _params_hash(params: dict) -> str:
    # Guards against a changed unit list under an unchanged config.
    text = json.dumps(params, sort_keys=True, separators=(",", ":"), default=str)
    return _sha256(text.encode("utf-8"))[:16]


@dataclass(frozen=True)
class _Maker:
    """What made a stored unit: the code key and the repository state."""

    code_key: str
    commit: str | None
    dirty: bool | None


def _store(unit_dir: Path, unit: Unit, chash: str, tables: Mapping[str, bytes],
           maker: _Maker) -> None:
    """Write the tables then, last, the completion record."""
    # Invalidate first: a crash below must not leave an old record beside new files.
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        (unit_dir / DONE_FILE).unlink()
    if unit_dir.is_symlink() or unit_dir.is_file():  # hand-made damage: never follow it
        unit_dir.unlink()
    elif unit_dir.exists():
        shutil.rmtree(unit_dir)
    unit_dir.mkdir(parents=True)
    files = {}
    for name, data in tables.items():
        fname = f"{name}.csv"
        write_bytes_atomic(unit_dir / fname, data)
        files[fname] = _sha256(data)
    # No timestamps: the record, like the tables, must not depend on when or where it ran.
    record = {"config_hash": chash, "key": list(unit.key), "params_hash": _params_hash(unit.params),
              "tables": list(tables), "files": files, "code_key": maker.code_key,
              "commit": maker.commit, "dirty": maker.dirty}
    write_json_atomic(unit_dir / DONE_FILE, record)


@dataclass
class _Stored:
    """A look at a unit's folder: its tables if reusable, else why not."""

    tables: dict[str, bytes] | None
    reason: str  # "" if reusable
    record: dict = field(default_factory=dict)  # the done.json record, if reusable


def _load_done(unit_dir: Path, unit: Unit, chash: str, code_key: str) -> _Stored:
    """The stored tables' bytes if the unit is validly complete, else the reason it is not."""
    try:
        text = (unit_dir / DONE_FILE).read_text(encoding="utf-8")
    except FileNotFoundError:
        return _Stored(None, "not stored")
    except OSError:
        return _Stored(None, "damaged record")
    try:
        record = json.loads(text)
        if (record["config_hash"] != chash or record["key"] != list(unit.key)
                or record["params_hash"] != _params_hash(unit.params)):
            return _Stored(None, "other config")
        if record.get("code_key") != code_key:
            return _Stored(None, "other code")
        out = {}
        for name in record["tables"]:
            fname = f"{name}.csv"
            data = (unit_dir / fname).read_bytes()
            if _sha256(data) != record["files"][fname]:
                return _Stored(None, "damaged files")
            out[name] = data
        return _Stored(out, "", record)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return _Stored(None, "damaged record")


def _parse_tables(tables: Mapping[str, bytes]) -> dict[str, pd.DataFrame]:
    out = {}
    for name, data in tables.items():
        if not data.strip():  # a DataFrame with no columns writes an empty file
            out[name] = pd.DataFrame()
        else:
            out[name] = pd.read_csv(io.BytesIO(data), **_READ_CSV_KW)
    return out


def _read_back(unit_dir: Path, unit: Unit, chash: str, code_key: str
               ) -> dict[str, pd.DataFrame]:
    stored = _load_done(unit_dir, unit, chash, code_key)
    if stored.tables is None:
        raise EngineError(f"stored results of unit {unit_dir.name} vanished or changed "
                          f"during the run ({stored.reason})")
    return _parse_tables(stored.tables)


# --------------------------------------------------------------------------- manifest


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _git_info() -> dict[str, Any]:
    """Commit and dirty flag of the repository holding this package (None if not a repo)."""
    here = Path(__file__).resolve().parent

    def git(*args: str) -> str | None:
        try:
            proc = subprocess.run(["git", *args], cwd=here, capture_output=True, text=True,
                                  timeout=20, check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        return proc.stdout if proc.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain")
    return {"commit": commit.strip() if commit else None,
            "dirty": bool(status.strip()) if status is not None else None}


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in _VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


class _Record:
    """This run's status file: ``manifest.json`` if the run owns it, else ``run.json``.

    See "Manifest and run record" in the module docstring.
    """

    def __init__(self, out_dir: Path, data: dict[str, Any],
                 status: dict[str, dict[str, Any]]) -> None:
        self.out_dir = out_dir
        self.data = data
        self.status = status
        previous = _read_json(out_dir / MANIFEST_FILE)
        owns = not (isinstance(previous, dict) and previous.get("status") == "complete")
        self.path = out_dir / (MANIFEST_FILE if owns else RUN_FILE)
        self.final: str | None = None

    def write(self, state: str, error: str | None = None, **fields: Any) -> None:
        data = self.data
        data.update(fields)
        data["status"] = state
        data["units"] = [{"name": n, **s} for n, s in self.status.items()]
        counts: dict[str, int] = {}
        for s in self.status.values():
            counts[s["status"]] = counts.get(s["status"], 0) + 1
        data["counts"] = counts
        if state != "running":
            data["ended"] = _now()
        if error is not None:
            data["error"] = error
        write_json_atomic(self.path, data)

    def finish(self, state: str, error: str | None = None) -> None:
        """Write the final state once; a completed run becomes the folder's manifest."""
        if self.final is not None:
            return
        self.final = state
        if state == "complete":
            self.path = self.out_dir / MANIFEST_FILE
            self.write(state, phase="done")
            # What a failed earlier attempt left is no longer the folder's story.
            for stale in (RUN_FILE, ERROR_LOG):
                with contextlib.suppress(FileNotFoundError):
                    (self.out_dir / stale).unlink()
        else:
            self.write(state, error)


# --------------------------------------------------------------------------- progress


class _Progress:
    """tqdm bar on a terminal, otherwise one stderr line per finished unit."""

    def __init__(self, label: str, total: int, already: int, pending: int) -> None:
        self.label = label or "run"
        self.total = total
        self.count = already
        self.bar = None
        if already:
            self.log(f"{already} units already done, skipped")
        if pending and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=already, desc=self.label, file=sys.stderr,
                            unit="unit", dynamic_ncols=True)

    def log(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(f"[{self.label}] {text}", file=sys.stderr)
        else:
            print(f"[{self.label}] {text}", file=sys.stderr, flush=True)

    def finished(self, name: str, duration: float, error: str | None) -> None:
        self.count += 1
        if error is not None:
            self.log(f"{name} FAILED after {duration:.1f} s ({self.count}/{self.total}): "
                     f"{error}")
        elif self.bar is None:
            self.log(f"{name} done in {duration:.1f} s ({self.count}/{self.total})")
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# --------------------------------------------------------------------------- executors

Finish = Callable[[Unit, dict[str, Any]], None]


def _future_outcome(fut: cf.Future) -> dict[str, Any]:
    try:
        return fut.result()
    except Exception as exc:  # unpicklable fn, a unit lost by dask, ...
        return {"error": exception_line(exc),
                "traceback": "".join(traceback.format_exception(exc))}


def _run_serial(pending: list[Unit], fn: UnitFn, seed: int, finish: Finish) -> None:
    for unit in pending:
        finish(unit, _execute(fn, unit.params, seed, unit.key))


def _run_pool(pending: list[Unit], fn: UnitFn, seed: int, finish: Finish, workers: int,
              restarts_allowed: int, on_restart: Callable[[int, str], None]) -> None:
    """Run on process pools: a dead worker breaks the pool, so make a new one and resubmit."""
    remaining = list(pending)
    restarts = 0
    finished: set[str] = set()

    def take(fut: cf.Future, unit: Unit) -> None:
        finish(unit, _future_outcome(fut))
        finished.add(unit_name(unit.key))

    while remaining:
        pool = make_pool(min(workers, len(remaining)))
        futures: dict[cf.Future, Unit] = {}
        broken: BaseException | None = None
        try:
            try:
                for unit in remaining:
                    futures[pool.submit(_execute, fn, unit.params, seed, unit.key)] = unit
            except BrokenProcessPool as exc:  # a worker died while we were still submitting
                broken = exc
            if broken is None:
                for fut in cf.as_completed(futures):
                    exc = None if fut.cancelled() else fut.exception()
                    if isinstance(exc, BrokenProcessPool):
                        broken = exc
                        break
                    take(fut, futures[fut])
        except BaseException:
            hard_stop(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        if broken is not None:
            # Units that finished before the pool broke are good; keep them.
            for fut, unit in futures.items():
                if (unit_name(unit.key) not in finished and fut.done() and not fut.cancelled()
                        and not isinstance(fut.exception(), BrokenProcessPool)):
                    take(fut, unit)
        remaining = [u for u in remaining if unit_name(u.key) not in finished]
        if not remaining:
            return
        reason = exception_line(broken)
        if restarts >= restarts_allowed:
            error = (f"a worker process died {restarts + 1} time(s), giving up after "
                     f"{restarts_allowed} pool restart(s) ({reason})")
            for unit in remaining:
                finish(unit, {"error": error, "traceback": error + "\n"})
            return
        restarts += 1
        on_restart(restarts, f"{reason}; {len(remaining)} units to redo")


def _run_dask(pending: list[Unit], fn: UnitFn, seed: int, finish: Finish, client: Any,
              address: str, worker_wait_s: float) -> None:
    """Run on dask; fail (EngineError) if the scheduler has no workers for worker_wait_s."""
    # pure=False: never let dask merge two submissions that look identical.
    ex = client.get_executor(pure=False)
    futures = {ex.submit(_execute, fn, u.params, seed, u.key): u for u in pending}
    waiting = set(futures)
    left = len(futures)
    idle_since: float | None = None
    try:
        while waiting:
            done, waiting = cf.wait(waiting, timeout=_POLL_S, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                # A lost scheduler cancels every future; that is not the units' fault.
                if fut.cancelled() and getattr(client, "status", "running") != "running":
                    raise EngineError(f"lost the connection to the dask scheduler at {address}; "
                                      f"{left} units not done (the finished ones are stored)")
                finish(futures[fut], _future_outcome(fut))
                left -= 1
            if done or worker_count(client) > 0:
                idle_since = None
            elif idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > worker_wait_s:
                raise EngineError(f"{no_workers_message(address, worker_wait_s)}; "
                                  f"{len(waiting)} units not done")
    except BaseException:
        for fut in futures:
            fut.cancel()
        ex.shutdown(wait=False)
        raise


# --------------------------------------------------------------------------- run_units


def run_units(
    units: Iterable[Unit],
    fn: UnitFn,
    out_dir: str | Path,
    *,
    seed: int,
    config_hash: str,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    label: str = "",
    manifest_extra: Mapping[str, Any] | None = None,
    code_key: str | None = None,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
    worker_wait_s: float = WORKER_WAIT_S,
    worker_restarts: int = WORKER_RESTARTS,
) -> dict[Key, dict[str, pd.DataFrame]]:
    """Run ``fn(unit.params, seed_sequence(seed, unit.key))`` for every unit not already done.

    Returns ``{unit.key: {table: DataFrame}}`` in *units* order, read back from the stored
    CSVs. ``workers=1`` without *scheduler* runs in this process; otherwise a process pool
    (``workers`` processes, default all cores) or the dask scheduler at *scheduler*.
    *code_key* (default: a hash of the project's sources) decides which stored units are
    reusable. Raises :class:`UnitFailed` after storing the others if any unit raised,
    :class:`~experiments.engine.errors.RunRefused` (before touching *out_dir*) for a bad
    *out_dir* or *scheduler*, :class:`~experiments.engine.errors.EngineError` if the run as a
    whole cannot go on. See the module docstring for the files it writes.
    """
    units = list(units)
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if worker_restarts < 0:
        raise ValueError(f"worker_restarts must be >= 0, got {worker_restarts}")
    if not connect_timeout_s > 0 or not worker_wait_s > 0:
        raise ValueError("connect_timeout_s and worker_wait_s must be > 0")
    names: dict[str, Unit] = {}
    for unit in units:
        name = unit_name(unit.key)
        if name in names:
            raise ValueError(f"units {names[name].key!r} and {unit.key!r} share the name {name}")
        names[name] = unit
    seed_sequence(seed, ())  # validate the seed before touching the disk (and the address:
    # ``connect`` checks it before out_dir is made)
    code = code_key if code_key is not None else current_code_key()

    out_dir = Path(out_dir)
    with contextlib.ExitStack() as stack:
        client = None
        if scheduler:
            import distributed  # noqa: F401 -- its import sets the log levels we override

            # The client logs a lost scheduler as tracebacks on stderr; our one line says it.
            stack.enter_context(_quiet_logger("distributed.client"))
            # Connect first: an unreachable scheduler must leave nothing behind in out_dir.
            client = connect(scheduler, connect_timeout_s, worker_wait_s)
            stack.callback(client.close)
        session = current_session()
        if session is not None and session.is_output(out_dir) and not in_use(out_dir):
            # Refused here, a folder of other results is left exactly as it was (taking the
            # lock would write to it); a folder in use is the lock's to refuse.
            _check_same_run(out_dir, label, config_hash, seed, force,
                            (manifest_extra or {}).get("config"))
        _make_out_dir(out_dir)
        with hold_out_dir(out_dir):
            return _run_locked(units, fn, out_dir, seed=seed, chash=config_hash, code=code,
                               workers=workers, scheduler=scheduler, client=client,
                               force=force, label=label, extra=dict(manifest_extra or {}),
                               worker_wait_s=worker_wait_s, worker_restarts=worker_restarts)


@contextlib.contextmanager
def _quiet_logger(name: str) -> Iterator[None]:
    logger = logging.getLogger(name)
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def _make_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise OutDirError(out_dir, "exists and is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutDirError(out_dir, f"cannot create it ({exc.strerror or exc})") from None


def _first_difference(a: Any, b: Any, path: str = "") -> str | None:
    """``key: <a> there, <b> here`` at the first dotted key where two resolved configs differ
    (None: equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            found = _first_difference(a.get(key), b.get(key), f"{path}{key}.")
            if found is not None:
                return found
        return None
    if a == b:
        return None
    there, here = (one_line(json.dumps(v, default=str), 40) for v in (a, b))
    return f"{path.rstrip('.')}: {there} there, {here} here"


def _check_same_run(out_dir: Path, label: str, chash: str, seed: int, force: bool,
                    config: Any) -> None:
    """A command's --out may hold only its own results: refuse (RunRefused, nothing touched)
    a folder another command made, and one made with another config or seed unless *force*
    (which recomputes every unit). Either record may match: a forced run that was killed has
    its config in run.json while manifest.json still holds the older results."""
    records = [r for r in (_read_json(out_dir / MANIFEST_FILE), _read_json(out_dir / RUN_FILE))
               if isinstance(r, dict) and "config_hash" in r]
    if not records or any(r.get("label") == label and r.get("config_hash") == chash
                          and r.get("seed") == seed for r in records):
        return
    other = records[0]
    if other.get("label") and other["label"] != label:
        raise OutDirError(out_dir, f"holds the results of {other['label']} "
                                   f"({MANIFEST_FILE}), not {label}; use another --out")
    if force:
        return
    what = []
    theirs = other.get("config")
    if isinstance(theirs, dict) and isinstance(config, dict):  # the seed is said apart
        diff = _first_difference({k: v for k, v in theirs.items() if k != "seed"},
                                 {k: v for k, v in config.items() if k != "seed"})
        if diff:
            what.append(f"another config ({diff})")
    elif other.get("config_hash") != chash:
        what.append("another config")
    if other.get("seed") != seed:
        what.append(f"seed {other.get('seed')} (this run: {seed})")
    if not what:  # configs that differ only where the record does not show it
        what.append("another config")
    raise OutDirError(out_dir, f"holds results made with {' and '.join(what)}; rerun with "
                               "--force to replace them, or use another --out")


def _run_locked(units: list[Unit], fn: UnitFn, out_dir: Path, *, seed: int, chash: str,
                code: str, workers: int | None, scheduler: str | None, client: Any,
                force: bool, label: str, extra: dict[str, Any], worker_wait_s: float,
                worker_restarts: int) -> dict[Key, dict[str, pd.DataFrame]]:
    session = current_session()
    if session is not None and session.is_output(out_dir):  # a command's own --out
        _check_same_run(out_dir, label, chash, seed, force, extra.get("config"))
    units_dir = out_dir / UNITS_DIR
    if units_dir.is_symlink() or (units_dir.exists() and not units_dir.is_dir()):
        raise OutDirError(out_dir, f"{UNITS_DIR} is not a folder (remove it to start afresh)")
    try:
        units_dir.mkdir(exist_ok=True)
    except OSError as exc:
        raise OutDirError(out_dir, f"cannot write in it ({exc.strerror or exc})") from None
    # Temp files left by a killed run are garbage (we hold the lock: no live writer owns them).
    remove_stale_temps(out_dir)
    for sub in units_dir.iterdir():
        if sub.is_dir() and not sub.is_symlink():
            remove_stale_temps(sub)

    git = _git_info()
    maker = _Maker(code, git["commit"], git["dirty"])
    status: dict[str, dict[str, Any]] = {}
    pending: list[Unit] = []
    reasons: dict[str, int] = {}
    reused_commits: set[str] = set()
    resumed: dict[str, dict[str, bytes]] = {}  # name -> the checked bytes of its stored tables
    for unit in units:
        name = unit_name(unit.key)
        stored = _Stored(None, "forced") if force else _load_done(units_dir / name, unit,
                                                                    chash, code)
        if stored.tables is not None:
            resumed[name] = stored.tables
            rec = stored.record
            status[name] = {"key": list(unit.key), "status": "resumed", "duration_s": None,
                            "made_by": {"commit": rec.get("commit"), "dirty": rec.get("dirty"),
                                        "code_key": rec.get("code_key")}}
            reused_commits.add(str(rec.get("commit")))
            continue
        status[name] = {"key": list(unit.key), "status": "pending", "duration_s": None}
        if stored.reason not in ("not stored", "forced"):
            status[name]["recomputed"] = stored.reason
            reasons[stored.reason] = reasons.get(stored.reason, 0) + 1
        pending.append(unit)

    if client is not None:
        kind, nworkers = "distributed", worker_count(client)
    elif workers == 1:
        kind, nworkers = "serial", 1
    else:
        kind, nworkers = "processes", workers or os.cpu_count() or 1
    data: dict[str, Any] = {
        **extra,
        "label": label,
        "status": "running",
        "phase": "units",
        "config": extra.get("config"),
        "config_hash": chash,
        "seed": seed,
        "scale": extra.get("scale"),
        "command": extra.get("command"),
        "git": git,
        "code_key": code,
        "versions": _versions(),
        "python": sys.version.split()[0],
        "host": {"name": platform.node(), "cpus": os.cpu_count()},
        "pid": os.getpid(),
        "started": _now(),
        "ended": None,
        "force": force,
        "executor": {"kind": kind, "workers": nworkers, "scheduler": scheduler},
        "worker_restarts": 0,
        "reused": {"units": len(units) - len(pending), "commits": sorted(reused_commits)},
    }
    record = _Record(out_dir, data, status)
    record.write("running")

    failures: dict[str, str] = {}
    progress = _Progress(label, len(units), len(units) - len(pending), len(pending))
    os.environ[LABEL_ENV] = progress.label  # for units' own progress lines (pool workers too)
    for reason, count in sorted(reasons.items()):
        progress.log(f"{count} stored units recomputed ({reason})")

    def finish(unit: Unit, outcome: dict[str, Any]) -> None:
        name = unit_name(unit.key)
        entry = status[name]
        entry["duration_s"] = round(float(outcome.get("duration_s", 0.0)), 3)
        if "error" in outcome:
            entry.update(status="failed", error=outcome["error"],
                         traceback=outcome.get("traceback"))
            failures[name] = outcome["error"]
        else:
            _store(units_dir / name, unit, chash, outcome["tables"], maker)
            entry["status"] = "done"
        progress.finished(name, entry["duration_s"], outcome.get("error"))
        record.write("running")  # a killed run's record is right up to here

    def restarted(count: int, why: str) -> None:
        data["worker_restarts"] = count
        progress.log(f"a worker process died; new pool ({count}/{worker_restarts}): {why}")
        record.write("running")

    try:
        if not pending:
            pass
        elif kind == "distributed":
            _run_dask(pending, fn, seed, finish, client, str(scheduler), worker_wait_s)
        elif kind == "serial":
            _run_serial(pending, fn, seed, finish)
        else:
            _run_pool(pending, fn, seed, finish, nworkers, worker_restarts, restarted)
        # Resumed units were read and checked above; only the units computed now are read back.
        results: dict[Key, dict[str, pd.DataFrame]] = {}
        for unit in units:
            name = unit_name(unit.key)
            if name in resumed:
                results[unit.key] = _parse_tables(resumed.pop(name))
            elif name not in failures:
                results[unit.key] = _read_back(units_dir / name, unit, chash, code)
    except BaseException as exc:
        progress.close()
        with contextlib.suppress(OSError):  # e.g. a full disk: keep the original error
            record.finish(*ended_by(exc))
        raise
    progress.close()

    if failures:
        # One line: the first error in full, the other failed units by name.
        first, *others = failures
        also = ""
        if others:
            also = f"; also {', '.join(others[:5])}" + (
                f" and {len(others) - 5} more" if len(others) > 5 else "")
        message = (f"{len(failures)} of {len(units)} units failed: {first}: "
                   f"{failures[first]}{also}; see {record.path}")
        record.finish("failed", message)
        tracebacks = {n: status[n].get("traceback") or status[n]["error"] for n in failures}
        raise UnitFailed(message, failures, results, tracebacks)
    session = current_session()
    if session is not None and session.is_output(out_dir):
        # The command still writes its outputs; the session marks it complete at the end.
        record.write("running", phase="outputs")
        session.on_close(out_dir, record.finish)
    else:
        record.finish("complete")
    return results


def concat_tables(results: Mapping[Key, Mapping[str, pd.DataFrame]], name: str,
                  units: Sequence[Unit] | None = None) -> pd.DataFrame:
    """Table *name* of every unit concatenated, in *units* order (default: *results* order)."""
    keys = [u.key for u in units] if units is not None else list(results)
    frames = []
    for key in keys:
        tables = results[key]
        if name not in tables:
            raise KeyError(f"unit {unit_name(key)} has no table {name!r}")
        frames.append(tables[name])
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True)
