"""``maze direct-q``: the DIRECT baseline of paper A (Fig 10), tabular Q-learning from scratch
(``direct``) or after replaying 5 teacher games 20 times (``direct_demo``).

A unit is a block of trials of one variant. Each trial learns alone (its own table) with the
learner's kernels (``learn.maze.direct_q``); ``physics.engine`` chooses only the physics: the
compiled engine runs a whole trial in one numba loop (``direct_q_compiled``), pymunk runs the
block's trials as lanes of one pymunk Space, stepped from a Python loop that calls the same
kernels per lane. Each trial's randomness (its demo games, its action draws) comes from
``seed_sequence(seed, (variant, trial))``, so a trial gives the same games whichever block it
runs in.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from experiments.claims import write_claims
from experiments.config import ConfigError, config_hash
from experiments.engine import (
    Unit,
    concat_tables,
    run_units,
    seed_sequence,
    write_csv_atomic,
    write_text_atomic,
)
from experiments.engine.progress import unit_progress
from experiments.maze.config import DirectQConfig
from experiments.maze.data import load_board, load_database
from experiments.maze.direct_q_demos import start_table
from experiments.maze.direct_q_fixes import fix_units, fixed, write_fixes
from experiments.maze.direct_q_report import (
    fig10_claims,
    fig10_report,
    plot_fig10,
    running_average,
)
from experiments.paths import resolve_path
from learn.maze.direct_q import StateGrid, lane_tables, lanes_act, lanes_learn, lanes_rows, learner
from learn.maze.q_values import KEY_LIMIT
from sim.maze.board import Board
from sim.maze.game import MazeGames

FIG10_COLUMNS = ["method", "trial", "game", "time_s", "falls"]
MEMORY_COLUMNS = ["method", "trial", "visited_states", "table_bytes_per_trial"]
NO_CHANGE = 4  # the action that keeps both board angles (row 3 * 1 + 1 of action_deltas)


def trial_streams(seed: int, variant: str, trials: list[int]) -> tuple[np.ndarray, list]:
    """Per trial: a 64-bit key for its action draws and a Generator for its setup draws."""
    streams, gens = [], []
    for t in trials:
        ss = seed_sequence(seed, (variant, t))
        a, b = ss.spawn(2)
        streams.append(a.generate_state(1, np.uint64)[0])
        gens.append(np.random.default_rng(b))
    return np.asarray(streams, dtype=np.uint64), gens


@lru_cache(maxsize=2)
def _demo_games(path: str) -> tuple[pd.DataFrame, ...]:
    games = pd.read_csv(path)
    cols = ["x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "bx_rad", "by_rad", "dbx_rad_s", "dby_rad_s"]
    return tuple(g[cols].reset_index(drop=True) for _, g in games.groupby("game"))


def demo_picks(cfg: DirectQConfig, variant: str, gens: list[np.random.Generator]
               ) -> list[list[pd.DataFrame] | None]:
    """Per trial: the teacher games it replays (None for ``direct``), drawn from its Generator."""
    if variant != "direct_demo" or cfg.demo_passes == 0:
        return [None] * len(gens)
    db = _demo_games(str(resolve_path(cfg.demos_dir) / "games.csv"))
    return [[db[i] for i in g.choice(len(db), cfg.demo_games, replace=False)] for g in gens]


class Played(NamedTuple):
    """A block's run: one row per game (FIG10_COLUMNS), per trial its table size and control
    steps (MEMORY_COLUMNS + steps), and per trial its first n_trace actions."""

    games: pd.DataFrame
    memory: pd.DataFrame
    actions: np.ndarray


def play_trials(cfg: DirectQConfig, variant: str, trials: list[int], n_trace: int = 0
                ) -> Played:
    """Run the trials as lanes of one MazeGames (pymunk, or the compiled physics lane by lane)
    until each has played cfg.n_games games; each lane's learner is the kernels on its own
    table (``lanes_*``: the same kernels ``direct_q_compiled`` runs per trial in numba).

    Lanes step together; a lane whose trial is done plays on (without learning, its board held)
    until the last trial is done."""
    board = Board.load(resolve_path(cfg.board))
    n = len(trials)
    games = MazeGames(board, n, cfg.physics, cfg.rules)
    lr = learner(tuple(board.spec.size_cm), cfg.learner, games.dt)
    streams, gens = trial_streams(cfg.seed, variant, trials)
    tables = lane_tables([start_table(games, cfg.learner, lr, d, cfg.demo_passes)
                          for d in demo_picks(cfg, variant, gens)])
    stall_terminal, fall_terminal = cfg.stall == "terminal", cfg.fall == "terminal"
    rows = np.zeros(n, dtype=np.int64)
    live = np.arange(n)
    lanes_rows(tables, games.state(), live, lr, rows)
    a = np.full(n, NO_CHANGE, dtype=np.int64)
    draws = np.zeros(n, dtype=np.int64)
    trace = np.full((n, n_trace), -1, dtype=np.int64)
    played = np.zeros(n, dtype=np.int64)
    records: list[np.ndarray] = []
    while len(live):
        lanes_act(tables, rows, streams, draws, live, lr, a)
        tracing = live[draws[live] <= n_trace]
        trace[tracing, draws[tracing] - 1] = a[tracing]
        res = games.step(lr.rates[a])
        lanes_learn(tables, lr, rows, a, games.state(), res.progress_cm, res.fell, res.stalled,
                    res.done, res.timed_out, live, stall_terminal, fall_terminal)
        ended = live[res.done[live]]
        if len(ended):
            records.append(np.stack([ended, played[ended], games.game_time_s[ended],
                                     games.falls[ended]], axis=1))
            played[ended] += 1
            games.reset(ended)
            lanes_rows(tables, games.state(), ended, lr, rows)
            a[ended[played[ended] >= cfg.n_games]] = NO_CHANGE
            live = np.flatnonzero(played < cfg.n_games)
    out = np.concatenate(records) if records else np.zeros((0, 4))
    df = pd.DataFrame({"method": variant, "trial": np.asarray(trials)[out[:, 0].astype(int)],
                       "game": out[:, 1].astype(int), "time_s": out[:, 2],
                       "falls": out[:, 3].astype(int)})
    df = df.sort_values(["trial", "game"], kind="stable").reset_index(drop=True)
    memory = pd.DataFrame({"method": variant, "trial": trials,
                           "visited_states": [int(t.n_rows[0]) for t in tables],
                           "table_bytes_per_trial": [t.slots.nbytes + t.values.nbytes
                                                     for t in tables],
                           "steps": draws})
    return Played(df, memory, trace)


def play_trials_compiled(cfg: DirectQConfig, variant: str, trials: list[int], n_trace: int = 0
                         ) -> Played:
    """The compiled engine: each trial runs alone in one numba loop (``direct_q_compiled``)
    with the same seeds, demo picks and kernels as ``play_trials``."""
    from experiments.maze.direct_q_compiled import play_trial  # numba compiles on first use

    board = Board.load(resolve_path(cfg.board))
    games = MazeGames(board, 1, cfg.physics, cfg.rules)
    streams, gens = trial_streams(cfg.seed, variant, trials)
    frames, mem, traces = [], [], []
    tick = unit_progress(f"{variant} trials {trials[0]}-{trials[-1]}")
    for k, (trial, stream, demos) in enumerate(zip(trials, streams,
                                                   demo_picks(cfg, variant, gens),
                                                   strict=True)):
        r = play_trial(games, cfg.learner, stream, cfg.n_games, demos, cfg.demo_passes,
                       cfg.stall == "terminal", cfg.fall == "terminal", n_trace)
        tick(f"{k + 1} of {len(trials)} trials played; trial {trial}'s last 100 games "
             f"{np.mean(r.times[-100:]):.1f} s, {np.mean(r.falls[-100:]):.1f} falls per game")
        frames.append(pd.DataFrame({"method": variant, "trial": trial,
                                    "game": np.arange(cfg.n_games), "time_s": r.times,
                                    "falls": r.falls}))
        mem.append((variant, trial, r.visited, r.nbytes, r.steps))
        traces.append(r.actions)
    memory = pd.DataFrame(mem, columns=[*MEMORY_COLUMNS, "steps"])
    return Played(pd.concat(frames, ignore_index=True), memory,
                  np.array(traces, dtype=np.int64).reshape(len(trials), n_trace))


def run_block(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: one block of trials of one variant (randomness per trial, see trial_streams)."""
    cfg = DirectQConfig.model_validate(params["config"])
    if "fix" in params:  # a fix's unit: direct's trials (their streams too) with the fix
        cfg = fixed(cfg, params["fix"])
    play = play_trials_compiled if cfg.physics.engine == "compiled" else play_trials
    r = play(cfg, params["variant"], params["trials"])
    if "fix" in params:
        return {"fixes": r.games.assign(fix=params["fix"])}
    return {"fig10": r.games, "memory": r.memory[MEMORY_COLUMNS]}


def run_direct_q(cfg: DirectQConfig, resolved: dict, out: Path, *, config_file: Path,
                 scale: str, engine: dict, manifest_extra: dict) -> Path:
    """Run (or resume) every block of trials and write fig10.csv, fig10.png, claims.csv,
    report.md; with ``fixes``, also direct's trials with each fix (``direct_q_fixes``)."""

    board = load_board(cfg.board, config_file)  # bad board: a config error before any write
    if cfg.physics.engine == "compiled" and len(board.rects):
        raise ConfigError(f"{config_file}: physics.engine: the compiled engine supports capsule "
                          f"walls only and {cfg.board} has rects; use pymunk")
    n_states = StateGrid(tuple(board.spec.size_cm), cfg.learner).n_states
    if n_states >= KEY_LIMIT:
        raise ConfigError(f"{config_file}: learner: the grid has {n_states:,} states; the "
                          "learner keys states in 32 bits (< 2^31); use coarser cells")
    if "direct_demo" in cfg.variants and cfg.demo_passes > 0:
        _, teacher = load_database(resolve_path(cfg.demos_dir), expect=cfg,
                                   config_file=config_file, scale=scale)
        if cfg.demo_games > len(teacher):  # each trial draws demo_games distinct games
            raise ConfigError(f"{config_file}: demo_games: {cfg.demo_games}, but the teacher "
                              f"database {cfg.demos_dir} has {len(teacher)} games")
    units = [Unit((variant, trials[0]), {"config": resolved, "variant": variant,
                                         "trials": trials})
             for variant in cfg.variants for trials in cfg.trial_blocks()]
    fixes = fix_units(cfg, resolved)
    results = run_units(units + fixes, run_block, out, seed=cfg.seed,
                        config_hash=config_hash(resolved), label="maze direct-q",
                        manifest_extra=manifest_extra, **engine)
    df = concat_tables(results, "fig10", units)[FIG10_COLUMNS]
    memory = concat_tables(results, "memory", units)
    write_csv_atomic(out / "fig10.csv", df)
    write_csv_atomic(out / "memory.csv", memory)
    curves = running_average(df, cfg.running_window)
    practice_csv = resolve_path(cfg.practice_curves) if cfg.practice_curves else None
    practice = pd.read_csv(practice_csv) if practice_csv and practice_csv.exists() else None
    if practice is not None:
        # Practice games are numbered from 1, DIRECT's from 0.
        practice = practice.assign(game=practice.game - 1)
        curves = pd.concat([curves, running_average(practice, cfg.running_window)])
    write_csv_atomic(out / "fig10_curves.csv", curves)
    plot_fig10(curves, out / "fig10.png", practice)
    claims, section = fig10_claims(cfg, df, practice), []
    if fixes:
        fix_claims, section = write_fixes(cfg, df, concat_tables(results, "fixes", fixes),
                                          practice, out)
        claims += fix_claims
    write_claims(out, claims, scale)
    write_text_atomic(out / "report.md", "\n".join(
        [fig10_report(cfg, df, curves, memory, scale, claims), *section]))
    return out
