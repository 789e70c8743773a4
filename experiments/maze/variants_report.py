"""The Guide's learning variants in ``maze observe``'s and ``maze practice``'s reports: per
(n, variant[, method]) falls per game, fall-free share and time, each with a 90% bootstrap
interval over the trials (a trial's value: the mean over its test games), and the variants'
own measurements (``variant_info.csv``)."""

from __future__ import annotations

import pandas as pd

from experiments.claims import fmt
from experiments.maze.variants import PAPER
from experiments.stats import bootstrap_ci

MEASURES = ("falls", "fall_free", "time_s")
LABELS = {PAPER: "the paper's learner", "dagger": "DAgger", "dart": "DART",
          "servo_dagger": "tilt policy + servo, DAgger",
          "servo": "tilt policy + servo"}


def order(variants) -> list[str]:
    """The paper's learner first, then the variants in the order given."""
    seen = list(dict.fromkeys(variants))
    return ([PAPER] if PAPER in seen else []) + [v for v in seen if v != PAPER]


def per_trial(df: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Per (by..., trial): falls per game, fall-free share and mean time of its test games."""
    return df.assign(fall_free=(df.falls == 0).astype(float)).groupby(
        [*by, "trial"])[list(MEASURES)].mean().reset_index()


def summary(df: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Per group of *by*: trials, test games, and each measure's mean with its 90% bootstrap
    interval over the trials (``<measure>_lo``, ``<measure>_hi``)."""
    rows, games = [], df.groupby(by).size()
    for key, g in per_trial(df, by).groupby(by, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        row = dict(zip(by, key, strict=True))
        row |= {"trials": len(g), "test_games": int(games[key if len(by) > 1 else key[0]])}
        for m in MEASURES:
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = bootstrap_ci(g[m].to_numpy())
        rows.append(row)
    out = pd.DataFrame(rows)
    if len(out) and "variant" in by:
        rank = {v: k for k, v in enumerate(order(out.variant))}
        out = out.sort_values([c for c in by if c != "variant"] + ["variant"],
                              key=lambda c: c.map(rank) if c.name == "variant" else c)
    return out.reset_index(drop=True)


def ci(row, m: str, digits: int = 2, pct: bool = False) -> str:
    """A measure and its interval for a table cell."""
    k = 100.0 if pct else 1.0
    unit = "%" if pct else ""
    mean, lo, hi = (row[m] * k, row[f"{m}_lo"] * k, row[f"{m}_hi"] * k)
    d = 0 if pct else digits
    return f"{fmt(mean, d, unit)} [{fmt(lo, d)}, {fmt(hi, d)}]"


def summary_table(s: pd.DataFrame, by: list[str]) -> list[str]:
    """Markdown rows of :func:`summary`."""
    head = " | ".join(by) + " | trials | falls per game [90% CI] | fall-free [90% CI] | " \
        "time (s) [90% CI] |"
    lines = ["| " + head, "|" + "---|" * (len(by) + 4)]
    for _, r in s.iterrows():
        keys = " | ".join(str(r[c]) if c != "variant" else f"`{r[c]}`" for c in by)
        lines.append(f"| {keys} | {r.trials} | {ci(r, 'falls')} | "
                     f"{ci(r, 'fall_free', pct=True)} | {ci(r, 'time_s', 1)} |")
    return lines


def info_table(info: pd.DataFrame) -> list[str]:
    """The variants' own measurements, mean over their trials and n."""
    if info is None or not len(info):
        return []
    lines = ["| variant | measure | mean over trials |", "|---|---|---|"]
    for (v, m), g in info.groupby(["variant", "measure"], sort=False):
        lines.append(f"| `{v}` | {m} | {g.value.mean():.3g} |")
    return lines


METHOD_TEXT = (
    "Beyond the paper. Each variant changes only how the Guide's policy is learned (and the "
    "servo variants the other primitives' policies), on the same "
    "observed games, test starts and seeds as the paper's learner (whose rows these are too): "
    "`dagger` (Ross, Gordon and Bagnell 2011): the learner plays {dagger_games} games per round "
    "for {dagger_rounds} rounds, the simulated teacher that played the database labels every "
    "Guide state with the rate it would command there, and the Guide is fitted again on its "
    "rows and every label so far; `dart` (Laskey et al. 2017): the teacher plays the trial's "
    "observed games again with white noise on its executed rates ({dart_scale:g} x the "
    "covariance of the paper's Guide's held-out errors), and the Guide learns the rates its "
    "hand gave; `servo`: the Guide gives the tilt the teacher held {lag:g} s later, from its "
    "position relative to the subgoal and {velocity} only, and a servo of time constant {lag:g} "
    "s turns it into "
    "the rate{others}; `servo_dagger`: that Guide, then DAgger's rounds labelled with the tilt the "
    "teacher wants at the learner's states. Intervals: 90% percentile bootstrap over the "
    "trials.")


def method_text(cfg) -> str:
    v = cfg.variant
    return METHOD_TEXT.format(dagger_games=v.dagger.games, dagger_rounds=v.dagger.rounds,
                              dart_scale=v.dart.scale, lag=v.servo.lag_s,
                              velocity="its velocity relative to the subgoal's"
                              if v.servo.relative_velocity else "its velocity",
                              others=" (and so do the policies of "
                              f"{', '.join(v.servo.primitives)}: `variant.servo.primitives`; "
                              "a wall primitive's gives the tilt along its wall)"
                              if v.servo.primitives else "")


def best_at(s: pd.DataFrame, n: int, method: str | None = None) -> pd.Series | None:
    """The variant with the highest fall-free share (then the least time) at *n*."""
    sel = s[s.n_games == n]
    if method is not None:
        sel = sel[sel.method == method]
    sel = sel[sel.variant != PAPER]
    if not len(sel):
        return None
    return sel.sort_values(["fall_free", "time_s"], ascending=[False, True]).iloc[0]


def time_trend(s: pd.DataFrame, variant: str, method: str | None = None) -> str:
    """Mean time at the smallest and the largest n, for a variant."""
    sel = s[s.variant == variant]
    if method is not None:
        sel = sel[sel.method == method]
    if sel.n_games.nunique() < 2:
        return "n/a"
    lo, hi = sel[sel.n_games == sel.n_games.min()].iloc[0], \
        sel[sel.n_games == sel.n_games.max()].iloc[0]
    return (f"{lo.time_s:.1f} s at n = {lo.n_games} -> {hi.time_s:.1f} s at n = "
            f"{hi.n_games}")


