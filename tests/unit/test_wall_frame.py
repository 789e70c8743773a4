"""The wall primitives' frame (paper A: "only motion along a wall is represented", "all corners
and walls are dynamically the same"): the agent's kernel by hand, and the pooling it promises."""

from __future__ import annotations

import numpy as np
import pytest

from learn.maze.agent import policy_action, wall_frame, wall_frame_rows

# Two walls of one corner: along y = 0 (x from 0 to 20) and along x = 0 (y from 0 to 20).
CAPS = np.array([[0.0, 0.0, 20.0, 0.0, 0.0], [0.0, 0.0, 0.0, 20.0, 0.0]])


def frame(state, goal, start):
    x = np.full(6, np.nan)
    t = wall_frame(CAPS, np.asarray(state, float), np.asarray(goal, float),
                   np.asarray(start, float), x)
    return np.array(t), x


def test_along_the_bottom_wall_by_hand() -> None:
    # 0.6 cm above the wall, rolling +x at 3 cm/s toward a subgoal 5 cm ahead, pressed down.
    t, x = frame([5.0, 0.6, 3.0, 0.1, 0.02, -0.01], [10.0, 0.6, 0, 0, 0, 0],
                 [4.0, 0.6, 0, 0, 0, 0])
    assert t == pytest.approx([1.0, 0.0])
    assert x == pytest.approx([-5.0, 0.0, 3.0, 0.0, 0.02, 0.0])
    # The same wall rolled the other way: the tangent turns with the subgoal.
    t, x = frame([15.0, 0.6, -3.0, 0.0, -0.02, -0.01], [10.0, 0.6, 0, 0, 0, 0],
                 [16.0, 0.6, 0, 0, 0, 0])
    assert t == pytest.approx([-1.0, 0.0])
    assert x == pytest.approx([-5.0, 0.0, 3.0, 0.0, 0.02, 0.0])


def test_every_wall_gives_the_same_input_so_their_data_pool() -> None:
    bottom = frame([5.0, 0.6, 3.0, 0.0, 0.02, -0.01], [10.0, 0.6, 0, 0, 0, 0],
                   [4.0, 0.6, 0, 0, 0, 0])
    # The same roll along the left wall (x = 0), 90 degrees on.
    left = frame([0.6, 5.0, 0.0, 3.0, -0.01, 0.02], [0.6, 10.0, 0, 0, 0, 0],
                 [0.6, 4.0, 0, 0, 0, 0])
    assert left[1] == pytest.approx(bottom[1])
    assert left[0] == pytest.approx([0.0, 1.0])


def test_actions_go_along_the_wall_and_rows_match_single_calls() -> None:
    t, _ = frame([0.6, 5.0, 0.0, 3.0, 0.0, 0.0], [0.6, 10.0, 0, 0, 0, 0],
                 [0.6, 4.0, 0, 0, 0, 0])
    assert policy_action(t[0], t[1], 0.3, 99.0) == pytest.approx((0.0, 0.3))
    assert policy_action(0.0, 0.0, 0.3, -0.2) == (0.3, -0.2)  # no frame: as predicted
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(0.6, 1.0, 20), rng.uniform(2, 18, 20),
                              rng.normal(size=(20, 2)), rng.normal(size=(20, 2)) * 0.02])
    goals, starts = states + [0, 3, 0, 0, 0, 0], states - [0, 1, 0, 0, 0, 0]
    X, T = np.zeros((20, 6)), np.zeros((20, 2))
    wall_frame_rows(CAPS, states, goals, starts, X, T)
    for i in range(20):
        t, x = frame(states[i], goals[i], starts[i])
        assert (T[i] == t).all() and (X[i] == x).all()
