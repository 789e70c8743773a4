"""The teacher's game database (the paper's 50 human games), as an experiment.

Each game slot is one unit of the run engine. Like the paper's database ("50 games with no
failures and playing times of 20-26 s"), only games meeting the acceptance rule are kept: a slot
replays with its next attempt seed until a game qualifies; every attempt is logged in
``attempts.csv`` and counted in the report, so the selection is visible. The database's files,
how they are written and checked, are ``experiments.maze.data``'s.
"""

from __future__ import annotations

import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from experiments.config import ConfigError
from experiments.maze.config import DemosConfig
from experiments.maze.data import (
    DEFAULT_DEMOS_CONFIG,
    GAME_COLUMNS,
    SUMMARY_COLUMNS,
    DatabaseError,
    check_database,
    load_board,
    write_database,
)
from experiments.paths import resolve_path
from sim.maze.board import Board
from sim.maze.game import MazeGames, RuleParams
from sim.maze.physics import PhysicsParams
from sim.maze.progress import ProgressField
from sim.maze.teacher import play_game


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


def load_or_play(folder: Path = DEFAULT_DEMOS_DIR, *, scale: str = "quick",
                 workers: int | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The teacher database in *folder*, checked (``data.check_database``), played first at
    *scale* if it is missing, saying so in one line. For diagnostics: a protocol reads its
    database with ``data.load_database``, which refuses a missing one and checks provenance.

    Learners must not read the ``contact`` column (ground truth kept for scoring only).
    """
    from experiments.config import load_config

    if folder.is_file():
        raise DatabaseError(f"{folder} is a file, not a teacher database folder")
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
