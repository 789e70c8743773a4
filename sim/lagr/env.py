"""Gymnasium environment ``LagrNav-v0``: the LAGR robot on a freshly generated course.

Observation: the learner's range rays (m) followed by the goal heading (rad, left positive).
Action: [v_m_s, w_rad_s], held for one control period (8 Hz by default). Reward: metres of
progress toward the goal minus ``bump_penalty`` per control step with the bumper pressed. The
episode terminates at the finish and is truncated at ``max_time_s`` or on leaving the map.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .sim import LagrSim, SimParams
from .world import Worlds, make_course


class LagrNavEnv(gym.Env):
    """One run from a random start of a new course of *behaviour* each episode."""

    metadata = {"render_modes": []}

    def __init__(self, behaviour: str = "obstacles", worlds: Worlds | None = None,
                 params: SimParams | None = None, control_hz: float = 8.0,
                 max_time_s: float = 120.0, bump_penalty: float = 1.0) -> None:
        self.behaviour, self.worlds = behaviour, worlds or Worlds()
        self.params = params or SimParams()
        self.max_time_s, self.bump_penalty = max_time_s, bump_penalty
        self.ticks = max(int(round(self.params.robot.physics_hz / control_hz)), 1)
        n, r = self.params.rays.n_rays, self.params.rays.max_range_m
        self.observation_space = spaces.Box(
            low=np.append(np.zeros(n), -np.pi), high=np.append(np.full(n, r), np.pi),
            dtype=np.float64)
        rp = self.params.robot
        self.action_space = spaces.Box(np.array([-rp.max_reverse_m_s, -rp.max_w_rad_s]),
                                       np.array([rp.max_v_m_s, rp.max_w_rad_s]),
                                       dtype=np.float64)
        self.sim: LagrSim | None = None

    def _obs(self) -> np.ndarray:
        assert self.sim is not None
        return np.append(self.sim.ranges(), self.sim.goal_heading())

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
        return self._obs(), {"time_s": 0.0}

    def step(self, action):
        assert self.sim is not None, "call reset() first"
        v, w = (float(a) for a in np.asarray(action, dtype=float).reshape(2))
        bumped = self.sim.advance(v, w, self.ticks)
        dist = self._goal_distance()
        reward = self._dist - dist - (self.bump_penalty if bumped else 0.0)
        self._dist = dist
        terminated = self.sim.finished()
        truncated = (not terminated) and (self.sim.time_s >= self.max_time_s
                                          or self.sim.out_of_bounds())
        info = {"time_s": self.sim.time_s, "bumped": bumped}
        return self._obs(), float(reward), terminated, truncated, info
