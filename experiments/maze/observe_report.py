"""``maze observe``'s figures and report: Fig 5 (wall-rolling velocity error), the Guide
tracking figure beside it, Fig 7's LfO bars and the Fig 6-style test games, with the paper's
numbers beside ours."""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.claims import Claim, claims_table, fmt
from experiments.figures import save_figure
from experiments.maze import variants_report as vr
from experiments.maze.config import ObserveConfig
from experiments.maze.variants import PAPER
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
    # A NaN spread (one trial) draws no bar rather than one of length 0.
    ax.bar(labels, g.mean().to_numpy(), yerr=g.std(ddof=1).to_numpy(), capsize=4)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel(f"training instances of {what} (first bar: default policy)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_png)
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
    save_figure(fig, out_png)
    plt.close(fig)


def plot_fig7_observe(df: pd.DataFrame, teacher_mean_s: float, out_png) -> None:
    """Mean +- std of time to goal per number of observed games, human level as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    per_trial = df.groupby(["n_games", "trial"]).time_s.mean().reset_index()
    g = per_trial.groupby("n_games").time_s
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.bar(g.mean().index, g.mean().to_numpy(), yerr=g.std(ddof=1).to_numpy(),
           capsize=4, color="tab:blue", alpha=0.8, label="learning from observation")
    ax.axhline(teacher_mean_s, color="k", ls="--", label=f"teacher {teacher_mean_s:.1f} s")
    ax.set_xticks(list(g.mean().index))  # whole games
    ax.set_xlabel("observed games")
    ax.set_ylabel("time to goal (s), mean +- std over trials")
    ax.set_title("Fig 7 (LfO): time to goal vs observed games", fontsize=10)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def observe_report(cfg: ObserveConfig, df: pd.DataFrame, teacher: pd.DataFrame,
                   scale: str, claims: list[Claim] | None = None) -> str:
    """The report's head: the claims table, Fig 7's LfO bars of the paper's learner (*df*)."""
    per_trial = df.groupby(["n_games", "trial"]).time_s.mean().reset_index()
    g = per_trial.groupby("n_games").time_s
    rows = [f"| {n} | {g.mean()[n]:.1f} | {fmt(g.std(ddof=1)[n])} | "
            f"{df[df.n_games == n].falls.mean():.2f} | "
            f"{(df[df.n_games == n].falls == 0).mean() * 100:.0f}% | "
            f"{df[df.n_games == n].finished.mean() * 100:.0f}% |" for n in g.mean().index]
    return "\n".join([
        "# Fig 7 (learning from observation): `maze observe`", "",
        f"Scale `{scale}`: {cfg.n_trials} trials per n, {cfg.n_test_games} test games each, "
        f"policy regressor `{cfg.policy.regressor}`.", "",
        f"Paper: {PAPER_FIG7}", "",
        f"Teacher (human stand-in) mean time: {teacher.time_s.mean():.1f} s.", "",
        *(claims_table(claims, scale) + [""] if claims else []),
        "| observed games | mean time (s) | std over trials (s) | falls per game | fall-free | "
        "reached goal |", "|---|---|---|---|---|---|", *rows, "",
        f"Games that did not reach the goal stop at the game-time cap of "
        f"{cfg.rules.max_game_s:g} s and count with that time, so the means above are lower "
        f"bounds where the goal share is below 100%.", "",
        "![fig7](fig7_observe.png)", "",
        f"Test games of trial 0 after {max(cfg.n_observed)} observed games (paper Fig 6 "
        "style), falls circled:", "", "![fig6](fig6_observe.png)", ""])


# The paper's hardware run after 3 observed games: 5 of 10 games without a fall (Fig 6); its
# 90% Clopper-Pearson interval, what a share of ours is held against.
HARDWARE_FALL_FREE = (5, 10)


def _hardware_interval() -> tuple[float, float]:
    from scipy.stats import binomtest

    k, n = HARDWARE_FALL_FREE
    ci = binomtest(k, n).proportion_ci(0.9)
    return float(ci.low), float(ci.high)


def fall_free_claim(s: pd.DataFrame, variant: str, label: str) -> Claim:
    """After 3 observed games, games without a fall as on the hardware (5 of 10): agrees where
    our 90% interval reaches the hardware's (as many or more), disagrees where it stays
    below."""
    lo_hw, hi_hw = _hardware_interval()
    row = s[(s.n_games == 3) & (s.variant == variant)]
    paper = f"5 of 10 hardware games (90% CI {lo_hw:.0%}-{hi_hw:.0%})"
    if not len(row):
        return Claim(f"{label}: 3 observed games, fall-free as the hardware's", paper,
                     "not run (3 not among n_observed)", "n/a", 0, "trials")
    r = row.iloc[0]
    hi = r.fall_free_hi if np.isfinite(r.fall_free_hi) else r.fall_free
    verdict = "unclear" if not np.isfinite(r.fall_free_lo) else \
        "agrees" if hi >= lo_hw else "disagrees"
    return Claim(f"{label}: 3 observed games, fall-free as the hardware's", paper,
                 f"{r.fall_free:.0%} of {int(r.test_games)} test games (90% CI "
                 f"{fmt(100 * r.fall_free_lo, 0)}-{fmt(100 * r.fall_free_hi, 0)}%), "
                 f"{r.falls:.2f} falls per game", verdict, int(r.trials), "trials")


def observe_claims(df: pd.DataFrame, teacher_mean_s: float, score: dict,
                   fig5: pd.DataFrame | None) -> list[Claim]:
    """The paper's claims that learning from observation can be judged on (the paper's
    learner), and the fall-free claim again for each variant of the Guide's learning."""

    s = vr.summary(df, ["n_games", "variant"])
    paper = s[s.variant == PAPER]
    out = []
    per = df[df.variant == PAPER].groupby(["n_games", "trial"]).time_s.mean()
    if len(paper):
        mean = float(per.mean())
        goal = float(df[df.variant == PAPER].finished.mean())
        out.append(Claim("learning from observation alone plays the game", "yes, above human "
                         "level", f"{goal:.0%} of test games reach the goal, {mean:.1f} s vs "
                         f"the teacher's {teacher_mean_s:.1f} s",
                         "agrees" if goal >= 0.9 and mean > teacher_mean_s else "disagrees",
                         len(per), "trials"))
    ns = sorted(set(paper.n_games))
    if len(ns) > 1:
        a, b = per.loc[ns[0]], per.loc[ns[-1]]
        se = float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))) \
            if min(len(a), len(b)) > 1 else float("nan")
        diff = float(a.mean() - b.mean())
        verdict = "unclear" if not np.isfinite(se) else "agrees" if diff > 2 * se \
            else "disagrees"
        out.append(Claim("LfO time falls with more observed games", "yes (Fig 7)",
                         f"{a.mean():.1f} s at n = {ns[0]}, {b.mean():.1f} s at n = {ns[-1]} "
                         f"(difference {diff:.1f} s, se {fmt(se)})", verdict,
                         len(a) + len(b), "trials"))
    out.append(fall_free_claim(s, PAPER, "LfO"))
    out.append(Claim("segmentation finds the primitives", "yes (Fig 3)",
                     f"wall contact precision {score['precision']:.3f}, recall "
                     f"{score['recall']:.3f}",
                     "agrees" if min(score["precision"], score["recall"]) >= 0.9 else
                     "disagrees", len(score["per_game"]), "games"))
    if fig5 is not None and len(fig5) and fig5.n_train.nunique() > 1:
        g = fig5.groupby("n_train").velocity_error_cm_s
        first, last = g.mean().iloc[0], g.mean().iloc[-1]
        spread = g.std(ddof=1)
        out.append(Claim("Fig 5: the wall-rolling error shrinks with training data", "yes",
                         f"std {fmt(spread.iloc[0], 2)} -> {fmt(spread.iloc[-1], 2)} cm/s, mean "
                         f"{first:+.2f} -> {last:+.2f} cm/s",
                         "n/a" if not np.isfinite(spread.iloc[-1]) else "agrees"
                         if abs(last) < abs(first) and spread.iloc[-1] < spread.iloc[0]
                         else "disagrees", int(fig5.trial.nunique()), "trials"))
        out.append(Claim("Fig 5: the marble ends slower than desired", "yes (errors negative)",
                         f"{last:+.2f} cm/s with {g.mean().index[-1]} instances",
                         "agrees" if last < 0 else "disagrees", int(fig5.trial.nunique()),
                         "trials"))
    for v in vr.order(df.variant):
        if v != PAPER:
            out.append(fall_free_claim(s, v, f"beyond the paper, {vr.LABELS.get(v, v)}"))
    return out


def variants_report(df: pd.DataFrame, info: pd.DataFrame, teacher_mean_s: float,
                    cfg: ObserveConfig) -> str:
    """The variants section: the summary table per n, the best variant at 3 observed games,
    the time from the fewest to the most observed games, the variants' own measurements."""

    s = vr.summary(df, ["n_games", "variant"])
    lines = ["## Variants of the Guide's learning (`variants.csv`, `variant_info.csv`)", "",
             vr.method_text(cfg), "", *vr.summary_table(s, ["n_games", "variant"]), "",
             f"Teacher: {teacher_mean_s:.1f} s, no falls. Time from the fewest to the most "
             "observed games: " + "; ".join(f"`{v}` {vr.time_trend(s, v)}"
                                            for v in vr.order(df.variant)) + ".", ""]
    best = vr.best_at(s, 3)
    if best is not None:
        lines += [f"Most fall-free at 3 observed games: `{best.variant}`, "
                  f"{best.fall_free:.0%} of test games without a fall, {best.falls:.2f} falls "
                  f"per game, {best.time_s:.1f} s.", ""]
    lines += [*vr.info_table(info), "", "![variants](fig7_variants.png)", ""]
    return "\n".join(lines)
