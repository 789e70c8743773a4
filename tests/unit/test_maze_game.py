"""sim.maze.progress and sim.maze.game: geodesic progress field and the game rules."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from oracles.maze_rules_numpy import NumpyGames, field_numpy
from sim.maze.board import Board
from sim.maze.game import MazeGames, RuleParams
from sim.maze.progress import ProgressField

BOARDS = Path(__file__).resolve().parents[2] / "configs" / "mazes"


@pytest.fixture(scope="module")
def board() -> Board:
    return Board.load(BOARDS / "labyrinth.yaml")


@pytest.fixture(scope="module")
def field(board: Board) -> ProgressField:
    return ProgressField(board)


# --------------------------------------------------------------------------- progress field


def test_field_zero_at_goal_and_larger_at_start(board: Board, field: ProgressField) -> None:
    # The goal centre (25.5, 1.6) is off the 0.25 cm grid: 0 at its grid cell, within a cell
    # of 0 at the exact point.
    assert float(field.dist.min()) == 0.0
    assert float(field(board.goal_center)) < field.params.cell_cm
    d_start = float(field(board.start))
    straight = float(np.linalg.norm(board.start - board.goal_center))
    # The serpentine is much longer than the straight line from start to goal.
    assert d_start > 2 * straight
    assert np.all(np.isfinite(field.dist)) and field.dist.min() >= 0.0


def test_field_finite_everywhere_on_the_board(board: Board, field: ProgressField) -> None:
    w, h = board.spec.size_cm
    gx, gy = np.meshgrid(np.linspace(0, w, 57), np.linspace(0, h, 48), indexing="ij")
    vals = field(np.stack([gx, gy], -1))
    assert vals.shape == gx.shape and np.all(np.isfinite(vals)) and np.all(vals >= 0)


def test_field_respects_walls(field: ProgressField) -> None:
    # Either side of the lane 2/3 divider (y = 8, from x = 5.5): 1.8 cm apart in a straight
    # line, but lane 2 has to go round by the gap at the left.
    above, below = np.array([10.0, 8.9]), np.array([10.0, 7.1])
    assert float(field(above) - field(below)) > 8.0
    # Either side of the lane 1/2 divider (y = 16, gap on the right).
    assert float(field(np.array([5.0, 16.9])) - field(np.array([5.0, 15.1]))) > 25.0
    # Along a free corridor the field changes about as fast as the straight distance.
    a, b = np.array([3.0, 12.0]), np.array([3.0, 10.0])
    assert abs(float(field(a) - field(b))) == pytest.approx(2.0, rel=0.2)


def test_field_matches_scipy_bilinear(board: Board, field: ProgressField) -> None:
    """The kernel's interpolation is scipy's map_coordinates (order 1, nearest) to rounding,
    inside the board, on grid nodes and outside it (edge values)."""
    rng = np.random.default_rng(2)
    pts = np.concatenate([rng.uniform(-2.0, board.size + 2.0, (5000, 2)),
                          rng.integers(0, 100, (200, 2)) * field.params.cell_cm])
    np.testing.assert_allclose(field(pts), field_numpy(field, pts), rtol=0, atol=1e-12)


def test_field_decreases_along_path(board: Board) -> None:
    games = MazeGames(board, 1)
    assert games.path_d[0] > games.path_d[-1]
    assert np.all(np.diff(games.path_d) < 0.05)  # (nearly) monotone toward the goal
    assert board.in_goal(games.path[-1:])[0] or games.path_d[-1] < board.spec.goal.radius


# --------------------------------------------------------------------------- rules


def test_fall_moves_forward_with_penalty(board: Board) -> None:
    games = MazeGames(board, 1)
    hole = board.holes[0]  # (4.5, 17.6), near the start
    games.physics.set_lanes(np.array([0]), hole + (-1.0, 0.0), vel=np.array([30.0, 0.0]))
    res = games.step(np.zeros((1, 2)))
    assert res.fell[0] and not res.stalled[0] and not res.done[0]
    assert games.falls[0] == 1 and games.stalls[0] == 0
    assert games.penalty_s[0] == pytest.approx(10.0)
    assert games.game_time_s[0] == pytest.approx(games.dt + 10.0)
    pos = games.physics.pos[0]
    d_hole = float(games.field(hole))
    assert float(games.field(pos)) < d_hole - games.rules.advance_cm  # forward, past the hole
    assert board.hole_index(pos[None])[0] == -1
    assert np.linalg.norm(pos - board.holes, axis=1).min() > board.spec.hole_radius_cm + 0.6
    assert board.wall_distance(pos) > board.spec.marble_radius_cm
    assert np.all(games.physics.vel[0] == 0) and np.all(games.physics.tilt[0] == 0)
    # Next step: no second fall.
    res = games.step(np.zeros((1, 2)))
    assert not res.fell[0] and games.falls[0] == 1


def test_fall_behind_the_best_progress(board: Board) -> None:
    """A player that got far and then fell into a hole it had passed is put down past its best
    progress, not only past the hole."""
    games = MazeGames(board, 1)
    hole = board.holes[0]
    d_hole = float(games.field(hole))
    games.best_d[:] = d_hole - 20.0  # it had got 20 cm further
    games.physics.set_lanes(np.array([0]), hole + (-1.0, 0.0), vel=np.array([30.0, 0.0]))
    res = games.step(np.zeros((1, 2)))
    assert res.fell[0]
    d_new = float(games.field(games.physics.pos[0]))
    assert d_new < d_hole - 20.0 - games.rules.advance_cm + 0.5


def test_stall_after_15_s_without_progress(board: Board) -> None:
    games = MazeGames(board, 1)
    rules = games.rules
    d0 = float(games.field(board.start))
    steps = 0
    while True:
        res = games.step(np.zeros((1, 2)))
        steps += 1
        if res.stalled[0]:
            break
        assert steps < 1000
    assert steps * games.dt == pytest.approx(rules.no_progress_s, abs=1.5 * games.dt)
    assert games.stalls[0] == 1 and games.falls[0] == 0 and not res.fell[0]
    assert games.penalty_s[0] == pytest.approx(rules.penalty_s)
    assert games.game_time_s[0] == pytest.approx(steps * games.dt + 10.0)
    assert float(games.field(games.physics.pos[0])) <= d0 - rules.advance_cm + 1e-9

    # reset restores the start
    games.reset()
    assert np.array_equal(games.state()[0], np.array([*board.start, 0, 0, 0, 0]))
    assert games.t_s[0] == 0 and games.penalty_s[0] == 0
    assert games.falls[0] == 0 and games.stalls[0] == 0
    assert games.game_time_s[0] == 0
    res = games.step(np.zeros((1, 2)))
    assert not res.stalled[0] and np.allclose(games.physics.pos[0], board.start)


def test_progress_resets_the_stall_clock(board: Board) -> None:
    rules = RuleParams(no_progress_s=1.0)
    games = MazeGames(board, 1, rules=rules)
    # Roll slowly right along the top lane (toward the goal) for 3 s: no stall.
    games.physics.set_lanes(np.array([0]), np.array([2.0, 20.5]), vel=np.array([3.0, 0.0]))
    for _ in range(int(1.5 / games.dt)):
        res = games.step(np.zeros((1, 2)))
        assert not res.stalled[0]
    assert res.progress_cm[0] > 0


def rate_plan(steps: int) -> np.ndarray:
    """Rates (steps, 3, 2): lane 0 random, lane 1 steered into the hole near the start,
    lane 2 a gentle push to the right, then level."""
    rng = np.random.default_rng(11)
    rates = np.zeros((steps, 3, 2))
    rates[:, 0] = rng.normal(0, 1.0, (steps, 2))
    direction = (np.array([4.5, 17.6]) - np.array([2.0, 21.5]))
    direction /= np.linalg.norm(direction)
    rates[:15, 1] = 2.0 * direction  # ramp the tilt toward the hole, then hold it
    rates[:10, 2] = [0.5, 0.0]
    return rates


def test_lanes_equal_single_games_including_a_fall(board: Board) -> None:
    steps = 180
    rates = rate_plan(steps)
    multi = MazeGames(board, 3)
    singles = [MazeGames(board, 1, field=multi.field) for _ in range(3)]
    fell_any = np.zeros(3, dtype=bool)
    for k in range(steps):
        res = multi.step(rates[k])
        fell_any |= res.fell
        for lane, g in enumerate(singles):
            r1 = g.step(rates[k, lane:lane + 1])
            assert np.allclose(g.state()[0], multi.state()[lane], rtol=0, atol=1e-12), (k, lane)
            assert r1.fell[0] == res.fell[lane] and r1.stalled[0] == res.stalled[lane]
            assert r1.done[0] == res.done[lane] and r1.contact[0] == res.contact[lane]
            assert r1.progress_cm[0] == pytest.approx(res.progress_cm[lane], abs=1e-9)
    assert fell_any[1]  # lane 1 really fell
    assert multi.falls[1] == 1
    for lane, g in enumerate(singles):
        assert g.falls[0] == multi.falls[lane] and g.stalls[0] == multi.stalls[lane]
        assert g.game_time_s[0] == pytest.approx(multi.game_time_s[lane])
    # reset of one lane leaves the others alone
    before = multi.state().copy()
    multi.reset(np.array([1]))
    assert np.array_equal(multi.state()[[0, 2]], before[[0, 2]])
    assert np.allclose(multi.state()[1, :2], board.start) and multi.falls[1] == 0


def test_goal_ends_the_game(board: Board) -> None:
    games = MazeGames(board, 1)
    games.physics.set_lanes(np.array([0]), board.goal_center + (-2.0, 0.0),
                            vel=np.array([20.0, 0.0]))
    done = False
    for _ in range(30):
        res = games.step(np.zeros((1, 2)))
        if res.done[0]:
            done = True
            break
    assert done and not res.timed_out[0]


def test_rules_match_the_numpy_oracle(board: Board) -> None:
    """MazeGames (pymunk, rules in the kernels) against the former numpy rules on random play:
    the same falls, stalls, ends, positions and clocks; the field's last bits may differ."""
    n, steps = 8, 600
    rules = RuleParams(no_progress_s=2.0, max_game_s=25.0)  # stalls and time-outs happen
    games = MazeGames(board, n, rules=rules)
    oracle = NumpyGames(board, n, rules=rules, field=games.field)
    np.testing.assert_allclose(games.path_d, oracle.path_d, rtol=0, atol=1e-12)
    assert np.array_equal(games.arrays.safe, oracle.safe)
    rng = np.random.default_rng(7)
    rates = np.repeat(rng.normal(0, 0.8, (steps // 20, n, 2)), 20, axis=0)
    counts = np.zeros(4, dtype=int)  # falls, stalls, goals, time-outs
    for k in range(steps):
        res, ref = games.step(rates[k]), oracle.step(rates[k])
        for name in ("fell", "stalled", "done", "timed_out"):
            assert np.array_equal(getattr(res, name), getattr(ref, name)), (k, name)
        np.testing.assert_allclose(res.progress_cm, ref.progress_cm, rtol=0, atol=1e-9)
        np.testing.assert_allclose(games.state(), oracle.physics.state(), rtol=0, atol=1e-9)
        for name in ("game_time_s", "d", "best_d", "last_progress_t"):
            np.testing.assert_allclose(getattr(games, name), getattr(oracle, name), rtol=0,
                                       atol=1e-9, err_msg=f"step {k}: {name}")
        assert np.array_equal(games.falls, oracle.falls)
        assert np.array_equal(games.stalls, oracle.stalls)
        counts += [res.fell.sum(), res.stalled.sum(), (res.done & ~res.timed_out).sum(),
                   res.timed_out.sum()]
        ended = np.flatnonzero(res.done)
        games.reset(ended)
        oracle.reset(ended)
    assert counts[0] > 3 and counts[1] > 3 and counts[3] > 0, counts  # the rules were exercised
