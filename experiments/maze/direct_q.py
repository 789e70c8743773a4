"""``maze direct-q``: the DIRECT baseline of paper A (Fig 10), tabular Q-learning from scratch
(``direct``) or after replaying 5 teacher games 20 times (``direct_demo``).

A unit is a block of trials of one variant. Each trial learns alone (its own table) with the
learner's kernels (``learn.direct_q_jit``); ``physics.engine`` chooses only the physics: the
compiled engine runs a whole trial in one numba loop (``direct_q_compiled``), pymunk runs the
block's trials as lanes of one pymunk Space, stepped from a Python loop that calls the same
kernels per lane. Each trial's randomness (its demo games, its action draws) comes from
``seed_sequence(seed, (variant, trial))``, so a trial gives the same games whichever block it
runs in.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal, NamedTuple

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
from experiments.maze.direct_q_demos import start_table
from experiments.paths import resolve_path
from learn.direct_q import DirectQParams, StateGrid
from learn.direct_q_jit import (
    KEY_LIMIT,
    lane_tables,
    lanes_act,
    lanes_learn,
    lanes_rows,
    learner,
)
from sim.maze.board import Board
from sim.maze.game import MazeGames, RuleParams
from sim.maze.physics import PhysicsParams

VARIANTS = ("direct", "direct_demo")
FIG10_COLUMNS = ["method", "trial", "game", "time_s", "falls"]
MEMORY_COLUMNS = ["method", "trial", "visited_states", "table_bytes_per_trial"]
NO_CHANGE = 4  # the action that keeps both board angles (row 3 * 1 + 1 of action_deltas)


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
    # loop) is what makes the paper's scale practical; "pymunk" steps lanes of pymunk.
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
    stall_terminal = cfg.stall == "terminal"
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
                    res.done, res.timed_out, live, stall_terminal)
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
    for trial, stream, demos in zip(trials, streams, demo_picks(cfg, variant, gens),
                                    strict=True):
        r = play_trial(games, cfg.learner, stream, cfg.n_games, demos, cfg.demo_passes,
                       cfg.stall == "terminal", n_trace)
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
    play = play_trials_compiled if cfg.physics.engine == "compiled" else play_trials
    r = play(cfg, params["variant"], params["trials"])
    return {"fig10": r.games, "memory": r.memory[MEMORY_COLUMNS]}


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
    if n_states >= KEY_LIMIT:
        raise ConfigError(f"{config_file}: learner: the grid has {n_states:,} states; the "
                          "learner keys states in 32 bits (< 2^31); use coarser cells")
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
