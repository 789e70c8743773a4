"""``maze direct-q``'s figure and report: Fig 10's running averages of DIRECT (and the
primitives' curves when present) with the paper's claims beside ours, as data
(``experiments.claims``: the report's claims table and ``claims.csv``).

Each verdict rests on per-trial means over blocks of games and a 90% percentile bootstrap
interval of the difference that the claim is about (2,000 resamples, seeded): a difference
counts where its interval excludes 0."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from experiments.claims import Claim, claims_table, fmt
from experiments.figures import save_figure
from experiments.maze.config import DirectQConfig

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
    save_figure(fig, out_png)
    plt.close(fig)


CONFIDENCE, RESAMPLES = 0.9, 2000
FIRST, LAST = 100, 100  # games in the first and last blocks compared


def block_means(df: pd.DataFrame, lo: int, hi: int) -> pd.Series:
    """Per trial: its mean time over games lo <= game < hi."""
    return df[(df.game >= lo) & (df.game < hi)].groupby("trial").time_s.mean()


def diff_ci(a: np.ndarray, b: np.ndarray | None = None, seed: int = 0
            ) -> tuple[float, float, float]:
    """mean(a) - mean(b) for two independent samples (b None: mean(a), a one sample of paired
    differences) and its percentile-bootstrap interval; NaN bounds below 2 values a side."""
    a = np.asarray(a, float)
    samples = (a,) if b is None else (a, np.asarray(b, float))
    est = float(a.mean() - (0.0 if b is None else samples[1].mean()))
    if min(len(x) for x in samples) < 2:
        return est, float("nan"), float("nan")
    if b is None:
        def stat(x, axis):
            return x.mean(axis=axis)
    else:
        def stat(x, y, axis):
            return x.mean(axis=axis) - y.mean(axis=axis)
    if all(np.all(x == x[0]) for x in samples):
        return est, est, est
    res = stats.bootstrap(samples, stat, vectorized=True, paired=False,
                          confidence_level=CONFIDENCE, n_resamples=RESAMPLES,
                          method="percentile", random_state=np.random.default_rng(seed))
    return est, float(res.confidence_interval.low), float(res.confidence_interval.high)


def _ci(est: float, lo: float, hi: float, unit: str = " s") -> str:
    return f"{fmt(est)}{unit}, 90% CI {fmt(lo)} to {fmt(hi)}"


def _sign(lo: float, hi: float) -> str:
    """"pos" / "neg" when the interval excludes 0 on that side, else "zero" (NaN: "nan")."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "nan"
    return "pos" if lo > 0 else "neg" if hi < 0 else "zero"


def fig10_claims(cfg: DirectQConfig, df: pd.DataFrame, practice: pd.DataFrame | None
                 ) -> list[Claim]:
    """The paper's Fig 10 claims, judged from the games (df: FIG10 rows; practice: the
    primitives' practice games, numbered from 0 as DIRECT's, or None)."""
    n = cfg.n_games
    direct = df[df.method == "direct"]
    n_direct = direct.trial.nunique()
    prim = None
    if practice is not None and len(practice):
        name = "primitives" if "primitives" in set(practice.method) else practice.method.iloc[0]
        prim = practice[practice.method == name]
    out = []
    if prim is not None and len(direct):
        k = min(FIRST, int(prim.game.max()) + 1, n)
        d, p = block_means(direct, 0, k), block_means(prim, 0, k)
        est, lo, hi = diff_ci(d.to_numpy(), p.to_numpy())
        out.append(Claim(
            "primitives learn much faster early", "much faster than DIRECT",
            f"first {k} games: `{name}` {p.mean():.0f} s, DIRECT {d.mean():.0f} s (DIRECT "
            f"slower by {_ci(est, lo, hi)})",
            {"pos": "agrees", "neg": "disagrees"}.get(_sign(lo, hi), "unclear"),
            n_direct, "trials"))
    for v in ("direct", "direct_demo"):
        g = df[df.method == v]
        if not len(g):
            continue
        if n < FIRST + LAST:
            out.append(Claim(f"`{v}` improves with practice", "yes, over 20,000 games",
                             f"too few games ({n})", "n/a", g.trial.nunique(), "trials"))
            continue
        first, last = block_means(g, 0, FIRST), block_means(g, n - LAST, n)
        est, lo, hi = diff_ci((first - last).to_numpy())
        out.append(Claim(
            f"`{v}` improves with practice", "yes, over 20,000 games",
            f"first {FIRST} games {first.mean():.0f} s, last {LAST} {last.mean():.0f} s "
            f"(gain {_ci(est, lo, hi)})",
            {"pos": "agrees", "neg": "disagrees", "zero": "disagrees"}.get(_sign(lo, hi),
                                                                         "unclear"),
            len(first), "trials"))
    if prim is not None and len(direct):
        k = min(LAST, int(prim.game.max()) + 1)
        p_games = int(prim.game.max()) + 1
        p_end = block_means(prim, p_games - k, p_games)
        d_end = block_means(direct, max(n - LAST, 0), n)
        est, lo, hi = diff_ci(d_end.to_numpy(), p_end.to_numpy())
        ours = (f"DIRECT's last {min(LAST, n)} games {d_end.mean():.0f} s vs `{name}`'s last "
                f"{k} of {p_games} practice games {p_end.mean():.0f} s (DIRECT slower by "
                f"{_ci(est, lo, hi)})")
        sign = _sign(lo, hi)
        verdict = ("n/a" if n <= 1000 else "disagrees" if sign == "pos" else
                   "unclear" if sign == "nan" else "agrees")
        out.append(Claim("DIRECT catches up after more than 1,000 games",
                         "matches and sometimes exceeds the primitives", ours, verdict,
                         n_direct, "trials"))
    if {"direct", "direct_demo"} <= set(df.method):
        demo = df[df.method == "direct_demo"]
        parts, sign, base = [], "nan", float("nan")
        for k in (10, FIRST):
            k = min(k, n)
            a, b = block_means(direct, 0, k), block_means(demo, 0, k)
            est, lo, hi = diff_ci(a.to_numpy(), b.to_numpy())
            parts.append(f"first {k} games {b.mean():.0f} s after the demos vs {a.mean():.0f} s "
                         f"from scratch (gain {_ci(est, lo, hi)})")
            sign, base, high = _sign(lo, hi), float(a.mean()), hi
        # judged on the first 100 games (the figure's running average): a gain whose interval
        # stays below 2% of DIRECT's time is no measurable help
        verdict = ("agrees" if sign == "pos" else "unclear" if sign == "nan" else
                   "disagrees" if sign == "neg" or high < 0.02 * base else "unclear")
        out.append(Claim("human games help DIRECT start",
                         "5 games replayed 20 times help it start", "; ".join(parts), verdict,
                         n_direct, "trials per variant"))
    return out


def fig10_report(cfg: DirectQConfig, df: pd.DataFrame, curves: pd.DataFrame,
                 memory: pd.DataFrame, scale: str, claims: list[Claim]) -> str:
    """report.md: the paper's claims beside our numbers (the claims table), the running
    averages at marks, falls and the table's size."""
    lines = ["# Fig 10: DIRECT tabular Q-learning (`maze direct-q`)", "",
             f"Scale `{scale}`: {cfg.n_trials} trials x {cfg.n_games} games per variant "
             f"(paper: 30 x 20,000); board `{cfg.board}`; t = {cfg.learner.temperature:g}, "
             f"fall: {cfg.fall}, stall: {cfg.stall}.", "",
             "The paper's claims:", ""]
    lines += [f"- {c}" for c in PAPER_CLAIMS]
    lines += ["", *claims_table(claims, scale), "",
              f"Verdicts: per-trial mean times over blocks of games, the difference's 90% "
              f"percentile bootstrap interval ({RESAMPLES:,} resamples) excluding 0; the demos' "
              "help is judged on the first 100 games (a gain whose interval stays below 2% "
              "of DIRECT's time is no measurable help).", "",
              f"Running average over the last {cfg.running_window} games, mean and std across "
              "trials:"]
    marks = sorted({g for g in (1, 10, 100, 1000, 10000, 20000) if g <= cfg.n_games}
                   | {cfg.n_games})
    lines += ["", "| method | " + " | ".join(f"game {g}" for g in marks) + " |",
              "|---|" + "---|" * len(marks)]
    for method, c in curves.groupby("method"):
        c = c.set_index("game")
        cells = [f"{c.mean_s[g - 1]:.0f} +- {c.std_s[g - 1]:.0f} s" if g - 1 in c.index
                 else "-" for g in marks]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += ["", "Falls per game (mean over all games; the first and last 100): " + ", ".join(
        f"{m} {g.falls.mean():.2f} ({g[g.game < FIRST].falls.mean():.2f}, "
        f"{g[g.game >= cfg.n_games - LAST].falls.mean():.2f})"
        for m, g in df.groupby("method")) + ".", ""]
    lines += ["Sparse Q table: " + ", ".join(
        f"{m} {g.visited_states.mean():,.0f} visited states per trial "
        f"({g.table_bytes_per_trial.mean() / 1e6:.1f} MB)"
        for m, g in memory.groupby("method")) + ".", ""]
    lines += ["![fig10](fig10.png)", ""]
    return "\n".join(lines)
