"""The synthetic trainer: finishes each course cleanly, decides from the scene the same way every
session, zigzags the same way round, covers every heading bin, and its consistency figure."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.config import load_config
from experiments.lagr.train import Training, consistency, initial_course, trainer_session
from experiments.lagr.train_config import TrainConfig
from learn.lagr.example_nn import heading_bins
from sim.lagr.sim import LagrSim, drive
from sim.lagr.trainer import Trainer
from sim.lagr.world import BEHAVIOURS, Course, Obstacle, Worlds, make_course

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
    assert not any(p[6] for p in d.path)
    # Recorded at the configured rate, every instance a full ray vector.
    assert len(d.records) == pytest.approx(sim.time_s * bc.record_hz, abs=2)
    assert all(r[-1].shape == (bc.sim.rays.n_rays,) for r in d.records)


def test_slalom_trainer_zigzags_and_passes_the_first_barrel_on_the_same_side() -> None:
    """The paper's operator zigzags; a fixed first side leaves a memoryless learner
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
    assert sides == {1.0}  # the first barrel on its +y side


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
    """Turned starts give demonstrations in all 8 goal-heading bins, where the old trainer's
    slalom left bins 2-6 empty."""
    bc = CFG.behaviours.slalom.model_copy(update={"max_session_s": 10.0,
                                                  "start_jitter_deg": 0.0})
    cfg = CFG.model_copy(update={"behaviours": CFG.behaviours.model_copy(
        update={"slalom": bc})})
    t = Training(cfg, "slalom")
    rng = np.random.default_rng(3)
    course = make_course("slalom", WORLDS, rng)
    for _ in range(4):  # turned_starts_deg cycles 0, +, 0, -
        trainer_session(t, rng, 0, course, 0, False)
    counts = np.bincount(heading_bins(t.arrays()["goal_heading_rad"], 8), minlength=8)
    assert (counts > 0).all(), counts


def test_initial_course_drives_every_start_and_pays_the_set_up_once() -> None:
    """The corrective protocol's initial training: a trainer session per start, the first
    paying the course set-up."""
    course = make_course("obstacles", WORLDS, np.random.default_rng(5))
    bc = CFG.behaviours.obstacles.model_copy(update={"max_session_s": 4.0})
    cfg = CFG.model_copy(update={"behaviours": CFG.behaviours.model_copy(
        update={"obstacles": bc})})
    t = Training(cfg, "obstacles")
    initial_course(t, np.random.default_rng(1), 0, course, range(2))
    assert [s["start"] for s in t.sessions] == [0, 1]
    setup = [s["operator_s"] - s["duration_s"] - cfg.run_reset_s for s in t.sessions]
    assert setup == pytest.approx([cfg.course_setup_s, 0.0])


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
    assert np.isnan(c["own_loo_nmse_w"])
    # Within the trainer's own sessions (here: the instances whose w follows the scene).
    own = np.arange(n) < n // 2
    arrays["w_rad_s"] = np.where(own, u[:, 1], arrays["w_rad_s"])
    c = consistency(arrays, 6, 8, own=own)
    assert c["own_loo_nmse_w"] < 0.3 < 1.0 < c["loo_nmse_w"]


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


def _one_bin_course(y_m: float = 0.0) -> Course:
    """Open ground with one 1.0 x 0.7 m bin 4 m ahead of the start (its centre at *y_m*)."""
    x0, hx, hy = 4.0, 0.35, 0.5
    verts = np.array([[x0 - hx, y_m - hy], [x0 + hx, y_m - hy], [x0 + hx, y_m + hy],
                      [x0 - hx, y_m + hy]])
    return Course("obstacles", [Obstacle("bin", verts)], [(0.0, 0.0, 0.0)], (30.0, 0.0), 20.0,
                  (-5.0, -8.0, 25.0, 8.0))


def test_graded_choice_turns_gradually_with_the_scene_and_off_when_the_way_closes() -> None:
    """choice_temp > 0: the turn rate is a smooth function of the scene. With one bin 2.5 m
    ahead sliding across the robot's path, the best-direction operator (choice_temp 0) switches
    from a hard left to a hard right; the graded one heads for the middle of the open way and
    its turn rate changes in small steps. Close to the bin (its directions no longer open) the
    graded operator turns clearly away."""
    bc = CFG.behaviours.obstacles

    def turns(temp: float, x: float) -> np.ndarray:
        p = bc.trainer.model_copy(update={"reaction_s": 0.0, "choice_temp": temp})
        out = []
        for y in np.linspace(-0.6, 0.6, 13):
            course = _one_bin_course(float(y))
            rng = np.random.default_rng(0)
            sim = LagrSim(course, bc.sim, rng)
            sim.reset((x, 0.0, 0.0))
            out.append(Trainer(course, p, rng, course.starts[0]).decide(sim)[1])
        return np.array(out)

    assert bc.trainer.choice_temp > 0  # the default law is the graded one
    best, graded = turns(0.0, 1.5), turns(bc.trainer.choice_temp, 1.5)
    assert np.abs(np.diff(best)).max() > 1.5  # a jump from left to right
    assert np.abs(np.diff(graded)).max() < 0.2  # gradual
    assert graded[0] > 0.2 and graded[-1] < -0.2  # still away from the bin's side
    close = turns(bc.trainer.choice_temp, 2.75)  # nose 0.3 m from the bin's face
    assert np.all(np.abs(close[4:9]) > 0.5)  # bin ahead: a clear turn (or turn in place)


def test_trainer_seeing_the_rays_has_only_the_learners_information() -> None:
    """sees = "rays": the operator's scene is the end points of the learner's range rays that
    stop short of their range, in the robot's frame (or an anticipated pose's). With a bin in
    the robot's map ahead it turns away from the bin's side as the true-scene operator does;
    with nothing perceived (an empty map) it sees no obstacle at all, whatever the truth."""
    bc = CFG.behaviours.obstacles
    p = bc.trainer.model_copy(update={"sees": "rays", "reaction_s": 0.0, "sight_m": 5.0})
    for y_bin in (0.3, -0.3):
        course = _one_bin_course(y_bin)
        rng = np.random.default_rng(0)
        sim = LagrSim(course, bc.sim.model_copy(
            update={"perception": bc.sim.perception.noiseless()}), rng)
        sim.reset((1.0, 0.0, 0.0))
        sim.advance(0.0, 0.0, 40)  # 1 s at rest: the bin 2.65-3.35 m ahead is in the map
        trainer = Trainer(course, p, rng, (1.0, 0.0, 0.0))
        pts = trainer.driver.scene(sim, 6.0)
        r = sim.ranges()
        hit = r < sim.p.rays.max_range_m
        assert len(pts) == hit.sum() > 0
        assert np.allclose(np.hypot(pts[:, 0], pts[:, 1]), r[hit])
        assert np.all((pts[:, 0] > 2.5) & (pts[:, 0] < 3.5))  # the bin's near face only
        # Anticipating its delay, the operator sees the same points from where the robot will
        # be: 0.5 m further on and turned 90 deg left, the bin ahead is on the right.
        ahead = trainer.driver.scene(sim, 6.0, (1.5, 0.0, np.pi / 2))
        assert np.allclose(ahead, np.column_stack([pts[:, 1], -(pts[:, 0] - 0.5)]))
        truth = Trainer(course, p.model_copy(update={"sees": "truth"}), rng, (1.0, 0.0, 0.0))
        w_rays, w_truth = trainer.decide(sim)[1], truth.decide(sim)[1]
        assert np.sign(w_rays) == np.sign(w_truth) == -np.sign(y_bin)  # away from the bin
        assert abs(w_rays) > 0.05 and abs(w_truth) > 0.05
        sim.map.reset()  # nothing perceived: no obstacle, though the bin is there
        assert len(trainer.driver.scene(sim, 6.0)) == 0


def test_goal_open_m_drops_the_pull_toward_a_blocked_goal() -> None:
    """goal_open_m > 0 (general): with the way toward the goal blocked closer than goal_open_m
    the operator decides as if there were no goal (it follows what is in the way); with the way
    open, or with goal_open_m 0, the goal still pulls."""
    bc = CFG.behaviours.general
    assert bc.trainer.goal_open_m > 0
    course = _one_bin_course(0.4)  # the goal (30, 0) is straight ahead, the bin slightly left
    rng = np.random.default_rng(0)
    sim = LagrSim(course, bc.sim, rng)

    def decide(x: float, **upd) -> tuple[float, float]:
        p = bc.trainer.model_copy(update={"reaction_s": 0.0, **upd})
        sim.reset((x, 0.0, 0.0))
        return Trainer(course, p, rng, course.starts[0]).decide(sim)

    blocked = 2.0  # nose 1.05 m from the bin's face: blocked within 2.5 m
    assert decide(blocked) == decide(blocked, goal_weight=0.0)
    assert decide(blocked, goal_open_m=0.0) != decide(blocked, goal_weight=0.0)
    open_way = -4.0  # 7 m short of the bin: the way toward the goal is open for 6 m
    assert decide(open_way) != decide(open_way, goal_weight=0.0)


def _one_trainer_session(behaviour: str, course: Course, session_s: float, corrective: str
                         ) -> tuple[Training, np.random.Generator]:
    """A Training of *behaviour* with its corrective settings overridden (YAML mapping), after
    one trainer session on *course*, and the random stream to go on with."""
    cfg, _ = load_config("configs/lagr/train.yaml", TrainConfig, overrides=[
        f"behaviours.{behaviour}.max_session_s={session_s}",
        f"behaviours.{behaviour}.corrective={corrective}"])
    t = Training(cfg, behaviour)
    g = np.random.default_rng(2)
    trainer_session(t, g, 0, course, 0, True)
    return t, g


def test_corrective_training_backs_away_straight_before_the_demonstration(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """What follows a collision in corrective training: the paper's straight back-away, so the
    demonstration starts straight in front of the bin, 0.6 m off its face."""
    import experiments.lagr.train as train

    course = _one_bin_course(0.0)  # the bin's near face 3.65 m ahead of the start
    real_drive = train.drive
    demo_starts: list[tuple[float, float, float]] = []

    def spy(sim: LagrSim, policy, **kw):
        if isinstance(getattr(policy, "__self__", None), Trainer):
            demo_starts.append(sim.robot.pose)
        return real_drive(sim, policy, **kw)

    t, g = _one_trainer_session("obstacles", course, 12.0, "{max_attempts: 1}")
    with monkeypatch.context() as m:
        m.setattr(train, "drive", spy)
        m.setattr(train, "learner_policy", lambda controller: lambda sim: (1.0, 0.0))
        train._corrective_attempt(t, g, 1, course, 0)  # the "learner" drives straight on
    assert t.sessions[-1]["collisions"] >= 1 and demo_starts
    x_back, y_back, _ = demo_starts[0]
    assert abs(y_back) < 0.1 and x_back < 3.65 - 0.6 - 0.4  # straight back, 0.6 m off the face


def test_slalom_corrective_takes_over_off_the_zigzag() -> None:
    """With ``off_route_m`` the trainer takes over when the learner is that far off its zigzag
    (no collision needed) and its demonstration is recorded; without it only collisions do."""
    from experiments.lagr.train import _corrective_attempt

    course = make_course("slalom", WORLDS, np.random.default_rng(5))
    trainer = Trainer(course, CFG.behaviours.slalom.trainer, np.random.default_rng(0),
                      course.starts[0])
    sim = LagrSim(course, CFG.behaviours.slalom.sim, np.random.default_rng(0))
    x0, y0, _ = course.starts[0]
    sim.reset((x0, y0 + 0.3, 0.0))
    assert trainer.off_route_m(sim) == pytest.approx(0.3, abs=1e-6)  # the zigzag starts straight
    obstacles = make_course("obstacles", WORLDS, np.random.default_rng(5))
    assert Trainer(obstacles, CFG.behaviours.obstacles.trainer, np.random.default_rng(0),
                   obstacles.starts[0]).off_route_m(sim) is None

    out = {}
    for off in (None, 0.3):
        trigger = "null" if off is None else off
        t, g = _one_trainer_session("slalom", course, 30.0,
                                    f"{{max_attempts: 1, off_route_m: {trigger}}}")
        before = len(t.records)
        _corrective_attempt(t, g, 1, course, 0)
        out[off] = (t.sessions[-1], len(t.records) - before)
    session, recorded = out[0.3]
    assert session["interventions"] >= 1
    # Each takeover is a demonstration of demo_s at the record rate (the last may be cut short).
    assert 0 < recorded <= session["interventions"] * (5.0 * 3 + 1)
    # Without the trigger only collisions hand over.
    assert out[None][0]["interventions"] == 0
    assert out[None][1] <= out[None][0]["collisions"] * (5.0 * 3 + 1)
