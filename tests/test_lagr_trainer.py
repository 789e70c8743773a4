"""The synthetic trainer finishes each behaviour's course without touching an obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.config import load_config
from experiments.lagr.train import TrainConfig
from sim.lagr.sim import LagrSim, drive
from sim.lagr.trainer import Trainer
from sim.lagr.world import BEHAVIOURS, Worlds, make_course

CFG, _ = load_config("configs/lagr/train.yaml", TrainConfig)
WORLDS = Worlds.load("configs/lagr/worlds.yaml")


@pytest.mark.parametrize("behaviour", BEHAVIOURS)
def test_trainer_finishes_the_course(behaviour: str) -> None:
    bc = getattr(CFG.behaviours, behaviour)
    rng = np.random.default_rng(11)
    course = make_course(behaviour, WORLDS, rng)
    pose = course.starts[-1]
    sim = LagrSim(course, bc.sim, rng)
    sim.reset(pose)
    d = drive(sim, Trainer(course, bc.trainer, rng, pose).command,
              control_hz=bc.trainer.control_hz, until_s=150.0, record_hz=bc.record_hz)
    assert d.finished and not d.bumped
    assert not any(p[-1] for p in d.path)
    # Recorded at the configured rate, every instance a full ray vector.
    assert len(d.records) == pytest.approx(sim.time_s * bc.record_hz, abs=2)
    assert all(r[-1].shape == (bc.sim.rays.n_rays,) for r in d.records)


def test_slalom_trainer_zigzags_and_changes_side_between_courses() -> None:
    bc = CFG.behaviours.slalom
    sides = set()
    for seed in range(4):
        rng = np.random.default_rng(seed)
        course = make_course("slalom", WORLDS, rng)
        sim = LagrSim(course, bc.sim, rng)
        sim.reset(course.starts[0])
        d = drive(sim, Trainer(course, bc.trainer, rng, course.starts[0]).command,
                  control_hz=bc.trainer.control_hz, until_s=150.0)
        path = np.array([p[1:3] for p in d.path])
        signs = []
        for ob in course.obstacles:
            cx, cy = ob.vertices.mean(axis=0)
            k = int(np.argmin(np.abs(path[:, 0] - cx)))
            signs.append(np.sign(path[k, 1] - cy))
        assert all(a == -b for a, b in zip(signs[:-1], signs[1:], strict=True))  # alternating
        sides.add(signs[0])
    assert sides == {-1.0, 1.0}  # the first barrel is passed on either side


def test_stealth_trainer_hugs_cover_and_leaves_only_with_the_goal_aside() -> None:
    """The paper's stealth: along cover, turning to the goal only when it is >= 90 deg aside."""
    bc = CFG.behaviours.stealth
    rng = np.random.default_rng(4)
    course = make_course("stealth", WORLDS, rng)
    trainer = Trainer(course, bc.trainer, rng, course.starts[0])
    route = trainer.route
    sim = LagrSim(course, bc.sim, rng)
    sim.reset(course.starts[0])
    states = []

    def policy(s: LagrSim) -> tuple[float, float]:
        before = route.hugging
        cmd = trainer.command(s)
        x, y, _ = s.robot.pose
        states.append((before, route.hugging, s.goal_heading(), trainer.planner.clearance_at(x, y)))
        return cmd

    d = drive(sim, policy, control_hz=bc.trainer.control_hz, until_s=150.0)
    assert d.finished and not d.bumped
    hugging = [st for st in states if st[1] is not None]
    assert len(hugging) > 0.2 * len(states)  # a good part of the run along cover
    assert all(c < bc.trainer.hug_enter_m + 0.5 for *_, c in hugging)
    leaves = [st for st in states if st[0] is not None and st[1] is None]
    assert leaves
    assert all(abs(h) >= np.radians(90) for _, _, h, _ in leaves)
