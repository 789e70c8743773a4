"""``maze observe``'s figures and report: Fig 5 (wall-rolling velocity error), the Guide
tracking figure beside it, Fig 7's LfO bars and the Fig 6-style test games, with the paper's
numbers beside ours."""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.engine import atomic_path
from experiments.maze.config import ObserveConfig
from sim.maze.board import Board


def plot_fig5(df: pd.DataFrame, out_png, column: str = "velocity_error_cm_s",
              what: str = "the wall primitive",
              ylabel: str = "speed error at primitive end (cm/s)",
              title: str = "Fig 5: velocity error of rolling along a wall") -> None:
    """Mean and std of the error per amount of training data (first bar: default)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = df.groupby("n_train")[column]
    labels = ["default" if n == 0 else str(n) for n in g.mean().index]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.bar(labels, g.mean().to_numpy(), yerr=g.std(ddof=1).fillna(0).to_numpy(), capsize=4)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel(f"training instances of {what} (first bar: default policy)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def fig5_report(df: pd.DataFrame, kind: str, cfg: ObserveConfig) -> str:
    if df.empty:  # e.g. a board where the teacher never rolls along a wall
        return "\n".join([
            "## Fig 5: velocity error at the end of rolling along a wall", "",
            f"Not drawn: the teacher's games on `{cfg.board}` hold no `{kind}` instance to test on "
            f"(`fig5.kind` picks the primitive).", ""])
    missing = sorted(set(cfg.fig5.n_train) - set(df.n_train))
    note = ([f"No bars for {', '.join(map(str, missing))} training instances: the teacher's "
             "games hold no instance beyond the test ones.", ""] if missing else [])
    g = df.groupby("n_train").velocity_error_cm_s
    rows = [f"| {'default' if n == 0 else n} | {g.mean()[n]:+.2f} | {g.std(ddof=1)[n]:.2f} |"
            for n in g.mean().index]
    return "\n".join([
        "## Fig 5: velocity error at the end of rolling along a wall", "",
        "Paper: the error (cm/s, mean and std) shrinks as training data grows; errors are "
        "negative (the marble ends slower than desired); the first bar is the default policy.",
        "", f"Ours (`{kind}`, held-out teacher starts and subgoals):", "",
        "| training instances | mean error (cm/s) | std (cm/s) |", "|---|---|---|", *rows, "",
        *note, "![fig5](fig5.png)", ""])


def tracking_report(df: pd.DataFrame) -> str:
    """The Guide tracking section: position error and falls per amount of training data."""
    head = ["## Guide tracking (ours, beside Fig 5; `tracking.csv`)", "",
            "Most falls come in Guides that do not reach their subgoals. Held-out "
            "teacher Guides give starts and subgoals; a Guide policy trained on the given number "
            "of other Guide instances runs alone from each start: the distance from where it "
            "ends to its subgoal, and the share that fell into a hole on the way.", ""]
    if df.empty:
        return "\n".join(head + ["Not drawn: the teacher's games hold no Guide.", ""])
    g = df.groupby("n_train")
    rows = [f"| {'default' if n == 0 else n} | {d.position_error_cm.mean():.2f} | "
            f"{d.position_error_cm.median():.2f} | {100 * d.fell.mean():.0f}% |"
            for n, d in g]
    return "\n".join(head + ["| training instances | mean error (cm) | median (cm) | fell |",
                             "|---|---|---|---|", *rows, "", "![tracking](tracking.png)", ""])


PAPER_FIG7 = ("Learning from observation alone (paper Fig 7, LfO bars): with 1-5 observed games "
              "the learner plays, but above human level and with high variance; practice then "
              "reaches human level.")


def plot_test_games(board: Board, paths: pd.DataFrame, out_png, title: str) -> None:
    """Fig 6 style: the test games' marble paths on the board, hole falls circled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.maze.plots import draw_board

    fig, ax = plt.subplots(figsize=(9, 7.8))
    draw_board(ax, board)
    for game, g in paths.groupby("test_game"):
        # Break the line where the marble was moved forward after a fall.
        xy = g[["x_cm", "y_cm"]].to_numpy()
        cut = np.flatnonzero(g.fell.to_numpy()) + 1
        for seg in np.split(xy, cut):
            ax.plot(seg[:, 0], seg[:, 1], lw=0.8, alpha=0.8, color=f"C{int(game) % 10}")
    falls = paths[paths.fell == 1]
    ax.plot(falls.x_cm, falls.y_cm, "o", ms=14, mfc="none", mec="tab:red", mew=1.5,
            label=f"falls ({len(falls)})")
    ax.legend(loc="upper right")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def plot_fig7_observe(df: pd.DataFrame, teacher_mean_s: float, out_png) -> None:
    """Mean +- std of time to goal per number of observed games, human level as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    per_trial = df.groupby(["n_games", "trial"]).time_s.mean().reset_index()
    g = per_trial.groupby("n_games").time_s
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.bar(g.mean().index, g.mean().to_numpy(), yerr=g.std(ddof=1).fillna(0).to_numpy(),
           capsize=4, color="tab:blue", alpha=0.8, label="learning from observation")
    ax.axhline(teacher_mean_s, color="k", ls="--", label=f"teacher {teacher_mean_s:.1f} s")
    ax.set_xlabel("observed games")
    ax.set_ylabel("time to goal (s), mean +- std over trials")
    ax.set_title("Fig 7 (LfO): time to goal vs observed games", fontsize=10)
    ax.legend()
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def observe_report(cfg: ObserveConfig, df: pd.DataFrame, teacher: pd.DataFrame,
                   scale: str) -> str:
    per_trial = df.groupby(["n_games", "trial"]).time_s.mean().reset_index()
    g = per_trial.groupby("n_games").time_s
    rows = [f"| {n} | {g.mean()[n]:.1f} | {g.std(ddof=1).fillna(0)[n]:.1f} | "
            f"{df[df.n_games == n].falls.mean():.2f} | "
            f"{df[df.n_games == n].finished.mean() * 100:.0f}% |" for n in g.mean().index]
    return "\n".join([
        "# Fig 7 (learning from observation): `maze observe`", "",
        f"Scale `{scale}`: {cfg.n_trials} trials per n, {cfg.n_test_games} test games each, "
        f"policy regressor `{cfg.policy.regressor}`.", "",
        f"Paper: {PAPER_FIG7}", "",
        f"Teacher (human stand-in) mean time: {teacher.time_s.mean():.1f} s.", "",
        "| observed games | mean time (s) | std over trials (s) | falls per game | reached goal |",
        "|---|---|---|---|---|", *rows, "",
        f"Games that did not reach the goal stop at the game-time cap of "
        f"{cfg.rules.max_game_s:g} s and count with that time, so the means above are lower "
        f"bounds where the goal share is below 100%.", "",
        "![fig7](fig7_observe.png)", "",
        f"Test games of trial 0 after {max(cfg.n_observed)} observed games (paper Fig 6 "
        "style), falls circled:", "", "![fig6](fig6_observe.png)", ""])
