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
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from pydantic import Field, model_validator

from experiments.config import StrictModel, config_hash
from experiments.engine import Unit, rng, run_units
from experiments.lagr.protocol import Protocol, timed_run
from experiments.lagr.train import (
    BehaviourConfig,
    Behaviours,
    Corrective,
    LearnerConfig,
    TrainConfig,
    _trainer_session,
    _Training,
    corrective_course,
    course_table,
    learner_policy,
    load_worlds,
    path_table,
    unit_inputs,
)
from sim.lagr.sim import LagrSim, SimParams
from sim.lagr.voting import VotingController, VotingParams
from sim.lagr.world import Course, Worlds, make_course

SCORECARD_BEHAVIOURS = ("slalom", "stealth", "path", "general")
FIRST_MEASURED = 3  # the paper's Table II starts at course 3


class Variant(StrictModel):
    """A learner variant: learner overrides and whether corrective training is DAgger-style."""

    learner: dict = Field(default_factory=dict)
    dagger: bool = False


def _default_variants() -> dict[str, Variant]:
    return {"paper": Variant()}


class ScorecardConfig(StrictModel):
    """Saved models of the other behaviours driven on fresh courses."""

    behaviours: list[str] = Field(default_factory=lambda: ["slalom", "stealth", "path",
                                                           "general"])
    courses: int = Field(3, ge=1)
    run_cap_s: float = Field(120.0, gt=0)
    slalom_max_skips: int = Field(2, ge=0)  # paper: skip at most one or two, non-consecutive
    stealth_near_m: float = Field(1.5, gt=0)  # "near a large obstacle": within this clearance
    culdesac_escape_m: float = Field(4.0, gt=0)  # escaped: this far past the start in x

    @model_validator(mode="after")
    def _check(self) -> ScorecardConfig:
        bad = [b for b in self.behaviours if b not in SCORECARD_BEHAVIOURS]
        if bad:
            raise ValueError(f"behaviours: unknown {bad[0]!r} (expected one of "
                             f"{', '.join(SCORECARD_BEHAVIOURS)})")
        return self


class EvalConfig(StrictModel):
    """``lagr eval``."""

    seed: int = Field(0, ge=0)
    worlds: str = "configs/lagr/worlds.yaml"
    training_courses: int = Field(4, ge=0)  # corrective courses after the 2 initial ones
    test_courses: int = Field(2, ge=0)  # measured, no further training
    runs_per_start: int = Field(2, ge=1)
    starts: int | None = Field(None, ge=1)  # use only the first N starts (smoke runs)
    obstacles: BehaviourConfig = BehaviourConfig(
        record_hz=3.0, max_session_s=90.0, corrective=Corrective())
    learner: LearnerConfig = LearnerConfig()
    variants: dict[str, Variant] = Field(default_factory=_default_variants)
    run_variants: list[str] | None = None  # run only these variants (None: all)
    protocol: Protocol = Protocol()
    voting: VotingParams = VotingParams()
    bootstrap_resamples: int = Field(2000, ge=100)
    confidence: float = Field(0.9, gt=0, lt=1)
    scorecards: ScorecardConfig = ScorecardConfig()

    @model_validator(mode="after")
    def _check_variants(self) -> EvalConfig:
        if "paper" not in self.variants:
            raise ValueError("variants: needs the paper's learner, named 'paper'")
        for name, v in self.variants.items():
            try:
                LearnerConfig.model_validate({**self.learner.model_dump(), **v.learner})
            except ValueError as exc:
                msg = " ".join(str(exc).split())
                raise ValueError(f"variants.{name}.learner: {msg}") from None
        for name in self.run_variants or []:
            if name not in self.variants:
                raise ValueError(f"run_variants: {name!r} is not in variants")
        return self

    def selected(self) -> list[str]:
        """The variants this run trains and measures (the paper's learner always first)."""
        names = self.run_variants or list(self.variants)
        return ["paper"] + [n for n in names if n != "paper"]

    def plot_course(self) -> int:
        """The course whose runs are plotted: the first without further training, else the
        last measured."""
        n = self.course_numbers()
        return n[min(self.training_courses, len(n) - 1)] if n else FIRST_MEASURED

    def course_numbers(self) -> list[int]:
        """Numbers of the measured courses (3, 4, ...)."""
        n = 2 + self.training_courses + self.test_courses
        return list(range(FIRST_MEASURED, n + 1))

    def train_config(self, variant: Variant) -> TrainConfig:
        """The part-1 training config for one variant's obstacle-field training."""
        learner = LearnerConfig.model_validate({**self.learner.model_dump(), **variant.learner})
        corrective = (self.obstacles.corrective or Corrective()).model_copy(
            update={"dagger": variant.dagger, "starts": self.starts})
        bcfg = self.obstacles.model_copy(update={"corrective": corrective})
        return TrainConfig(seed=self.seed, worlds=self.worlds,
                           behaviours=Behaviours(obstacles=bcfg),
                           learner=learner)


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
                                     "v_m_s", "w_rad_s", "bumped"])
    out = pd.concat(paths, ignore_index=True)
    out.insert(0, "behaviour", behaviour)
    return out


def variant_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Train one learner variant through the courses, measuring it on courses 3.. as it goes."""
    cfg, worlds = unit_inputs(params, EvalConfig)
    name = params["variant"]
    tcfg = cfg.train_config(cfg.variants[name])
    t = _Training(tcfg, "obstacles")
    train_rng = np.random.default_rng(seedseq)
    laid = courses(cfg, worlds)
    rows, paths = [], []
    for k, course in laid.items():
        starts = _starts(cfg, course)
        if k <= 2:
            for s in starts:
                _trainer_session(t, train_rng, k, course, s, s == 0)
            continue
        controller = t.controller()

        def make_policy(controller=controller):
            return learner_policy(controller), controller.reset
        for row in measure(cfg, k, course, t.bcfg.sim, make_policy, paths):
            rows.append({"behaviour": name, "instances": len(t.records), **row})
        if k <= 2 + cfg.training_courses:
            corrective_course(t, train_rng, k, course, starts)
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
    return units


def dispatch(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """One engine entry point for every kind of unit."""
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
    runs = pd.concat([r["runs"] for key, r in results.items() if key[0] != "scorecard"],
                     ignore_index=True)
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
    write_text_atomic(out / "fixes.md", tb.fixes_markdown(fixes, conf))
    plot_fig8(per_start, out / "fig8.png")
    plot_fig9(per_course, out / "fig9.png", conf)
    plot_fixes(fixes, out / "fixes.png", conf)
    paths = pd.concat([r["paths"] for key, r in results.items() if key[0] != "scorecard"],
                      ignore_index=True)
    write_csv_atomic(out / "course_paths.csv", paths)
    k = cfg.plot_course()
    course = courses(cfg, worlds)[k]
    panels = [{"behaviour": f"{b} (course {k})", "obstacles": course_table(course),
               "finish_x_m": course.finish_x_m,
               "runs": list(paths[paths.behaviour == b].groupby("run", sort=False))}
              for b in dict.fromkeys(paths.behaviour)]
    plot_runs(panels, out / "runs.png", "Measured runs on one course (x: collisions; each "
              "collision is followed by the sideways shift)")
    summary = pd.DataFrame()
    if cards:
        card = pd.concat([results[u.key]["scorecard"] for u in cards], ignore_index=True)
        summary = summarise(card, cfg.scorecards)
        write_csv_atomic(out / "scorecard_runs.csv", card)
        write_csv_atomic(out / "scorecards.csv", summary)
    from experiments.lagr.eval_report import eval_report

    write_text_atomic(out / "report.md", eval_report(cfg, scale, runs, t2, t3, t4, per_course,
                                                     fixes, summary, models))
    return out
