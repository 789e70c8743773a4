"""The Gymnasium envs' games: lanes of marble-maze games, stepped and scored in one call.

``MarbleMazeEnv`` (one lane) and ``MarbleMazeVectorEnv`` (many) drive these. Why not
``MazeGames`` alone: on the compiled engine its step costs ~30 us from Python (array copies,
two numba calls, a result object) around ~1 us of physics, and a single env stepping through
it ran at only 3x the pymunk env. Here one numba call steps every lane with the compiled
engine's own functions (``compiled.lane_step``, ``lane_hole``, ``kernels.rules_step``: what
``compiled.game_step`` runs, plus the wall contact it drops),
scores it (the env's reward, ``step_reward``) and writes the float32 observations.
The pymunk engine cannot run inside numba: ``PymunkLanes`` steps ``MazeGames`` and scores its
lanes with the same ``write_outcome``. Both share one interface (``GameLanes``).

A lane's game starts wherever it is put (``place``): the record's distance to the goal is taken
there, so the first step's reward is the progress from that start.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)

from .board import Board
from .compiled import Contacts, GameArrays, game_arrays, lane_hole, lane_step, new_contacts
from .game import MazeGames, RuleParams
from .kernels import GameRecord, field_at, new_game, new_record, rules_step
from .physics import PhysicsParams
from .progress import ProgressField

# The reward per step: the DIRECT baseline's (10 x cm travelled along the path toward the goal
# - 1), and -1000 for a fall into a hole.
PROGRESS_REWARD, STEP_COST, FALL_REWARD = 10.0, 1.0, -1000.0
MAX_SPEED_CM_S = 200.0  # the observation space's speed bound (the teacher stays below 30)

_FAR = 1 << 30  # contact age of a wall never touched (no cached impulse, as new_contacts)


class Outcome(NamedTuple):
    """A step's outcome, per lane (n,) float arrays (``write_outcome``); flags are 1.0 or 0.0."""

    reward: np.ndarray
    terminated: np.ndarray  # at the goal
    truncated: np.ndarray  # at the rules' time cap
    fell: np.ndarray
    stalled: np.ndarray
    contact: np.ndarray
    game_time_s: np.ndarray  # the game record's time, penalties included
    falls: np.ndarray
    progress: np.ndarray  # cm along the path toward the goal


def new_outcome(n: int) -> Outcome:
    """Zero outcomes for n lanes."""
    return Outcome(**{f: np.zeros(n) for f in Outcome._fields})


def clear_outcome(out: Outcome, which: np.ndarray) -> None:
    """Lanes *which* back to zero outcomes (their infos: zero, False)."""
    for column in out:
        column[which] = 0.0


@njit(cache=True, inline="always")
def step_reward(progress: float, fell: bool) -> float:
    """The env's reward for one step (module constants)."""
    return FALL_REWARD if fell else PROGRESS_REWARD * progress - STEP_COST


@njit(cache=True, inline="always")
def write_outcome(out: Outcome, i: int, progress: float, fell: bool, stalled: bool,
                  done: bool, timed_out: bool, contact: bool, rec: GameRecord) -> None:
    """Lane *i* of *out*: reward, the episode's end (terminated at the goal, truncated at the
    rules' time cap), what happened, and the game record's time and falls."""
    out.reward[i] = step_reward(progress, fell)
    out.terminated[i] = 1.0 if done and not timed_out else 0.0
    out.truncated[i] = 1.0 if timed_out else 0.0
    out.fell[i] = 1.0 if fell else 0.0
    out.stalled[i] = 1.0 if stalled else 0.0
    out.contact[i] = 1.0 if contact else 0.0
    out.game_time_s[i] = rec.t_s[i] + rec.penalty_s[i]
    out.falls[i] = rec.falls[i]
    out.progress[i] = progress


@njit(cache=True, inline="always")
def write_obs(state: np.ndarray, bounds: np.ndarray, obs: np.ndarray, i: int) -> None:
    """Row i of obs: a lane's state clipped to the space's bounds (2, 6) (obs: float32)."""
    for k in range(6):
        obs[i, k] = min(max(state[k], bounds[0, k]), bounds[1, k])


@njit(cache=True)
def step_lanes(states: np.ndarray, cs: Contacts, rec: GameRecord, actions: np.ndarray,
               scale: np.ndarray, ga: GameArrays, bounds: np.ndarray, obs: np.ndarray,
               out: Outcome) -> bool:
    """One control step of every compiled lane with tilt rates actions x scale (n, 2); False
    (nothing stepped) if an action is not finite. states (n, 6): [x, y, vx, vy, bx, by]."""
    n = states.shape[0]
    for i in range(n):
        if not (np.isfinite(actions[i, 0]) and np.isfinite(actions[i, 1])):
            return False
    for i in range(n):
        state = states[i]
        x0, y0 = state[0], state[1]
        contact = lane_step(state, actions[i, 0] * scale[0], actions[i, 1] * scale[1], cs, i,
                            ga.physics)
        hole = lane_hole(x0, y0, state, ga.physics)
        progress, fell, stalled, done, timed_out = rules_step(state, hole, rec, i, ga.rules)
        write_outcome(out, i, progress, fell, stalled, done, timed_out, contact, rec)
        write_obs(state, bounds, obs, i)
    return True


@njit(cache=True)
def place_lanes(states: np.ndarray, cs: Contacts, rec: GameRecord, which: np.ndarray,
                starts: np.ndarray, ga: GameArrays, bounds: np.ndarray, obs: np.ndarray) -> None:
    """New games in lanes *which*, each starting from its row of starts (k, 6), with no wall
    contact cached; their observations into obs."""
    for k in range(which.shape[0]):
        i = which[k]
        state = states[i]
        new_game(state, rec, i, ga.rules)
        state[:] = starts[k]
        d = field_at(ga.rules.field, ga.rules.inv_cell, state[0], state[1])
        rec.d[i], rec.best_d[i] = d, d
        cs.vbias[i] = 0.0
        cs.jacc[i] = 0.0
        cs.age[i] = _FAR
        write_obs(state, bounds, obs, i)


@njit(cache=True)
def score_lanes(progress: np.ndarray, fell: np.ndarray, stalled: np.ndarray, done: np.ndarray,
                timed_out: np.ndarray, contact: np.ndarray, rec: GameRecord,
                out: Outcome) -> None:
    """``write_outcome`` for every lane of a ``MazeGames`` step (the pymunk engine)."""
    for i in range(progress.shape[0]):
        write_outcome(out, i, progress[i], fell[i], stalled[i], done[i], timed_out[i],
                      contact[i], rec)


def obs_bounds(board: Board, physics: PhysicsParams) -> np.ndarray:
    """Observation bounds (2, 6) on *board*: the field, the speed bound, the tilt limit."""
    w, h = board.spec.size_cm
    v, t = MAX_SPEED_CM_S, physics.max_tilt_rad
    return np.array([[0.0, 0.0, -v, -v, -t, -t], [w, h, v, v, t, t]])


class GameLanes:
    """n lanes of games on one board: ``place`` starts games, ``step`` advances every lane.

    ``step`` applies ``actions`` (n, 2) x ``scale`` (2,) as tilt rates (rad/s): the caller
    writes them in place. After ``step`` and ``place``, ``obs`` (n, 6) float32 holds the
    observations and, after ``step``, ``out`` the outcome (:class:`Outcome`, (n,) per field); both
    are overwritten by the next call. Also what ``sim.maze.teacher.Teacher`` reads of a game:
    board, field, path, dt, ``state()``.
    """

    engine = ""

    def __init__(self, board: Board, n: int, physics: PhysicsParams, rules: RuleParams,
                 field: ProgressField | None = None) -> None:
        self.board, self.n, self.rules = board, n, rules
        self.physics_params = physics.model_copy(update={"engine": self.engine})
        self.games = MazeGames(board, n, self.physics_params, rules, field=field)
        self.field, self.path, self.dt = self.games.field, self.games.path, self.games.dt
        self.bounds = obs_bounds(board, physics)
        self.obs = np.zeros((n, 6), dtype=np.float32)
        self.out = new_outcome(n)
        self.actions = np.zeros((n, 2))
        self.scale = np.ones(2)

    def state(self) -> np.ndarray:
        """(n, 6) mx, my cm; vx, vy cm/s; bx, by rad (a copy)."""
        raise NotImplementedError

    def place(self, which: np.ndarray, states: np.ndarray) -> None:
        """New games in lanes *which* (k,) from states (k, 6): position, velocity, tilt."""
        raise NotImplementedError

    def step(self) -> bool:
        """Step every lane with rates actions x scale (rad/s); False if an action is not
        finite (then nothing moved)."""
        raise NotImplementedError


class CompiledLanes(GameLanes):
    """Lanes on the compiled engine, stepped by ``step_lanes`` (one numba call for all)."""

    engine = "compiled"

    def __init__(self, board: Board, n: int, physics: PhysicsParams, rules: RuleParams,
                 field: ProgressField | None = None) -> None:
        super().__init__(board, n, physics, rules, field)
        self.ga = game_arrays(self.games)
        self.rec = new_record(n)
        self.cs = new_contacts(n, len(self.ga.physics.walls))
        self.states = np.zeros((n, 6))
        self._step = bound_call(step_lanes, self.states, self.cs, self.rec, self.actions,
                                self.scale, self.ga, self.bounds, self.obs, self.out)
        self.place(np.arange(n), np.tile(np.r_[board.start, 0.0, 0.0, 0.0, 0.0], (n, 1)))

    def state(self) -> np.ndarray:
        return self.states.copy()

    def place(self, which: np.ndarray, states: np.ndarray) -> None:
        place_lanes(self.states, self.cs, self.rec, np.asarray(which, dtype=np.int64),
                    np.ascontiguousarray(states, dtype=float), self.ga, self.bounds, self.obs)

    def step(self) -> bool:
        return self._step()


class PymunkLanes(GameLanes):
    """Lanes on the pymunk engine: ``MazeGames`` steps them, ``score_lanes`` scores them."""

    engine = "pymunk"

    def __init__(self, board: Board, n: int, physics: PhysicsParams, rules: RuleParams,
                 field: ProgressField | None = None) -> None:
        super().__init__(board, n, physics, rules, field)
        self._write_obs(np.arange(n))

    def state(self) -> np.ndarray:
        return self.games.state()

    def _write_obs(self, which: np.ndarray) -> None:
        s = self.games.state()[which]
        self.obs[which] = np.minimum(np.maximum(s, self.bounds[0]), self.bounds[1])

    def place(self, which: np.ndarray, states: np.ndarray) -> None:
        which = np.asarray(which, dtype=np.int64)
        states = np.asarray(states, dtype=float).reshape(len(which), 6)
        g = self.games
        g.reset(which)
        g.physics.set_lanes(which, states[:, 0:2], states[:, 2:4], tilt=states[:, 4:6])
        d = g.field(g.physics.pos[which])  # where pymunk holds the marble (rounded to its tile)
        g.record.d[which] = d
        g.record.best_d[which] = d
        self._write_obs(which)

    def step(self) -> bool:
        rates = self.actions * self.scale
        if not np.isfinite(rates).all():
            return False
        res = self.games.step(rates)
        score_lanes(res.progress_cm, res.fell, res.stalled, res.done, res.timed_out,
                    res.contact, self.games.record, self.out)
        self._write_obs(np.arange(self.n))
        return True


def bound_call(fn, *args) -> Callable[[], bool]:
    """``fn(*args)`` as a call without arguments, for a numba function and arguments whose
    types never change (the same arrays, updated in place).

    Why: numba's dispatcher types every argument on every call, ~18 us for the named tuples
    here, three times the step itself; the compiled entry point for their types (compiled or
    loaded from the cache once, not run) skips that. Falls back to the dispatcher if this numba
    lacks either method.
    """
    try:
        entry = fn.compile(tuple(fn.typeof_pyval(a) for a in args))
    except AttributeError:
        return lambda: fn(*args)
    return lambda: entry(*args)


# The envs' infos: key -> (outcome field, type).
INFO_COLUMNS: dict[str, tuple[str, type]] = {
    "game_time_s": ("game_time_s", float), "falls": ("falls", int), "contact": ("contact", bool),
    "fell": ("fell", bool), "stalled": ("stalled", bool), "is_success": ("terminated", bool)}
INFO_KEYS = tuple(INFO_COLUMNS)


def infos(out: Outcome) -> dict[str, np.ndarray]:
    """The vector env's info arrays (n,) from a step's outcome."""
    return {k: getattr(out, f).astype(t) for k, (f, t) in INFO_COLUMNS.items()}


def info_of(out: Outcome, i: int) -> dict[str, float | int | bool]:
    """The single env's info from lane *i*'s outcome."""
    return {k: t(getattr(out, f)[i]) for k, (f, t) in INFO_COLUMNS.items()}


def zero_info() -> dict[str, float | int | bool]:
    """The info of no step yet (a reset's: the step's keys, zero, False)."""
    return {k: t(0.0) for k, (_, t) in INFO_COLUMNS.items()}


def make_lanes(board: Board, n: int, physics: PhysicsParams, rules: RuleParams,
               field: ProgressField | None = None) -> GameLanes:
    """Lanes on *physics.engine* (pymunk or compiled)."""
    cls = CompiledLanes if physics.engine == "compiled" else PymunkLanes
    return cls(board, n, physics, rules, field)


def start_states(board: Board, rng: np.random.Generator | None, n: int,
                 noise_cm: float) -> np.ndarray:
    """n start states (n, 6) at rest, level: the board's start, or with *rng*, a uniform point
    within *noise_cm* of it, as ``sim.maze.teacher.play_game`` varies its games' starts."""
    out = np.zeros((n, 6))
    out[:, 0:2] = board.start
    if rng is not None and noise_cm > 0:
        angle = rng.uniform(0, 2 * np.pi, n)
        r = noise_cm * np.sqrt(rng.uniform(size=n))
        out[:, 0] += r * np.cos(angle)
        out[:, 1] += r * np.sin(angle)
    return out
