"""``maze practice``'s figures and report: Fig 7 (LfO, practice with tables, practice with
LWPR) against the paper's, per trial, paired by trial."""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.claims import Claim, claims_table, fmt
from experiments.figures import save_figure
from experiments.maze import variants_report as vr
from experiments.maze.config import METHODS, PracticeConfig
from experiments.maze.variants import PAPER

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
        mean, std = g.mean().reindex(values), g.std(ddof=1).reindex(values)  # NaN: no bar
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
    # the legend in a band of its own above the bars, so it hides no error bar
    ax.set_ylim(top=ax.get_ylim()[1] * 1.25)
    ax.legend(fontsize=8, ncol=2, loc="upper center")
    fig.tight_layout()
    save_figure(fig, out_png)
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


def _gain(per: pd.DataFrame, a: str, b: str) -> tuple[float, float, int]:
    """Mean per-trial time of *a* minus *b* on the same trials (same observed games), its
    standard error (NaN with one pair) and the number of pairs."""
    wide = per.pivot_table(index=["n_games", "trial"], columns="method", values="time_s")
    gain = (wide[a] - wide[b]).dropna()
    se = gain.std(ddof=1) / np.sqrt(len(gain)) if len(gain) > 1 else float("nan")
    return float(gain.mean()), float(se), len(gain)


def practice_claims(df: pd.DataFrame, teacher_mean_s: float) -> list[Claim]:
    """The paper's Fig 7 claims on practice, judged from the test games: a difference counts
    where it exceeds two standard errors of the per-trial pairs."""
    per = trial_means(df, ["n_games", "method"])
    methods = set(per.method)
    means = per.groupby("method").time_s.mean()
    stds = per.groupby(["n_games", "method"]).time_s.std(ddof=1).groupby("method").mean()
    out = []
    for m in ("practice_table", "practice_lwpr"):
        if not {"observe", m} <= methods:
            continue
        gain, se, n = _gain(per, "observe", m)
        verdict = ("unclear" if not np.isfinite(se) else "agrees" if gain > 2 * se
                   else "disagrees")
        out.append(Claim(f"`{m}` improves on observation alone", "yes, much",
                         f"{means[m]:.1f} s vs {means['observe']:.1f} s (gain "
                         f"{gain:.1f} s, se {fmt(se)})", verdict, n, "paired trials"))
        human = bool(means[m] <= 1.1 * teacher_mean_s)
        out.append(Claim(f"`{m}` reaches human level", "yes, after 300 games",
                         f"{means[m]:.1f} s vs the teacher's {teacher_mean_s:.1f} s",
                         "agrees" if human else "disagrees", n, "trials"))
        shrinks = stds.get(m, np.nan) < stds.get("observe", np.nan)
        out.append(Claim(f"`{m}` has less variance than observation alone", "yes",
                         f"std over trials {fmt(stds.get(m, np.nan))} s vs "
                         f"{fmt(stds.get('observe', np.nan))} s",
                         "n/a" if not np.isfinite(stds.get(m, np.nan)) else
                         "agrees" if shrinks else "disagrees", n, "trials"))
    if {"practice_table", "practice_lwpr"} <= methods:
        diff, se, n = _gain(per, "practice_table", "practice_lwpr")
        verdict = ("unclear" if not np.isfinite(se) else
                   "agrees" if abs(diff) <= 2 * se else "disagrees")
        out.append(Claim("tables and LWPR perform about the same", "yes",
                         f"{means['practice_table']:.1f} s vs {means['practice_lwpr']:.1f} s "
                         f"(difference {diff:.1f} s, se {fmt(se)})", verdict, n,
                         "paired trials"))
    return out


def practice_report(cfg: PracticeConfig, df: pd.DataFrame, curves: pd.DataFrame | None,
                    practice_log: pd.DataFrame | None, teacher_mean_s: float,
                    scale: str, claims: list[Claim] | None = None) -> str:
    """report.md: the paper's Fig 7 claims beside ours (*claims*, by default the paper's
    learner's), with numbers."""
    per = trial_means(df, ["n_games", "method"])
    means = per.groupby(["method"]).time_s.mean()
    stds = per.groupby(["n_games", "method"]).time_s.std(ddof=1).groupby("method").mean()
    lines = [
        "# Fig 7: learning from observation, then from practice (`maze practice`)", "",
        f"Board `{cfg.board}`, teacher database `{cfg.demos_dir}`.", "",
        f"Scale `{scale}`: n = {cfg.n_observed}, {cfg.n_trials} trials per n and method, "
        f"{cfg.n_test_games} test games per trial, {cfg.practice.n_games} practice games "
        f"({cfg.practice.lanes} at a time sharing one learner), policy regressor "
        f"`{cfg.policy.regressor}`, Q version {cfg.practice.q.version}.", "",
        f"Paper: {PAPER_FIG7}", "",
        f"Teacher (human stand-in) mean time: {teacher_mean_s:.1f} s.", "",
        *claims_table(claims if claims is not None else practice_claims(df, teacher_mean_s),
                      scale), "",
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


# --- the variants of the Guide's learning -----------------------------------------------------
def variant_claims(df_all: pd.DataFrame, teacher_mean_s: float) -> list[Claim]:
    """The paper's practice claims judged again for each variant of the Guide's learning (its
    practice with tables, as the paper's hardware, against its own observation alone)."""
    out = []
    for v in vr.order(df_all.variant):
        if v == PAPER:
            continue
        for c in practice_claims(df_all[(df_all.variant == v)
                                        & df_all.method.isin(["observe", "practice_table"])],
                                 teacher_mean_s):
            out.append(Claim(f"beyond the paper, {vr.LABELS.get(v, v)}: {c.claim}", c.paper,
                             c.ours, c.verdict, c.n, c.unit))
    return out


def variants_section(cfg: PracticeConfig, df_all: pd.DataFrame, info: pd.DataFrame,
                     log: pd.DataFrame | None, teacher_mean_s: float) -> str:
    """The variants' section: per variant and method over all n and at each n, falls, the
    fall-free share and time with 90% bootstrap intervals; the spread over trials; the last
    practice games; the variants' own measurements."""

    over = vr.summary(df_all.assign(n_games="all"), ["n_games", "variant", "method"])
    per_n = vr.summary(df_all, ["n_games", "variant", "method"])
    stds = trial_means(df_all, ["n_games", "variant", "method"]).groupby(
        ["variant", "method", "n_games"]).time_s.std(ddof=1).groupby(
        ["variant", "method"]).mean()
    lines = ["", "## Variants of the Guide's learning, then practice (`variants.csv`, "
             "`variant_info.csv`)", "", vr.method_text(cfg) + " Practice then runs on top of "
             "each, as on the paper's learner: the same practice games' and test games' "
             "starts.", "", "Over all n:", "",
             *vr.summary_table(over, ["variant", "method"]), "",
             "Spread of the mean time over trials (std, mean over n): " + "; ".join(
                 f"`{v}` " + ", ".join(f"{m} {fmt(stds.get((v, m), np.nan))} s"
                                       for m in cfg.methods if (v, m) in stds.index)
                 for v in vr.order(df_all.variant)) + ".", "",
             f"Teacher: {teacher_mean_s:.1f} s. Time from the fewest to the most observed "
             "games, observation alone: " + "; ".join(
                 f"`{v}` {vr.time_trend(per_n, v, 'observe')}" for v in vr.order(df_all.variant)
                 if "observe" in cfg.methods) + ".", ""]
    if log is not None and len(log):
        last = log[log.game > log.game.max() - 100]
        g = last.groupby(["variant", "method"])
        lines += ["Last 100 practice games of each trial: " + "; ".join(
            f"`{v}` {m} {100 * (d.falls == 0).mean():.0f}% fall-free, {d.time_s.mean():.1f} s"
            for (v, m), d in g) + ".", ""]
    lines += ["Per n:", "", *vr.summary_table(per_n, ["n_games", "variant", "method"]), "",
              *vr.info_table(info), "", "![variants](fig7_variants.png)", ""]
    return "\n".join(lines)
