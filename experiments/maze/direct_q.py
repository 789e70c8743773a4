"""``maze direct-q``: the DIRECT baseline of paper A (Fig 10), tabular Q-learning from scratch
(``direct``) or after replaying 5 teacher games 20 times (``direct_demo``).

A unit is a block of trials of one variant; its trials play in lockstep as lanes of one pymunk
Space and learn as lanes of one vectorised Q-learner. Each trial's randomness (its demo games,
its action draws) comes from ``seed_sequence(seed, (variant, trial))``, so a trial gives the same
games whichever block it runs in.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
from pydantic import Field

from experiments.config import ConfigError, StrictModel, config_hash
from experiments.engine import (
    Unit,
    atomic_path,
    concat_tables,
    run_units,
    seed_sequence,
    write_csv_atomic,
    write_text_atomic,
)
from experiments.maze.demos import load_board, load_database
from experiments.maze.direct_q_demos import padded_demos
from experiments.paths import resolve_path
from learn.direct_q import DirectQ, DirectQParams, StateGrid
from sim.maze.board import Board
from sim.maze.game import MazeGames, RuleParams, StepResult
from sim.maze.physics import PhysicsParams

VARIANTS = ("direct", "direct_demo")
FIG10_COLUMNS = ["method", "trial", "game", "time_s", "falls"]
MEMORY_COLUMNS = ["method", "trial", "visited_states", "table_bytes_per_trial"]


class DirectQConfig(StrictModel):
    """``maze direct-q``: Fig 10's DIRECT curves."""

    seed: int = Field(0, ge=0)
    board: str = "configs/mazes/labyrinth.yaml"
    variants: list[Literal["direct", "direct_demo"]] = Field(list(VARIANTS), min_length=1)
    n_trials: int = Field(30, ge=1)
    n_games: int = Field(20000, ge=1)
    trials_per_unit: int = Field(1, ge=1)
    demo_games: int = Field(5, ge=1)
    demo_passes: int = Field(20, ge=0)
    demos_dir: str = "results/maze-demos"
    learner: DirectQParams = DirectQParams()
    # The compiled engine (the pymunk scene's physics in numba, a whole trial in one compiled
    # loop) is what makes the paper's scale practical; "pymunk" runs the lockstep lanes.
    physics: PhysicsParams = PhysicsParams(engine="compiled")
    rules: RuleParams = RuleParams()
    running_window: int = Field(100, ge=1)  # games in the trailing running average of Fig 10
    # After a no-progress move: "bootstrap" from the state the marble is put down in (the
    # 15 s of -1 per step are its cost), or "terminal" (no bootstrap; then the stall's Q is ~-1,
    # far above Q_init, and DIRECT learns to sit still; see README).
    stall: Literal["bootstrap", "terminal"] = "bootstrap"
    # `maze practice`'s learning curves to overlay ("" for none).
    practice_curves: str = "results/maze-practice/curves.csv"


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


def replay_demos(q: DirectQ, games: MazeGames, demos: list[list[pd.DataFrame]],
                 passes: int) -> None:
    """Q updates along teacher games as if the agent had played them (teacher actions mapped to
    the nearest of the 9 actions), ``passes`` times, each trial on its own games.

    Games are replayed one at a time per trial (vectorised across trials), so two updates of the
    same trial never hit the same table entry at once.
    """
    prepared = []
    for k in range(len(demos[0])):
        states, actions, rewards, lengths = padded_demos(
            games, q.p, [demos[t][k] for t in range(q.n_trials)])
        # valid[t, i]: step i is in trial t's game; the extra False column closes every game.
        valid = np.arange(states.shape[1] + 1)[None, :] < lengths[:, None]
        prepared.append((states, actions, rewards, valid))
    for _ in range(passes):
        for states, actions, rewards, valid in prepared:
            for i in range(states.shape[1]):
                lanes = np.flatnonzero(valid[:, i])
                if not len(lanes):
                    break
                last = ~valid[lanes, i + 1]
                rows = q.rows(states[lanes, i], lanes)
                nxt = q.rows(states[lanes, np.where(last, i, i + 1)], lanes)
                q.learn(rows, actions[lanes, i], rewards[lanes, i], nxt, last)


def q_step(q: DirectQ, games: MazeGames, rows: np.ndarray, rates_of: np.ndarray,
           learning: np.ndarray, stall_terminal: bool = False) -> tuple[np.ndarray, StepResult]:
    """One control step of DIRECT in every lane: softmax action, game step, the paper's reward
    (10 x cm along the path - 1, -1000 for a fall, 0 at the goal) and the Q update on the
    *learning* lanes. Returns the next states' table rows and the step result; ended games
    are left for the caller to reset."""
    a = q.act(rows)
    res = games.step(rates_of[a])
    reward = np.where(res.fell, -1000.0, 10.0 * res.progress_cm - 1.0)
    reward = np.where(res.done & ~res.timed_out, 0.0, reward)
    # A fall teleports the marble: no bootstrapping across the move (stalls: cfg.stall).
    terminal = res.done | res.fell | (res.stalled & stall_terminal)
    # Rows only for learning lanes: a finished trial playing on must not grow the table.
    next_rows = rows.copy()
    next_rows[learning] = q.rows(games.state()[learning], learning)
    q.learn(rows[learning], a[learning], reward[learning], next_rows[learning],
            terminal[learning])
    return next_rows, res


def play_trials(cfg: DirectQConfig, variant: str, trials: list[int]
                ) -> tuple[pd.DataFrame, DirectQ]:
    """Run the trials in lockstep lanes until each has played cfg.n_games games.

    Returns one row per game (method, trial, game, time_s, falls) and the learner."""
    board = Board.load(resolve_path(cfg.board))
    n = len(trials)
    games = MazeGames(board, n, cfg.physics, cfg.rules)
    streams, gens = trial_streams(cfg.seed, variant, trials)
    q = DirectQ(tuple(board.spec.size_cm), n, streams, cfg.learner)
    if variant == "direct_demo" and cfg.demo_passes > 0:
        db = _demo_games(str(resolve_path(cfg.demos_dir) / "games.csv"))
        picks = [g.choice(len(db), cfg.demo_games, replace=False) for g in gens]
        replay_demos(q, games, [[db[i] for i in pick] for pick in picks], cfg.demo_passes)

    rates_of = q.deltas / games.dt  # the 9 actions as tilt rates
    played = np.zeros(n, dtype=np.int64)
    records: list[np.ndarray] = []
    rows = q.rows(games.state())
    active = np.ones(n, dtype=bool)
    while active.any():
        next_rows, res = q_step(q, games, rows, rates_of, np.flatnonzero(active),
                                cfg.stall == "terminal")
        ended = np.flatnonzero(res.done & active)
        if len(ended):
            records.append(np.stack([ended, played[ended], games.game_time_s[ended],
                                     games.falls[ended]], axis=1))
            played[ended] += 1
            active = played < cfg.n_games
            games.reset(ended)
            next_rows[ended] = q.rows(games.state()[ended], ended)
        rows = next_rows
    out = np.concatenate(records) if records else np.zeros((0, 4))
    df = pd.DataFrame({"method": variant, "trial": np.asarray(trials)[out[:, 0].astype(int)],
                       "game": out[:, 1].astype(int), "time_s": out[:, 2],
                       "falls": out[:, 3].astype(int)})
    return df.sort_values(["trial", "game"], kind="stable").reset_index(drop=True), q


def play_trials_compiled(cfg: DirectQConfig, variant: str, trials: list[int]
                         ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The compiled engine: each trial runs alone in one numba loop (``direct_q_compiled``)
    with the same seeds, demo picks and learner as ``play_trials``. Returns the games and the
    table sizes."""
    from experiments.maze.direct_q_compiled import play_trial  # numba compiles on first use

    board = Board.load(resolve_path(cfg.board))
    games = MazeGames(board, 1, cfg.physics, cfg.rules)
    streams, gens = trial_streams(cfg.seed, variant, trials)
    db = None
    if variant == "direct_demo" and cfg.demo_passes > 0:
        db = _demo_games(str(resolve_path(cfg.demos_dir) / "games.csv"))
    frames, mem = [], []
    for trial, stream, gen in zip(trials, streams, gens, strict=True):
        demos = [db[i] for i in gen.choice(len(db), cfg.demo_games, replace=False)] if db \
            else None
        times, falls, visited, nbytes, _ = play_trial(games, cfg.learner, stream, cfg.n_games,
                                                   demos, cfg.demo_passes,
                                                   cfg.stall == "terminal")
        frames.append(pd.DataFrame({"method": variant, "trial": trial,
                                    "game": np.arange(cfg.n_games), "time_s": times,
                                    "falls": falls}))
        mem.append((trial, visited, nbytes))
    memory = pd.DataFrame(mem, columns=["trial", "visited_states", "table_bytes_per_trial"])
    return pd.concat(frames, ignore_index=True), memory.assign(method=variant)


def run_block(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: one block of trials of one variant (randomness per trial, see trial_streams)."""
    cfg = DirectQConfig.model_validate(params["config"])
    if cfg.physics.engine == "compiled":
        df, mem = play_trials_compiled(cfg, params["variant"], params["trials"])
        return {"fig10": df, "memory": mem[MEMORY_COLUMNS]}
    df, q = play_trials(cfg, params["variant"], params["trials"])
    visited = q.table.keys_per_prefix(q.grid.n_states, q.n_trials)
    mem = pd.DataFrame({"method": params["variant"], "trial": params["trials"],
                        "visited_states": visited,
                        "table_bytes_per_trial": q.table.nbytes // q.n_trials})
    return {"fig10": df, "memory": mem[MEMORY_COLUMNS]}


PAPER_CLAIMS = [
    "Primitives learn much faster than DIRECT early on.",
    "DIRECT needs more than 1000 games to catch up with the primitives, and then sometimes "
    "exceeds them.",
    "Training DIRECT first on 5 human games (Q updated 20 times on them) helps it start.",
]


def running_average(df: pd.DataFrame, window: int) -> pd.DataFrame:
    """Per method and game: mean and std across trials of each trial's trailing running average
    of time to goal over its last *window* games."""
    df = df.sort_values(["method", "trial", "game"])
    df = df.assign(running_s=df.groupby(["method", "trial"]).time_s.transform(
        lambda s: s.rolling(window, min_periods=1).mean()))
    g = df.groupby(["method", "game"]).running_s
    return pd.DataFrame({"mean_s": g.mean(), "std_s": g.std(ddof=1).fillna(0.0),
                         "n_trials": g.size()}).reset_index()


def plot_fig10(curves: pd.DataFrame, out_png: Path, practice: pd.DataFrame | None) -> None:
    """Running average of time to goal vs games played (log x), std across trials as bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    styles = {"direct": "-", "direct_demo": "--", "primitives": "-.", "primitives2": ":"}
    for method, c in curves.groupby("method"):
        x = c.game.to_numpy() + 1
        ax.plot(x, c.mean_s, styles.get(method, "-"), label=method.upper().replace("_", " "))
        marks = np.unique(np.geomspace(1, len(x), 12).astype(int)) - 1
        ax.errorbar(x[marks], c.mean_s.to_numpy()[marks], yerr=c.std_s.to_numpy()[marks],
                    fmt="none", capsize=2, color=ax.lines[-1].get_color(), alpha=0.7)
    ax.set_xscale("log")
    ax.set_xlabel("games played")
    ax.set_ylabel("time to goal, running average (s)")
    title = "Fig 10: direct state-to-action Q-learning"
    if practice is None:
        title += " (primitive curves: run `maze practice`)"
    ax.set_title(title, fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def fig10_report(cfg: DirectQConfig, df: pd.DataFrame, curves: pd.DataFrame,
                 memory: pd.DataFrame, scale: str) -> str:
    """report.md: the paper's claims beside our numbers."""
    lines = ["# Fig 10: DIRECT tabular Q-learning (`maze direct-q`)", "",
             f"Scale `{scale}`: {cfg.n_trials} trials x {cfg.n_games} games per variant "
             f"(paper: 30 x 20,000). Running average over the last {cfg.running_window} games, "
             "mean and std across trials.", "",
             "The paper's claims:", ""]
    lines += [f"- {c}" for c in PAPER_CLAIMS]
    marks = sorted({g for g in (1, 10, 100, 1000, 10000, 20000) if g <= cfg.n_games}
                   | {cfg.n_games})
    lines += ["", "| method | " + " | ".join(f"game {g}" for g in marks) + " |",
              "|---|" + "---|" * len(marks)]
    for method, c in curves.groupby("method"):
        c = c.set_index("game")
        cells = [f"{c.mean_s[g - 1]:.0f} +- {c.std_s[g - 1]:.0f} s" if g - 1 in c.index
                 else "-" for g in marks]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += ["", "Falls per game (mean over all games): " + ", ".join(
        f"{m} {g.falls.mean():.2f}" for m, g in df.groupby("method")) + ".", ""]
    lines += ["Sparse Q table: " + ", ".join(
        f"{m} {g.visited_states.mean():,.0f} visited states per trial "
        f"({g.table_bytes_per_trial.mean() / 1e6:.1f} MB)"
        for m, g in memory.groupby("method")) + ".", ""]
    lines += ["Our numbers against the claims:", ""]
    lines += [f"- {c}" for c in our_claims(cfg, df, curves)]
    lines += ["", "![fig10](fig10.png)", ""]
    return "\n".join(lines)


def _block_mean(df: pd.DataFrame, games: slice) -> tuple[float, float]:
    """Mean over trials of each trial's mean time over the given games, and its std error."""
    per_trial = df[(df.game >= games.start) & (df.game < games.stop)].groupby("trial").time_s
    m = per_trial.mean()
    return float(m.mean()), float(m.std(ddof=1) / np.sqrt(len(m))) if len(m) > 1 else 0.0


def our_claims(cfg: DirectQConfig, df: pd.DataFrame, curves: pd.DataFrame) -> list[str]:
    """Our verdict on each of the paper's claims, computed from the games."""
    out = []
    last = curves.groupby("method").game.max()
    at = curves.set_index(["method", "game"]).mean_s
    prim = "primitives" if "primitives" in last.index else None
    if prim and "direct" in last.index:
        verdict = "faster" if at[prim, 0] < at["direct", 0] else "**not** faster"
        out.append(f"Early: in the first game the primitives ({at[prim, 0]:.0f} s) are {verdict} "
                   f"than DIRECT ({at['direct', 0]:.0f} s).")
    n = cfg.n_games
    window = slice(0, min(100, n)), slice(max(n - 100, 0), n)
    for v in ("direct", "direct_demo"):
        g = df[df.method == v]
        if len(g) and n >= 200:
            (a, sa), (b, sb) = _block_mean(g, window[0]), _block_mean(g, window[1])
            trend = ("improves" if b < a - 2 * np.hypot(sa, sb) else
                     "gets **worse**" if b > a + 2 * np.hypot(sa, sb) else "does **not** improve")
            out.append(f"Learning: `{v}` {trend} over its {n:,} games: {a:.0f} +- {sa:.0f} s over "
                       f"the first 100 games, {b:.0f} +- {sb:.0f} s over the last 100 (mean and "
                       "std error across trials).")
    if prim and "direct" in last.index:
        p_last = at[prim, last[prim]]
        d_last = at["direct", last["direct"]]
        caught = "has caught up with" if d_last <= p_last else "has **not** caught up with"
        out.append(f"Catching up: after {last['direct'] + 1:,} games DIRECT ({d_last:.0f} s, "
                   f"running average) {caught} the primitives' {p_last:.0f} s after their "
                   f"{last[prim] + 1} practice games (their curve ends there).")
    if {"direct", "direct_demo"} <= set(df.method):
        k = slice(0, min(10, n))
        (a, sa), (b, sb) = (_block_mean(df[df.method == m], k) for m in ("direct", "direct_demo"))
        helps = ("helps" if b < a - 2 * np.hypot(sa, sb) else "does **not** measurably help")
        out.append(f"Human data {helps} DIRECT start: first {k.stop} games {b:.0f} +- {sb:.0f} s "
                   f"after the demos vs {a:.0f} +- {sa:.0f} s from scratch.")
    return out or ["Too few games or methods at this scale to judge the claims."]


def run_direct_q(cfg: DirectQConfig, resolved: dict, out: Path, *, config_file: Path,
                 scale: str, engine: dict, manifest_extra: dict) -> Path:
    """Run (or resume) every block of trials and write fig10.csv, fig10.png, report.md."""

    board = load_board(cfg.board, config_file)  # bad board: a config error before any write
    if cfg.physics.engine == "compiled" and len(board.rects):
        raise ConfigError(f"{config_file}: physics.engine: the compiled engine supports capsule "
                          f"walls only and {cfg.board} has rects; use pymunk")
    n_states = StateGrid(tuple(board.spec.size_cm), cfg.learner).n_states
    if cfg.physics.engine == "compiled" and n_states >= 2**31:  # direct_q_jit.KEY_LIMIT
        raise ConfigError(f"{config_file}: learner: the grid has {n_states:,} states; the "
                          "compiled engine keys states in 32 bits (< 2^31); use "
                          "physics.engine: pymunk")
    if "direct_demo" in cfg.variants and cfg.demo_passes > 0:
        _, teacher = load_database(resolve_path(cfg.demos_dir), workers=engine.get("workers"))
        if cfg.demo_games > len(teacher):  # each trial draws demo_games distinct games
            raise ConfigError(f"{config_file}: demo_games: {cfg.demo_games}, but the teacher "
                              f"database {cfg.demos_dir} has {len(teacher)} games")
    units = []
    for variant in cfg.variants:
        for start in range(0, cfg.n_trials, cfg.trials_per_unit):
            trials = list(range(start, min(start + cfg.trials_per_unit, cfg.n_trials)))
            units.append(Unit((variant, start), {"config": resolved, "variant": variant,
                                                 "trials": trials}))
    results = run_units(units, run_block, out, seed=cfg.seed, config_hash=config_hash(resolved),
                        label="maze direct-q", manifest_extra=manifest_extra, **engine)
    df = concat_tables(results, "fig10")[FIG10_COLUMNS]
    memory = concat_tables(results, "memory")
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
    write_text_atomic(out / "report.md", fig10_report(cfg, df, curves, memory, scale))
    return out
