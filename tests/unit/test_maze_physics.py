"""sim.maze.physics: rolling, friction, tilt limits, walls, holes, determinism, lanes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from oracles.maze_rules_numpy import hole_on_segment_numpy
from sim.maze.board import Board
from sim.maze.physics import G_CM_S2, ROLLING, MarbleLanes, PhysicsParams, tilt_acceleration

BOARDS = Path(__file__).resolve().parents[2] / "configs" / "mazes"
P = PhysicsParams()
DT = P.dt


@pytest.fixture(scope="module")
def board() -> Board:
    return Board.load(BOARDS / "labyrinth.yaml")


def lanes_at(board: Board, pos, vel=None, tilt=None, params: PhysicsParams | None = None
             ) -> MarbleLanes:
    """MarbleLanes with one lane per row of *pos* (and optional vel / tilt rows)."""
    pos = np.atleast_2d(np.asarray(pos, dtype=float))
    lanes = MarbleLanes(board, len(pos), params)
    vel = None if vel is None else np.atleast_2d(np.asarray(vel, dtype=float))
    tilt = None if tilt is None else np.atleast_2d(np.asarray(tilt, dtype=float))
    lanes.set_lanes(np.arange(len(pos)), pos, vel, tilt)
    return lanes


def run(lanes: MarbleLanes, steps: int, rates=None):
    """Step with constant rates (default 0); return per-step pos, vel, tilt, applied, contact,
    hole as arrays with a leading step axis."""
    rates = np.zeros((lanes.n, 2)) if rates is None else np.broadcast_to(rates, (lanes.n, 2))
    out = {k: [] for k in ("pos", "vel", "tilt", "applied", "contact", "hole")}
    for _ in range(steps):
        applied, contact, hole = lanes.step(rates)
        for k, v in zip(out, (lanes.pos, lanes.vel, lanes.tilt, applied, contact, hole),
                        strict=True):
            out[k].append(np.array(v, copy=True))
    return {k: np.asarray(v) for k, v in out.items()}


def test_open_spot_is_open(board: Board) -> None:
    """The spots the tests below roll through are clear of walls and holes."""
    for spot in [(2.0, 13.0), (6.4, 11.2), (3.0, 12.0), (22.3, 11.2)]:
        assert board.wall_distance(np.array(spot)) > 1.0, spot
    assert board.hole_index(np.array([[2.0, 13.0], [6.4, 11.2], [3.0, 12.0]])).tolist() == [-1] * 3


# --------------------------------------------------------------------------- free rolling


def test_free_rolling_acceleration_matches_rolling_sphere(board: Board) -> None:
    tilt = np.array([0.05, -0.02])
    lanes = lanes_at(board, (2.0, 13.0), tilt=tilt)
    r = run(lanes, 30)
    assert not r["contact"].any() and (r["hole"] == -1).all()
    assert np.allclose(r["tilt"], tilt) and np.allclose(r["applied"], 0.0)
    vel = np.concatenate([np.zeros((1, 2)), r["vel"][:, 0]])
    acc = np.diff(vel, axis=0) / DT  # (30, 2)
    # From the second step on the marble moves, so rolling resistance opposes the motion.
    sign_v = np.sign(vel[1:-1])
    expected = ROLLING * G_CM_S2 * (np.sin(tilt) - 0.0012 * np.cos(tilt) * sign_v)
    assert np.all(np.abs(acc[1:] - expected) <= 0.02 * np.abs(expected))
    assert np.all(sign_v == np.sign(tilt))
    # Position is consistent with the velocity (moved about 0.5 a t^2).
    t = 30 * DT
    moved = r["pos"][-1, 0] - np.array([2.0, 13.0])
    assert np.allclose(moved, 0.5 * expected[-1] * t**2, rtol=0.05)


def test_tilt_acceleration_function() -> None:
    tilt = np.array([0.05, -0.02])
    vel = np.array([3.0, -1.0])
    acc = tilt_acceleration(tilt, vel, 0.0012, DT)
    assert np.allclose(acc, ROLLING * G_CM_S2 * (np.sin(tilt) - 0.0012 * np.cos(tilt)
                                                 * np.sign(vel)))
    # Below the resistance: the marble stops within dt but does not reverse.
    small = tilt_acceleration(np.array([0.0005, 0.0]), np.array([0.001, 0.0]), 0.0012, DT)
    assert small[0] <= 0 and 0.001 + small[0] * DT >= -1e-15
    assert np.all(tilt_acceleration(np.array([0.0005, -0.0005]), np.zeros(2), 0.0012, DT) == 0)


def test_static_friction_below_rolling_resistance(board: Board) -> None:
    assert 0.0005 < P.rolling_resistance
    lanes = lanes_at(board, (3.0, 12.0), tilt=(0.0005, -0.0005))
    r = run(lanes, 120)
    assert np.all(r["pos"] == np.array([3.0, 12.0]))
    assert np.all(r["vel"] == 0.0)


def test_small_tilt_stops_a_slow_marble(board: Board) -> None:
    lanes = lanes_at(board, (3.0, 12.0), vel=(0.2, 0.0), tilt=(0.0005, 0.0))
    r = run(lanes, 120)
    assert r["vel"][-1, 0, 0] == 0.0
    assert np.all(r["vel"][:, 0, 0] >= 0.0)  # never reversed


# --------------------------------------------------------------------------- tilt limits


def test_tilt_clip_and_rate_limit(board: Board) -> None:
    lanes = lanes_at(board, [(3.0, 12.0), (3.0, 12.0)])
    rng = np.random.default_rng(1)
    prev = lanes.tilt.copy()
    for k in range(300):
        if k < 100:
            rates = np.array([[50.0, -50.0], [-1e6, 1e6]])
        else:
            rates = rng.normal(0.0, 20.0, (2, 2))
        applied, _, _ = lanes.step(rates)
        assert np.all(np.abs(lanes.tilt) <= P.max_tilt_rad + 1e-15)
        assert np.all(np.abs(applied) <= P.max_tilt_rate_rad_s + 1e-9)
        assert np.allclose(lanes.tilt, prev + applied * DT, atol=1e-15)
        prev = lanes.tilt.copy()
        if k == 99:  # the first phase drove both lanes to the clip on both axes
            assert np.allclose(np.abs(lanes.tilt), P.max_tilt_rad)


def test_rate_limit_ramp(board: Board) -> None:
    lanes = lanes_at(board, (3.0, 12.0))
    applied, _, _ = lanes.step(np.array([[10.0, -0.5]]))
    assert np.allclose(applied, [[P.max_tilt_rate_rad_s, -0.5]])
    assert np.allclose(lanes.tilt, [[P.max_tilt_rate_rad_s * DT, -0.5 * DT]])
    steps_to_clip = int(np.ceil(P.max_tilt_rad / (P.max_tilt_rate_rad_s * DT)))
    for _ in range(steps_to_clip + 5):
        applied, _, _ = lanes.step(np.array([[10.0, 0.0]]))
    assert lanes.tilt[0, 0] == pytest.approx(P.max_tilt_rad)
    assert applied[0, 0] == 0.0  # at the clip, no further rate is applied


# --------------------------------------------------------------------------- walls


def test_rolling_along_a_wall(board: Board) -> None:
    """Pressed against the left frame wall (x = 0) while tilted down along it."""
    r_m = board.spec.marble_radius_cm
    lanes = lanes_at(board, (1.5, 14.5), tilt=(-0.03, -0.02))
    r = run(lanes, 60)
    pos, contact = r["pos"][:, 0], r["contact"][:, 0]
    reached = int(np.argmax(pos[:, 0] < r_m + 0.05))
    assert reached > 0
    after = slice(reached, None)
    assert contact[after].mean() > 0.8
    gap = board.wall_distance(pos[after]) - r_m
    assert np.all(np.abs(gap) < 0.1)
    assert np.all(np.abs(pos[after, 0] - r_m) < 0.1)
    y = pos[after, 1]
    assert np.all(np.diff(y) < 0) and y[0] - y[-1] > 3.0  # moves along the wall
    # After the small rebound of the first impact it no longer moves off the wall.
    assert np.all(np.abs(r["vel"][reached + 5:, 0, 0]) < 0.05)


def test_low_restitution(board: Board) -> None:
    speed = 20.0
    lanes = lanes_at(board, (2.0, 12.0), vel=(-speed, 0.0))
    r = run(lanes, 20)
    vx = r["vel"][:, 0, 0]
    hit = int(np.argmax(vx > 0))
    assert hit > 0 and r["contact"][:, 0].any()
    rebound = vx[hit]
    assert 0.05 * speed < rebound < 0.2 * speed
    assert rebound == pytest.approx(P.wall_restitution * speed, rel=0.25)
    assert np.all(r["pos"][:, 0, 0] > board.spec.marble_radius_cm - 0.1)


@pytest.mark.parametrize("speed", [50.0, 100.0, 150.0])
def test_no_tunnelling_through_dividers(board: Board, speed: float) -> None:
    """Marbles shot straight at the 0.5 cm walls, across and along them, stay on their side."""
    # (start, velocity direction, which coordinate, which side it must stay on of value)
    shots = [
        ((14.0, 10.5), (0, -1), 1, 8.0, +1),   # down at the lane 2/3 divider
        ((14.0, 5.5), (0, 1), 1, 8.0, -1),     # up at it from lane 3
        ((10.0, 13.5), (0, 1), 1, 16.0, -1),   # up at the lane 1/2 divider
        ((10.0, 18.5), (0, -1), 1, 16.0, +1),  # down at it from lane 1
        ((14.5, 10.0), (-1, 0), 0, 11.0, +1),  # left at the standing stub in lane 2
        ((7.5, 10.5), (1, 0), 0, 11.0, -1),    # right at it
        ((21.5, 14.0), (-1, 0), 0, 18.0, +1),  # left at the hanging stub in lane 2
        ((16.0, 6.0), (1, 0), 0, 19.0, -1),    # right at the stub in lane 3
    ]
    pos = np.array([s[0] for s in shots])
    vel = speed * np.array([s[1] for s in shots], dtype=float)
    lanes = lanes_at(board, pos, vel=vel)
    r = run(lanes, 30)
    for k, (_, _, axis, wall, side) in enumerate(shots):
        coord = r["pos"][:, k, axis]
        assert np.all(side * (coord - wall) > board.spec.marble_radius_cm * 0.5), (k, speed)
    assert r["contact"].any(axis=0).all()  # every shot hit its wall


# --------------------------------------------------------------------------- holes


def test_hole_capture_rolling(board: Board) -> None:
    hole = 6
    centre = board.holes[hole]
    assert np.allclose(centre, [22.3, 11.2])
    lanes = lanes_at(board, centre + (-2.5, 0.0), tilt=(0.03, 0.0))
    r = run(lanes, 120)
    entered = r["hole"][:, 0]
    first = int(np.argmax(entered >= 0))
    assert entered[first] == hole
    assert np.all(entered[:first] == -1)
    # Reported on the step its centre reached the disc (slow roll: at most ~0.3 cm per step).
    assert np.linalg.norm(r["pos"][first, 0] - centre) < board.spec.hole_radius_cm + 0.3


def test_hole_capture_at_high_speed_in_one_step(board: Board) -> None:
    hole = 6
    centre = board.holes[hole]
    start = centre + (-1.8, 0.0)
    speed = 3.5 / DT  # 3.5 cm in one control step: jumps clean over the 1.5 cm disc
    lanes = lanes_at(board, start, vel=(speed, 0.0))
    _, contact, entered = lanes.step(np.zeros((1, 2)))
    end = lanes.pos[0].copy()
    assert end[0] > centre[0] + board.spec.hole_radius_cm  # both ends are off the hole ...
    assert board.hole_index(np.stack([start, end])).tolist() == [-1, -1]
    assert entered[0] == hole  # ... but the segment crossed it
    assert board.hole_on_segment(start[None], end[None])[0] == hole
    assert not contact[0]


def test_hole_on_segment_and_hole_index(board: Board) -> None:
    c = board.holes[6]
    r_h = board.spec.hole_radius_cm
    p0 = np.array([c + (-3, 0), c + (-3, r_h + 0.05), c + (-3, 0.7 * r_h), c])
    p1 = np.array([c + (3, 0), c + (3, r_h + 0.05), c + (3, 0.7 * r_h), c])
    assert board.hole_on_segment(p0, p1).tolist() == [6, -1, 6, 6]
    assert board.hole_index(np.stack([c, c + (r_h * 0.99, 0), c + (r_h * 1.01, 0)])).tolist() == \
        [6, 6, -1]



def test_hole_on_segment_matches_the_numpy_oracle(board: Board) -> None:
    """The kernel's grid filter and exact test give the former numpy test's hole, on moves
    ending near and far from holes, short and long (beyond the reach the grid covers)."""
    rng = np.random.default_rng(3)
    near_holes = board.holes[rng.integers(len(board.holes), size=3000)] + rng.normal(0, 1.5,
                                                                                      (3000, 2))
    p0 = np.concatenate([near_holes, rng.uniform(-0.5, board.size + 0.5, (1000, 2))])
    step = rng.normal(0, 0.4, p0.shape) * rng.choice([0.2, 1.0, 6.0], size=(len(p0), 1))
    p1 = p0 + step
    got = board.hole_on_segment(p0, p1)
    assert got.tolist() == hole_on_segment_numpy(board, p0, p1).tolist()
    assert (got >= 0).sum() > 300 and (got < 0).sum() > 300  # both outcomes exercised
    long_hits = (got >= 0) & (np.linalg.norm(step, axis=1) > board.HOLE_REACH_CM)
    assert long_hits.sum() > 10

# --------------------------------------------------------------------------- determinism, lanes


def random_rates(seed: int, steps: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 1.5, (steps, n, 2))


def test_deterministic_bit_identical(board: Board) -> None:
    rates = random_rates(3, 200, 2)
    start = np.array([[3.0, 12.0], [2.0, 21.5]])
    states = []
    for _ in range(2):
        lanes = lanes_at(board, start, vel=[(5.0, -2.0), (0.0, 0.0)])
        contacts = []
        for k in range(200):
            _, c, _ = lanes.step(rates[k])
            contacts.append(c.copy())
        states.append((lanes.state().copy(), np.asarray(contacts)))
    assert states[0][0].tobytes() == states[1][0].tobytes()
    assert np.array_equal(states[0][1], states[1][1])
    assert states[0][1].any()  # the random walk reached some wall


@pytest.mark.parametrize("tile_lanes", [True, False])
def test_lanes_equal_single_games(board: Board, tile_lanes: bool) -> None:
    """Lanes with wall contacts (random tilts) match one-lane simulations to 1e-12."""
    params = PhysicsParams(tile_lanes=tile_lanes)
    n, steps = 5, 200
    start = np.array([[3.0, 12.0], [2.0, 21.5], [14.0, 10.5], [20.0, 2.0], [24.0, 20.0]])
    vel = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, -30.0], [-10.0, 5.0], [0.0, 0.0]])
    rates = random_rates(7, steps, n)
    multi = lanes_at(board, start, vel=vel, params=params)
    singles = [lanes_at(board, start[k], vel=vel[k], params=params) for k in range(n)]
    for k in range(steps):
        a, c, h = multi.step(rates[k])
        for lane, single in enumerate(singles):
            a1, c1, h1 = single.step(rates[k, lane:lane + 1])
            assert np.allclose(single.state()[0], multi.state()[lane], rtol=0, atol=1e-12), \
                (k, lane)
            assert np.allclose(a1[0], a[lane], rtol=0, atol=1e-12)
            assert c1[0] == c[lane] and h1[0] == h[lane]


@pytest.mark.parametrize("tile_lanes", [True, False])
def test_lanes_do_not_collide(board: Board, tile_lanes: bool) -> None:
    """Two marbles started on one spot (with tile_lanes=False, truly overlapping in one board)."""
    params = PhysicsParams(tile_lanes=tile_lanes)
    same = np.array([[3.0, 12.0], [3.0, 12.0]])
    lanes = lanes_at(board, same, tilt=[(0.03, 0.01), (0.03, 0.01)], params=params)
    r = run(lanes, 30)
    assert not r["contact"].any()  # two marbles on one spot: no contact between them
    assert np.allclose(r["pos"][:, 0], r["pos"][:, 1], rtol=0, atol=1e-12)
    assert np.allclose(r["vel"][:, 0], r["vel"][:, 1], rtol=0, atol=1e-12)
    single = lanes_at(board, same[0], tilt=(0.03, 0.01), params=params)
    r1 = run(single, 30)
    assert np.allclose(r1["pos"][:, 0], r["pos"][:, 0], rtol=0, atol=1e-12)


def test_contact_ground_truth(board: Board) -> None:
    r_m = board.spec.marble_radius_cm
    # lane 0: open space at rest; lane 1: open space rolling; lane 2: resting against the left
    # frame, pressed into it; lane 3: resting on the lane 2/3 divider's top face, pressed down.
    lanes = lanes_at(board, [(3.0, 12.0), (3.0, 12.0), (r_m, 12.0), (24.0, 8.25 + r_m)],
                     vel=[(0, 0), (4.0, 2.0), (0, 0), (0, 0)],
                     tilt=[(0, 0), (0, 0), (-0.02, 0), (0, -0.02)])
    r = run(lanes, 30)
    assert not r["contact"][:, :2].any()
    assert r["contact"][:, 2:].all()
    assert np.all(np.abs(r["pos"][:, 2:] - np.array([(r_m, 12.0), (24.0, 8.25 + r_m)]))
                  < 0.05)
