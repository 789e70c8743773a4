"""sim.lagr.env: the LagrNav-v0 Gymnasium environment (conventions; driving: test_lagr_sim)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401  (registers the environments)
from sim.lagr.env import INFO_KEYS, LagrNavEnv, command_bounds, default_max_steps


def test_registered_limit_is_the_time_cap() -> None:
    spec = gym.spec("LagrNav-v0")
    env = LagrNavEnv()
    assert spec.max_episode_steps == default_max_steps() == round(env.max_time_s * 8.0)


def test_checkers_are_silent_with_normalised_actions() -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make("LagrNav-v0", behaviour="slalom", max_time_s=3.0, normalize_actions=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


def test_stable_baselines3_checker_is_silent() -> None:
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make("LagrNav-v0", behaviour="slalom", max_time_s=3.0, normalize_actions=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3.check_env(env.unwrapped)


def test_spaces_and_normalised_commands() -> None:
    env = LagrNavEnv(behaviour="slalom", normalize_actions=True)
    obs, info = env.reset(seed=2)
    assert set(info) == set(INFO_KEYS) and not info["is_success"]
    assert obs.dtype == np.float32 and obs in env.observation_space
    assert env.observation_space.dtype == env.action_space.dtype == np.float32
    lo, hi = command_bounds(env.params)
    assert env.command([-1, -1]) == pytest.approx(tuple(lo))  # reverse, right
    assert env.command([1, 1]) == pytest.approx(tuple(hi))
    assert env.command([0, 0]) == pytest.approx(tuple((lo + hi) / 2))
    raw = LagrNavEnv(behaviour="slalom")
    assert np.allclose(raw.action_space.low, lo) and np.allclose(raw.action_space.high, hi)
    assert raw.command([0.7, -0.2]) == pytest.approx((0.7, -0.2))
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.inf, 0.0]))
    obs, _, _, _, info = env.step(np.array([1.0, 0.0]))
    assert set(info) == set(INFO_KEYS) and obs in env.observation_space


def test_finish_is_success() -> None:
    env = LagrNavEnv(behaviour="slalom")
    env.reset(seed=0)
    course = env.sim.course
    y = course.starts[0][1]
    env.sim.robot.reset((course.finish_x_m - 0.1, y, 0.0))
    for _ in range(8):  # from rest, ~0.2 m in 1 s
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
        if terminated:
            break
        assert not info["is_success"]
    assert terminated and not truncated and info["is_success"]


def test_render_rgb_array_and_human(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("pygame")
    env = LagrNavEnv(behaviour="obstacles", render_mode="rgb_array")
    env.reset(seed=1)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and max(first.shape[:2]) >= 400
    for _ in range(12):
        env.step(np.array([1.0, 0.3]))
    later = env.render()
    assert later.shape == first.shape and (later != first).any(axis=2).sum() > 100
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # a window without a display
    human = LagrNavEnv(behaviour="slalom", render_mode="human", control_hz=1e6)
    human.reset(seed=0)
    assert human._renderer.window.screen is not None
    human.close()
