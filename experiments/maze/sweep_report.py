"""Fig 9 from a ``maze sweep`` over the distance weights: the table, the figure and the
report beside the paper's claim."""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.claims import Claim, claims_table
from experiments.figures import save_figure
from experiments.paths import resolve_path

# --- Fig 9 ------------------------------------------------------------------------------------
WEIGHT_KEYS = {"learn.weights.position": "position", "learn.weights.velocity": "velocity",
               "learn.weights.angle": "angle"}


FIG9_COLUMNS = ["param", "value", "method", "trial", "test_game", "time_s", "falls",
                "finished"]


def fig9_frame(df: pd.DataFrame, swept: list[str]) -> pd.DataFrame:
    """fig9.csv: (param, value, method, trial, test_game, time_s, falls, finished) from the
    points that vary one weight and no other swept key (none: no rows); the paper's learner
    only (Fig 9 is the paper's; variants of the Guide's learning are not in it)."""
    if "variant" in df:
        df = df[df.variant == "paper"]
    frames = []
    for key, param in WEIGHT_KEYS.items():
        if key not in df:
            continue
        others = [k for k in swept if k != key and k in df]
        sub = df[df[key].notna() & df[others].isna().all(axis=1)] if others else df
        sub = sub.rename(columns={key: "value"}).assign(param=param)
        frames.append(sub[FIG9_COLUMNS])
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=FIG9_COLUMNS)


def teacher_mean(cfg) -> float:
    path = resolve_path(cfg.demos_dir) / "games_summary.csv"
    return float(pd.read_csv(path).time_s.mean()) if path.is_file() else float("nan")


def plot_fig9(df: pd.DataFrame, teacher_mean_s: float, out_png, n_observed=None) -> None:
    """Three panels (position, velocity, angle weight), three bars per value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.maze.practice_report import plot_bars

    params = [p for p in WEIGHT_KEYS.values() if p in set(df.param)]
    fig, axes = plt.subplots(1, len(params), figsize=(5 * len(params), 4.2), sharey=True,
                             squeeze=False)
    for ax, param in zip(axes[0], params, strict=True):
        plot_bars(df[df.param == param], "value", teacher_mean_s, ax, f"{param} weight")
    axes[0][0].set_ylabel("time to goal (s), mean +- std over trials")
    axes[0][-1].legend(fontsize=7)
    observed = ", ".join(str(n) for n in np.atleast_1d(n_observed)) if n_observed is not None \
        else "?"
    fig.suptitle(f"Fig 9: effect of the distance weights ({observed} observed games)",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


PAPER_FIG9 = ("the position weight matters most for learning from observation; after practice "
              "performance is relatively independent of the original weights.")


def _spreads(df: pd.DataFrame) -> pd.DataFrame:
    """Max - min over the swept values of each method's mean time, per weight."""
    per = df.groupby(["param", "value", "method", "trial"]).time_s.mean().reset_index()
    means = per.groupby(["param", "value", "method"]).time_s.mean().unstack("method")
    return means.groupby("param").agg(lambda s: s.max() - s.min())


def fig9_claims(df: pd.DataFrame) -> list[Claim]:
    """Fig 9's two claims: the position weight matters most for learning from observation;
    after practice the weights matter less."""
    spread = _spreads(df)
    n = int(df.trial.nunique()) if len(df) else 0
    claims = []
    if "observe" in spread and len(spread) > 1:
        top = str(spread["observe"].idxmax())
        claims.append(Claim("the position weight matters most for observation alone",
                            "position", f"{top} (spread {spread['observe'].max():.1f} s)",
                            "agrees" if top == "position" else "disagrees", n, "trials"))
        practice = [m for m in spread.columns if m != "observe"]
        if practice:
            lo = float(np.nanmean(spread[practice].to_numpy()))
            hi = float(np.nanmean(spread["observe"].to_numpy()))
            claims.append(Claim("after practice the weights matter less",
                                "relatively independent of the weights",
                                f"mean spread {lo:.1f} s after practice vs {hi:.1f} s",
                                "agrees" if lo < hi else "disagrees", n, "trials"))
    else:
        claims.append(Claim("the position weight matters most for observation alone",
                            "position", "fewer than two weights swept", "n/a", n, "trials"))
    return claims


def fig9_report(df: pd.DataFrame, cfg, teacher_mean_s: float, scale: str) -> list[str]:
    """The paper's Fig 9 claims beside ours: spread of the per-value means per weight."""
    per = df.groupby(["param", "value", "method", "trial"]).time_s.mean().reset_index()
    means = per.groupby(["param", "value", "method"]).time_s.mean().unstack("method")
    lines = ["# Fig 9: effect of the distance weights (`maze sweep`)", "",
             f"Scale `{scale}`: {per.trial.nunique()} trials per bar, "
             f"{cfg.practice.n_games} practice games, {cfg.n_test_games} test games; "
             f"observed games {cfg.n_observed}. Teacher mean {teacher_mean_s:.1f} s.", "",
             f"Paper: {PAPER_FIG9}", "", *claims_table(fig9_claims(df), scale), "",
             "| weight | value | " + " | ".join(f"{m} (s)" for m in means.columns) + " |",
             "|---|---|" + "---|" * len(means.columns)]
    for (param, value), row in means.iterrows():
        lines.append(f"| {param} | {value:g} | "
                     + " | ".join(f"{row[m]:.1f}" for m in means.columns) + " |")
    lines += ["", "Spread (max - min over the swept values of the mean time, s):", "",
              "| weight | " + " | ".join(means.columns) + " |",
              "|---|" + "---|" * len(means.columns)]
    spread = _spreads(df)
    for param, row in spread.iterrows():
        lines.append(f"| {param} | " + " | ".join(f"{row[m]:.1f}" for m in means.columns) + " |")
    if "observe" in spread and len(spread) > 1:
        top = spread["observe"].idxmax()
        lines += ["", f"Learning from observation is most sensitive to the **{top}** weight "
                  f"(paper: position)."]
        practice = [m for m in spread.columns if m != "observe"]
        if practice:
            lo = float(np.nanmean(spread[practice].to_numpy()))
            hi = float(np.nanmean(spread["observe"].to_numpy()))
            lines.append(f"Mean spread after practice {lo:.1f} s vs {hi:.1f} s for observation "
                         "alone (paper: practice makes performance relatively independent of "
                         "the weights).")
    lines += ["", "![fig9](fig9.png)", ""]
    return lines
