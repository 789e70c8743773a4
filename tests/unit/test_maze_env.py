"""sim.maze.env and sim.maze.vector_env: the MarbleMaze-v0 Gymnasium environments."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401  (registers the environments)
from sim.maze.board import Board
from sim.maze.env import DEFAULT_BOARD, INFO_KEYS, MarbleMazeEnv, default_max_steps
from sim.maze.game import RuleParams
from sim.maze.lanes import make_lanes, step_lanes
from sim.maze.physics import PhysicsParams
from sim.maze.teacher import TeacherParams, play_game
from sim.maze.vector_env import MarbleMazeVectorEnv

BOARDS = Path(__file__).resolve().parents[2] / "configs" / "mazes"


@pytest.fixture(scope="module")
def env() -> MarbleMazeEnv:
    return MarbleMazeEnv()


def test_registered_with_limit_and_vector_entry() -> None:
    spec = gym.spec("MarbleMaze-v0")
    assert spec.max_episode_steps == default_max_steps()  # the rules' cap in control steps
    e = gym.make("MarbleMaze-v0")
    assert isinstance(e.unwrapped, MarbleMazeEnv) and e.unwrapped.engine == "compiled"
    assert Path(e.unwrapped.board.source) == DEFAULT_BOARD
    v = gym.make_vec("MarbleMaze-v0", num_envs=3)
    assert isinstance(v.unwrapped, MarbleMazeVectorEnv) and v.num_envs == 3
    assert v.unwrapped.max_episode_steps == spec.max_episode_steps
    assert gym.make("MarbleMaze-v0", engine="pymunk").unwrapped.engine == "pymunk"


def test_checkers_are_silent_with_normalised_actions() -> None:
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails
        # Through make: the checker renders every mode of an env that has a spec.
        check_env(gym.make("MarbleMaze-v0", normalize_actions=True,
                           render_mode="rgb_array").unwrapped,
                  skip_render_check=not _has_pygame())
    with pytest.warns(UserWarning, match="symmetric and normalized"):  # rad/s: not [-1, 1]
        check_env(gym.make("MarbleMaze-v0").unwrapped)


def test_stable_baselines3_checker_is_silent() -> None:
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3.check_env(MarbleMazeEnv(normalize_actions=True))


def test_spaces_units_and_tilt(env: MarbleMazeEnv) -> None:
    board = env.board
    obs, info = env.reset(seed=0, options={"fixed_start": True})
    assert set(info) == set(INFO_KEYS) and not info["is_success"]
    assert obs.dtype == np.float32 and obs in env.observation_space
    assert env.observation_space.dtype == env.action_space.dtype == np.float32
    assert np.array_equal(obs, np.float32([*board.start, 0, 0, 0, 0]))  # cm, cm/s, rad
    assert np.array_equal(env.observation_space.high[:2], board.spec.size_cm)
    assert env.observation_space.high[4] == pytest.approx(0.14)
    assert env.action_space.high[0] == pytest.approx(2.0)  # rad/s
    dt = env.games.dt
    obs, _, terminated, truncated, info = env.step(np.array([1.2, -0.6]))
    assert not terminated and not truncated
    assert obs[4:6] == pytest.approx([1.2 * dt, -0.6 * dt])  # tilt in rad after one step
    for _ in range(20):
        obs, *_ = env.step(np.zeros(2))
    # Tilted +x / -y: the marble rolls right and down (cm/s), position in cm.
    assert obs[2] > 0 and obs[3] < 0 and obs[0] > board.start[0] and obs[1] < board.start[1]
    assert np.array_equal(obs, env.state().astype(np.float32))
    assert set(info) == set(INFO_KEYS) and info["game_time_s"] == pytest.approx(dt)
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.nan, 0.0]))


def test_normalised_actions_scale_to_the_rate_limit() -> None:
    raw, norm = MarbleMazeEnv(), MarbleMazeEnv(normalize_actions=True)
    assert np.array_equal(norm.action_space.low, [-1, -1]) and norm.action_space.high[0] == 1
    a, b = raw.reset(seed=3)[0], norm.reset(seed=3)[0]
    assert np.array_equal(a, b)
    for _ in range(5):
        a = raw.step(np.array([1.0, -0.5]))[0]
        b = norm.step(np.array([0.5, -0.25]))[0]  # halves of the 2 rad/s limit
    assert np.array_equal(a, b)


def test_reset_seed_draws_the_teachers_start(env: MarbleMazeEnv) -> None:
    board = env.board
    starts = [env.reset(seed=s)[0][:2] for s in range(6)]
    assert np.array_equal(env.reset(seed=4)[0][:2], starts[4])  # same seed, same start
    assert len({tuple(s) for s in starts}) == 6
    noise = TeacherParams().start_noise_cm
    assert all(np.linalg.norm(s - board.start) <= noise + 1e-5 for s in starts)
    # The very start the teacher's game of the same seed begins from.
    game = play_game(board, TeacherParams(), np.random.default_rng(4), max_steps=1)
    assert starts[4] == pytest.approx(game["steps"][0, 1:3], abs=1e-5)
    fixed = env.reset(seed=4, options={"fixed_start": True})[0][:2]
    assert np.array_equal(fixed, np.float32(board.start))
    assert np.array_equal(MarbleMazeEnv(random_start=False).reset(seed=4)[0][:2], fixed)


def test_bounds_come_from_the_loaded_board(tmp_path: Path) -> None:
    wide = tmp_path / "wide.yaml"
    wide.write_text("name: wide\nsize_cm: [40.0, 30.0]\nholes: [[20.0, 15.0]]\n"
                    "start: [36.0, 27.0]\ngoal: {center: [3.0, 3.0], radius: 1.5}\n")
    env = MarbleMazeEnv()
    obs, _ = env.reset(options={"board": str(wide), "fixed_start": True})
    assert env.board.spec.name == "wide"
    assert np.array_equal(env.observation_space.high[:2], [40.0, 30.0])
    assert np.array_equal(obs[:2], [36.0, 27.0]) and obs in env.observation_space  # not 28 x 23.5
    env.step(np.zeros(2))
    obs, _ = env.reset(options={"board": DEFAULT_BOARD})
    assert env.board.spec.name == "labyrinth" and env.observation_space.high[0] == 28.0


@pytest.mark.parametrize("engine", ["compiled", "pymunk"])
def test_reward_is_progress_minus_one(engine: str) -> None:
    env = MarbleMazeEnv(engine=engine)
    env.reset(seed=0)
    field = env.games.field
    rng = np.random.default_rng(0)
    seen_positive = False
    for _ in range(60):
        before = env.state()[0:2]
        _, reward, _, _, info = env.step(rng.uniform(-0.5, 1.0, 2))
        assert not info["fell"]
        expected = 10.0 * float(field(before) - field(env.state()[0:2])) - 1.0
        assert reward == pytest.approx(expected, abs=1e-9)
        seen_positive |= reward > 0
    assert seen_positive  # moved toward the goal at more than 0.1 cm per step


@pytest.mark.parametrize("engine", ["compiled", "pymunk"])
def test_fall_and_goal(engine: str) -> None:
    env = MarbleMazeEnv(engine=engine)
    env.reset(seed=0)
    lane = np.zeros(1, dtype=np.int64)
    env.games.place(lane, np.array([[*(env.board.holes[0] + (-1.0, 0.0)), 30.0, 0, 0, 0]]))
    obs, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert reward == -1000.0 and info["fell"] and info["falls"] == 1
    assert info["game_time_s"] == pytest.approx(env.games.dt + 10.0)
    assert not terminated and not truncated and not info["is_success"]
    assert env.board.hole_index(obs[None, :2])[0] == -1  # moved forward off the hole
    goal, r = env.board.goal_center, env.board.spec.goal.radius
    env.games.place(lane, np.array([[goal[0], goal[1] + r + 0.1, 0.0, -20.0, 0, 0]]))
    obs, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert terminated and not truncated and info["is_success"]


def test_bound_call_equals_the_dispatcher() -> None:
    """The env steps through the compiled entry point (lanes.bound_call); the plain numba call
    gives the same lanes, bit for bit."""
    board, p = Board.load(DEFAULT_BOARD), PhysicsParams(engine="compiled")
    fast, plain = make_lanes(board, 4, p, RuleParams()), make_lanes(board, 4, p, RuleParams())
    rng = np.random.default_rng(1)
    for _ in range(200):
        fast.actions[:] = plain.actions[:] = rng.normal(0, 0.8, (4, 2))
        assert fast.step()
        assert step_lanes(plain.states, plain.cs, plain.rec, plain.actions, plain.scale,
                          plain.ga, plain.bounds, plain.obs, plain.out)
    assert np.array_equal(fast.state(), plain.state()) and np.array_equal(fast.out, plain.out)
    assert fast.state()[:, 0].std() > 0.5  # the lanes went their own ways


def test_vector_lanes_are_single_envs() -> None:
    vec = MarbleMazeVectorEnv(4, random_start=False)
    single = MarbleMazeEnv(random_start=False)
    obs, info = vec.reset(seed=0)
    assert obs.shape == (4, 6) and obs.dtype == np.float32 and set(info) == set(INFO_KEYS)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, (40, 4, 2))
    single.reset()
    for a in actions:
        vo, vr, *_ = vec.step(a)
        so, sr, *_ = single.step(a[2])
    assert np.array_equal(vo[2], so) and vr[2] == sr  # lane 2 is the single env fed its actions
    assert vo[:, 0].std() > 0.1
    starts = MarbleMazeVectorEnv(5).reset(seed=1)[0][:, :2]
    assert len({tuple(s) for s in starts}) == 5  # every lane draws its own start
    assert np.array_equal(MarbleMazeVectorEnv(5).reset(seed=1)[0][:, :2], starts)


def test_vector_autoreset_next_step_and_limit() -> None:
    vec = MarbleMazeVectorEnv(3, max_episode_steps=5, random_start=False)
    vec.reset(seed=0)
    goal, r = vec.board.goal_center, vec.board.spec.goal.radius
    vec.games.place(np.array([1]), np.array([[goal[0], goal[1] + r + 0.1, 0.0, -20.0, 0, 0]]))
    _, reward, terminated, truncated, info = vec.step(np.zeros((3, 2)))
    assert list(terminated) == [False, True, False] and info["is_success"][1]
    obs, reward, terminated, truncated, _ = vec.step(np.ones((3, 2)))
    assert np.array_equal(obs[1], np.float32([*vec.board.start, 0, 0, 0, 0]))  # its new game
    assert reward[1] == 0.0 and not terminated[1] and not truncated[1]
    for _ in range(3):
        _, _, terminated, truncated, _ = vec.step(np.zeros((3, 2)))
    assert list(truncated) == [True, False, True] and not terminated.any()  # 5 steps; lane 1: 4
    obs, reward, *_ = vec.step(np.zeros((3, 2)))
    assert reward[0] == reward[2] == 0.0 and np.array_equal(obs[0], obs[2])


def _has_pygame() -> bool:
    try:
        import pygame  # noqa: F401
    except ImportError:
        return False
    return True


def test_render_rgb_array_and_human(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("pygame")
    env = MarbleMazeEnv(render_mode="rgb_array")
    env.reset(seed=0, options={"fixed_start": True})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] > 300 and frame.shape[1] > 300
    for _ in range(30):
        env.step(np.array([2.0, -2.0]))
    moved = env.render()
    assert moved.shape == frame.shape and (moved != frame).any(axis=2).sum() > 50
    vec = MarbleMazeVectorEnv(2, render_mode="rgb_array")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and frames[0].shape == frame.shape
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # a window without a display
    human = MarbleMazeEnv(render_mode="human")
    human.metadata["render_fps"] = 1e6  # no waiting between frames
    human.reset(seed=0)
    human.step(np.zeros(2))
    assert human._renderer.window.screen is not None
    human.close()
    with pytest.raises(ValueError, match="render_mode"):
        MarbleMazeEnv(render_mode="ascii")
