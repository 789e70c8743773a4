"""``lagr eval``: the paper's random-obstacle-field comparison, its proposed fixes, scorecards.

Course numbering follows the paper: courses 1-2 are initial training (the trainer drives from all
five starts), courses 3-6 corrective training, courses 7-8 no further training. On every course
3-8 each behaviour is measured from every start, ``runs_per_start`` runs each, with the paper's
timing rule (:mod:`experiments.lagr.protocol`); on courses 3-6 the learned behaviour is measured
with the model as it stands when the course is laid out, and corrective training on that course
follows the measurement (our separation: the paper measured during the corrective runs).

Run-engine units:

- ``("variant", name)``: one learner variant (the paper's 1-NN, or a proposed fix) trained
  through courses 1-6 and measured on 3-8. The variants share the courses and the measurement
  seeds, so each run of a start has a counterpart for every variant and for the hand-coded one.
- ``("handcoded", course)``: the voting baseline measured on one course.
- ``("scorecard", behaviour)``: a saved model of another behaviour driven on fresh courses.
- ``("seed", s, "variant", "paper")`` and ``("seed", s, "handcoded", course)``: the same two
  units with seed *s* (``more_seeds``): its config's seed is *s* and its stream is the one
  ``lagr eval --seed s`` gives the unit, so its runs are that command's runs.
- ``("driver", d)`` and ``("seed", s, "driver", d)`` (``drivers``): the paper's learner's
  training again (its stream), with driver *d* making the measured runs
  (:mod:`experiments.lagr.drivers`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from experiments.config import config_hash
from experiments.engine import Unit, rng, run_units
from experiments.engine.seeds import seed_sequence
from experiments.lagr.drivers import driver_policies
from experiments.lagr.eval_config import EvalConfig
from experiments.lagr.protocol import timed_run
from experiments.lagr.train import (
    Training,
    corrective_course,
    course_table,
    initial_course,
    learner_policy,
    path_table,
)
from experiments.lagr.train_config import load_worlds, unit_inputs
from sim.lagr.sim import LagrSim, SimParams
from sim.lagr.voting import VotingController
from sim.lagr.world import Course, Worlds, make_course


def courses(cfg: EvalConfig, worlds: Worlds) -> dict[int, Course]:
    """Courses 1..N, the same for every unit (their own seed stream, keyed 'courses')."""
    gen = rng(cfg.seed, ("courses",))
    n = 2 + cfg.training_courses + cfg.test_courses
    return {k: make_course("obstacles", worlds, gen) for k in range(1, n + 1)}


def _starts(cfg: EvalConfig, course: Course) -> range:
    return range(min(cfg.starts or len(course.starts), len(course.starts)))


def measure(cfg: EvalConfig, course_no: int, course: Course, sim_params: SimParams,
            make_policy, paths: list[pd.DataFrame] | None = None) -> list[dict]:
    """Measured runs of one behaviour from every start of one course.

    *make_policy()* returns ``(policy, reset)``. Each run's randomness (start jitter, perception
    noise) comes from its own stream keyed (course, start, run), shared by all behaviours.
    On the plotted course, each run's control-tick path is appended to *paths*.
    """
    rows = []
    for s in _starts(cfg, course):
        for r in range(cfg.runs_per_start):
            g = rng(cfg.seed, ("run", course_no, s, r))
            x, y, th = course.starts[s]
            j = cfg.protocol.start_jitter_m
            pose = (x, y + float(g.uniform(-j, j)), th)
            sim = LagrSim(course, sim_params, g)
            sim.reset(pose)
            policy, reset = make_policy()
            reset()
            row, drives = timed_run(sim, policy, cfg.protocol, reset)
            rows.append({"course": course_no, "start": s, "run": r, **row})
            if paths is not None and course_no == cfg.plot_course():
                paths.append(path_table(f"start {s + 1} run {r}", drives))
    return rows


def course_paths(behaviour: str, paths: list[pd.DataFrame]) -> pd.DataFrame:
    """The plotted course's runs of one behaviour as one table (only the columns if none)."""
    if not paths:
        return pd.DataFrame(columns=["behaviour", "run", "t_s", "x_m", "y_m", "heading_rad",
                                     "v_m_s", "w_rad_s", "bumped", "touched"])
    out = pd.concat(paths, ignore_index=True)
    out.insert(0, "behaviour", behaviour)
    return out


def variant_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Train one learner variant through the courses, measuring it on courses 3.. as it goes;
    with ``params["driver"]``, that driver makes the measured runs instead, on the variant's
    training as it stands (:mod:`experiments.lagr.drivers`)."""
    cfg, worlds = unit_inputs(params, EvalConfig)
    name, driver = params["variant"], params.get("driver")
    tcfg = cfg.train_config(cfg.variants[name])
    t = Training(tcfg, "obstacles")
    train_rng = np.random.default_rng(seedseq)
    laid = courses(cfg, worlds)
    rows, paths = [], []
    for k, course in laid.items():
        starts = _starts(cfg, course)
        if k <= 2:
            initial_course(t, train_rng, k, course, starts)
            continue
        if driver is None:
            controller = t.controller()

            def make_policy(controller=controller):
                return learner_policy(controller), controller.reset
        else:
            make_policy = driver_policies(driver, cfg, t, course, k)
        for row in measure(cfg, k, course, t.bcfg.sim, make_policy,
                           paths if driver is None else None):
            rows.append({"behaviour": driver or name, "instances": len(t.records), **row})
        if k <= 2 + cfg.training_courses:
            corrective_course(t, train_rng, k, course, starts)
    if driver is not None:
        return {"runs": pd.DataFrame(rows)}
    sessions = pd.DataFrame(t.sessions)
    sessions.insert(0, "behaviour", name)
    return {"runs": pd.DataFrame(rows), "sessions": sessions,
            "paths": course_paths(name, paths)}


def handcoded_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """The voting baseline measured on one course (no training, no randomness of its own)."""
    cfg, worlds = unit_inputs(params, EvalConfig)
    k = params["course"]
    course = courses(cfg, worlds)[k]

    def make_policy():
        ctl = VotingController(cfg.voting)
        return ctl.command, ctl.reset
    paths: list[pd.DataFrame] = []
    rows = [{"behaviour": "handcoded", "instances": 0, **row}
            for row in measure(cfg, k, course, cfg.obstacles.sim, make_policy, paths)]
    return {"runs": pd.DataFrame(rows), "paths": course_paths("handcoded", paths)}


def eval_units(cfg: EvalConfig, resolved: dict, worlds: Worlds) -> list[Unit]:
    """The obstacle-field units: one per variant, one per measured course for the baseline."""
    w = worlds.model_dump(mode="json")
    units = [Unit(("variant", name), {"config": resolved, "variant": name, "worlds": w})
             for name in cfg.selected()]
    units += [Unit(("handcoded", k), {"config": resolved, "course": k, "worlds": w})
              for k in cfg.course_numbers()]
    # Drivers retrain the paper's learner from its stream (the same training), then drive.
    paper = {"variant": "paper", "worlds": w, "stream": ["variant", "paper"]}
    units += [Unit(("driver", d), {"config": resolved, **paper, "driver": d})
              for d in cfg.drivers]
    for sd in cfg.other_seeds():
        again = {**resolved, "seed": sd}
        units.append(Unit(("seed", sd, "variant", "paper"), {"config": again, **paper}))
        units += [Unit(("seed", sd, "handcoded", k),
                       {"config": again, "course": k, "worlds": w, "stream": ["handcoded", k]})
                  for k in cfg.course_numbers()]
        units += [Unit(("seed", sd, "driver", d), {"config": again, **paper, "driver": d})
                  for d in cfg.drivers]
    return units


def dispatch(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """One engine entry point for every kind of unit."""
    if "stream" in params:  # a more_seeds unit: the stream `lagr eval --seed S` gives it
        seedseq = seed_sequence(params["config"]["seed"], tuple(params["stream"]))
    if "variant" in params:
        return variant_unit(params, seedseq)
    if "course" in params:
        return handcoded_unit(params, seedseq)
    from experiments.lagr.scorecards import scorecard_unit

    return scorecard_unit(params, seedseq)


def run_obstacle_units(cfg: EvalConfig, resolved: dict, out: Path, *, config_file: Path,
                       scorecard_units: list[Unit], engine: dict, manifest_extra: dict
                       ) -> dict:
    """Run (or resume) every unit; returns the engine's results."""
    worlds = load_worlds(cfg.worlds, config_file)
    units = eval_units(cfg, resolved, worlds) + scorecard_units
    return run_units(units, dispatch, out, seed=cfg.seed, config_hash=config_hash(resolved),
                     label="lagr eval", manifest_extra=manifest_extra, **engine)


# --------------------------------------------------------------------------- the command


def run_eval(cfg: EvalConfig, resolved: dict, out: Path, *, config_file: Path, models: Path,
             scorecards: list[str], scale: str, engine: dict, manifest_extra: dict) -> Path:
    """Run (or resume) ``lagr eval``; write tables, figures, scorecards and the report."""
    from experiments.engine import write_csv_atomic, write_text_atomic
    from experiments.lagr import tables as tb
    from experiments.lagr.plots import plot_fig8, plot_fig9, plot_fixes, plot_runs
    from experiments.lagr.scorecards import scorecard_units, summarise

    worlds = load_worlds(cfg.worlds, config_file)
    cards = scorecard_units(cfg, resolved, worlds, models, scorecards)  # checks the files
    results = run_obstacle_units(cfg, resolved, out, config_file=config_file,
                                 scorecard_units=cards, engine=engine,
                                 manifest_extra=manifest_extra)
    main = {key: r for key, r in results.items()
            if key[0] not in ("scorecard", "seed", "driver")}
    runs = pd.concat([r["runs"] for r in main.values()], ignore_index=True)
    by_seed = {cfg.seed: runs[runs.behaviour.isin([tb.LEARNED, tb.HANDCODED])]}
    driven = {cfg.seed: [results[("driver", d)]["runs"] for d in cfg.drivers]}
    for sd in cfg.other_seeds():
        by_seed[sd] = pd.concat([r["runs"] for key, r in results.items()
                                 if key[:2] == ("seed", sd) and "driver" not in key],
                                ignore_index=True)
        driven[sd] = [results[("seed", sd, "driver", d)]["runs"] for d in cfg.drivers]
    seeds = tb.seeds_table(by_seed)
    # The paper's learner's runs beside the other drivers' on its training, seed by seed.
    driver_runs = pd.concat(
        [pd.concat([by_seed[sd][by_seed[sd].behaviour == tb.LEARNED], *driven[sd]],
                   ignore_index=True).assign(seed=sd) for sd in by_seed], ignore_index=True) \
        if cfg.drivers else pd.DataFrame()
    drivers = tb.drivers_table(driver_runs) if cfg.drivers else pd.DataFrame()
    seed_runs = pd.concat([df.assign(seed=sd) for sd, df in by_seed.items()], ignore_index=True)
    sessions = pd.concat([r["sessions"] for key, r in results.items() if key[0] == "variant"],
                         ignore_index=True)
    conf, nres = cfg.confidence, cfg.bootstrap_resamples
    t2 = tb.table2(runs)
    t3 = tb.time_table(runs, tb.PAPER_TABLE3, collision_free=False)
    t4 = tb.time_table(runs, tb.PAPER_TABLE4, collision_free=True)
    per_start, per_course = tb.differences(runs, conf, nres, cfg.seed)
    fixes = tb.fixes_table(runs, conf, nres, cfg.seed)
    write_csv_atomic(out / "runs.csv", runs)
    write_csv_atomic(out / "training_sessions.csv", sessions)
    for name, table in (("table2", t2), ("table3", t3), ("table4", t4)):
        write_csv_atomic(out / f"{name}.csv", table)
    write_text_atomic(out / "table2.md", tb.table2_markdown(t2))
    write_text_atomic(out / "table3.md", tb.time_markdown(t3))
    write_text_atomic(out / "table4.md", tb.time_markdown(t4))
    write_csv_atomic(out / "fig8_differences.csv", per_start)
    write_csv_atomic(out / "fig9_differences.csv", per_course)
    write_csv_atomic(out / "fixes.csv", fixes)
    write_csv_atomic(out / "seeds.csv", seeds)
    write_csv_atomic(out / "seed_runs.csv", seed_runs)
    if cfg.drivers:
        write_csv_atomic(out / "drivers.csv", drivers)
        write_csv_atomic(out / "driver_runs.csv", driver_runs)
    # An output this run does not make must not stay behind from an earlier run here.
    for name in ([] if cfg.drivers else ["drivers.csv", "driver_runs.csv"]) \
            + ([] if cards else ["scorecards.csv", "scorecard_runs.csv"]):
        (out / name).unlink(missing_ok=True)
    write_text_atomic(out / "fixes.md", tb.fixes_markdown(fixes, conf))
    plot_fig8(per_start, out / "fig8.png")
    plot_fig9(per_course, out / "fig9.png", conf)
    plot_fixes(fixes, out / "fixes.png", conf)
    paths = pd.concat([r["paths"] for r in main.values()], ignore_index=True)
    write_csv_atomic(out / "course_paths.csv", paths)
    k = cfg.plot_course()
    course = courses(cfg, worlds)[k]
    panels = [{"behaviour": f"{b} (course {k})", "obstacles": course_table(course),
               "finish_x_m": course.finish_x_m,
               "runs": list(paths[paths.behaviour == b].groupby("run", sort=False))}
              for b in dict.fromkeys(paths.behaviour)]
    plot_runs(panels, out / "runs.png", "Measured runs on one course (x: collisions; each "
              "collision is followed by the sideways shift)",
              marker="touched" if cfg.protocol.collision == "contact" else "bumped")
    summary = pd.DataFrame()
    if cards:
        card = pd.concat([results[u.key]["scorecard"] for u in cards], ignore_index=True)
        summary = summarise(card, cfg.scorecards)
        write_csv_atomic(out / "scorecard_runs.csv", card)
        write_csv_atomic(out / "scorecards.csv", summary)
    from experiments.claims import write_claims
    from experiments.lagr.eval_report import eval_claims, eval_report

    write_claims(out, eval_claims(cfg, runs, t4, summary), scale)
    write_text_atomic(out / "report.md", eval_report(cfg, scale, runs, t2, t3, t4, per_course,
                                                     fixes, summary, models, seeds,
                                                     seed_runs, drivers))
    return out
