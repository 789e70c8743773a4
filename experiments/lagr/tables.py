"""Tables II-IV, the fixes table and the time differences of Figs 8-9, from a run log.

A run log has one row per measured run: ``behaviour`` (a learner variant or ``handcoded``),
``course``, ``start``, ``run``, ``time_s`` (timed seconds; an unfinished run scores the cap),
``collisions`` (what the protocol counted: any contact, or bumper presses), ``contacts``
(episodes of any body contact) and ``bumper`` (drives ended by a bumper press; both optional)
and ``finished``. Runs with the same (course, start, run) are counterparts (same
course, start jitter and seed stream) and are paired for differences.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.stats import bootstrap_ci

LEARNED, HANDCODED = "paper", "handcoded"
KEY = ["course", "start", "run"]

# Paper Table II: course -> (learned collision-free %, hand-coded %, learned / hand-coded
# collisions per run); Table III / IV: course -> (learned, hand-coded) mean seconds.
PAPER_TABLE2 = {3: (49, 100, 0.69, 0.00), 4: (33, 72, 1.22, 0.28), 5: (71, 64, 0.57, 0.36),
                6: (56, 69, 0.56, 0.31), 7: (50, 90, 0.80, 0.10), 8: (30, 70, 0.90, 0.30)}
PAPER_TABLE3 = {3: (22.5, 22.5), 4: (23.5, 22.8), 5: (23.4, 22.1), 6: (22.5, 21.8),
                7: (23.0, 21.4), 8: (21.7, 22.3)}
PAPER_TABLE4 = {3: (20.2, 22.5), 4: (21.8, 22.6), 5: (22.4, 22.6), 6: (20.7, 21.2),
                7: (23.6, 21.0), 8: (19.0, 20.9)}


def _paper(table: dict, course: int, i: int) -> float:
    return float(table[course][i]) if course in table else float("nan")


def table2(runs: pd.DataFrame, learned: str = LEARNED) -> pd.DataFrame:
    """Per course and behaviour: collision-free % and collisions per run, with the paper's, and
    contacts (any part of the body) and bumper presses per run (NaN for a log without them)."""
    rows = []
    for (course, beh), g in runs[runs.behaviour.isin([learned, HANDCODED])].groupby(
            ["course", "behaviour"], sort=True):
        i = 0 if beh == learned else 1
        rows.append({"course": int(course), "behaviour": "learned" if beh == learned else beh,
                     "runs": len(g),
                     "collision_free_pct": 100 * float((g.collisions == 0).mean()),
                     "collisions_per_run": float(g.collisions.mean()),
                     **{f"{c}_per_run": float(g[c].mean()) if c in g else float("nan")
                        for c in ("contacts", "bumper")},
                     "paper_collision_free_pct": _paper(PAPER_TABLE2, course, i),
                     "paper_collisions_per_run": _paper(PAPER_TABLE2, course, 2 + i)})
    return pd.DataFrame(rows)


def paired(runs: pd.DataFrame, learned: str = LEARNED) -> pd.DataFrame:
    """Learned and hand-coded counterparts side by side, one row per (course, start, run)."""
    cols = KEY + ["time_s", "collisions", "finished"]
    a = runs.loc[runs.behaviour == learned, cols]
    b = runs.loc[runs.behaviour == HANDCODED, cols]
    both = a.merge(b, on=KEY, how="inner", suffixes=("_learned", "_handcoded"))
    both["diff_s"] = both.time_s_handcoded - both.time_s_learned  # hand-coded minus learned
    # Table IV's runs: neither collided (and both finished: a collision-free run that timed
    # out, stuck or wandering, scores the cap and says nothing about speed).
    both["neither_collided"] = ((both.collisions_learned == 0) & (both.collisions_handcoded == 0)
                                & (both.finished_learned == 1) & (both.finished_handcoded == 1))
    return both.sort_values(KEY).reset_index(drop=True)


def _finished(pairs: pd.DataFrame, beh: str) -> tuple[float, float]:
    """Of paired runs, the share (%) where *beh* (``learned`` or ``handcoded``) finished and
    the mean time of those finished runs (NaN when there are none)."""
    done = pairs[pairs[f"finished_{beh}"] == 1]
    pct = 100 * len(done) / len(pairs) if len(pairs) else float("nan")
    mean = float(done[f"time_s_{beh}"].mean()) if len(done) else float("nan")
    return pct, mean


def time_table(runs: pd.DataFrame, paper: dict, collision_free: bool,
               learned: str = LEARNED) -> pd.DataFrame:
    """Table III (all runs) or IV (runs where neither behaviour collided): mean time per course.

    Beside the paper's mean over the runs (an unfinished run scores the cap), the share of runs
    that finished and the mean time over the finished runs alone, so a cap-inflated mean can be
    told from a slow robot."""
    pairs = paired(runs, learned)
    if collision_free:
        pairs = pairs[pairs.neither_collided]
    rows = []
    for course in sorted(set(runs.course)):  # a course without such pairs: 0 runs, NaN
        g = pairs[pairs.course == course]
        for i, beh in enumerate(("learned", "handcoded")):
            finished_pct, finished_s = _finished(g, beh)
            rows.append({"course": int(course), "behaviour": beh, "runs": len(g),
                         "mean_time_s": float(g[f"time_s_{beh}"].mean()) if len(g)
                         else float("nan"),
                         "paper_mean_time_s": _paper(paper, course, i),
                         "finished_pct": finished_pct, "mean_time_finished_s": finished_s})
    return pd.DataFrame(rows, columns=["course", "behaviour", "runs", "mean_time_s",
                                       "paper_mean_time_s", "finished_pct",
                                       "mean_time_finished_s"])


def differences(runs: pd.DataFrame, confidence: float, n_resamples: int, seed: int,
                learned: str = LEARNED) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Figs 8 and 9: hand-coded minus learned time per start and per course (with CIs)."""
    pairs = paired(runs, learned)
    per_start, per_course = [], []
    for subset, sel in (("all", pairs), ("collision_free", pairs[pairs.neither_collided])):
        for (course, start), g in sel.groupby(["course", "start"], sort=True):
            per_start.append({"subset": subset, "course": int(course), "start": int(start),
                              "runs": len(g), "mean_diff_s": float(g.diff_s.mean())})
        for course, g in sel.groupby("course", sort=True):
            m, lo, hi = bootstrap_ci(g.diff_s.to_numpy(), confidence, n_resamples,
                                     seed + int(course))
            per_course.append({"subset": subset, "course": int(course), "runs": len(g),
                               "mean_diff_s": m, "ci_low_s": lo, "ci_high_s": hi})
    return pd.DataFrame(per_start), pd.DataFrame(per_course)


def fixes_table(runs: pd.DataFrame, confidence: float, n_resamples: int, seed: int
                ) -> pd.DataFrame:
    """Every behaviour on the same runs: collisions per run and times with CIs, and the paired
    difference in collisions per run against the paper's learner (negative: fewer)."""
    base = runs[runs.behaviour == LEARNED].set_index(KEY)
    rows = []
    for i, (beh, g) in enumerate(runs.groupby("behaviour", sort=False)):
        c, clo, chi = bootstrap_ci(g.collisions.to_numpy(), confidence, n_resamples, seed + i)
        t, tlo, thi = bootstrap_ci(g.time_s.to_numpy(), confidence, n_resamples, seed + 100 + i)
        free = g[g.collisions == 0]
        d = g.set_index(KEY).collisions.sub(base.collisions).dropna()
        dm, dlo, dhi = bootstrap_ci(d.to_numpy(), confidence, n_resamples, seed + 200 + i)
        rows.append({"behaviour": beh, "runs": len(g),
                     "collision_free_pct": 100 * float((g.collisions == 0).mean()),
                     "collisions_per_run": c, "collisions_ci_low": clo,
                     "collisions_ci_high": chi, "finished_pct": 100 * float(g.finished.mean()),
                     "left_area_pct": 100 * float(g.left_area.mean()) if "left_area" in g
                     else float("nan"),
                     "mean_time_s": t, "time_ci_low_s": tlo, "time_ci_high_s": thi,
                     "collision_free_mean_time_s": float(free.time_s.mean()) if len(free)
                     else float("nan"),
                     "collisions_vs_paper": dm, "collisions_vs_paper_ci_low": dlo,
                     "collisions_vs_paper_ci_high": dhi})
    return pd.DataFrame(rows)


LOOP_COLLISIONS = 5  # a run with at least this many collisions is caught in a loop


def collision_split(collisions: pd.Series) -> dict[str, float]:
    """Runs' collisions as first collisions (collision-free share) and repeats (collisions per
    colliding run), with the runs caught in loops."""
    hit = collisions > 0
    return {"collisions_per_run": float(collisions.mean()),
            "collision_free_pct": 100 * float((~hit).mean()),
            "collisions_per_colliding_run": float(collisions[hit].mean())
            if hit.any() else float("nan"),
            "loop_runs": int((collisions >= LOOP_COLLISIONS).sum())}


def paper_collision_split() -> tuple[float, float, float]:
    """The paper's learned robot over courses 3-8 (Table II's means): collision-free %,
    collisions per run, and collisions per colliding run implied by the two."""
    p2 = np.array(list(PAPER_TABLE2.values()), float)
    free, per_run = p2[:, 0].mean(), p2[:, 2].mean()
    return free, per_run, per_run / (1 - free / 100)


def seeds_table(runs_by_seed: dict[int, pd.DataFrame]) -> pd.DataFrame:
    """The paper's learner and the hand-coded robot, one row per seed (``more_seeds``): the
    headline figures, the split of collisions into first collisions (collision-free runs) and
    repeats (collisions per colliding run), and the runs caught in loops."""
    rows = []
    for sd, runs in runs_by_seed.items():
        a = runs[runs.behaviour == LEARNED]
        h = runs[runs.behaviour == HANDCODED]
        rows.append({"seed": sd, "runs": len(a),
                     **{f"learned_{k}": v for k, v in collision_split(a.collisions).items()},
                     "handcoded_collisions_per_run": float(h.collisions.mean()),
                     "learned_mean_time_s": float(a.time_s.mean()),
                     "handcoded_mean_time_s": float(h.time_s.mean()),
                     "collision_free_pairs": int(paired(runs).neither_collided.sum())})
    return pd.DataFrame(rows)


def seeds_markdown(t: pd.DataFrame) -> str:
    """The seeds table with the mean over seeds and the paper's figures (Tables II, III; its
    collisions per colliding run from Table II's means)."""
    p2 = np.array(list(PAPER_TABLE2.values()), float)
    p3 = np.array(list(PAPER_TABLE3.values()), float)
    free, per_run, per_hit = paper_collision_split()
    lines = ["| seed | runs | learned collisions/run | collision-free % | collisions per colliding "
             f"run | runs with >= {LOOP_COLLISIONS} collisions | hand-coded collisions/run | "
             "mean time learned / hand-coded (s) | pairs neither collided |",
             "|---|---|---|---|---|---|---|---|---|"]

    def row(label: str, r: pd.Series | dict, runs: str) -> str:
        return (f"| {label} | {runs} | {_f(r['learned_collisions_per_run'], '.2f')} | "
                f"{_f(r['learned_collision_free_pct'], '.0f')} | "
                f"{_f(r['learned_collisions_per_colliding_run'], '.2f')} | "
                f"{_f(r['learned_loop_runs'], '.1f' if label == 'mean' else '.0f')} | "
                f"{_f(r['handcoded_collisions_per_run'], '.2f')} | "
                f"{_f(r['learned_mean_time_s'], '.1f')} / {_f(r['handcoded_mean_time_s'], '.1f')}"
                f" | {_f(r['collision_free_pairs'], '.1f' if label == 'mean' else '.0f')} |")
    for r in t.to_dict("records"):
        lines.append(row(str(r["seed"]), r, str(r["runs"])))
    if len(t) > 1:
        lines.append(row("mean", t.mean(numeric_only=True).to_dict(), "-"))
    lines.append(row("paper", {"learned_collisions_per_run": per_run,
                               "learned_collision_free_pct": free,
                               "learned_collisions_per_colliding_run": per_hit,
                               "learned_loop_runs": float("nan"),
                               "handcoded_collisions_per_run": p2[:, 3].mean(),
                               "learned_mean_time_s": p3[:, 0].mean(),
                               "handcoded_mean_time_s": p3[:, 1].mean(),
                               "collision_free_pairs": float("nan")}, "-"))
    return "\n".join(lines) + "\n"


def drivers_table(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (seed, driver) of the paper's learner's runs and the other drivers' on its
    training (column ``behaviour`` names the driver), in the order they come."""
    rows = []
    for (sd, beh), g in runs.groupby(["seed", "behaviour"], sort=False):
        rows.append({"seed": sd, "driver": beh, "runs": len(g), **collision_split(g.collisions),
                     "finished_pct": 100 * float(g.finished.mean()),
                     "mean_time_s": float(g.time_s.mean())})
    return pd.DataFrame(rows)


def drivers_summary(t: pd.DataFrame) -> pd.DataFrame:
    """Per driver, the means over seeds of :func:`drivers_table`'s figures (drivers in order)."""
    cols = ["collisions_per_run", "collision_free_pct", "collisions_per_colliding_run",
            "finished_pct"]
    return t.groupby("driver", sort=False)[cols].mean()


def drivers_markdown(t: pd.DataFrame) -> str:
    """Drivers as rows, collisions per run by seed, then the means over seeds."""
    seeds = list(dict.fromkeys(t.seed))
    wide = t.pivot(index="driver", columns="seed", values="collisions_per_run")
    mean = drivers_summary(t)
    free, per_run, per_hit = paper_collision_split()
    head = " | ".join(f"seed {sd}" for sd in seeds)
    lines = [f"| driver | {head} | mean | collision-free % | collisions per colliding run | "
             "finished % |", "|---|" + "---|" * (len(seeds) + 4)]
    for d, m in mean.iterrows():
        cells = " | ".join(_f(wide.loc[d, sd], ".2f") for sd in seeds)
        label = f"{d} (the paper's learner: PCA 6, 8 bins, 1-NN)" if d == LEARNED else d
        lines.append(f"| {label} | {cells} | {m.collisions_per_run:.2f} | "
                     f"{m.collision_free_pct:.0f} | {_f(m.collisions_per_colliding_run, '.2f')} | "
                     f"{m.finished_pct:.0f} |")
    blank = " | ".join("" for _ in seeds)
    lines.append(f"| the paper's robot (Table II) | {blank} | {per_run:.2f} | {free:.0f} | "
                 f"{per_hit:.2f} | n/a |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- markdown


def _f(x: float, fmt: str) -> str:
    return "n/a" if x != x else format(x, fmt)


def table2_markdown(t2: pd.DataFrame, collision: str = "contact") -> str:
    """Table II, each cell ours / paper; then the other count per run (ours only): bumper
    presses when a collision is any contact (*collision* ``contact``), else contacts."""
    other = "bumper" if collision == "contact" else "contacts"
    label = "bumper presses" if other == "bumper" else "contacts"
    lines = ["| course | runs | learned collision-free % | hand-coded collision-free % | "
             f"learned collisions/run | hand-coded collisions/run | learned {label}/run | "
             f"hand-coded {label}/run |", "|---|---|---|---|---|---|---|---|"]
    for course, g in t2.groupby("course", sort=True):
        r = {row.behaviour: row for row in g.itertuples()}
        lo, hc = r.get("learned"), r.get("handcoded")
        cells = []
        for attr, paper, fmt in (("collision_free_pct", "paper_collision_free_pct", ".0f"),
                                 ("collisions_per_run", "paper_collisions_per_run", ".2f")):
            for row in (lo, hc):
                cells.append("n/a" if row is None else
                             f"{_f(getattr(row, attr), fmt)} / {_f(getattr(row, paper), fmt)}")
        cells += ["n/a" if row is None else _f(getattr(row, f"{other}_per_run"), ".2f")
                  for row in (lo, hc)]
        runs = "/".join(str(row.runs) for row in (lo, hc) if row is not None)
        lines.append(f"| {course} | {runs} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def time_markdown(t: pd.DataFrame) -> str:
    """Table III or IV, each cell ours / paper (seconds); then finished runs only (ours)."""
    lines = ["| course | runs | learned (s) | hand-coded (s) | learned finished: % / mean s | "
             "hand-coded finished: % / mean s |", "|---|---|---|---|---|---|"]
    for course, g in t.groupby("course", sort=True):
        r = {row.behaviour: row for row in g.itertuples()}
        cells = [f"{_f(r[b].mean_time_s, '.1f')} / {_f(r[b].paper_mean_time_s, '.1f')}"
                 for b in ("learned", "handcoded")]
        done = [f"{_f(r[b].finished_pct, '.0f')} / {_f(r[b].mean_time_finished_s, '.1f')}"
                for b in ("learned", "handcoded")]
        lines.append(f"| {course} | {int(g.runs.iloc[0])} | {cells[0]} | {cells[1]} | "
                     f"{done[0]} | {done[1]} |")
    return "\n".join(lines) + "\n"


def time_summary(pairs: pd.DataFrame) -> dict[str, float]:
    """Over all of :func:`paired`'s rows: the finished share and the mean time of the finished
    runs, per behaviour (keys ``learned_finished_pct``, ``handcoded_finished_s``, ...)."""
    out: dict[str, float] = {}
    for beh in ("learned", "handcoded"):
        out[f"{beh}_finished_pct"], out[f"{beh}_finished_s"] = _finished(pairs, beh)
    return out


def fixes_markdown(f: pd.DataFrame, confidence: float) -> str:
    """The fixes table with confidence intervals."""
    pct = f"{confidence:.0%}"
    lines = [f"| behaviour | runs | collision-free % | collisions/run [{pct} CI] | "
             f"vs paper's learner [{pct} CI] | finished % | left the area % | "
             f"mean time s [{pct} CI] | mean time, collision-free runs (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in f.itertuples():
        lines.append(
            f"| {r.behaviour} | {r.runs} | {r.collision_free_pct:.0f} | "
            f"{r.collisions_per_run:.2f} [{_f(r.collisions_ci_low, '.2f')}, "
            f"{_f(r.collisions_ci_high, '.2f')}] | {_f(r.collisions_vs_paper, '+.2f')} "
            f"[{_f(r.collisions_vs_paper_ci_low, '+.2f')}, "
            f"{_f(r.collisions_vs_paper_ci_high, '+.2f')}] | {r.finished_pct:.0f} | "
            f"{_f(r.left_area_pct, '.0f')} | "
            f"{r.mean_time_s:.1f} [{_f(r.time_ci_low_s, '.1f')}, {_f(r.time_ci_high_s, '.1f')}]"
            f" | {_f(r.collision_free_mean_time_s, '.1f')} |")
    return "\n".join(lines) + "\n"
