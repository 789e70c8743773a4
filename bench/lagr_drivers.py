"""LAGR obstacle fields: who drives the measured runs, with the same training. A diagnostic, not
part of ``make figures`` (docs/lagr.md, "Who drives after the shift").

Reruns ``lagr eval``'s unit of the paper's learner (same config, seed and unit stream, so the
same training and runs). On every measured course (3-8), beside the paper's learner, other
drivers make the same measured runs (each run's stream keyed (course, start, run), so the same
start jitter and perception noise, the same sideways shift after each collision):

- ``operator``: the trainer as it trains (the true scene, reaction delay, stick noise);
- ``operator_rays``: the trainer deciding from the learner's own rays and goal heading only,
  without delay or noise (``sees: rays``): what the learner's input allows;
- ``handover``: the paper's learner, but for ``--handover-s`` after every shift the
  ``operator_rays`` drives (does the learner's driving right after the shift make the repeats?);
- ``pca20`` / ``raw``: exact 1-NN in 8 heading bins on the same instances with 20 components /
  every ray (the paper's hypothesis: "not captured by six principal components");
- ``boost``: a learner that generalises instead of copying, on the same instances
  (:class:`learn.boosted.BoostedCommands`).

``lagr eval`` reports ``operator_rays``, ``raw`` and ``boost`` itself (its ``drivers``); this
bench adds the trainer as it trains, the handover and PCA-20, and prints one seed at a time.

Every learner is fitted on the paper's learner's instances as they stand when the course is
laid out (the data its corrective training gathered). Prints, per driver, collisions per run,
collision-free runs, collisions per colliding run, runs finishing and the runs with >= 5
collisions::

    .venv/bin/python -m bench.lagr_drivers [--scale paper] [--set seed=S] [--drivers a,b]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

import experiments.lagr.evaluate as E
from experiments.config import load_config
from experiments.engine.seeds import seed_sequence
from experiments.lagr.drivers import MakePolicy, driver_policies, fitted_policy
from experiments.lagr.eval_config import EvalConfig
from experiments.lagr.tables import drivers_table
from experiments.lagr.train import Training, learner_policy
from experiments.lagr.train_config import LearnerConfig, load_worlds, single_threaded_blas
from sim.lagr.robot import RobotParams
from sim.lagr.trainer import Trainer
from sim.lagr.world import Course

DRIVERS = ("operator", "operator_rays", "handover", "pca20", "raw", "boost")


LEARNERS = ("pca20", "raw", "boost")


def learner_maker(name: str, arrays: dict[str, np.ndarray], learner: LearnerConfig,
                  robot: RobotParams) -> MakePolicy:
    """make() -> (policy, reset) for one of LEARNERS fitted on *arrays* (a model's layout):
    ``lagr eval``'s own drivers (experiments/lagr/drivers.py), and 1-NN on 20 components;
    *learner*: the paper's learner's settings."""
    if name == "boost":
        return fitted_policy(arrays, LearnerConfig(kind="boost"), robot)
    n = 20 if name == "pca20" else arrays["ranges_m"].shape[1]
    return fitted_policy(arrays, learner.model_copy(update={"n_components": n}), robot)


def make_policies(cfg: EvalConfig, t: Training, course: Course, course_no: int,
                  counter: list[int], drivers: list[str], handover_s: float
                  ) -> dict[str, MakePolicy]:
    """driver name -> make_policy() for :func:`experiments.lagr.evaluate.measure`."""
    arrays, robot = t.arrays(), t.bcfg.sim.robot

    rays_only = driver_policies("operator_rays", cfg, t, course, course_no)

    def operator():
        """The trainer as it trains (its imprecision on the measured runs' 8 Hz ticks)."""
        counter[0] += 1  # each run its own operator stream (this diagnostic's, not the unit's)
        g = np.random.default_rng(np.random.SeedSequence([cfg.seed, 4242, course_no,
                                                          counter[0]]))
        p = t.bcfg.trainer.model_copy(update={"control_hz": cfg.protocol.control_hz})
        tr = Trainer(course, p, g, course.starts[0])
        return tr.command, tr.reset

    def handover():
        learner = t.controller()
        op, op_reset = rays_only()
        state = {"resets": 0, "since": None}

        def reset():
            state["resets"] += 1
            state["since"] = None
            learner.reset()
            op_reset()
        inner = learner_policy(learner)

        def policy(sim):
            if state["since"] is None:
                state["since"] = sim.time_s
            if state["resets"] > 1 and sim.time_s - state["since"] < handover_s:
                return op(sim)  # the first seconds after a shift: the operator drives
            return inner(sim)
        return policy, reset

    makers = {"operator": operator, "operator_rays": rays_only, "handover": handover}
    makers.update({n: learner_maker(n, arrays, t.cfg.learner, robot)
                   for n in LEARNERS if n in drivers})
    return makers


def driven_unit(cfg: EvalConfig, resolved: dict, worlds, drivers: list[str],
                handover_s: float) -> pd.DataFrame:
    """Every driver's measured runs beside the paper's learner's (one table, column driver)."""
    state: dict = {}
    rows: list[dict] = []
    counter = [0]
    measure, initial = E.measure, E.initial_course

    def grab(t, *a, **kw):
        state["t"] = t
        return initial(t, *a, **kw)

    def also_measure(cfg_, k, course, sim_params, make_policy, paths=None):
        out = measure(cfg_, k, course, sim_params, make_policy, paths)
        rows.extend({"driver": "paper", **r} for r in out)
        makers = make_policies(cfg_, state["t"], course, k, counter, drivers, handover_s)
        for name in drivers:
            rows.extend({"driver": name, **r}
                        for r in measure(cfg_, k, course, sim_params, makers[name]))
        return out

    saved = E.measure, E.initial_course
    E.measure, E.initial_course = also_measure, grab
    try:
        unit = next(u for u in E.eval_units(cfg, resolved, worlds) if u.key == ("variant", "paper"))
        E.dispatch(unit.params, seed_sequence(cfg.seed, unit.key))
    finally:
        E.measure, E.initial_course = saved
    return pd.DataFrame(rows)


def summary(runs: pd.DataFrame) -> pd.DataFrame:
    """lagr eval's drivers table of one seed's runs (column driver)."""
    t = drivers_table(runs.rename(columns={"driver": "behaviour"}).assign(seed=0))
    return t.drop(columns="seed").set_index("driver").round(2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/lagr/eval.yaml")
    ap.add_argument("--scale", default="paper")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--drivers", default=",".join(DRIVERS))
    ap.add_argument("--handover-s", type=float, default=2.0)
    ap.add_argument("--out", default=None, help="CSV of every driver's runs")
    a = ap.parse_args()
    drivers = [d for d in a.drivers.split(",") if d]
    unknown = sorted(set(drivers) - set(DRIVERS))
    if unknown:
        ap.error(f"--drivers: unknown {', '.join(unknown)} (choose from {', '.join(DRIVERS)})")
    single_threaded_blas()
    cfg, resolved = load_config(Path(a.config), EvalConfig, scale=a.scale, overrides=a.overrides)
    runs = driven_unit(cfg, resolved, load_worlds(cfg.worlds, Path(a.config)), drivers,
                       a.handover_s)
    if a.out:
        runs.to_csv(a.out, index=False)
    print(f"seed {cfg.seed}, courses 3-8, paper's learner's training; per driver:")
    print(summary(runs).to_string())


if __name__ == "__main__":
    main()
