"""Other drivers of ``lagr eval``'s measured runs on the paper's learner's training (beyond the
paper; docs/journal/2026-12-18-lagr-drivers.md).

The paper's learner copies one example; these drivers make the same measured runs (same starts,
jitter, perception noise and shift manoeuvre), each course with the paper's learner's instances
as they stand when it is laid out, so the two questions they answer are paired with its runs:

- ``operator_rays``: can the runs be driven from the learner's own information? The trainer
  deciding from the learner's range rays and goal heading only, without reaction delay or
  stick noise (``sees: rays``).
- ``raw``: is it the six components? Exact 1-NN in the same heading bins on every ray.
- ``boost``: is it the copying? A learner that generalises, on the same data
  (:class:`learn.lagr.boosted.BoostedCommands`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from experiments.engine import rng
from experiments.lagr.eval_config import EvalConfig
from experiments.lagr.model import build_learner
from experiments.lagr.train import Training, learner_policy, make_controller
from experiments.lagr.train_config import LearnerConfig
from sim.lagr.robot import RobotParams
from sim.lagr.sim import LagrSim
from sim.lagr.trainer import Trainer
from sim.lagr.world import Course

MakePolicy = Callable[[], tuple[Callable[[LagrSim], tuple[float, float]], Callable[[], None]]]


def driver_policies(name: str, cfg: EvalConfig, t: Training, course: Course,
                    course_no: int) -> MakePolicy:
    """``make_policy()`` for :func:`experiments.lagr.evaluate.measure`: driver *name* on
    *course*, fitted (learners) on *t*'s instances now."""
    robot = t.bcfg.sim.robot
    if name == "operator_rays":
        p = t.bcfg.trainer.model_copy(update={
            "sees": "rays", "reaction_s": 0.0, "stick_v_m_s": 0.0, "stick_w_rad_s": 0.0,
            "control_hz": cfg.protocol.control_hz})
        # Its draws (the cruise factor, the stick noise) are all scaled to zero here; a stream
        # of its own all the same, keyed by course.
        g = rng(cfg.seed, ("driver", name, course_no))

        def operator():
            tr = Trainer(course, p, g, course.starts[0])
            return tr.command, tr.reset
        return operator
    if name == "raw":  # the variant's own learner settings, every ray kept
        n_rays = t.bcfg.sim.rays.n_rays
        return fitted_policy(t.arrays(), t.cfg.learner.model_copy(
            update={"n_components": n_rays}), robot)
    if name == "boost":
        return fitted_policy(t.arrays(), LearnerConfig(kind="boost"), robot)
    raise ValueError(f"unknown driver {name!r}")


def fitted_policy(arrays: dict[str, np.ndarray], learner: LearnerConfig,
                  robot: RobotParams) -> MakePolicy:
    """The learner :func:`experiments.lagr.model.build_learner` fits with *learner*'s settings
    (the paper's with more components, or boosting) and its controller."""
    model = build_learner(arrays, learner.model_dump())

    def make():
        c = make_controller(model, learner, robot)
        return learner_policy(c), c.reset
    return make

