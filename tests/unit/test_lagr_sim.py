"""LAGR simulator: robot kinematics, bumper, ray ranges, perception, courses, Gymnasium env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim  # noqa: F401  (registers LagrNav-v0)
from sim.lagr.perception import ObstacleMap, PerceptionParams, RayParams, cast_rays
from sim.lagr.robot import Robot, RobotParams
from sim.lagr.sim import Drive, LagrSim, SimParams, contact_episodes, drive
from sim.lagr.world import (
    BEHAVIOURS,
    Course,
    Grid,
    Obstacle,
    Worlds,
    make_course,
    rasterise,
    rect,
)

CELL = 0.1


def run(robot: Robot, v: float, w: float, seconds: float) -> None:
    robot.command(v, w)
    for _ in range(int(round(seconds * robot.p.physics_hz))):
        robot.step()


def test_straight_line_reaches_speed_within_acceleration_limit() -> None:
    robot = Robot([], RobotParams(accel_m_s2=1.0))
    run(robot, 1.0, 0.0, 0.5)
    assert robot.speed_m_s == pytest.approx(0.5, abs=0.03)  # still accelerating at 1 m/s^2
    run(robot, 1.0, 0.0, 2.5)
    x, y, th = robot.pose
    # The 1 s ramp to 1 m/s covers 0.5 m, then 2 s at 1 m/s.
    assert x == pytest.approx(0.5 + 2.0, abs=0.05)
    assert abs(y) < 1e-6 and abs(th) < 1e-6
    assert robot.speed_m_s == pytest.approx(1.0, abs=1e-3)


def test_constant_turn_follows_a_circle_of_radius_v_over_w() -> None:
    robot = Robot([], RobotParams(accel_m_s2=50.0, ang_accel_rad_s2=100.0))
    run(robot, 0.5, 0.5, 2 * np.pi / 0.5 * 0.75)  # three quarters of a circle of radius 1
    x, y, th = robot.pose
    assert np.hypot(x - 0.0, y - 1.0) == pytest.approx(1.0, abs=0.05)
    assert th % (2 * np.pi) == pytest.approx(1.5 * np.pi, abs=0.05)


def test_commands_are_clipped_to_limits() -> None:
    p = RobotParams()
    robot = Robot([], p)
    robot.command(10.0, -10.0)
    assert robot.target == (p.max_v_m_s, -p.max_w_rad_s)
    robot.command(-10.0, 0.0)
    assert robot.target[0] == -p.max_reverse_m_s


def test_bumper_pressed_by_wall_ahead_not_by_wall_beside() -> None:
    p = RobotParams()
    wall = Obstacle("wall", rect(3.0, 0.0, 0.4, 4.0))
    robot = Robot([wall], p)
    run(robot, 0.8, 0.0, 2.0)
    assert not robot.bumped()
    run(robot, 0.8, 0.0, 4.0)
    x = robot.pose[0]
    assert robot.bumped()
    # Stopped at the wall face (2.8 m) minus half the length, not pushed through it.
    assert x == pytest.approx(2.8 - p.length_m / 2, abs=0.06)
    # Scraping along a wall beside the robot touches the body but not the bumper.
    side = Robot([Obstacle("wall", rect(2.0, 0.0, 4.0, 0.2))],
                 p, pose=(1.0, 0.1 + p.width_m / 2 - 0.01, 0.0))
    run(side, 0.5, 0.0, 1.0)
    assert side.touching() and not side.bumped()


def contact_sim(obstacle: np.ndarray) -> LagrSim:
    """The robot at rest at the origin facing +x, beside one obstacle (noiseless sensor)."""
    params = SimParams().model_copy(update={"perception": SimParams().perception.noiseless()})
    course = Course("obstacles", [Obstacle("bin", obstacle)], [(0.0, 0.0, 0.0)], (30.0, 0.0),
                    15.0, (-5.0, -5.0, 10.0, 5.0))
    lsim = LagrSim(course, params, np.random.default_rng(0))
    lsim.reset(course.starts[0])
    return lsim


def test_rear_corner_touch_while_turning_in_place_is_touched_not_bumped() -> None:
    # A bin 5 cm behind the rear face, across the centre line: turning left in place swings
    # the rear-left corner (radius 0.71 m) into it; the front bumper is nowhere near.
    p = RobotParams()
    lsim = contact_sim(rect(-p.length_m / 2 - 0.3, 0.0, 0.5, 0.4))
    assert not lsim.advance(0.0, 0.0, 4) and not lsim.touched  # at rest: clear of it
    d = drive(lsim, lambda s: (0.0, 1.0), control_hz=8.0, until_s=2.0)
    assert not d.bumped and d.touched and len(d.path) == 16  # no stop: the bumper is free
    assert not any(q[6] for q in d.path)
    # Clear at first, then the corner presses on the bin (pushing the robot on) and slides off.
    flags = [q[7] for q in d.path]
    assert flags[0] == 0 and 1 in flags and flags[-1] == 0
    assert contact_episodes(d) == 1
    assert max(q[1] for q in d.path) > 0.03  # the corner pushed the robot forward


def test_contact_episodes_are_runs_of_touched_ticks() -> None:
    flags = [(0, 0), (0, 1), (0, 1), (0, 0), (1, 1), (0, 1), (0, 0), (0, 1)]
    d = Drive(path=[(0.125 * i, 0.0, 0.0, 0.0, 0.0, 0.0, b, t) for i, (b, t) in
                    enumerate(flags)])
    assert contact_episodes(d) == 3
    assert contact_episodes(Drive()) == 0


def test_bumper_press_is_touched_and_bumped() -> None:
    p = RobotParams()
    lsim = contact_sim(rect(p.length_m / 2 + 1.0, 0.0, 0.4, 3.0))  # a wall 0.8 m ahead
    d = drive(lsim, lambda s: (0.5, 0.0), control_hz=8.0, until_s=10.0)
    assert d.bumped and d.touched and d.path[-1][6] == 1 and d.path[-1][7] == 1
    assert not any(q[7] for q in d.path[:-1])  # untouched until it reached the wall
    assert contact_episodes(d) == 1


def wall_grid(distance: float, angle: float) -> tuple[np.ndarray, Grid]:
    """A long wall whose face is *distance* from the origin along direction *angle*."""
    grid = Grid.over((-10, -10, 10, 10), CELL)
    c, s = np.cos(angle), np.sin(angle)
    centre = (distance + 1.0) * np.array([c, s])
    wall = Obstacle("wall", rect(*centre, 2.0, 30.0, angle))
    return rasterise([wall], grid), grid


@pytest.mark.parametrize("distance,angle", [(3.0, 0.0), (2.35, 0.7), (4.1, -1.2), (1.5, 2.5)])
def test_rays_match_analytic_distance_to_a_wall(distance: float, angle: float) -> None:
    occ, grid = wall_grid(distance, angle)
    rays = RayParams(n_rays=60, spread_deg=180.0, max_range_m=8.0)
    angles = rays.angles()
    ranges = cast_rays(occ, grid, (0.0, 0.0, angle), angles, rays.max_range_m)
    expected = np.minimum(distance / np.cos(angles), rays.max_range_m)
    expected[np.cos(angles) <= 0] = rays.max_range_m
    # Rasterising puts the face within half a cell diagonal; sampling adds half a cell.
    tol = CELL * (0.5 * np.sqrt(2) + 0.5) / np.maximum(np.cos(angles), 1e-3)
    near = expected < rays.max_range_m - 0.5
    assert near.sum() > 20
    assert np.all(np.abs(ranges[near] - expected[near]) <= tol[near])
    assert np.all(ranges <= rays.max_range_m)


def test_rays_hit_nothing_in_open_space() -> None:
    grid = Grid.over((-10, -10, 10, 10), CELL)
    ranges = cast_rays(np.zeros(grid.shape, bool), grid, (0, 0, 0), RayParams().angles(), 5.0)
    assert np.all(ranges == 5.0)


def test_ray_angles_cover_the_spread_in_three_degree_steps() -> None:
    a = np.degrees(RayParams().angles())
    assert len(a) == 60 and np.allclose(np.diff(a), 3.0)
    assert a[0] == pytest.approx(-88.5) and a[-1] == pytest.approx(88.5)
    assert np.degrees(np.ptp(RayParams(n_rays=70, spread_deg=210).angles())) == pytest.approx(207)


def test_noiseless_perception_gives_the_exact_ranges() -> None:
    """Without noise or lag every ray whose first obstacle cell was seen has the true range.

    The sensor samples directions every 0.75 deg, so now and then a ray's first cell lies between
    two sensor rays and is not in the map (a resolution effect, bounded here at 3% of hits).
    """
    course = make_course("obstacles", Worlds(), np.random.default_rng(3))
    grid = Grid.over(course.bounds, CELL)
    truth = rasterise(course.obstacles, grid)
    params = PerceptionParams(fov_deg=360.0, range_m=8.0).noiseless()
    pmap = ObstacleMap(truth, grid, params, np.random.default_rng(0))
    rays = RayParams()
    hits = missed = 0
    rng = np.random.default_rng(0)
    for _ in range(30):
        pose = (rng.uniform(0, 15), rng.uniform(0, 10), rng.uniform(-np.pi, np.pi))
        pmap.reset()
        pmap.observe(pose, 0.0)
        got = pmap.rays(pose, rays)
        exact = cast_rays(truth, grid, pose, rays.angles(), rays.max_range_m)
        seen = cast_rays(truth & pmap.occ, grid, pose, rays.angles(), rays.max_range_m) == exact
        assert np.array_equal(got[seen], exact[seen])
        hit = exact < rays.max_range_m
        hits += int(hit.sum())
        missed += int((hit & ~seen).sum())
        assert not (pmap.occ & ~truth).any()  # no false obstacles
    assert hits > 300 and missed <= 0.03 * hits


def test_perception_noise_and_lag_change_the_map() -> None:
    course = make_course("obstacles", Worlds(), np.random.default_rng(3))
    grid = Grid.over(course.bounds, CELL)
    truth = rasterise(course.obstacles, grid)
    pose = (6.0, 3.0, 0.0)
    lagged = ObstacleMap(truth, grid, PerceptionParams(lag_s=0.4, false_gap_p=0.0,
                                                       false_obstacle_p=0.0),
                         np.random.default_rng(0))
    lagged.observe(pose, 0.0)
    assert not lagged.occ.any()  # nothing yet: the frame is still in the pipeline
    lagged.observe(pose, 0.4)
    assert lagged.occ.any()
    noisy = ObstacleMap(truth, grid, PerceptionParams(lag_s=0.0, false_gap_p=0.3,
                                                      false_obstacle_p=0.01),
                        np.random.default_rng(0))
    noisy.observe(pose, 0.0)
    clean = ObstacleMap(truth, grid, PerceptionParams().noiseless(), np.random.default_rng(0))
    clean.observe(pose, 0.0)
    assert (noisy.occ & ~truth).any()  # false obstacles
    assert (clean.occ & ~noisy.occ).any()  # false gaps
    fov_out = ObstacleMap(truth, grid, PerceptionParams(fov_deg=60.0).noiseless(),
                          np.random.default_rng(0))
    fov_out.observe((6.0, 3.0, np.pi), 0.0)  # looking back at the start line: no bins there
    assert not fov_out.occ[grid.index(np.array([8.0, 3.0]))[0]:].any()


@pytest.mark.parametrize("behaviour", BEHAVIOURS)
def test_courses_are_seeded_and_rearranged(behaviour: str) -> None:
    worlds = Worlds.load("configs/lagr/worlds.yaml")
    a = make_course(behaviour, worlds, np.random.default_rng(5))
    b = make_course(behaviour, worlds, np.random.default_rng(5))
    c = make_course(behaviour, worlds, np.random.default_rng(6))
    va = np.vstack([o.vertices for o in a.obstacles])
    assert np.array_equal(va, np.vstack([o.vertices for o in b.obstacles]))
    vc = np.vstack([o.vertices for o in c.obstacles])
    assert va.shape != vc.shape or not np.allclose(va, vc)
    assert a.obstacles and a.starts
    if behaviour == "obstacles":
        assert len(a.obstacles) == 20 and len(a.starts) == 5
        assert a.goal[0] > a.finish_x_m


def test_env_passes_check_env_and_runs() -> None:
    env = gym.make("LagrNav-v0", behaviour="slalom", max_time_s=5.0)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (61,)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(np.array([1.0, 0.0]))
        total += reward
        done = terminated or truncated
    assert total > 2.0  # drove toward the goal
    again, _ = env.reset(seed=1)
    first, _ = gym.make("LagrNav-v0", behaviour="slalom").reset(seed=1)
    assert np.array_equal(again, first)


def test_false_gaps_are_independent_cells_at_false_gap_p() -> None:
    """A missed face cell's neighbour is missed no more often than any cell (gaps drawn per
    cell), and the share of missed cells is false_gap_p."""
    course = make_course("obstacles", Worlds(), np.random.default_rng(3))
    grid = Grid.over(course.bounds, CELL)
    truth = rasterise(course.obstacles, grid)
    pose = (6.0, 3.0, 0.0)
    p = PerceptionParams(lag_s=0.0, false_gap_p=0.2, false_obstacle_p=0.0, fov_deg=360.0)
    missed = together = seen = total = 0
    for seed in range(20):
        clean = ObstacleMap(truth, grid, p.noiseless(), np.random.default_rng(seed))
        clean.observe(pose, 0.0)
        noisy = ObstacleMap(truth, grid, p, np.random.default_rng(seed))
        noisy.observe(pose, 0.0)
        gap = clean.occ & ~noisy.occ
        # neighbour along the grid (either axis) that is also a seen face cell
        for shift in ((1, 0), (0, 1)):
            both_seen = clean.occ & np.roll(clean.occ, shift, axis=(0, 1))
            together += int((gap & np.roll(gap, shift, axis=(0, 1)) & both_seen).sum())
            seen += int((gap & both_seen).sum())
        missed += int(gap.sum())
        total += int(clean.occ.sum())
    assert together / max(seen, 1) < 0.35  # ~ false_gap_p: independent, not clustered
    assert 0.1 < missed / total < 0.3  # ~ false_gap_p


def test_edge_distance_and_out_of_bounds() -> None:
    """edge_m is the distance to the nearest side of the mapped area, negative outside it."""
    course = make_course("stealth", Worlds.load("configs/lagr/worlds.yaml"),
                         np.random.default_rng(0))
    xmin, ymin, xmax, ymax = course.bounds
    s = LagrSim(course, SimParams(), np.random.default_rng(0))
    for (x, y), want in (((xmin + 1.0, 0.5 * (ymin + ymax)), 1.0), ((20.0, ymax - 0.25), 0.25),
                         ((20.0, ymin - 0.5), -0.5)):
        s.reset((x, y, 0.0))
        assert s.edge_m() == pytest.approx(want)
        assert s.out_of_bounds() == (want < 0)


def _numpy_first_hits(occ, grid, x, y, directions, max_range):
    """The brute-force reference: every sample of every ray at once (the compiled walk's
    first hits and the cells up to them)."""
    step = grid.cell / 2
    r = np.arange(1, int(np.ceil(max_range / step)) + 1) * step
    r[-1] = min(r[-1], max_range)
    fx = (x - grid.x0) / grid.cell + np.cos(directions)[:, None] * (r / grid.cell)
    fy = (y - grid.y0) / grid.cell + np.sin(directions)[:, None] * (r / grid.cell)
    nx, ny = grid.shape
    valid = (fx >= 0) & (fx < nx) & (fy >= 0) & (fy < ny)
    flat = np.where(valid, fx.astype(np.intp) * ny + fy.astype(np.intp), 0)
    hit = occ.ravel()[flat] & valid
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(r))
    seen = (np.arange(len(r))[None, :] <= first[:, None]) & valid
    return first, r, flat[seen]


def test_the_compiled_ray_walk_equals_the_numpy_reference() -> None:
    from sim.lagr.perception import first_hits

    course = make_course("obstacles", Worlds(), np.random.default_rng(5))
    grid = Grid.over(course.bounds, CELL)
    truth = rasterise(course.obstacles, grid)
    rng = np.random.default_rng(1)
    xmin, ymin, xmax, ymax = course.bounds
    for k in range(40):
        # poses inside and outside the grid (rays that enter and leave it)
        pose = (rng.uniform(xmin - 3, xmax + 3), rng.uniform(ymin - 3, ymax + 3),
                rng.uniform(-np.pi, np.pi))
        directions = pose[2] + np.radians(np.linspace(-60, 60, 161 if k % 2 else 7))
        got = first_hits(truth, grid, pose[0], pose[1], directions, 7.0)
        want = _numpy_first_hits(truth, grid, pose[0], pose[1], directions, 7.0)
        for g, w in zip(got, want, strict=True):
            assert np.array_equal(g, w)
    assert truth.any()


def test_the_box_check_skips_only_queries_with_nothing_to_report() -> None:
    from sim.lagr.robot import OBSTACLE

    course = make_course("obstacles", Worlds(), np.random.default_rng(2))
    robot = Robot(course.obstacles, RobotParams())
    rng = np.random.default_rng(0)
    xmin, ymin, xmax, ymax = course.bounds
    touched = 0
    for _ in range(300):
        robot.reset((rng.uniform(xmin, xmax), rng.uniform(ymin, ymax), rng.uniform(-3, 3)))
        for shape in (robot.shape, robot.bumper):
            want = {i.shape for i in robot.space.shape_query(shape)
                    if i.shape is not None and i.shape.collision_type == OBSTACLE}
            assert {i.shape for i in robot._obstacle_hits(shape)} == want
            touched += bool(want)
    assert touched > 10  # some poses overlap obstacles
