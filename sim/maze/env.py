"""Gymnasium environment ``MarbleMaze-v0``: one marble-maze game with the paper's rules.

Observation (float32): [mx_cm, my_cm, vx_cm_s, vy_cm_s, bx_rad, by_rad], bounded by the loaded
board's field, 200 cm/s and the tilt limit. Action (float32): tilt rates [dbx_rad_s, dby_rad_s]
within the actuator's limit, or with ``normalize_actions=True`` the same as fractions of it in
[-1, 1]. Reward per step is the DIRECT baseline's: 10 x cm travelled along the path toward the
goal - 1, and -1000 for a fall into a hole (the marble is then moved forward with the 10 s
penalty, as in the paper's simulations). The episode terminates at the goal
(``info["is_success"]``) and is truncated at the rules' game-time cap.

``reset(seed=...)`` starts the marble within ``start_noise_cm`` (the teacher's 0.3 cm) of the
board's start, as the teacher's games vary theirs; ``random_start=False`` or
``reset(options={"fixed_start": True})`` starts at the board's start exactly;
``reset(options={"board": path})`` loads another board (its own bounds). The compiled engine
is the default (``engine="pymunk"`` selects the pymunk scene: the same algorithm, several
times slower; ``make bench``).
``render_mode``: "rgb_array" (frames drawn by ``sim.maze.render``, with pygame off-screen) or
"human" (a pygame window); pygame is optional, needed only to render.
Many lanes at once: ``sim.maze.vector_env.MarbleMazeVectorEnv``.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.viewer import Renderer, warn_no_mode

from .board import Board
from .game import RuleParams
from .lanes import INFO_KEYS as INFO_KEYS
from .lanes import GameLanes, info_of, make_lanes, start_states, zero_info
from .physics import PhysicsParams
from .progress import ProgressField
from .teacher import TeacherParams

DEFAULT_BOARD = Path(__file__).resolve().parents[2] / "configs" / "mazes" / "labyrinth.yaml"
Engine = Literal["compiled", "pymunk"]
RENDER_PX_PER_CM = 16.0  # frames of 480 x 410 pixels on the labyrinth


def board_path(board: str | Path) -> Path:
    """A board file: relative to the current directory, else to the repository (as configs'
    paths are), so a stored env spec (a Minari dataset's) works from anywhere."""
    path = Path(board)
    in_repo = DEFAULT_BOARD.parents[2] / path
    return in_repo if not path.is_absolute() and not path.exists() and in_repo.exists() else path


@lru_cache(maxsize=16)
def _board_and_field(path: str, mtime_ns: int, size: int) -> tuple[Board, ProgressField]:
    return (board := Board.load(path)), ProgressField(board)


def board_and_field(board: str | Path) -> tuple[Board, ProgressField]:
    """A board file loaded and its progress field, once per file version (building them takes
    a fifth of a second; envs made by the dozen, as a synchronous vector env makes them, share
    them: both are only read)."""
    path = board_path(board)
    try:
        st = path.stat()
    except OSError:
        Board.load(path)  # raises the board's own one-line error
        raise
    return _board_and_field(str(path.resolve()), st.st_mtime_ns, st.st_size)


def env_params(physics: PhysicsParams | dict | None, rules: RuleParams | dict | None,
               engine: Engine | None) -> tuple[PhysicsParams, RuleParams]:
    """The physics (on *engine*: by default the compiled one, unless *physics* names one) and
    rules of an env; dicts are validated (so ``gym.make`` kwargs can be plain JSON)."""
    if physics is None:
        physics = PhysicsParams(engine=engine or "compiled")
    else:
        physics = PhysicsParams.model_validate(physics) if isinstance(physics, dict) else physics
        if engine is not None:
            physics = physics.model_copy(update={"engine": engine})
    rules = RuleParams.model_validate(rules) if isinstance(rules, dict) else rules
    return physics, rules or RuleParams()


def default_max_steps(physics: PhysicsParams | None = None, rules: RuleParams | None = None
                      ) -> int:
    """Control steps in the rules' game-time cap: the registered ``max_episode_steps``."""
    physics, rules = physics or PhysicsParams(), rules or RuleParams()
    return int(round(rules.max_game_s * physics.control_hz))


def action_space(physics: PhysicsParams, normalize: bool) -> spaces.Box:
    """Tilt rates in rad/s within the actuator's limit, or fractions of it in [-1, 1]."""
    r = 1.0 if normalize else physics.max_tilt_rate_rad_s
    return spaces.Box(-r, r, shape=(2,), dtype=np.float32)


def action_scale(physics: PhysicsParams, normalize: bool) -> np.ndarray:
    """Rad/s per unit of action (2,)."""
    return np.full(2, physics.max_tilt_rate_rad_s if normalize else 1.0)


def observation_space(bounds: np.ndarray) -> spaces.Box:
    return spaces.Box(low=bounds[0].astype(np.float32), high=bounds[1].astype(np.float32),
                      dtype=np.float32)


class Frames:
    """Pictures of one board's games: ``sim.maze.render`` on an off-screen pygame surface (the
    board drawn once)."""

    def __init__(self, board: Board, path: np.ndarray, max_tilt_rad: float) -> None:
        from sim.viewer import require_pygame

        pg = require_pygame()
        from .render import BoardView, draw_board

        self.board, self.max_tilt = board, max_tilt_rad
        self.view = BoardView.of(board, RENDER_PX_PER_CM)
        self.background = pg.Surface(self.view.window_px)
        draw_board(self.background, board, self.view, path)
        self.surface = pg.Surface(self.view.window_px)

    def draw(self, state: np.ndarray):
        """The surface with the marble and tilt of *state* (overwritten by the next call)."""
        from .render import draw_scene

        draw_scene(self.surface, self.board, self.view, state, background=self.background,
                   max_tilt_rad=self.max_tilt)
        return self.surface


class MarbleMazeEnv(gym.Env):
    """A single Labyrinth game (module docstring)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 60}

    def __init__(self, board: str | Path = DEFAULT_BOARD,
                 physics: PhysicsParams | dict | None = None,
                 rules: RuleParams | dict | None = None, *, engine: Engine | None = None,
                 random_start: bool = True, start_noise_cm: float | None = None,
                 normalize_actions: bool = False, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: {render_mode!r} is not one of "
                             f"{self.metadata['render_modes']}")
        self._physics, self._rules = env_params(physics, rules, engine)
        self.render_mode = render_mode
        self.random_start = random_start
        self.start_noise_cm = (TeacherParams().start_noise_cm if start_noise_cm is None
                               else float(start_noise_cm))
        self.normalize_actions = normalize_actions
        self.metadata = {**self.metadata, "render_fps": self._physics.control_hz}
        self.action_space = action_space(self._physics, normalize_actions)
        self._painter = self._renderer = None
        self._load(board)

    def _load(self, board: str | Path | Board) -> None:
        self.board, field = (board, None) if isinstance(board, Board) else board_and_field(board)
        self.games: GameLanes = make_lanes(self.board, 1, self._physics, self._rules, field)
        self.games.scale[:] = action_scale(self._physics, self.normalize_actions)
        self.observation_space = observation_space(self.games.bounds)
        self._painter = None

    @property
    def engine(self) -> str:
        return self.games.engine

    def state(self) -> np.ndarray:
        """The marble's true state (6,) float64: position, velocity, tilt."""
        return self.games.state()[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "board" in options:
            self._load(options["board"])
        fixed = options.get("fixed_start", not self.random_start)
        start = start_states(self.board, None if fixed else self.np_random, 1,
                             self.start_noise_cm)
        self.games.place(np.zeros(1, dtype=np.int64), start)
        if self.render_mode == "human":
            self.render()
        # The reset's info has the step's keys (Minari's collectors want them alike).
        return self.games.obs[0].copy(), zero_info()

    def step(self, action):
        self.games.actions[0] = action
        if not self.games.step():
            raise ValueError(f"action {action!r} is not finite")
        out = self.games.out
        if self.render_mode == "human":
            self.render()
        return (self.games.obs[0].copy(), float(out.reward[0]), bool(out.terminated[0] > 0),
                bool(out.truncated[0] > 0), info_of(out, 0))

    def render(self):
        if self.render_mode is None:
            return warn_no_mode()
        if self._painter is None:
            self._painter = Frames(self.board, self.games.path, self._physics.max_tilt_rad)
        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, "MarbleMaze-v0",
                                      self.metadata["render_fps"])
        return self._renderer.output(self._painter.draw(self.state()))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
