"""sim.maze.env: the MarbleMaze-v0 Gymnasium environment."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401  (registers the environments)
from sim.maze.board import Board
from sim.maze.env import DEFAULT_BOARD, MarbleMazeEnv

BOARDS = Path(__file__).resolve().parents[2] / "configs" / "mazes"


def test_import_registers_env() -> None:
    assert "MarbleMaze-v0" in gym.envs.registry
    env = gym.make("MarbleMaze-v0")
    try:
        assert isinstance(env.unwrapped, MarbleMazeEnv)
        assert Path(env.unwrapped.board.source) == DEFAULT_BOARD
        assert env.unwrapped.board.spec.name == "labyrinth"
    finally:
        env.close()


def test_env_checker_passes() -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make("MarbleMaze-v0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any other warning fails the check
        warnings.filterwarnings("ignore", message=".*symmetric and normalized.*",
                                category=UserWarning)
        check_env(env.unwrapped)
    env.close()


def test_observation_layout_and_units() -> None:
    env = MarbleMazeEnv()
    board = env.board
    obs, info = env.reset(seed=0)
    assert info == {}
    assert obs.shape == (6,) and obs.dtype == np.float64
    assert np.array_equal(obs, [*board.start, 0.0, 0.0, 0.0, 0.0])  # cm, cm/s, rad
    assert np.array_equal(env.observation_space.high[:2], board.spec.size_cm)
    assert env.observation_space.high[4] == pytest.approx(0.14)
    assert env.action_space.shape == (2,)
    assert env.action_space.high[0] == pytest.approx(2.0)  # rad/s

    dt = env.games.dt
    obs, _, terminated, truncated, info = env.step(np.array([1.2, -0.6]))
    assert not terminated and not truncated
    assert obs[4:6] == pytest.approx([1.2 * dt, -0.6 * dt])  # tilt in rad after one step
    for _ in range(20):
        obs, *_ = env.step(np.zeros(2))
    # Tilted +x / -y: the marble rolls right and down (cm/s), position in cm.
    assert obs[2] > 0 and obs[3] < 0
    assert obs[0] > board.start[0] and obs[1] < board.start[1]
    assert np.array_equal(obs, env.games.state()[0])
    assert set(info) == {"game_time_s", "falls", "contact", "fell", "stalled"}
    assert info["game_time_s"] == pytest.approx(dt)


def test_reset_switches_board() -> None:
    env = MarbleMazeEnv()
    easy_file = BOARDS / "easy.yaml"
    easy = Board.load(easy_file)
    obs, _ = env.reset(options={"board": str(easy_file)})
    assert env.board.spec.name == "easy"
    assert np.array_equal(obs[:2], easy.start) and not np.array_equal(obs[:2], [2.0, 21.5])
    assert np.array_equal(obs[2:], np.zeros(4))
    obs, _ = env.reset()  # board stays
    assert env.board.spec.name == "easy" and np.array_equal(obs[:2], easy.start)
    obs, _ = env.reset(options={"board": DEFAULT_BOARD})
    assert env.board.spec.name == "labyrinth" and np.array_equal(obs[:2], [2.0, 21.5])


def test_reward_is_progress_minus_one() -> None:
    env = MarbleMazeEnv()
    env.reset(seed=0)
    field = env.games.field
    rng = np.random.default_rng(0)
    seen_positive = False
    for _ in range(60):
        before = env.games.physics.pos[0].copy()
        _, reward, _, _, info = env.step(rng.uniform(-0.5, 1.0, 2))
        assert not info["fell"]
        after = env.games.physics.pos[0]
        expected = 10.0 * float(field(before) - field(after)) - 1.0
        assert reward == pytest.approx(expected, abs=1e-9)
        seen_positive |= reward > 0
    assert seen_positive  # moved toward the goal at more than 0.1 cm per step


def test_fall_reward() -> None:
    env = MarbleMazeEnv()
    env.reset(seed=0)
    hole = env.board.holes[0]
    env.games.physics.set_lanes(np.array([0]), hole + (-1.0, 0.0), vel=np.array([30.0, 0.0]))
    obs, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert reward == -1000.0
    assert info["fell"] and info["falls"] == 1
    assert info["game_time_s"] == pytest.approx(env.games.dt + 10.0)
    assert not terminated and not truncated
    assert env.board.hole_index(obs[None, :2])[0] == -1  # moved forward off the hole
