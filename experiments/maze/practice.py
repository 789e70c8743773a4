"""``maze practice``: learning from practice after observation (paper A, Fig 7 and Fig 10's
primitive curves).

A Fig 7 unit is one (n observed games, method, trial). The n teacher games and the policies
learned from them depend on (seed, n, trial) only, so the three methods of a trial start from
the same learning-from-observation agent (a paired comparison):

- ``observe``: no practice;
- ``practice_table``: practice games while Q values, stored in sparse tables per experience,
  reshape the memory's distance function;
- ``practice_lwpr``: the same with the Q values encoded by LWPR models.

Then test games are played with learning frozen, under the paper's penalty rules.

A curve unit (``primitives`` with the primitives' reward, ``primitives2`` with the DIRECT
baseline's reward) observes 5 games and records the time of every practice game, for Fig 10.
"""

from __future__ import annotations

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
from experiments.maze.observe import (
    LearnedSkills,
    LfoConfig,
    learn_from_observation,
    play_test_games,
    plot_test_games,
    segmented_database,
    start_offsets,
)
from experiments.maze.observe import check_engine as check_lfo_engine
from experiments.paths import resolve_path
from learn.policies import LwprParams
from learn.practice import PracticeParams, PrimitiveReward
from sim.maze.board import Board
from sim.maze.game import MazeGames

METHODS = ("observe", "practice_table", "practice_lwpr")
FIG7_COLUMNS = ["n_games", "method", "trial", "test_game", "time_s", "falls", "finished"]
CURVE_COLUMNS = ["method", "trial", "game", "time_s", "falls"]
# PRIMITIVES2: the DIRECT baseline's reward (10 x distTrav - 1 per 60 Hz step, -1000 for a
# hole, 0 at the goal) summed over each primitive.
DIRECT_REWARD = PrimitiveReward(per_cm=10.0, per_second=-60.0, no_progress=0.0, timeout=0.0,
                                corner=0.0, hole=-1000.0, goal=0.0)


class PracticeSettings(StrictModel):
    """Practice: how many games, how many at once, the Q representation's constants."""

    n_games: int = Field(300, ge=0)  # paper: results after 300 practice games
    lanes: int = Field(10, ge=1)  # ours: games played at once, all updating one learner
    q: PracticeParams = PracticeParams()
    reward: PrimitiveReward = PrimitiveReward()


class CurvesConfig(StrictModel):
    """Fig 10's primitive learning curves: 5 observed games, then practice."""

    n_trials: int = Field(30, ge=0)
    n_observed: int = Field(5, ge=1)
    n_games: int = Field(300, ge=1)
    methods: list[Literal["primitives", "primitives2"]] = ["primitives", "primitives2"]
    representation: Literal["table", "lwpr"] = "table"


class PracticeConfig(LfoConfig):
    """``maze practice``: Fig 7 (LfO, practice with tables, practice with LWPR), curves."""

    methods: list[Literal["observe", "practice_table", "practice_lwpr"]] = Field(
        list(METHODS), min_length=1)
    practice: PracticeSettings = PracticeSettings()
    curves: CurvesConfig = CurvesConfig()


# --- one trial's pieces -----------------------------------------------------------------------
def observed_skills(cfg: LfoConfig, n: int, trial: int, board: Board
                    ) -> tuple[LearnedSkills, np.ndarray]:
    """LfO on n teacher games drawn for (seed, n, trial): every method of the trial gets the
    same games and the same fitted policies."""
    _, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"),
                                     str(resolve_path(cfg.board)))
    rng = np.random.default_rng(seed_sequence(cfg.seed, ("lfo", n, trial)))
    picks = rng.choice(sorted(per_game), size=n, replace=False)
    instances = [i for g in picks for i in per_game[int(g)]]
    return learn_from_observation(cfg, instances, board, rng), picks


def practice_trial(cfg: PracticeConfig, skills: LearnedSkills, board: Board,
                   representation: str, reward: PrimitiveReward, n_games: int,
                   rng: np.random.Generator):
    """Practice n_games games from the LfO skills. Returns the games' log and what was learned
    (``learn.practice.QState``, for the test games)."""
    from experiments.maze.play import practise

    s = cfg.practice
    rng.integers(2**31)  # a draw kept so the start offsets stay those of earlier versions
    games = MazeGames(board, s.lanes, cfg.physics, cfg.rules)
    return practise(games, skills, cfg, representation, reward,
                    start_offsets(rng, n_games, cfg.start_noise_cm), s.lanes)


# --- units ------------------------------------------------------------------------------------
def run_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Dispatch: a Fig 7 unit or a learning-curve unit."""
    return run_curve(params, seedseq) if "curve" in params else run_fig7(params, seedseq)


def run_fig7(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: LfO on n games, practice with the method (none for ``observe``), test games."""
    cfg = PracticeConfig.model_validate(params["config"])
    n, method, trial = params["n_games"], params["method"], params["trial"]
    board = Board.load(resolve_path(cfg.board))
    skills, _ = observed_skills(cfg, n, trial, board)
    rng = np.random.default_rng(seedseq)
    out, learned = {}, None
    if method != "observe":
        log, learned = practice_trial(cfg, skills, board, method.removeprefix("practice_"),
                                      cfg.practice.reward, cfg.practice.n_games, rng)
        log.insert(0, "trial", trial)
        log.insert(0, "method", method)
        log.insert(0, "n_games", n)
        out["practice"] = log
    df, paths = play_test_games(cfg, skills, board, rng, paths=trial == 0, learned=learned)
    for col, val in (("trial", trial), ("method", method), ("n_games", n)):
        df.insert(0, col, val)
        paths.insert(0, col, val)
    return {**out, "fig7": df[FIG7_COLUMNS], "paths": paths}


def run_curve(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: one Fig 10 curve trial: LfO on 5 games, then the practice games' times."""
    cfg = PracticeConfig.model_validate(params["config"])
    c, method, trial = cfg.curves, params["curve"], params["trial"]
    board = Board.load(resolve_path(cfg.board))
    skills, _ = observed_skills(cfg, c.n_observed, trial, board)
    rng = np.random.default_rng(seedseq)
    reward = cfg.practice.reward if method == "primitives" else DIRECT_REWARD
    log, _ = practice_trial(cfg, skills, board, c.representation, reward, c.n_games, rng)
    log.insert(0, "trial", trial)
    log.insert(0, "method", method)
    return {"curves": log[CURVE_COLUMNS]}


# --- outputs ----------------------------------------------------------------------------------
LABELS = {"observe": "learning from observation", "practice_table": "practice, tables",
          "practice_lwpr": "practice, LWPR"}


def trial_means(df: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Mean time per trial (over its test games), the unit of the paper's error bars."""
    return df.groupby([*by, "trial"]).time_s.mean().reset_index()


def plot_bars(df: pd.DataFrame, group: str, teacher_mean_s: float, ax, xlabel: str) -> None:
    """Three bars (methods) per value of *group*, mean +- std over trials, human level line."""
    per = trial_means(df, [group, "method"])
    values = sorted(per[group].unique())
    methods = [m for m in METHODS if m in set(per.method)]
    width = 0.8 / len(methods)
    for j, m in enumerate(methods):
        g = per[per.method == m].groupby(group).time_s
        mean, std = g.mean().reindex(values), g.std(ddof=1).reindex(values).fillna(0)
        x = np.arange(len(values)) + (j - (len(methods) - 1) / 2) * width
        ax.bar(x, mean.to_numpy(), width, yerr=std.to_numpy(), capsize=3, label=LABELS[m],
               color=f"C{j}", alpha=0.85)
    ax.axhline(teacher_mean_s, color="k", ls="--", lw=1, label=f"teacher {teacher_mean_s:.1f} s")
    ax.set_xticks(np.arange(len(values)), [f"{v:g}" for v in values])
    ax.set_xlabel(xlabel)


def plot_fig7(df: pd.DataFrame, teacher_mean_s: float, out_png) -> None:
    """Fig 7: time to goal vs observed games, three bars per n."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.4))
    plot_bars(df, "n_games", teacher_mean_s, ax, "observed games")
    ax.set_ylabel("time to goal (s), mean +- std over trials")
    ax.set_title("Fig 7: learning from observation, then practice", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def summary_rows(df: pd.DataFrame, group: str) -> list[str]:
    """Markdown rows: per group value and method, mean/std over trials, falls, goal share."""
    per = trial_means(df, [group, "method"])
    rows = []
    for (v, m), g in per.groupby([group, "method"], sort=True):
        tests = df[(df[group] == v) & (df.method == m)]
        rows.append(f"| {v:g} | {m} | {g.time_s.mean():.1f} | {g.time_s.std(ddof=1):.1f} | "
                    f"{tests.falls.mean():.2f} | {tests.finished.mean() * 100:.0f}% |")
    return rows


PAPER_FIG7 = ("with 1-5 observed games, learning from observation alone plays well above "
              "human time with high variance; after 300 practice games both Q representations "
              "reach human level and the variance shrinks; tables and LWPR perform about the "
              "same.")


def _paired_claim(per: pd.DataFrame, method: str, teacher_mean_s: float) -> str:
    """Practice vs observation alone on the same trials (same observed games): the mean
    per-trial gain with its standard error, and whether the human level is reached."""
    wide = per.pivot_table(index=["n_games", "trial"], columns="method", values="time_s")
    gain = (wide["observe"] - wide[method]).dropna()
    se = gain.std(ddof=1) / np.sqrt(len(gain)) if len(gain) > 1 else float("nan")
    verdict = ("improves on" if gain.mean() > 2 * se else
               "is **worse** than" if gain.mean() < -2 * se else
               "is **not clearly different** from")
    mean_t = float(wide[method].mean())
    human = "reaches" if mean_t <= 1.1 * teacher_mean_s else "does **not** reach"
    return (f"- `{method}` {verdict} observation alone: {mean_t:.1f} s vs "
            f"{float(wide['observe'].mean()):.1f} s, mean gain per trial {gain.mean():.1f} s "
            f"(standard error {se:.1f} s, {len(gain)} paired trials); it {human} the human "
            f"level ({teacher_mean_s:.1f} s, within 10%).")


def practice_report(cfg: PracticeConfig, df: pd.DataFrame, curves: pd.DataFrame | None,
                    practice_log: pd.DataFrame | None, teacher_mean_s: float,
                    scale: str) -> str:
    """report.md: the paper's Fig 7 claims beside ours, with numbers."""
    per = trial_means(df, ["n_games", "method"])
    means = per.groupby(["method"]).time_s.mean()
    stds = per.groupby(["n_games", "method"]).time_s.std(ddof=1).groupby("method").mean()
    lines = [
        "# Fig 7: learning from observation, then from practice (`maze practice`)", "",
        f"Scale `{scale}`: n = {cfg.n_observed}, {cfg.n_trials} trials per n and method, "
        f"{cfg.n_test_games} test games per trial, {cfg.practice.n_games} practice games "
        f"({cfg.practice.lanes} at a time sharing one learner), policy regressor "
        f"`{cfg.policy.regressor}`, Q version {cfg.practice.q.version}.", "",
        f"Paper: {PAPER_FIG7}", "",
        f"Teacher (human stand-in) mean time: {teacher_mean_s:.1f} s.", "",
        "| observed games | method | mean time (s) | std over trials (s) | falls per game | "
        "reached goal |", "|---|---|---|---|---|---|", *summary_rows(df, "n_games"), "",
        "Over all n: " + ", ".join(f"`{m}` {means[m]:.1f} s (mean std {stds[m]:.1f} s)"
                                   for m in means.index) + ".", "",
        f"Games that miss the goal stop at the {cfg.rules.max_game_s:g} s cap and count with "
        "that time, so the means are lower bounds where the goal share is below 100%.", ""]
    for m in ("practice_table", "practice_lwpr"):
        if {"observe", m} <= set(means.index):
            lines.append(_paired_claim(per, m, teacher_mean_s))
    lines.append("")
    if {"practice_table", "practice_lwpr"} <= set(means.index):
        lines += [f"Tables vs LWPR: {means['practice_table']:.1f} s vs "
                  f"{means['practice_lwpr']:.1f} s.", ""]
    lines += ["![fig7](fig7.png)", ""]
    if practice_log is not None and len(practice_log):
        g = practice_log.groupby("method")
        first = g.apply(lambda d: d[d.game <= 10].time_s.mean(), include_groups=False)
        last = g.apply(lambda d: d[d.game > d.game.max() - 10].time_s.mean(),
                       include_groups=False)
        lines += ["During practice, mean game time over the first and last 10 practice games: "
                  + ", ".join(f"`{m}` {first[m]:.1f} s -> {last[m]:.1f} s" for m in first.index)
                  + ".", ""]
    if curves is not None and len(curves):
        lines += ["## Learning curves for Fig 10 (`curves.csv`)", "",
                  f"{cfg.curves.n_trials} trials x {cfg.curves.n_games} practice games after "
                  f"{cfg.curves.n_observed} observed games, Q as `{cfg.curves.representation}`; "
                  "overlaid on Fig 10 by `maze direct-q`. The curves stop there (the paper's "
                  "run as long as DIRECT's 20,000 games: `--set curves.n_games=20000`, about "
                  "70x a 300-game unit's cost, see `make bench`).", "",
                  "| method | first 10 games (s) | last 10 games (s) |", "|---|---|---|"]
        for m, g in curves.groupby("method"):
            lines.append(f"| {m} | {g[g.game <= 10].time_s.mean():.1f} | "
                         f"{g[g.game > g.game.max() - 10].time_s.mean():.1f} |")
        lines.append("")
    lines += [f"Test games of trial 0 after {max(cfg.n_observed)} observed games and practice "
              "with tables (paper Fig 6 style), falls circled:", "", "![fig6](fig6_practice.png)",
              ""]
    return "\n".join(lines)


def check_observed(config_file, cfg: PracticeConfig, n_database: int) -> None:
    """A trial cannot observe more games than the teacher database holds."""
    for key, n in (("n_observed", max(cfg.n_observed)), ("curves.n_observed",
                                                         cfg.curves.n_observed)):
        if n > n_database and (key == "n_observed" or cfg.curves.n_trials):
            raise ConfigError(f"{config_file}: {key}: {n} observed games, but the teacher "
                              f"database {cfg.demos_dir} has {n_database}")


def practice_units(cfg: PracticeConfig, resolved: dict, curves: bool = True) -> list[Unit]:
    """Fig 7 units (n, method, trial) and, with *curves*, the learning-curve units."""
    units = [Unit(("fig7", n, m, t), {"config": resolved, "n_games": n, "method": m, "trial": t})
             for n in cfg.n_observed for t in range(cfg.n_trials) for m in cfg.methods]
    if curves:
        units += [Unit(("curve", m, t), {"config": resolved, "curve": m, "trial": t})
                  for m in cfg.curves.methods for t in range(cfg.curves.n_trials)]
    return units


def check_engine(config_file, cfg: PracticeConfig) -> None:
    """:func:`experiments.maze.observe.check_engine`, and the LWPR-encoded Q (when a method
    uses it) needs models the agent's compact diagonal fields suit (on either physics: the
    agent is one)."""
    check_lfo_engine(config_file, cfg)
    uses_q_lwpr = "practice_lwpr" in cfg.methods or cfg.curves.representation == "lwpr"
    if uses_q_lwpr:
        from learn.lwpr_jit import compact_diagonal  # numba: only when it is needed

        if not compact_diagonal(LwprParams.model_validate(cfg.practice.q.lwpr)):
            raise ConfigError(f"{config_file}: practice.q.lwpr: LWPR-encoded Q needs "
                              "diag_only: true and w_prune >= 1")


def run_practice(cfg: PracticeConfig, resolved: dict, out, *, config_file, scale: str,
                 engine: dict, manifest_extra: dict):
    """Run (or resume) every unit; write fig7.csv/.png, practice.csv, curves.csv, report.md."""
    load_board(cfg.board, config_file)  # bad board: a config error before anything is written
    check_engine(config_file, cfg)
    _, teacher = load_database(resolve_path(cfg.demos_dir), workers=engine.get("workers"))
    check_observed(config_file, cfg, len(teacher))
    results = run_units(practice_units(cfg, resolved), run_unit, out, seed=cfg.seed,
                        config_hash=config_hash(resolved), label="maze practice",
                        manifest_extra=manifest_extra, **engine)
    fig7 = {k: v for k, v in results.items() if k[0] == "fig7"}
    df = concat_tables(fig7, "fig7")
    write_csv_atomic(out / "fig7.csv", df)
    log = concat_tables({k: v for k, v in fig7.items() if "practice" in v}, "practice") \
        if any("practice" in v for v in fig7.values()) else None
    if log is not None:
        write_csv_atomic(out / "practice.csv", log)
    curves = None
    if cfg.curves.n_trials and cfg.curves.methods:
        curves = concat_tables({k: v for k, v in results.items() if k[0] == "curve"}, "curves")
        write_csv_atomic(out / "curves.csv", curves)
    teacher_mean = float(teacher.time_s.mean())
    plot_fig7(df, teacher_mean, out / "fig7.png")
    paths = concat_tables(fig7, "paths")
    show = "practice_table" if "practice_table" in cfg.methods else cfg.methods[0]
    paths = paths[(paths.n_games == max(cfg.n_observed)) & (paths.method == show)]
    plot_test_games(Board.load(resolve_path(cfg.board)), paths, out / "fig6_practice.png",
                    f"Test games after {max(cfg.n_observed)} observed games and "
                    f"{cfg.practice.n_games} practice games ({show}, trial 0); falls circled")
    write_text_atomic(out / "report.md",
                      practice_report(cfg, df, curves, log, teacher_mean, scale))
    return out
