"""Gymnasium environment ``LagrNav-v0``: the LAGR robot on a freshly generated course.

Observation (float32): the learner's range rays (m, 0 to their range) followed by the goal
heading (rad, left positive, within +-pi). Action (float32): [v_m_s, w_rad_s] within the
robot's limits (reverse to top speed, +- the turn rate), held for one control period (8 Hz by
default); with ``normalize_actions=True`` the same range as [-1, 1] per component (-1 the lower
limit, 1 the upper). Reward: metres of progress toward the goal minus ``bump_penalty`` per
control step with the bumper pressed. The episode terminates at the finish
(``info["is_success"]``) and is truncated at ``max_time_s`` or on leaving the map.
``reset(seed=...)`` draws a new course of *behaviour* and one of its starts.
``render_mode``: "rgb_array" (``sim.lagr.render``, pygame off-screen) or "human" (a window).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.viewer import Renderer, require_pygame, warn_no_mode

from .sim import LagrSim, SimParams
from .world import Worlds, make_course

INFO_KEYS = ("time_s", "bumped", "is_success")


def command_bounds(params: SimParams) -> tuple[np.ndarray, np.ndarray]:
    """The robot's command limits: (low, high) of [v_m_s, w_rad_s]."""
    rp = params.robot
    return (np.array([-rp.max_reverse_m_s, -rp.max_w_rad_s]),
            np.array([rp.max_v_m_s, rp.max_w_rad_s]))


def default_max_steps(control_hz: float = 8.0, max_time_s: float = 120.0) -> int:
    """Control steps in the time cap: the registered ``max_episode_steps``."""
    return int(round(max_time_s * control_hz))


class LagrNavEnv(gym.Env):
    """One run from a random start of a new course of *behaviour* each episode."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 8}

    def __init__(self, behaviour: str = "obstacles", worlds: Worlds | dict | None = None,
                 params: SimParams | dict | None = None, control_hz: float = 8.0,
                 max_time_s: float = 120.0, bump_penalty: float = 1.0, *,
                 normalize_actions: bool = False, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: {render_mode!r} is not one of "
                             f"{self.metadata['render_modes']}")
        self.behaviour = behaviour
        # dicts too, so that gym.make's keyword arguments can be plain JSON (a Minari spec)
        self.worlds = Worlds.model_validate(worlds) if isinstance(worlds, dict) else (
            worlds or Worlds())
        self.params = SimParams.model_validate(params) if isinstance(params, dict) else (
            params or SimParams())
        self.max_time_s, self.bump_penalty = max_time_s, bump_penalty
        self.ticks = max(int(round(self.params.robot.physics_hz / control_hz)), 1)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": control_hz}
        n, r = self.params.rays.n_rays, self.params.rays.max_range_m
        self.observation_space = spaces.Box(
            low=np.append(np.zeros(n), -np.pi).astype(np.float32),
            high=np.append(np.full(n, r), np.pi).astype(np.float32), dtype=np.float32)
        self._lo, self._hi = command_bounds(self.params)
        self.normalize_actions = normalize_actions
        if normalize_actions:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(self._lo.astype(np.float32),
                                           self._hi.astype(np.float32), dtype=np.float32)
        self.sim: LagrSim | None = None
        self._painter = self._renderer = None

    def command(self, action) -> tuple[float, float]:
        """The (v, w) an action asks for: itself, or with normalised actions the point of the
        limits' range it names (clipped by the robot, as any command)."""
        a = np.asarray(action, dtype=float).reshape(2)
        if not np.isfinite(a).all():
            raise ValueError(f"action {action!r} is not finite")
        if self.normalize_actions:
            a = self._lo + (a + 1.0) * 0.5 * (self._hi - self._lo)
        return float(a[0]), float(a[1])

    def _obs(self) -> np.ndarray:
        assert self.sim is not None
        obs = np.append(self.sim.ranges(), self.sim.goal_heading())
        return np.clip(obs, self.observation_space.low, self.observation_space.high).astype(
            np.float32)

    def _goal_distance(self) -> float:
        assert self.sim is not None
        x, y, _ = self.sim.robot.pose
        return float(np.hypot(self.sim.course.goal[0] - x, self.sim.course.goal[1] - y))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        course = make_course(self.behaviour, self.worlds, self.np_random)
        self.sim = LagrSim(course, self.params, self.np_random)
        start = course.starts[int(self.np_random.integers(len(course.starts)))]
        self.sim.reset(start)
        self._dist = self._goal_distance()
        self._painter = None
        if self.render_mode == "human":
            self.render()
        return self._obs(), {"time_s": 0.0, "bumped": False, "is_success": False}

    def step(self, action):
        assert self.sim is not None, "call reset() first"
        v, w = self.command(action)
        bumped = self.sim.advance(v, w, self.ticks)
        dist = self._goal_distance()
        reward = self._dist - dist - (self.bump_penalty if bumped else 0.0)
        self._dist = dist
        terminated = self.sim.finished()
        truncated = (not terminated) and (self.sim.time_s >= self.max_time_s
                                          or self.sim.out_of_bounds())
        info = {"time_s": self.sim.time_s, "bumped": bumped, "is_success": terminated}
        if self.render_mode == "human":
            self.render()
        return self._obs(), float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            return warn_no_mode()
        if self.sim is None:
            raise RuntimeError("call reset() before render()")
        require_pygame()
        from .render import CoursePainter

        if self._painter is None:
            self._painter = CoursePainter(self.sim)
        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, "LagrNav-v0", self.metadata["render_fps"])
        return self._renderer.output(self._painter.draw(self.sim))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
