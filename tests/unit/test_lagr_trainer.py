"""The synthetic trainer: finishes each course cleanly, decides from the scene the same way every
session, zigzags the same way round, covers every heading bin, and its consistency figure."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.config import load_config
from experiments.lagr.train import TrainConfig, Training, consistency, trainer_session
from learn.example_nn import heading_bins
from sim.lagr.sim import LagrSim, drive
from sim.lagr.trainer import Trainer, recovery_pose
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


def test_slalom_trainer_zigzags_and_passes_the_first_barrel_on_the_same_side() -> None:
    """The paper's operator zigzags; a fixed first side (issue 16) leaves a memoryless learner
    no left/right ambiguity at barrel 1."""
    bc = CFG.behaviours.slalom
    sides = set()
    for seed in range(3):
        rng = np.random.default_rng(seed)
        course = make_course("slalom", WORLDS, rng)
        sim = LagrSim(course, bc.sim, rng)
        sim.reset(course.starts[0])
        d = drive(sim, Trainer(course, bc.trainer, rng, course.starts[0]).command,
                  control_hz=bc.trainer.control_hz, until_s=150.0)
        path = np.array([p[1:3] for p in d.path])
        signs = []
        for ob in sorted(course.obstacles, key=lambda o: float(o.vertices[:, 0].mean())):
            cx, cy = ob.vertices.mean(axis=0)
            k = int(np.argmin(np.abs(path[:, 0] - cx)))
            signs.append(np.sign(path[k, 1] - cy))
        assert all(a == -b for a, b in zip(signs[:-1], signs[1:], strict=True))  # alternating
        sides.add(signs[0])
    assert sides == {np.sign(bc.trainer.slalom_first_side)}


def test_trainer_decides_from_the_scene_the_same_way_every_session() -> None:
    """Two sessions (different random streams) decide the same command in the same scene: no
    per-session cost field; only the stick noise differs."""
    bc = CFG.behaviours.obstacles
    course = make_course("obstacles", WORLDS, np.random.default_rng(5))
    decisions = []
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        sim = LagrSim(course, bc.sim, rng)
        trainer = Trainer(course, bc.trainer, rng, course.starts[2])
        row = []
        for pose in [(3.0, 5.0, 0.0), (6.0, 2.0, 0.6), (9.0, 7.0, -1.0), (1.0, 1.0, 2.5)]:
            sim.reset(pose)
            row.append(trainer.decide(sim))
        decisions.append(row)
    assert decisions[0] == decisions[1]


def test_trainer_sessions_populate_every_heading_bin() -> None:
    """Turned starts (and recovery starts) give demonstrations in all 8 goal-heading bins,
    where the old trainer's slalom left bins 2-6 empty."""
    bc = CFG.behaviours.slalom.model_copy(update={"max_session_s": 10.0,
                                                  "start_jitter_deg": 0.0})
    cfg = CFG.model_copy(update={"behaviours": CFG.behaviours.model_copy(
        update={"slalom": bc})})
    t = Training(cfg, "slalom")
    rng = np.random.default_rng(3)
    course = make_course("slalom", WORLDS, rng)
    for _ in range(4):  # turned_starts_deg cycles 0, +, 0, - (recovery sessions in between)
        trainer_session(t, rng, 0, course, 0, False)
        trainer_session(t, rng, 0, course, 0, False, recovery=True)
    counts = np.bincount(heading_bins(t.arrays()["goal_heading_rad"], 8), minlength=8)
    assert (counts > 0).all(), counts
    pose = recovery_pose(course, rng, bc.recovery_clearance_m)
    sim = LagrSim(course, bc.sim, rng)
    sim.reset(pose)
    assert not sim.robot.touching()


def test_consistency_figure() -> None:
    """LOO error near 0 for commands that follow from the ranges, near 2 for random ones."""
    rng = np.random.default_rng(0)
    n, rays = 600, 40
    u = rng.uniform(-1, 1, (n, 2))  # two scene factors: obstacle left-right, nearness
    angle = np.linspace(-1, 1, rays)
    ranges = 3.0 + u[:, :1] * angle + u[:, 1:] * np.cos(angle) + rng.normal(0, 0.02, (n, rays))
    heading = rng.uniform(-np.pi, np.pi, n)
    arrays = {"ranges_m": ranges, "goal_heading_rad": heading, "v_m_s": 1 + 0.2 * u[:, 0],
              "w_rad_s": rng.normal(size=n)}
    c = consistency(arrays, 6, 8)
    assert c["loo_nmse_v"] < 0.5 < 1.5 < c["loo_nmse_w"] < 2.5
    assert sum(c[f"bin{k}"] for k in range(8)) == n and c["empty_bins"] == 0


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
