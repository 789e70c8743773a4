"""``MarbleMaze-v0`` as a Gymnasium vector env: many games stepped by one compiled call.

``gym.make_vec("MarbleMaze-v0", num_envs=256)`` builds this (the registered
``vector_entry_point``); it takes the single env's keyword arguments. Every lane is a
``MarbleMazeEnv`` game with the same spaces, reward, starts and infos, but all lanes step
together in ``sim.maze.lanes`` (one numba call on the compiled engine), which is what makes a
lane-step cost about a microsecond. Autoreset follows Gymnasium's default (``NEXT_STEP``): the
step after a lane's episode ended starts its next game (that step's action is ignored, its
reward is 0 and it is neither terminated nor truncated). ``max_episode_steps`` (by default the
registered one, when made by ``make_vec``) truncates a lane after that many steps.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .env import (
    DEFAULT_BOARD,
    Engine,
    Frames,
    action_scale,
    action_space,
    board_and_field,
    env_params,
    observation_space,
)
from .game import RuleParams
from .lanes import clear_outcome, infos, make_lanes, start_states
from .physics import PhysicsParams
from .teacher import TeacherParams


class MarbleMazeVectorEnv(VectorEnv):
    """*num_envs* lanes of ``MarbleMaze-v0`` on one board (module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 60,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 16, board: str | Path = DEFAULT_BOARD,
                 physics: PhysicsParams | dict | None = None,
                 rules: RuleParams | dict | None = None, *, engine: Engine | None = None,
                 random_start: bool = True, start_noise_cm: float | None = None,
                 normalize_actions: bool = False, max_episode_steps: int | None = None,
                 render_mode: str | None = None) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs: {num_envs} is not a positive number of lanes")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: {render_mode!r} is not one of "
                             f"{self.metadata['render_modes']}")
        self.num_envs = num_envs
        self._physics, self._rules = env_params(physics, rules, engine)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self._physics.control_hz}
        self.random_start = random_start
        self.start_noise_cm = (TeacherParams().start_noise_cm if start_noise_cm is None
                               else float(start_noise_cm))
        self.max_episode_steps = max_episode_steps
        self.board, field = board_and_field(board)
        self.games = make_lanes(self.board, num_envs, self._physics, self._rules, field)
        self.single_observation_space = observation_space(self.games.bounds)
        self.single_action_space = action_space(self._physics, normalize_actions)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.games.scale[:] = action_scale(self._physics, normalize_actions)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._fixed = not random_start
        self._painter = None

    @property
    def engine(self) -> str:
        return self.games.engine

    def _place(self, which: np.ndarray) -> None:
        rng = None if self._fixed else self.np_random
        self.games.place(which, start_states(self.board, rng, len(which), self.start_noise_cm))
        self._steps[which] = 0

    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None):
        """New games in every lane (or those of ``options["reset_mask"]``); *seed*: one int
        seeds the vector's generator (the lanes' starts come from it)."""
        if seed is not None:
            if not isinstance(seed, int | np.integer):
                raise TypeError(f"seed: expected one int for the vector's generator, got {seed!r}")
            self._np_random, self._np_random_seed = seeding.np_random(int(seed))
        options = dict(options or {})
        self._fixed = options.get("fixed_start", not self.random_start)
        mask = options.get("reset_mask")
        which = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        self._place(which)
        self._autoreset[which] = False
        clear_outcome(self.games.out, which)  # the reset lanes' infos: zero, False
        return self.games.obs.copy(), infos(self.games.out)

    def step(self, actions):
        self.games.actions[:] = actions
        if not self.games.step():
            raise ValueError("actions: not all finite")
        self._steps += 1
        out = self.games.out
        restart = np.flatnonzero(self._autoreset)
        if len(restart):  # ended last step: a new game instead of this step
            self._place(restart)
            clear_outcome(out, restart)
        terminated = out.terminated > 0
        truncated = out.truncated > 0
        if self.max_episode_steps is not None:
            truncated |= (self._steps >= self.max_episode_steps) & ~terminated
        self._autoreset = terminated | truncated
        return (self.games.obs.copy(), out.reward.copy(), terminated, truncated,
                infos(self.games.out))

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One frame per lane (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        from sim.viewer import to_rgb

        if self._painter is None:
            self._painter = Frames(self.board, self.games.path, self._physics.max_tilt_rad)
        return tuple(to_rgb(self._painter.draw(state)) for state in self.games.state())
