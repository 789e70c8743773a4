"""The game rules of the paper's simulations, over lanes of one physics engine.

A fall into a hole, or no progress toward the goal for 15 s, moves the marble forward along the
path past the trouble and adds a 10 s penalty; a game ends at the goal (or at a time cap); game
time = simulated time + penalties. The rules are written once, as the numba kernels of
``kernels`` (``rules_step``, ``new_game``): ``MazeGames`` steps its physics (pymunk or the
compiled engine), then runs them over its lanes, and the compiled whole-run loops call the same
kernels through ``compiled.game_step``. A lane whose game ends is reset by its owner
(``reset(lanes)``) without stalling the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from common.params import Params

from .board import Board
from .kernels import (
    RuleArrays,
    Rules,
    StepEvents,
    forward_points,
    lanes_rules,
    new_games,
    new_record,
)
from .physics import MarbleLanes, PhysicsParams
from .progress import ProgressField, ProgressParams


class RuleParams(Params):
    """Paper's failure rule and our choices where it is silent (docs/deviations.md)."""

    no_progress_s: float = Field(15.0, gt=0)
    penalty_s: float = Field(10.0, ge=0)
    # A new best distance-to-goal by this much counts as progress.
    progress_eps_cm: float = Field(0.5, ge=0)
    advance_cm: float = Field(2.0, ge=0)  # how far past the trouble the marble is put back
    hole_clearance_cm: float = Field(0.5, ge=0)  # extra clearance from holes where put down
    max_game_s: float = Field(600.0, gt=0)  # safety cap on game time (simulated + penalties)


@dataclass
class StepResult:
    """What happened to each lane in one control step."""

    applied_rates: np.ndarray  # (n, 2) rad/s after rate limit and tilt clip
    contact: np.ndarray  # (n,) ground-truth wall contact
    progress_cm: np.ndarray  # (n,) distance moved along the path toward the goal (before a move)
    fell: np.ndarray  # (n,) bool, fell into a hole (and was moved forward)
    stalled: np.ndarray  # (n,) bool, no progress for no_progress_s (and was moved forward)
    done: np.ndarray  # (n,) bool, reached the goal (or hit the time cap) this step
    timed_out: np.ndarray  # (n,) bool, hit max_game_s


def rule_arrays(board: Board, rules: RuleParams, field: ProgressField, path: np.ndarray,
                dt: float) -> RuleArrays:
    """The rule kernels' view of a board: its field, the path with the points a marble may be
    put down on, where "past" each hole starts, the goal, the rules and the control period."""
    r = board.spec
    path = np.ascontiguousarray(path, dtype=float)
    safe = board.wall_distance(path) > r.marble_radius_cm + 0.1
    if len(board.holes):
        dh = np.linalg.norm(path[:, None] - board.holes[None], axis=-1).min(1)
        safe &= dh > r.hole_radius_cm + r.marble_radius_cm + rules.hole_clearance_cm
    return RuleArrays(
        field=field.dist, inv_cell=field.inv_cell, path=path,
        path_d=np.ascontiguousarray(field(path)), safe=np.ascontiguousarray(safe),
        past_hole_d=np.ascontiguousarray(field(board.holes) - r.hole_radius_cm).reshape(-1),
        goal=np.array([*board.goal_center, r.goal.radius], dtype=float),
        consts=Rules(no_progress_s=float(rules.no_progress_s), penalty_s=float(rules.penalty_s),
                     progress_eps_cm=float(rules.progress_eps_cm),
                     advance_cm=float(rules.advance_cm), max_game_s=float(rules.max_game_s),
                     dt=float(dt)),
        start=board.start.copy())


class MazeGames:
    """Marble-maze games in lockstep lanes; the single game is ``MazeGames(board, 1)``."""

    def __init__(self, board: Board, n_lanes: int = 1, physics: PhysicsParams | None = None,
                 rules: RuleParams | None = None, field: ProgressField | None = None,
                 progress: ProgressParams | None = None):
        self.board = board
        self.rules = rules or RuleParams()
        if physics is not None and physics.engine == "compiled":
            from .compiled import CompiledMarbleLanes  # numba compiles on first use

            self.physics = CompiledMarbleLanes(board, n_lanes, physics)
        else:
            self.physics = MarbleLanes(board, n_lanes, physics)
        self.field = field or ProgressField(board, progress)
        self.n = n_lanes
        self.dt = self.physics.params.dt
        path = np.asarray(board.spec.path, dtype=float) if board.spec.path else \
            self.field.path_from(board.start)
        self.arrays = rule_arrays(board, self.rules, self.field, path, self.dt)
        self.path, self.path_d = self.arrays.path, self.arrays.path_d
        # The game record of every lane (kernels.GameRecord): the kernels update it in place,
        # the attributes below are views onto it.
        self.record = new_record(n_lanes)
        self.reset()

    # --- the game record, per lane -----------------------------------------------------------
    @property
    def t_s(self) -> np.ndarray:
        """Simulated time of the game (s)."""
        return self.record.t_s

    @property
    def penalty_s(self) -> np.ndarray:
        """Penalty time of the game (s)."""
        return self.record.penalty_s

    @property
    def falls(self) -> np.ndarray:
        """Falls in the game so far (a copy)."""
        return self.record.falls.astype(int)

    @property
    def stalls(self) -> np.ndarray:
        """Stalls in the game so far (a copy)."""
        return self.record.stalls.astype(int)

    @property
    def best_d(self) -> np.ndarray:
        """Best (least) distance to goal of the game so far (cm)."""
        return self.record.best_d

    @property
    def last_progress_t(self) -> np.ndarray:
        """Simulated time of the game's last progress (s)."""
        return self.record.last_progress_t

    @property
    def d(self) -> np.ndarray:
        """Distance to goal now (cm)."""
        return self.record.d

    # --- lane management ---------------------------------------------------------------------
    def reset(self, lanes: np.ndarray | None = None) -> None:
        """Start new games in the given lanes (all by default): marble at rest at start, level."""
        # Through arange: any index (int array, mask, scalar) becomes the int64 the kernel takes.
        lanes = np.arange(self.n) if lanes is None else np.atleast_1d(np.arange(self.n)[lanes])
        if not len(lanes):
            return
        states = np.empty((len(lanes), 6))
        new_games(states, self.record, lanes, self.arrays)
        self.physics.set_lanes(lanes, states[:, 0:2], states[:, 2:4], tilt=states[:, 4:6])

    def state(self) -> np.ndarray:
        """(n, 6) mx, my cm; vx, vy cm/s; bx, by rad."""
        return self.physics.state()

    @property
    def game_time_s(self) -> np.ndarray:
        """Simulated time plus penalties, per lane."""
        return self.t_s + self.penalty_s

    def forward_point(self, d_trouble: np.ndarray) -> np.ndarray:
        """Safe path points at least advance_cm closer to the goal than d_trouble (n, 2)."""
        d_trouble = np.ascontiguousarray(d_trouble, dtype=float).reshape(-1)
        idx = np.empty(len(d_trouble), dtype=np.int64)
        forward_points(self.arrays, d_trouble, idx)
        return self.path[idx]

    # --- stepping ----------------------------------------------------------------------------
    def step(self, rates: np.ndarray) -> StepResult:
        """Advance every lane one control step (physics), then apply the game rules
        (``kernels.rules_step``); a lane that fell or stalled is put down by its physics
        where the rules moved it."""
        applied, contact, hole = self.physics.step(rates)
        states = self.physics.state()
        n = self.n
        ev = StepEvents(progress_cm=np.empty(n), fell=np.empty(n, dtype=np.bool_),
                        stalled=np.empty(n, dtype=np.bool_), done=np.empty(n, dtype=np.bool_),
                        timed_out=np.empty(n, dtype=np.bool_))
        lanes_rules(states, hole, self.record, self.arrays, ev)
        moved = np.flatnonzero(ev.fell | ev.stalled)
        if len(moved):
            s = states[moved]
            self.physics.set_lanes(moved, s[:, 0:2], s[:, 2:4], tilt=s[:, 4:6])
        return StepResult(applied, contact, ev.progress_cm, ev.fell, ev.stalled, ev.done,
                          ev.timed_out)
