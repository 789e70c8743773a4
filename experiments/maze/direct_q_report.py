"""``maze direct-q``'s figure and report: Fig 10's running averages of DIRECT (and the
primitives' curves when present) with the paper's claims beside ours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from experiments.engine import atomic_path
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
