"""Other drivers of ``lagr eval``'s measured runs on the paper's learner's training (beyond the
paper; docs/lagr.md, "Who drives the measured runs").

The paper's learner copies one example; these drivers make the same measured runs (same starts,
jitter, perception noise and shift manoeuvre), each course with the paper's learner's instances
as they stand when it is laid out, so the two questions they answer are paired with its runs:

- ``operator_rays``: can the runs be driven from the learner's own information? The trainer
  deciding from the learner's range rays and goal heading only, without reaction delay or
  stick noise (``sees: rays``).
- ``raw``: is it the six components? Exact 1-NN in the same heading bins on every ray.
- ``boost``: is it the copying? A learner that generalises, on the same data
  (:class:`learn.boosted.BoostedCommands`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from experiments.engine import rng
from experiments.lagr.eval_config import EvalConfig
from experiments.lagr.train import Training, learner_policy
from learn.boosted import BoostedCommands
from learn.example_nn import ExampleController, ExampleNN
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
            "lapse_hz": 0.0, "control_hz": cfg.protocol.control_hz})
        # Its only draw (the session's cruise factor) is fixed by speed_jitter; a stream of its
        # own all the same, keyed by course.
        g = rng(cfg.seed, ("driver", name, course_no))

        def operator():
            tr = Trainer(course, p, g, course.starts[0])
            return tr.command, tr.reset
        return operator
    if name == "raw":
        return nearest_policy(t.arrays(), None, cfg.learner.n_bins, robot)
    if name == "boost":
        return boosted_policy(t.arrays(), robot)
    raise ValueError(f"unknown driver {name!r}")


def _rows(a: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """A model's arrays as the learners' rows: X = [ranges..., heading], y = [v, w]."""
    return (np.column_stack([a["ranges_m"], a["goal_heading_rad"]]),
            np.column_stack([a["v_m_s"], a["w_rad_s"]]))


def nearest_policy(arrays: dict[str, np.ndarray], n_components: int | None, n_bins: int,
                   robot: RobotParams) -> MakePolicy:
    """Exact 1-NN in *n_bins* heading bins with *n_components* (None: every ray)."""
    X, y = _rows(arrays)
    model = ExampleNN(n_components=n_components or X.shape[1] - 1, n_bins=n_bins).fit(X, y)

    def make():
        c = ExampleController(model, 0.0, 1, (robot.max_v_m_s, robot.max_w_rad_s))
        return learner_policy(c), c.reset
    return make


def boosted_policy(arrays: dict[str, np.ndarray], robot: RobotParams) -> MakePolicy:
    """:class:`learn.boosted.BoostedCommands` on *arrays*, its commands clipped to the robot's
    limits."""
    boosted = BoostedCommands().fit(*_rows(arrays))
    lo = np.array([-robot.max_reverse_m_s, -robot.max_w_rad_s])
    hi = np.array([robot.max_v_m_s, robot.max_w_rad_s])

    def policy(sim: LagrSim) -> tuple[float, float]:
        v, w = np.clip(boosted.predict_one(sim.ranges(), sim.goal_heading()), lo, hi)
        return float(v), float(w)
    return lambda: (policy, lambda: None)
