"""The game rules of the paper's simulations, over lanes of one physics Space.

A fall into a hole, or no progress toward the goal for 15 s, moves the marble forward along the
path past the trouble and adds a 10 s penalty; a game ends at the goal; game time = simulated time
+ penalties. Everything is vectorised across lanes; a lane whose game ends is reset by its owner
(``reset(lanes)``) without stalling the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field

from common.params import Params

from .board import Board
from .physics import MarbleLanes, PhysicsParams
from .progress import ProgressField, ProgressParams


class RuleParams(Params):
    """Paper's failure rule and our choices where it is silent (see README)."""

    no_progress_s: float = Field(15.0, gt=0)
    penalty_s: float = Field(10.0, ge=0)
    # A new best distance-to-goal by this much counts as progress.
    progress_eps_cm: float = Field(0.5, ge=0)
    advance_cm: float = Field(2.0, ge=0)  # how far past the trouble the marble is put back
    hole_clearance_cm: float = Field(0.5, ge=0)  # extra clearance from holes where put down
    max_game_s: float = Field(600.0, gt=0)  # safety cap on game time (simulated + penalties)
    # Where "forward" is measured from after a fall or stall: past the trouble spot only
    # ("trouble"), or also past the best progress of the game ("best"), so a player who
    # wanders back and falls is not put down behind where it already was.
    forward_from: Literal["trouble", "best"] = "best"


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
        self.path = np.asarray(board.spec.path, dtype=float) if board.spec.path else \
            self.field.path_from(board.start)
        self.path_d = self.field(self.path)
        r = board.spec
        safe = self.board.wall_distance(self.path) > r.marble_radius_cm + 0.1
        if len(board.holes):
            dh = np.linalg.norm(self.path[:, None] - board.holes[None], axis=-1).min(1)
            safe &= dh > r.hole_radius_cm + r.marble_radius_cm + self.rules.hole_clearance_cm
        self._safe = safe
        # Where "past the hole" starts, per hole (a fall's trouble point), computed once.
        self._past_hole_d = self.field(board.holes) - r.hole_radius_cm
        self.t_s = np.zeros(n_lanes)
        self.penalty_s = np.zeros(n_lanes)
        self.falls = np.zeros(n_lanes, dtype=int)
        self.stalls = np.zeros(n_lanes, dtype=int)
        self.best_d = np.zeros(n_lanes)
        self.last_progress_t = np.zeros(n_lanes)
        self.d = np.zeros(n_lanes)
        self.reset()

    # --- lane management ---------------------------------------------------------------------
    def reset(self, lanes: np.ndarray | None = None) -> None:
        """Start new games in the given lanes (all by default): marble at rest at start, level."""
        lanes = np.arange(self.n) if lanes is None else np.atleast_1d(lanes)
        if not len(lanes):
            return
        self.physics.set_lanes(lanes, self.board.start, tilt=np.zeros(2))
        self.t_s[lanes] = 0.0
        self.penalty_s[lanes] = 0.0
        self.falls[lanes] = 0
        self.stalls[lanes] = 0
        d0 = self.field(self.board.start)
        self.d[lanes] = d0
        self.best_d[lanes] = d0
        self.last_progress_t[lanes] = 0.0

    def state(self) -> np.ndarray:
        """(n, 6) mx, my cm; vx, vy cm/s; bx, by rad."""
        return self.physics.state()

    @property
    def game_time_s(self) -> np.ndarray:
        """Simulated time plus penalties, per lane."""
        return self.t_s + self.penalty_s

    def forward_point(self, d_trouble: np.ndarray) -> np.ndarray:
        """Safe path points at least advance_cm closer to the goal than d_trouble (n, 2)."""
        target = np.asarray(d_trouble) - self.rules.advance_cm
        ok = (self.path_d[None, :] <= target[:, None]) & self._safe[None, :]
        idx = np.where(ok.any(1), ok.argmax(1), len(self.path) - 1)
        return self.path[idx]

    # --- stepping ----------------------------------------------------------------------------
    def step(self, rates: np.ndarray) -> StepResult:
        """Advance every lane one control step and apply the game rules."""
        rules = self.rules
        applied, contact, hole = self.physics.step(rates)
        self.t_s += self.dt
        d_new = self.field(self.physics.pos)
        progress = self.d - d_new
        self.d = d_new
        improved = d_new < self.best_d - rules.progress_eps_cm
        self.best_d = np.where(improved, d_new, self.best_d)
        self.last_progress_t = np.where(improved, self.t_s, self.last_progress_t)
        fell = hole >= 0
        stalled = ~fell & (self.t_s - self.last_progress_t >= rules.no_progress_s)
        trouble = fell | stalled
        if trouble.any():
            lanes = np.flatnonzero(trouble)
            # Past the hole itself for a fall, past the current position for a stall.
            d_trouble = np.where(fell[lanes], self._past_hole_d[np.maximum(hole[lanes], 0)],
                                 d_new[lanes])
            d_trouble = np.minimum(d_trouble, d_new[lanes])
            if rules.forward_from == "best":
                d_trouble = np.minimum(d_trouble, self.best_d[lanes])
            self.physics.set_lanes(lanes, self.forward_point(d_trouble), tilt=np.zeros(2))
            self.penalty_s[lanes] += rules.penalty_s
            self.falls[lanes] += fell[lanes]
            self.stalls[lanes] += stalled[lanes]
            self.d[lanes] = self.field(self.physics.pos[lanes])
            self.best_d[lanes] = np.minimum(self.best_d[lanes], self.d[lanes])
            self.last_progress_t[lanes] = self.t_s[lanes]
        in_goal = self.board.in_goal(self.physics.pos)
        timed_out = ~in_goal & (self.game_time_s >= rules.max_game_s)
        return StepResult(applied, contact, progress, fell, stalled, in_goal | timed_out,
                          timed_out)
