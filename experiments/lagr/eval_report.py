"""``lagr eval``'s report.md: the paper's claims beside ours, agreement stated with numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from experiments.claims import Claim, claims_table
from experiments.lagr import tables as tb
from experiments.lagr.protocol import APPROACHES

# "Comparable" times: the overall mean difference within this share of the hand-coded mean
# (the paper's per-course differences are at most 1.6 s of ~22 s, about 7%).
COMPARABLE = 0.10


def _paper_means() -> tuple[float, float, float, float]:
    t2 = np.array(list(tb.PAPER_TABLE2.values()), float)
    t3 = np.array(list(tb.PAPER_TABLE3.values()), float)
    return float(t2[:, 2].mean()), float(t2[:, 3].mean()), float(t3[:, 0].mean()), \
        float(t3[:, 1].mean())


def _mean(runs: pd.DataFrame, column: str) -> float:
    """Mean of *column* (NaN if the run log has no such column)."""
    return float(runs[column].mean()) if column in runs else float("nan")


def _approaches(runs: pd.DataFrame, prefix: str = "approach_") -> str:
    """The runs' collisions by approach (``protocol.approach_kind``; *prefix* ``ticks_``:
    all their control ticks), as shares."""
    cols = [f"{prefix}{k}" for k in APPROACHES]
    if not set(cols) <= set(runs.columns) or runs[cols].to_numpy().sum() == 0:
        return "none"
    n = runs[cols].sum()
    total = int(n.sum())
    shares = (f"{k} {100 * n[c] / total:.0f}%" for k, c in zip(APPROACHES, cols, strict=True))
    return ", ".join(shares) + f" of {total}"


def _bold(c: Claim) -> str:
    """A claim's verdict as the report's numbered list prints it."""
    return f"**{c.verdict.capitalize()}.**"


def eval_claims(cfg, runs: pd.DataFrame, t4: pd.DataFrame,
                scorecards: pd.DataFrame) -> list[Claim]:
    """The paper's claims 1-4 of the obstacle-field and slalom evaluation, judged on this run
    (claims 1-3 over its paired runs, claim 4 over the learned slalom runs)."""
    pairs = tb.paired(runs)
    learned = runs[runs.behaviour == tb.LEARNED]
    hand = runs[runs.behaviour == tb.HANDCODED]
    p_lc, p_hc, p_lt, p_ht = _paper_means()
    d = (pairs.collisions_learned - pairs.collisions_handcoded).to_numpy()
    more = len(d) > 0 and d.mean() > 0
    claims = [Claim("learned collides more often than hand-coded",
                    f"{p_lc:.2f} vs {p_hc:.2f} collisions per run",
                    f"{learned.collisions.mean():.2f} vs {hand.collisions.mean():.2f}",
                    "agrees" if more else ("disagrees" if len(d) else "n/a"),
                    len(pairs), "paired runs")]
    diff_all = pairs.diff_s.to_numpy()
    mean_all = float(diff_all.mean()) if len(diff_all) else float("nan")
    comparable = abs(mean_all) <= COMPARABLE * float(hand.time_s.mean())
    claims.append(Claim("times comparable over all runs",
                        f"{p_lt:.1f} s vs {p_ht:.1f} s",
                        f"{learned.time_s.mean():.1f} s vs {hand.time_s.mean():.1f} s",
                        "agrees" if comparable else ("disagrees" if len(diff_all) else "n/a"),
                        len(pairs), "paired runs"))
    by_course = t4[t4.runs > 0].pivot(index="course", columns="behaviour",
                                      values="mean_time_s") \
        if (t4.runs > 0).any() else pd.DataFrame(columns=["learned", "handcoded"])
    faster = int((by_course.learned < by_course.handcoded).sum())
    paper_faster = sum(v[0] < v[1] for v in tb.PAPER_TABLE4.values())
    usually = len(by_course) > 0 and faster > len(by_course) / 2
    claims.append(Claim("learned usually faster when neither collides",
                        f"faster on {paper_faster} of 6 courses",
                        f"faster on {faster} of {len(by_course)} courses",
                        "agrees" if usually else ("disagrees" if len(by_course) else "n/a"),
                        int(pairs.neither_collided.sum()), "collision-free pairs"))
    s = scorecards[(scorecards.behaviour == "slalom") & (scorecards.driver == "learned")] \
        if len(scorecards) and "behaviour" in scorecards else scorecards.iloc[0:0]
    if len(s):
        ok = float(s.slalom_success_pct.iloc[0])
        claims.append(Claim("slalom: about 80% of runs skip at most one or two barrels",
                            "about 80%", f"{ok:.0f}%",
                            "agrees" if abs(ok - 80) <= 15 else "disagrees",
                            int(s.runs.iloc[0]), "runs"))
    else:
        claims.append(Claim("slalom: about 80% of runs skip at most one or two barrels",
                            "about 80%", "no slalom scorecard", "n/a", 0, "runs"))
    return claims


def _ci(x: np.ndarray, cfg, seed: int) -> str:
    m, lo, hi = tb.bootstrap_ci(x, cfg.confidence, cfg.bootstrap_resamples, seed)
    return f"{m:+.2f} [{lo:+.2f}, {hi:+.2f}]" if lo == lo else f"{m:+.2f} [n/a]"


def eval_report(cfg, scale: str, runs: pd.DataFrame, t2: pd.DataFrame, t3: pd.DataFrame,
                t4: pd.DataFrame, per_course: pd.DataFrame, fixes: pd.DataFrame,
                scorecards: pd.DataFrame, models: Path, seeds: pd.DataFrame | None = None,
                seed_runs: pd.DataFrame | None = None,
                drivers: pd.DataFrame | None = None) -> str:
    """Markdown report of ``lagr eval``. *seeds*: :func:`tables.seeds_table` of *seed_runs*,
    the paper's learner's and the hand-coded robot's runs of every seed (``more_seeds``; a
    ``seed`` column); with more than one seed, claims 1-3 are judged on them too. *drivers*:
    :func:`tables.drivers_table` (``drivers``), if any."""
    many = seeds is not None and seed_runs is not None and len(seeds) > 1
    pct = f"{cfg.confidence:.0%}"
    pairs = tb.paired(runs)
    free = pairs[pairs.neither_collided]
    learned = runs[runs.behaviour == tb.LEARNED]
    hand = runs[runs.behaviour == tb.HANDCODED]
    p_lc, p_hc, p_lt, p_ht = _paper_means()
    claims = eval_claims(cfg, runs, t4, scorecards)
    lines = ["# LAGR evaluation on random obstacle fields (`lagr eval`)", "",
             f"Scale `{scale}`, seed {cfg.seed}; courses {cfg.course_numbers()} measured "
             f"(courses 1-2 initial training, 3-{2 + cfg.training_courses} corrective training "
             f"after their measurement, the rest no further training); "
             f"{cfg.runs_per_start} run(s) per start from "
             f"{cfg.starts or 5} start(s). Each table cell: ours / paper. Timing: the timer stops "
             f"on each collision, the robot backs off {cfg.protocol.back_s:g} s and shifts "
             f"{cfg.protocol.shift_m:g} m sideways, then robot and timer restart; an unfinished "
             f"run scores the {cfg.protocol.run_cap_s:g} s cap.", "",
             "## The paper's claims and ours", "", *claims_table(claims, scale), ""]
    d = pairs.collisions_learned - pairs.collisions_handcoded
    lines.append(
        f"1. **Learned collides more often than hand-coded.** Paper: {p_lc:.2f} vs {p_hc:.2f} "
        f"collisions per run (mean over courses 3-8). Ours: {learned.collisions.mean():.2f} vs "
        f"{hand.collisions.mean():.2f}; paired difference learned - hand-coded "
        f"{_ci(d.to_numpy(), cfg, 1)} ({pct} CI). "
        + _bold(claims[0])
        + (f" A collision is any contact of the robot with an obstacle, as the people timing "
           f"the paper's runs saw them; counting front-bumper presses only (the robot's own "
           f"sensor, which misses corners and sides): ours {_mean(learned, 'bumper'):.2f} vs "
           f"{_mean(hand, 'bumper'):.2f} per run."
           if cfg.protocol.collision == "contact" else
           f" A collision is a front-bumper press; counting any contact of the robot with an "
           f"obstacle: ours {_mean(learned, 'contacts'):.2f} vs "
           f"{_mean(hand, 'contacts'):.2f} per run.")
        + f" How the learned robot approached its collisions (the paper's known failure "
          f"modes; turn rates of at least {cfg.protocol.approach_turn_rad_s:g} rad/s over the "
          f"last {cfg.protocol.approach_s:g} s: both ways = oscillating, none = straight, "
          f"one way = turning): {_approaches(learned)} collisions; over all its control ticks "
          f"{_approaches(learned, 'ticks_')}. Hand-coded: {_approaches(hand)} collisions; "
          f"ticks {_approaches(hand, 'ticks_')}.")
    diff_all = pairs.diff_s.to_numpy()
    ts = tb.time_summary(pairs)
    lines.append(
        f"2. **Times comparable over all runs.** Paper: {p_lt:.1f} s learned vs {p_ht:.1f} s "
        f"hand-coded. Ours: {learned.time_s.mean():.1f} s vs {hand.time_s.mean():.1f} s; "
        f"hand-coded - learned {_ci(diff_all, cfg, 2)} s. Comparable here means within "
        f"{COMPARABLE:.0%} of the hand-coded mean: "
        + _bold(claims[1])
        + f" Runs that finish: learned {ts['learned_finished_pct']:.0f}%, hand-coded "
        f"{ts['handcoded_finished_pct']:.0f}% (an unfinished run scores the cap); mean time "
        f"of finished runs: learned {ts['learned_finished_s']:.1f} s, hand-coded "
        f"{ts['handcoded_finished_s']:.1f} s.")
    if many:
        lines.append(_over_seeds(seeds, p_lc, p_hc))
    by_course = t4[t4.runs > 0].pivot(index="course", columns="behaviour",
                                      values="mean_time_s") \
        if (t4.runs > 0).any() else pd.DataFrame(columns=["learned", "handcoded"])
    faster = int((by_course.learned < by_course.handcoded).sum())
    paper_faster = sum(v[0] < v[1] for v in tb.PAPER_TABLE4.values())
    lines.append(
        f"3. **Learned usually faster when neither collides.** Paper: faster on "
        f"{paper_faster} of 6 courses. Ours: faster on {faster} of {len(by_course)} courses "
        f"with such runs ({len(free)} pairs); hand-coded - learned "
        f"{_ci(free.diff_s.to_numpy(), cfg, 3)} s. "
        + _bold(claims[2]))
    if many:
        lines.append(_faster_over_seeds(seed_runs, cfg))
    if len(scorecards) and (scorecards.behaviour == "slalom").any():
        s = scorecards[(scorecards.behaviour == "slalom") & (scorecards.driver == "learned")]
        ok = float(s.slalom_success_pct.iloc[0])
        lines.append(
            f"4. **Slalom: about 80% of runs finish skipping at most one or two non-consecutive "
            f"barrels.** Ours: {ok:.0f}% of {int(s.runs.iloc[0])} runs. "
            + _bold(claims[3]) + " (agrees: within 15 points)")
    else:
        lines.append("4. Slalom: no slalom scorecard in this run.")
    lines += ["", "## Table II: collision-free runs and collisions per run", "",
              ("Collisions are contacts of any part of the robot with an obstacle (what the "
               "protocol reacts to, `protocol.collision: contact`); the last two columns (ours "
               "only) count the runs' front-bumper presses." if cfg.protocol.collision ==
               "contact" else "Collisions are front-bumper presses (`protocol.collision: "
               "bumper`); the last two columns (ours only) count contacts of any part of the "
               "robot."), "",
              tb.table2_markdown(t2, cfg.protocol.collision),
              "## Table III: mean time on course, all runs", "",
              "The paper's Table III averages all runs; the last two columns (ours only) give "
              "the share of runs that finished and their mean time.", "",
              tb.time_markdown(t3),
              "## Table IV: mean time on course, runs where neither behaviour collided (both "
              "finished)", "",
              tb.time_markdown(t4),
              "## Figures 8 and 9", "",
              "Hand-coded minus learned time (> 0: learned faster), per start location and per "
              f"course with {pct} bootstrap intervals.", "", "![fig8](fig8.png)", "",
              "![fig9](fig9.png)", "",
              f"Every measured run on course {cfg.plot_course()}, per behaviour "
              "(`course_paths.csv`):", "", "![runs](runs.png)", "",
              *(_seeds_section(cfg, seeds, p_lc) if many else []),
              "## Beyond the paper: its proposed fixes, measured", "",
              "Every learner variant is trained with the same protocol on the same courses "
              "(its own corrective sessions, since what it collides with depends on it) and "
              "measured on the same runs (same starts, jitter and perception-noise streams) as "
              "the paper's learner and the hand-coded behaviour. `vs paper's learner`: paired "
              "difference in collisions per run (negative: fewer).", "",
              tb.fixes_markdown(fixes, cfg.confidence), ""]
    for r in fixes.itertuples():
        if r.behaviour in (tb.LEARNED, tb.HANDCODED):
            continue
        if r.collisions_vs_paper_ci_high < 0:
            verdict = "helps: fewer collisions than the paper's learner, interval below zero"
        elif r.collisions_vs_paper_ci_low > 0:
            verdict = "hurts: more collisions than the paper's learner, interval above zero"
        else:
            verdict = "no clear effect: the interval includes zero"
        lines.append(f"- `{r.behaviour}` ({_variant_text(cfg, r.behaviour)}): {verdict} "
                     f"({r.collisions_vs_paper:+.2f} collisions per run).")
    lines += ["", "![fixes](fixes.png)", ""]
    if drivers is not None and len(drivers):
        lines += _drivers_section(drivers)
    lines += ["## Behaviour scorecards", ""]
    if len(scorecards):
        lines.append(f"Saved models from `{models}` (`lagr train`), driven from every start of "
                     f"{cfg.scorecards.courses} fresh course(s) each, beside the trainer on the "
                     "same course; after a collision the learner makes the measured runs' "
                     "manoeuvre (back off, shift sideways; the paper's robot running fully "
                     "autonomously makes \"a similar automatic maneuver\"), at most "
                     f"{cfg.protocol.max_collisions} collisions per run; the learner's time "
                     "is its timed driving, the cap if unfinished.")
        lines.append("")
        lines.append(_scorecard_markdown(scorecards))
    else:
        lines.append("No scorecards in this run.")
    return "\n".join(lines) + "\n"


DRIVER_TEXT = {
    "operator_rays": "the trainer deciding from the learner's own rays and goal heading only, "
                     "without reaction delay or stick noise: can these runs be driven from "
                     "the learner's information?",
    "raw": "exact 1-NN in the same heading bins on every ray instead of 6 components: the "
           "paper's hypothesis that six components do not capture the scenes",
    "boost": "gradient boosting on every ray and the goal heading, fitted on the same "
             "instances: a learner that generalises instead of copying one example",
}


def _drivers_section(t: pd.DataFrame) -> list[str]:
    """Who could drive the paper's learner's runs, on its training (``drivers``)."""
    mean = tb.drivers_summary(t)
    base = mean.loc[tb.LEARNED]
    lines = ["## Beyond the paper: other drivers on the paper's learner's training "
             "(`drivers.csv`)", "",
             "Each driver makes the paper's learner's measured runs (same courses, starts, "
             "jitter, perception noise and shift manoeuvre) on every seed of the seeds table; "
             "the learners are fitted on the paper's learner's instances as they stand when "
             "each course is laid out. A run that stalls until the cap has less driving to "
             "collide in, so read the collisions beside the finished runs. Collisions per "
             "run:", "",
             tb.drivers_markdown(t)]
    for d, m in mean.iterrows():
        if d == tb.LEARNED:
            continue
        share = (f"{m.collisions_per_run / base.collisions_per_run:.0%} of"
                 if base.collisions_per_run else "against")
        lines.append(f"- `{d}` ({DRIVER_TEXT.get(d, d)}): {m.collisions_per_run:.2f} "
                     f"collisions per run over the seeds, {share} the paper's "
                     f"learner's {base.collisions_per_run:.2f}; "
                     f"{tb._f(m.collisions_per_colliding_run, '.2f')} per colliding run "
                     f"against its {tb._f(base.collisions_per_colliding_run, '.2f')}.")
    return lines + [""]


def _over_seeds(seeds: pd.DataFrame, p_lc: float, p_hc: float) -> str:
    """Claims 1 and 2 judged again on the mean over every seed of the seeds table."""
    a, h = seeds.learned_collisions_per_run, seeds.handcoded_collisions_per_run
    lt, ht = seeds.learned_mean_time_s.mean(), seeds.handcoded_mean_time_s.mean()
    comparable = abs(ht - lt) <= COMPARABLE * ht
    return (f"   Over seeds {', '.join(str(s) for s in seeds.seed)} (the seeds table below): "
            f"learned {a.mean():.2f} collisions per run (from {a.min():.2f} to {a.max():.2f}) "
            f"vs hand-coded {h.mean():.2f}, against the paper's {p_lc:.2f} vs {p_hc:.2f}: "
            + ("claim 1 **agrees**" if a.mean() > h.mean() else "claim 1 **disagrees**")
            + f"; all-run times {lt:.1f} s vs {ht:.1f} s: claim 2 "
            + ("**agrees**." if comparable else "**disagrees**."))


def _faster_over_seeds(seed_runs: pd.DataFrame, cfg) -> str:
    """Claim 3 judged again on every seed's pairs where neither collided: on how many (seed,
    course) cells the learned robot was faster, and the pooled time difference."""
    faster = cells = 0
    diffs = []
    for _, runs in seed_runs.groupby("seed", sort=False):
        free = tb.paired(runs)
        free = free[free.neither_collided]
        diffs.append(free.diff_s.to_numpy())
        by_course = free.groupby("course")[["time_s_learned", "time_s_handcoded"]].mean()
        faster += int((by_course.time_s_learned < by_course.time_s_handcoded).sum())
        cells += len(by_course)
    d = np.concatenate(diffs)
    return (f"   Claim 3 over the same seeds: {len(d)} pairs where neither collided; learned "
            f"faster on {faster} of {cells} (seed, course) cells with such runs; hand-coded - "
            f"learned {_ci(d, cfg, 4)} s: "
            + ("**agrees**." if cells and faster > cells / 2 else "**disagrees**."))


def _seeds_section(cfg, seeds: pd.DataFrame, p_lc: float) -> list[str]:
    """The same comparison with ``more_seeds``."""
    a = seeds.learned_collisions_per_run
    return ["## The same comparison with other seeds (`seeds.csv`)", "",
            f"The paper's learner and the hand-coded robot again with seeds "
            f"{', '.join(str(s) for s in cfg.other_seeds())} (`more_seeds`): new courses, "
            f"training and runs, as `lagr eval --seed S` would draw them. Seed {cfg.seed} is "
            "the one reported above. A collision-free run never met a first collision; "
            "collisions per colliding run are the first one and its repeats.", "",
            tb.seeds_markdown(seeds),
            f"Learned collisions per run range over {a.min():.2f}-{a.max():.2f} with the seed "
            f"(mean {a.mean():.2f}; seed {cfg.seed}: {a.iloc[0]:.2f}; the paper {p_lc:.2f}).", ""]


def _variant_text(cfg, name: str) -> str:
    v = cfg.variants[name]
    parts = [f"{k}={val}" for k, val in v.learner.items() if k != "kind"]
    if v.learner.get("kind") == "boost":
        parts.insert(0, "beyond the paper: gradient-boosted commands, trained by the same "
                        "protocol")
    if v.dagger:
        parts.append("DAgger corrective training")
    if v.request_quantile is not None:
        parts.append(f"requests a demonstration beyond the {v.request_quantile:.0%} quantile "
                     "of its examples' spacing")
    return ", ".join(parts) or "as the paper"


def _scorecard_markdown(s: pd.DataFrame) -> str:
    lines = ["| behaviour | driver | runs | finished % | collisions/run | headline |",
             "|---|---|---|---|---|---|"]
    for r in s.itertuples():
        if r.behaviour == "slalom":
            head = (f"{r.slalom_success_pct:.0f}% finish with <= 2 non-consecutive skips "
                    f"(paper ~80%); {r.mean_skipped_barrels:.1f} skips/run")
        elif r.behaviour == "stealth":
            head = f"{r.near_obstacle_pct:.0f}% of time near obstacles"
        elif r.behaviour == "path":
            head = f"{r.mean_on_path_s:.1f} s on the path; {r.left_path_pct:.0f}% left it"
        else:
            head = (f"cul-de-sac escapes {r.culdesac_escape_pct:.0f}%"
                    if r.culdesac_escape_pct == r.culdesac_escape_pct else "no cul-de-sac")
        lines.append(f"| {r.behaviour} | {r.driver} | {r.runs} | {r.finished_pct:.0f} | "
                     f"{r.collisions_per_run:.2f} | {head} |")
    return "\n".join(lines) + "\n"
