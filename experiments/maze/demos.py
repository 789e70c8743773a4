"""The teacher's game database (the paper's 50 human games), as an experiment.

Each game slot is one unit of the run engine. Like the paper's database ("50 games with no
failures and playing times of 20-26 s"), only games meeting the acceptance rule are kept: a slot
replays with its next attempt seed until a game qualifies; every attempt is logged in
``attempts.csv`` and counted in the report, so the selection is visible.
"""

from __future__ import annotations

import hashlib
import io
import json
import sys
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.config import ConfigError
from experiments.maze.config import DemosConfig
from experiments.paths import resolve_path
from sim.maze.board import Board, BoardError
from sim.maze.game import MazeGames, RuleParams
from sim.maze.physics import PhysicsParams
from sim.maze.progress import ProgressField
from sim.maze.teacher import play_game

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


@lru_cache(maxsize=4)
def _field(board_file: str) -> tuple[Board, ProgressField]:
    """The board and its distance field, once per process (the field takes a moment)."""
    board = Board.load(board_file)
    return board, ProgressField(board)


def _games(board_file: str, physics_json: str, rules_json: str) -> MazeGames:
    """A fresh single-lane game for each unit: a pymunk scene reused across units carried state
    from whatever game the process played before (which state is not pinned down; see
    docs/engine.md, "Determinism"), and which game that was depends on the scheduling."""
    board, field = _field(board_file)
    return MazeGames(board, 1, PhysicsParams.model_validate_json(physics_json),
                     RuleParams.model_validate_json(rules_json), field=field)


def play_demo_slot(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: play attempts for one database slot until a game meets the acceptance rule."""
    cfg = DemosConfig.model_validate(params["config"])
    game = params["game"]
    games = _games(str(resolve_path(cfg.board)), cfg.physics.model_dump_json(),
                   cfg.rules.model_dump_json())
    teacher = cfg.teacher
    lo, hi = params["window"]
    attempts = []
    for attempt, child in enumerate(seedseq.spawn(cfg.max_attempts)):
        out = play_game(games.board, teacher, np.random.default_rng(child), games=games)
        ok = (out["falls"] <= cfg.accept.max_falls and out["finished"]
              and lo <= out["time_s"] <= hi)
        attempts.append({"game": game, "attempt": attempt, "time_s": out["time_s"],
                         "falls": out["falls"], "stalls": out["stalls"],
                         "finished": int(out["finished"]), "accepted": int(ok)})
        if ok:
            steps = pd.DataFrame(out["steps"], columns=GAME_COLUMNS[1:])
            steps.insert(0, "game", game)
            steps["contact"] = steps["contact"].astype(int)
            summary = pd.DataFrame([{"game": game, "time_s": out["time_s"],
                                     "falls": out["falls"], "attempts": attempt + 1}])
            return {"games": steps, "summary": summary, "attempts": pd.DataFrame(attempts)}
    raise RuntimeError(f"game {game}: no acceptable game in {cfg.max_attempts} attempts "
                       f"(last: {attempts[-1]['time_s']:.1f} s, {attempts[-1]['falls']} falls)")


def run_demos(cfg: DemosConfig, resolved: dict, out: Path, *, config_file: Path, scale: str,
              engine: dict, manifest_extra: dict) -> Path:
    """Play (or resume) the database and write CSVs, plots and the report into *out*."""
    from experiments.config import config_hash
    from experiments.engine import (
        Unit,
        concat_tables,
        run_units,
        write_csv_atomic,
        write_text_atomic,
    )
    board = load_board(cfg.board, config_file)
    window = acceptance_window(cfg, board, config_file)
    units = [Unit(("game", i), {"config": resolved, "game": i, "window": list(window[:2])})
             for i in range(cfg.n_games)]
    results = run_units(units, play_demo_slot, out, seed=cfg.seed,
                        config_hash=config_hash(resolved),
                        label="maze demos", manifest_extra=manifest_extra, **engine)
    games = concat_tables(results, "games")
    summary = concat_tables(results, "summary")
    attempts = concat_tables(results, "attempts")
    write_database(out, games[GAME_COLUMNS], summary[SUMMARY_COLUMNS], board=cfg.board,
                   physics=cfg.physics, rules=cfg.rules)
    write_csv_atomic(out / "attempts.csv", attempts)

    from experiments.maze.plots import animate_game, plot_games  # matplotlib: only now

    mg = MazeGames(board, 1, cfg.physics, cfg.rules)
    per_game = {g: df[["x_cm", "y_cm", "contact"]].to_numpy() for g, df in games.groupby("game")}
    plot_games(board, per_game, mg.path, out / "games.png",
               f"Teacher database: {len(per_game)} games on {board.spec.name} (red: wall contact)")
    gif_game = min(cfg.gif_game, cfg.n_games - 1)
    steps = games[games.game == gif_game][["x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "bx_rad",
                                            "by_rad"]].to_numpy()
    animate_game(board, steps, out / "game.gif", control_hz=cfg.physics.control_hz)
    learn_table = None
    if cfg.learnability_rows:
        from experiments.maze.learnability import learnability, linear_gains
        from learn.maze.segmentation import segment_frame

        instances = [i for g in segment_frame(games, board).values() for i in g]
        rows = learnability(instances, seed=cfg.seed, max_rows=cfg.learnability_rows)
        gains = linear_gains(instances)
        write_csv_atomic(out / "learnability.csv", rows)
        write_csv_atomic(out / "learnability_gains.csv", gains)
        learn_table = (rows, gains)
    write_text_atomic(out / "report.md", demos_report(cfg, games, summary, attempts, scale,
                                                      window, learn_table))
    return out


def acceptance_window(cfg: DemosConfig, board: Board, config_file: Path
                      ) -> tuple[float, float, str]:
    """(min, max) playing time (s) a game needs to enter the database, and where it comes
    from: the config, the board, or the teacher's median over pilot games on the board (an
    absolute window made for one board accepts no game on a smaller one)."""
    a = cfg.accept
    if a.min_time_s is not None and a.max_time_s is not None:
        return a.min_time_s, a.max_time_s, "the config's accept.min_time_s/max_time_s"
    if board.spec.teacher_window_s is not None:
        lo, hi = board.spec.teacher_window_s
        source = f"the board's teacher_window_s ({board.spec.name})"
    else:
        lo, hi, source = _pilot_window(cfg, board, config_file)
    if a.min_time_s is not None or a.max_time_s is not None:  # one end from the config
        lo = a.min_time_s if a.min_time_s is not None else lo
        hi = a.max_time_s if a.max_time_s is not None else hi
        if lo >= hi:
            key = "min_time_s" if a.min_time_s is not None else "max_time_s"
            raise ConfigError(f"{config_file}: accept.{key}: the window {lo:g}-{hi:g} s is "
                              f"empty (the other end is {source})")
        source = f"{source}, one end from the config's accept"
    return lo, hi, source


def _pilot_window(cfg: DemosConfig, board: Board, config_file: Path
                  ) -> tuple[float, float, str]:
    """``relative`` x the teacher's median time over pilot games without too many falls."""
    from experiments.engine import seed_sequence

    a = cfg.accept
    games = MazeGames(board, 1, cfg.physics, cfg.rules)
    times = []
    for child in seed_sequence(cfg.seed, ("pilot",)).spawn(a.pilot_games):
        out = play_game(board, cfg.teacher, np.random.default_rng(child), games=games)
        if out["finished"] and out["falls"] <= a.max_falls:
            times.append(out["time_s"])
    if not times:
        raise ConfigError(f"{config_file}: board: the teacher finished none of its "
                          f"{a.pilot_games} pilot games on {cfg.board} with at most "
                          f"{a.max_falls} falls, so it cannot make a database there")
    median = float(np.median(times))
    return (a.relative[0] * median, a.relative[1] * median,
            f"{a.relative[0]:g}-{a.relative[1]:g} x the teacher's median {median:.1f} s over "
            f"{len(times)} of {a.pilot_games} pilot games")


def demos_report(cfg: DemosConfig, games: pd.DataFrame, summary: pd.DataFrame,
                 attempts: pd.DataFrame, scale: str, window: tuple[float, float, str],
                 learn_table: tuple[pd.DataFrame, pd.DataFrame] | None) -> str:
    """Markdown report: the database against the paper's description of its human games,
    and how learnable its actions are from the paper's policy input."""
    t = summary.time_s
    lo, hi, source = window
    rejected = attempts[attempts.accepted == 0]
    within = ((t >= lo) & (t <= hi)).mean() * 100
    contact = games.contact.mean() * 100
    lines = [
        "# Teacher game database (`maze demos`)",
        "",
        f"Scale `{scale}`: board `{cfg.board}`, {cfg.n_games} games, seed {cfg.seed}.",
        "",
        "| | paper (human) | ours (simulated teacher) |",
        "|---|---|---|",
        f"| games | 50 | {len(summary)} |",
        f"| falls in database | 0 | {int(summary.falls.sum())} |",
        f"| time to goal (s) | 20-26 | {t.min():.1f}-{t.max():.1f} (mean {t.mean():.1f}, "
        f"sd {t.std(ddof=1) if len(t) > 1 else 0:.1f}) |",
        f"| share within {lo:g}-{hi:g} s | 100% | {within:.0f}% |",
        "",
        f"Selection: like the paper's database (games *with no failures*), a game enters only "
        f"if it "
        f"has at most {cfg.accept.max_falls} falls and takes {lo:g}-"
        f"{hi:g} s. The teacher played {len(attempts)} games for "
        f"{len(summary)} slots; {len(rejected)} were rejected "
        f"({int((rejected.falls > 0).sum())} with a fall, "
        f"{int(((rejected.falls == 0) & (rejected.time_s < lo)).sum())} "
        f"too fast, "
        f"{int(((rejected.falls == 0) & (rejected.time_s > hi)).sum())} "
        f"too slow). Every attempt is in `attempts.csv`.",
        # The board's own window needs no note (the labyrinth's is the paper's 20-26 s).
        *([f"The window is {source}."] if source and (not source.startswith("the board's")
                                                      or "config" in source) else []),
        "",
        f"Wall contact (ground truth from pymunk, for scoring segmentation later): "
        f"{contact:.0f}% of control steps.",
        "",
        "![games](games.png)",
        "",
        "One game animated: `game.gif`.",
        "",
    ]
    if learn_table is not None:
        rows, gains = learn_table
        lines += [
            "## Learnability (`learnability.csv`, `learnability_gains.csv`)",
            "",
            "Held-out R^2 of the teacher's tilt rates from the paper's policy input (state with "
            "the subgoal position subtracted), per primitive as segmented from the games, whole "
            "games held out (5 folds); a linear fit and gradient boosting (the data's ceiling). "
            "The teacher's hand errs on the executed tilt rate, and its eye corrects it.",
            "",
            "| primitive | rows used | games | R^2 linear | R^2 boosting |",
            "|---|---|---|---|---|",
            *[f"| {r.primitive} | {r.rows_used} | {r.games} | {r.r2_linear:.3f} | "
              f"{r.r2_boosting:.3f} |" for r in rows.itertuples()],
            "",
            "A linear fit of each rate on the policy input (all primitives pooled) recovers "
            "these gains; the teacher's own servo has d(rate)/d(tilt) = -1/lag "
            f"(lag {cfg.teacher.hand_lag_s[0]:g}-{cfg.teacher.hand_lag_s[1]:g} s) on its "
            "believed tilt, with the wanted tilt a nonlinear function of speed error and route:",
            "",
            "| rate | d rate / d tilt (1/s) | d rate / d velocity (rad/cm) |",
            "|---|---|---|",
            *[f"| {g.rate} | {g.d_rate_d_tilt_per_s:.3f} | "
              f"{g.d_rate_d_velocity_rad_per_cm:.4f} |" for g in gains.itertuples()],
            "",
        ]
    return "\n".join(lines)


DEFAULT_DEMOS_DIR = Path("results/maze-demos")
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


def load_database(folder: Path = DEFAULT_DEMOS_DIR, *, scale: str = "quick",
                  workers: int | None = None, expect: Any = None,
                  config_file: Path | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The teacher's games (games.csv, games_summary.csv), checked against their record
    (:func:`check_database`, a :class:`DatabaseError` if bad).

    With *expect* (a command's config: ``board``, ``physics``, ``rules``) the database must
    exist (else an error naming the ``maze demos`` command that makes it, at *scale*) and
    have been played on that board with that physics and rules (:func:`check_provenance`).
    Without it a missing database is played first, at *scale*, saying so in one line.

    Learners must not read the ``contact`` column (ground truth kept for scoring only).
    """
    from experiments.config import load_config

    where = f"{config_file}: demos_dir: " if config_file is not None else ""
    if folder.is_file():
        raise DatabaseError(f"{where}{folder} is a file, not a teacher database folder")
    if expect is not None:
        if not (folder / META_FILE).exists() and not (folder / "games.csv").exists():
            raise DatabaseError(f"{where}no teacher database in {folder}; make it with: "
                                f"{make_command(expect, folder, scale)}")
        games, summary = check_database(folder)
        check_provenance(folder, expect, config_file, scale)
        return games, summary
    if not (folder / "games.csv").exists() or not (folder / "games_summary.csv").exists():
        cfg_path = resolve_path(DEFAULT_DEMOS_CONFIG)
        cfg, resolved = load_config(cfg_path, DemosConfig, scale=scale)
        print(f"no teacher database in {folder}: playing one "
              f"(maze demos --scale {scale} --out {folder})", file=sys.stderr, flush=True)
        run_demos(cfg, resolved, folder, config_file=cfg_path, scale=scale,
                  engine={"workers": workers},
                  manifest_extra={"config": resolved, "config_path": str(cfg_path),
                                  "scale": scale, "command": "load_database"})
    return check_database(folder)
