"""The teacher database on disk, as every protocol reads it: boards, and the game databases
``maze demos`` (``experiments.maze.demos``) and ``maze record`` write.

A database is games.csv and games_summary.csv with games.meta.json, the record of their
columns, rows and sha256 and of the board (by content), physics and rules the games were played
with (:func:`write_database`). A reader checks the files against the record
(:func:`check_database`) and the record against its own board, physics and rules
(:func:`check_provenance`); :func:`load_database` does both. Every problem is a
:class:`DatabaseError` or a config error: one line naming the file, exit status 2.
"""

from __future__ import annotations

import hashlib
import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.config import ConfigError
from experiments.maze.config import DemosConfig
from experiments.paths import resolve_path
from sim.maze.board import Board, BoardError
from sim.maze.game import RuleParams
from sim.maze.physics import PhysicsParams

GAME_COLUMNS = ["game", "t_s", "x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "bx_rad", "by_rad",
                "dbx_rad_s", "dby_rad_s", "contact"]
SUMMARY_COLUMNS = ["game", "time_s", "falls", "attempts"]
# The teacher database's files, their columns, and the record of what maze demos wrote.
DATABASE_FILES = {"games.csv": GAME_COLUMNS, "games_summary.csv": SUMMARY_COLUMNS}
META_FILE = "games.meta.json"
META_FORMAT = "lfo-lab/maze-games"
# 2: the record carries the board's content hash, the physics and the rules (provenance).
META_VERSION = 2
# What a game in the database depends on besides the teacher: the board's content, the
# physics and the rules, apart from choices that do not change a game (which engine steps
# the physics, how lanes are laid out, the cap on a game's length: accepted games are short).
PHYSICS_FREE = ("engine", "tile_lanes")
RULES_FREE = ("max_game_s",)


class DatabaseError(ConfigError):
    """A teacher database that cannot be used (one line naming the file): exit status 2."""


def load_board(board: str, config_file: Path) -> Board:
    """A config's ``board`` file, with its errors reported as config errors naming the key."""
    try:
        return Board.load(resolve_path(board))
    except BoardError as exc:
        raise ConfigError(f"{config_file}: board: {exc}") from None


# The config make_command starts from (the maze demos default).
DEFAULT_DEMOS_CONFIG = "configs/maze/demos.yaml"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def board_digest(board: str) -> str:
    """sha256 of a board file's bytes (a config names the board by path; the games depend on
    its content)."""
    return _sha256(resolve_path(board).read_bytes())


def write_database(out: Path, games: pd.DataFrame, summary: pd.DataFrame, *,
                   board: str, physics: PhysicsParams, rules: RuleParams) -> None:
    """games.csv, games_summary.csv and games.meta.json (their columns, rows and sha256; the
    board, its content hash, the physics and the rules the games were played with), so every
    reader can tell a damaged or cut-short database from the one maze demos wrote, and a
    database from another board or physics from its own. The meta file is written last: a
    run killed before it leaves no valid-looking record."""
    from experiments.engine import write_bytes_atomic, write_json_atomic
    from experiments.engine.atomic import csv_bytes

    files: dict[str, Any] = {}
    for name, df in (("games.csv", games), ("games_summary.csv", summary)):
        data = csv_bytes(df)
        write_bytes_atomic(out / name, data)
        files[name] = {"columns": list(df.columns), "rows": len(df), "sha256": _sha256(data)}
    write_json_atomic(out / META_FILE, {"format": META_FORMAT, "version": META_VERSION,
                                        "board": board, "board_sha256": board_digest(board),
                                        "physics": physics.model_dump(mode="json"),
                                        "rules": rules.model_dump(mode="json"),
                                        "n_games": int(summary.game.nunique()),
                                        "files": files})


def _read_meta(folder: Path, rerun: str) -> dict:
    """games.meta.json, checked for the keys every reader relies on."""
    meta_path = folder / META_FILE
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatabaseError(f"{meta_path}: missing: the teacher database has no record of "
                            f"its files' checksums (made by an older maze demos?); "
                            f"{rerun}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatabaseError(f"{meta_path}: not a database record "
                            f"({' '.join(str(exc).split())}); {rerun}") from None
    if not isinstance(meta, dict) or meta.get("format") != META_FORMAT:
        raise DatabaseError(f"{meta_path}: format: expected {META_FORMAT!r}; {rerun}")
    if meta.get("version") != META_VERSION:
        raise DatabaseError(f"{meta_path}: version: {meta.get('version')!r} is not "
                            f"{META_VERSION} (a database from an older maze demos); {rerun}")
    for key, kind in (("files", dict), ("board", str), ("board_sha256", str),
                      ("physics", dict), ("rules", dict)):
        if not isinstance(meta.get(key), kind):
            raise DatabaseError(f"{meta_path}: {key}: expected a "
                                f"{'mapping' if kind is dict else 'string'}, got "
                                f"{type(meta.get(key)).__name__}; {rerun}")
    return meta


def check_database(folder: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Read and check a teacher database: the meta record, every file's columns, numbers
    (finite), row count and sha256; the games the summary lists are the games played.

    Raises :class:`DatabaseError` (one line naming the file) on the first problem.
    """
    meta_path = folder / META_FILE
    rerun = f"rerun: maze demos --out {folder}"
    meta = _read_meta(folder, rerun)
    frames = []
    for name, columns in DATABASE_FILES.items():
        record = meta["files"].get(name)
        if not isinstance(record, dict) or not {"rows", "sha256"} <= set(record):
            raise DatabaseError(f"{meta_path}: files.{name}: missing rows or sha256; {rerun}")
        frames.append(_check_table(folder / name, columns, record, rerun))
    games, summary = frames
    played = sorted(int(g) for g in games.game.unique())
    listed = sorted(int(g) for g in summary.game)
    if played != listed:
        raise DatabaseError(f"{folder / 'games_summary.csv'}: game: lists games "
                            f"{listed[:5]}..., games.csv holds {played[:5]}...; {rerun}")
    return games, summary


def _differs(recorded: Mapping[str, Any], own: Mapping[str, Any], free: tuple[str, ...]
             ) -> str | None:
    return next((k for k in own if k not in free and recorded.get(k) != own[k]), None)


def make_command(expect: Any, folder: Path, scale: str | None) -> str:
    """The ``maze demos`` command line that makes the database *expect* needs in *folder*:
    its board, the physics and rules that shape a game where they differ from the demos
    config's, at the command's own scale."""
    from experiments.config import load_config

    cfg_path = resolve_path(DEFAULT_DEMOS_CONFIG)
    args = ["maze demos"] + ([f"--scale {scale}"] if scale else [])
    try:
        base, _ = load_config(cfg_path, DemosConfig, scale=scale)
    except ConfigError:
        base = DemosConfig()
    if expect.board != base.board:
        args.append(f"--set board={expect.board}")
    for section, free in (("physics", PHYSICS_FREE), ("rules", RULES_FREE)):
        theirs = getattr(base, section).model_dump(mode="json")
        for key, value in getattr(expect, section).model_dump(mode="json").items():
            if key not in free and theirs.get(key) != value:
                args.append(f"--set {section}.{key}={json.dumps(value)}")
    return " ".join([*args, f"--out {folder}"])


def check_provenance(folder: Path, expect: Any, config_file: Path | None,
                     scale: str | None) -> None:
    """The database in *folder* was played on *expect*'s board (by content), physics and rules
    (those that shape a game): else a :class:`DatabaseError` naming both."""
    meta = _read_meta(folder, f"rerun: maze demos --out {folder}")
    where = folder / META_FILE

    def hint(suffix: str) -> str:
        other = folder.with_name(f"{folder.name}-{suffix}")
        return f"make one with: {make_command(expect, other, scale)} and set demos_dir={other}"

    try:
        own = board_digest(expect.board)
    except OSError as exc:
        raise ConfigError(f"{config_file}: board: cannot read {expect.board}: "
                          f"{exc.strerror or exc}") from None
    if own != meta["board_sha256"]:
        same_path = resolve_path(meta["board"]) == resolve_path(expect.board)
        why = "the board file changed since" if same_path else "another board"
        raise DatabaseError(f"{where}: board: the teacher database was played on "
                            f"{meta['board']} (sha256 {meta['board_sha256'][:12]}), this "
                            f"command's board is {expect.board} (sha256 {own[:12]}): {why}; "
                            f"{hint(Path(expect.board).stem)}")
    for section, free in (("physics", PHYSICS_FREE), ("rules", RULES_FREE)):
        mine = getattr(expect, section).model_dump(mode="json")
        key = _differs(meta[section], mine, free)
        if key is not None:
            raise DatabaseError(f"{where}: {section}.{key}: the teacher database was played "
                                f"with {json.dumps(meta[section].get(key))}, this command "
                                f"runs with {json.dumps(mine[key])}; {hint(key)}")


def _check_table(path: Path, columns: list[str], record: dict, rerun: str) -> pd.DataFrame:
    """One database file: parsed, the expected columns, finite numbers, rows and checksum."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DatabaseError(f"{path}: missing; {rerun}") from None
    except OSError as exc:
        raise DatabaseError(f"{path}: cannot read: {' '.join(str(exc).split())}") from None
    try:
        df = pd.read_csv(io.BytesIO(data))
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError,
            pd.errors.EmptyDataError) as exc:
        raise DatabaseError(f"{path}: not a CSV table ({' '.join(str(exc).split())[:120]}); "
                            f"{rerun}") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise DatabaseError(f"{path}: missing column {', '.join(missing)} (expected "
                            f"{', '.join(columns)}); {rerun}")
    # Rows and checksum before the values: a file cut mid-line ends in a half row, and
    # "cut short" says more than the NaN that half row reads as.
    if len(df) != record["rows"]:
        raise DatabaseError(f"{path}: {len(df)} rows, but {META_FILE} records "
                            f"{record['rows']} (cut short or appended to?); {rerun}")
    if _sha256(data) != record["sha256"]:
        raise DatabaseError(f"{path}: sha256 differs from the one in {META_FILE} (the file "
                            f"changed after maze demos wrote it); {rerun}")
    for col in columns:  # also what a faulty writer recorded faithfully
        values = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise DatabaseError(f"{path}: {col}: {int(bad.sum())} values are not finite "
                                f"numbers (first at data row {row + 1}: "
                                f"{df[col].iloc[row]}); {rerun}")
    return df


def load_database(folder: Path, *, expect: Any, config_file: Path | None = None,
                  scale: str | None = "quick") -> tuple[pd.DataFrame, pd.DataFrame]:
    """The teacher's games (games.csv, games_summary.csv) that a command's config *expect*
    (``board``, ``physics``, ``rules``) reads: they must exist (else an error naming the
    ``maze demos`` command that makes them, at *scale*), match their record
    (:func:`check_database`) and have been played on that board with that physics and rules
    (:func:`check_provenance`); a :class:`DatabaseError` otherwise.

    Learners must not read the ``contact`` column (ground truth kept for scoring only).
    """
    where = f"{config_file}: demos_dir: " if config_file is not None else ""
    if folder.is_file():
        raise DatabaseError(f"{where}{folder} is a file, not a teacher database folder")
    if not (folder / META_FILE).exists() and not (folder / "games.csv").exists():
        raise DatabaseError(f"{where}no teacher database in {folder}; make it with: "
                            f"{make_command(expect, folder, scale)}")
    games, summary = check_database(folder)
    check_provenance(folder, expect, config_file, scale)
    return games, summary
