"""DIRECT's fixes beside Fig 10 (beyond the paper): ``direct`` again with one measured mechanism
changed, on the same trials and draws, and whether that closes the gap to the primitives.

- ``q_scale_temperature``: the softmax's temperature set to the scale of the Q values it
  weighs. The journal measured why DIRECT barely learns: at the paper's t = 10 the choices stay
  nearly uniform (p of the greedy action 0.11-0.12 of nine for 2,000 games) while the same
  table's greedy policy plays at the primitives' level: the values that separate one move from
  another differ by less than 1 (a row's spread over the actions no fall has taught, 0.73 on
  average after 2,000 games), so exp(difference / t) stays near 1. The fix's t is that spread,
  measured on tuning seeds (``direct_q_fix_config``).

A fix's trial uses the ``direct`` trial's streams (``seed_sequence(seed, ("direct", trial))``),
so the two differ only by the fix. Outputs: ``fig10_fixes.csv`` (one row per game),
``fixes_summary.csv`` (per method: first and last 100 games, falls, 90% bootstrap intervals
over trials), ``fig10_fixes.png``, a claim per fix and a report section.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from experiments.claims import Claim, fmt
from experiments.engine import Unit, write_csv_atomic
from experiments.figures import save_figure
from experiments.maze.direct_q_report import FIRST, LAST, RESAMPLES, block_means, running_average
from experiments.stats import bootstrap_ci

if TYPE_CHECKING:
    from experiments.maze.config import DirectQConfig

PAPER = "direct"  # the paper's DIRECT (t = 10), the fixes' baseline
FIX_COLUMNS = ["fix", "method", "trial", "game", "time_s", "falls"]
LABELS = {"q_scale_temperature": "softmax temperature at the Q scale"}


def fixed(cfg: DirectQConfig, name: str) -> DirectQConfig:
    """The config with fix *name* applied."""
    if name == "q_scale_temperature":
        t = cfg.fix.q_scale_temperature.temperature
        return cfg.model_copy(update={"learner": cfg.learner.model_copy(
            update={"temperature": t})})
    raise ValueError(f"unknown fix {name!r}")


def fix_units(cfg: DirectQConfig, resolved: dict) -> list[Unit]:
    """Per fix, ``direct``'s trials in blocks of ``trials_per_unit``."""
    return [Unit(("fix", name, PAPER, trials[0]),
                 {"config": resolved, "variant": PAPER, "fix": name, "trials": trials})
            for name in cfg.fixes for trials in cfg.trial_blocks()]


def summary(rows: pd.DataFrame, n_games: int) -> pd.DataFrame:
    """Per (fix, method): trials, the first and last 100 games' time and falls (means of the
    per-trial means, 90% bootstrap intervals over trials), and the gain first - last."""
    out = []
    for (fix, method), g in rows.groupby(["fix", "method"], sort=False):
        k_first, k_last = min(FIRST, n_games), min(LAST, n_games)
        first = block_means(g, 0, k_first)
        last = block_means(g, n_games - k_last, n_games)
        f_first = g[g.game < k_first].groupby("trial").falls.mean()
        f_last = g[g.game >= n_games - k_last].groupby("trial").falls.mean()
        row = {"fix": fix, "method": method, "trials": g.trial.nunique()}
        for name, x in (("first_s", first), ("last_s", last), ("gain_s", first - last),
                        ("first_falls", f_first), ("last_falls", f_last)):
            row[name], row[f"{name}_lo"], row[f"{name}_hi"] = bootstrap_ci(x.to_numpy())
        out.append(row)
    return pd.DataFrame(out)


def closed_fraction(direct: pd.DataFrame, fix: pd.DataFrame, prim_end: np.ndarray,
                    n_games: int, seed: int = 0) -> tuple[float, float, float]:
    """The share of the gap between ``direct``'s first 100 games and the primitives' level
    (per-trial means of their last practice games, *prim_end*) that the fix's last 100 games
    close: (D_first - F_last) / (D_first - P_end), with a 90% bootstrap interval (the direct
    and fix trials resampled as pairs, the primitives' trials on their own)."""
    d = block_means(direct, 0, min(FIRST, n_games))
    f = block_means(fix, max(n_games - LAST, 0), n_games)
    pair = pd.concat([d.rename("d"), f.rename("f")], axis=1).dropna()
    dd, ff, pp = pair.d.to_numpy(), pair.f.to_numpy(), np.asarray(prim_end, float)
    est = float((dd.mean() - ff.mean()) / (dd.mean() - pp.mean()))
    if len(dd) < 2 or len(pp) < 2:
        return est, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    i = rng.integers(0, len(dd), (RESAMPLES, len(dd)))
    j = rng.integers(0, len(pp), (RESAMPLES, len(pp)))
    dm, fm, pm = dd[i].mean(1), ff[i].mean(1), pp[j].mean(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = (dm - fm) / (dm - pm)
    lo, hi = np.nanpercentile(frac, [5, 95])
    return est, float(lo), float(hi)


def fix_claims(cfg: DirectQConfig, df: pd.DataFrame, rows: pd.DataFrame,
               practice: pd.DataFrame | None) -> list[Claim]:
    """Per fix: does it close at least half the gap to the primitives' curve (the fraction's
    interval above one half: agrees; below: disagrees)?"""
    direct = df[df.method == PAPER]
    out = []
    for name in cfg.fixes:
        claim = f"beyond the paper, {LABELS[name]}: DIRECT closes at least half the gap to " \
                "the primitives' curve"
        paper = "DIRECT matches the primitives after more than 1,000 games"
        fix = rows[rows.fix == name]
        n_trials = fix.trial.nunique()
        if practice is None or not len(practice) or not len(direct):
            out.append(Claim(claim, paper, "no primitives' curve or no `direct` rows", "n/a",
                             n_trials, "trials"))
            continue
        if cfg.n_games < FIRST + LAST:
            out.append(Claim(claim, paper, f"too few games ({cfg.n_games})", "n/a", n_trials,
                             "trials"))
            continue
        pname = "primitives" if "primitives" in set(practice.method) else practice.method.iloc[0]
        prim = practice[practice.method == pname]
        p_games = int(prim.game.max()) + 1
        k = min(LAST, p_games)
        p_end = block_means(prim, p_games - k, p_games)
        est, lo, hi = closed_fraction(direct, fix, p_end.to_numpy(), cfg.n_games)
        d_first = block_means(direct, 0, FIRST).mean()
        f_last = block_means(fix, cfg.n_games - LAST, cfg.n_games).mean()
        ours = (f"`direct` first {FIRST} games {d_first:.0f} s, with the fix last {LAST} "
                f"{f_last:.0f} s, `{pname}` last {k} of {p_games} {p_end.mean():.0f} s: closes "
                f"{fmt(100 * est, 0)}% of the gap (90% CI {fmt(100 * lo, 0)} to "
                f"{fmt(100 * hi, 0)}%)")
        verdict = ("unclear" if not np.isfinite(lo) else "agrees" if lo > 0.5 else
                   "disagrees" if hi < 0.5 else "unclear")
        out.append(Claim(claim, paper, ours, verdict, n_trials, "trials"))
    return out


def plot_fixes(cfg: DirectQConfig, df: pd.DataFrame, rows: pd.DataFrame, out_png: Path,
               practice: pd.DataFrame | None) -> None:
    """Time per game (running average, log x) and falls per game, ``direct`` against each fix
    and the primitives' curve when present; std across trials as bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    window = cfg.running_window
    frames = {f"DIRECT, the paper's t = {cfg.learner.temperature:g}": df[df.method == PAPER]}
    for name, g in rows.groupby("fix", sort=False):
        t = fixed(cfg, name).learner.temperature
        frames[f"DIRECT, {LABELS[name]} (t = {t:g})"] = g
    fig, (ax_t, ax_f) = plt.subplots(1, 2, figsize=(11, 4.5))
    for label, g in frames.items():
        for ax, col in ((ax_t, "time_s"), (ax_f, "falls")):
            c = running_average(g.assign(method=label, time_s=g[col].astype(float)), window)
            x = c.game.to_numpy() + 1
            ax.plot(x, c.mean_s, label=label)
            marks = np.unique(np.geomspace(1, len(x), 12).astype(int)) - 1
            ax.errorbar(x[marks], c.mean_s.to_numpy()[marks], yerr=c.std_s.to_numpy()[marks],
                        fmt="none", capsize=2, color=ax.lines[-1].get_color(), alpha=0.7)
    if practice is not None and len(practice):
        for method, c in running_average(practice, window).groupby("method"):
            ax_t.plot(c.game.to_numpy() + 1, c.mean_s, "-.", label=method.upper())
    for ax, ylabel in ((ax_t, "time to goal, running average (s)"),
                       (ax_f, "falls per game, running average")):
        ax.set_xscale("log")
        ax.set_xlabel("games played")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    ax_t.legend(fontsize=8)
    fig.suptitle("Fig 10 beside DIRECT's fixes (beyond the paper)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def fixes_section(cfg: DirectQConfig, s: pd.DataFrame, claims: list[Claim]) -> list[str]:
    """The report's section on the fixes."""
    t = cfg.fix.q_scale_temperature.temperature
    lines = ["", "## Beyond the paper: DIRECT's fixes (`fig10_fixes.csv`, `fixes_summary.csv`)",
             "", f"`direct` again on the same trials and draws with one mechanism changed. "
             f"`q_scale_temperature`: the softmax's temperature t = {t:g} instead of the "
             f"paper's {cfg.learner.temperature:g}: the mean spread max_a Q - min_a Q of a "
             "visited row over the actions no fall has taught, measured at the paper's t on "
             "tuning seeds (not this run's); against it the paper's t keeps the choices nearly "
             "uniform. Intervals: 90% percentile bootstrap "
             "over trials.", "",
             "| fix | method | trials | first 100 games (s) | last 100 (s) | gain (s) | "
             "falls, first 100 | falls, last 100 |", "|---|---|---|---|---|---|---|---|"]

    def cell(r, m, d=1):
        return f"{fmt(r[m], d)} [{fmt(r[f'{m}_lo'], d)}, {fmt(r[f'{m}_hi'], d)}]"

    for _, r in s.iterrows():
        lines.append(f"| `{r.fix}` | {r.method} | {r.trials} | {cell(r, 'first_s')} | "
                     f"{cell(r, 'last_s')} | {cell(r, 'gain_s')} | {cell(r, 'first_falls', 2)} "
                     f"| {cell(r, 'last_falls', 2)} |")
    lines += ["", "The claim (in the table above): " + "; ".join(
        f"{c.ours} -> {c.verdict}" for c in claims) + ".", "", "![fixes](fig10_fixes.png)", ""]
    return lines


def write_fixes(cfg: DirectQConfig, df: pd.DataFrame, rows: pd.DataFrame,
                practice: pd.DataFrame | None, out: Path) -> tuple[list[Claim], list[str]]:
    """Write the fixes' CSVs and figure; their claims and report section. *df*: Fig 10's rows
    (the paper's variants), *rows*: the fixes' (FIX_COLUMNS)."""
    rows = rows[FIX_COLUMNS].sort_values(["fix", "trial", "game"], kind="stable")
    write_csv_atomic(out / "fig10_fixes.csv", rows.reset_index(drop=True))
    paper = df[df.method == PAPER].assign(fix="none (the paper's t)")
    s = summary(pd.concat([paper, rows], ignore_index=True), cfg.n_games)
    write_csv_atomic(out / "fixes_summary.csv", s)
    plot_fixes(cfg, df, rows, out / "fig10_fixes.png", practice)
    claims = fix_claims(cfg, df, rows, practice)
    return claims, fixes_section(cfg, s, claims)
