"""Reference: the maze game rules as numpy code vectorised over lanes, before they were written
once as numba kernels (``sim/maze/kernels.py``). Tests only: ``MazeGames`` must keep giving
what this gives (to float tolerances: scipy's interpolation and numba's round differently in
the last bits).

``NumpyGames`` is the former ``MazeGames`` (same rules, same operation order) on its own pymunk
``MarbleLanes``; ``field_numpy`` the former ``ProgressField.__call__`` (scipy
``map_coordinates``); ``hole_on_segment_numpy`` the former ``Board.hole_on_segment``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sim.maze.board import Board
from sim.maze.game import RuleParams
from sim.maze.physics import MarbleLanes, PhysicsParams
from sim.maze.progress import ProgressField


def field_numpy(field: ProgressField, p: np.ndarray) -> np.ndarray:
    """Distance to goal (cm) at points p (..., 2), bilinear between grid cells."""
    p = np.asarray(p, dtype=float)
    coords = (p.reshape(-1, 2) / field.params.cell_cm).T
    vals = ndimage.map_coordinates(field.dist, coords, order=1, mode="nearest")
    return vals.reshape(p.shape[:-1])


def hole_on_segment_numpy(board: Board, p0: np.ndarray, p1: np.ndarray,
                          reach: float = 1.0, cell: float = 0.25) -> np.ndarray:
    """Index of a hole the centre passes over moving straight from p0 to p1, or -1: a grid of
    cells near holes first, the exact segment-disc test only for those moves (or long ones)."""
    out = np.full(len(p1), -1)
    holes = board.holes
    if not len(holes):
        return out
    nx, ny = (board.size / cell).astype(int) + 2
    c = (np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), -1) + 0.5) * cell
    d = np.linalg.norm(c[..., None, :] - holes, axis=-1).min(-1)
    grid = d < board.spec.hole_radius_cm + reach + cell
    top = np.array(grid.shape) - 1
    ij = (p1 * (1.0 / cell)).astype(np.intp)
    np.minimum(np.maximum(ij, 0), top, out=ij)
    d = p1 - p0
    long_move = (d * d).sum(-1) > reach**2
    near = np.flatnonzero(grid[ij[:, 0], ij[:, 1]] | long_move)
    if len(near):
        a, d = p0[near], d[near]
        rel = holes[None] - a[:, None]  # (k, H, 2)
        dd = np.maximum((d * d).sum(-1), 1e-18)[:, None]
        t = np.minimum(np.maximum((rel * d[:, None]).sum(-1) / dd, 0.0), 1.0)
        gap = rel - t[..., None] * d[:, None]
        inside = (gap * gap).sum(-1) < board.spec.hole_radius_cm**2
        out[near] = np.where(inside.any(1), inside.argmax(1), -1)
    return out


@dataclass
class NumpyStep:
    progress_cm: np.ndarray
    fell: np.ndarray
    stalled: np.ndarray
    done: np.ndarray
    timed_out: np.ndarray


class NumpyGames:
    """The former ``MazeGames`` (pymunk engine): lanes of games under the paper's rules."""

    def __init__(self, board: Board, n_lanes: int, physics: PhysicsParams | None = None,
                 rules: RuleParams | None = None, field: ProgressField | None = None):
        self.board = board
        self.rules = rules or RuleParams()
        self.physics = MarbleLanes(board, n_lanes, physics)
        self.field = field or ProgressField(board)
        self.n = n_lanes
        self.dt = self.physics.params.dt
        self.path = np.asarray(board.spec.path, dtype=float) if board.spec.path else \
            self.field.path_from(board.start)
        self.path_d = field_numpy(self.field, self.path)
        r = board.spec
        safe = board.wall_distance(self.path) > r.marble_radius_cm + 0.1
        if len(board.holes):
            dh = np.linalg.norm(self.path[:, None] - board.holes[None], axis=-1).min(1)
            safe &= dh > r.hole_radius_cm + r.marble_radius_cm + self.rules.hole_clearance_cm
        self.safe = safe
        self.past_hole_d = field_numpy(self.field, board.holes) - r.hole_radius_cm
        self.t_s = np.zeros(n_lanes)
        self.penalty_s = np.zeros(n_lanes)
        self.falls = np.zeros(n_lanes, dtype=int)
        self.stalls = np.zeros(n_lanes, dtype=int)
        self.best_d = np.zeros(n_lanes)
        self.last_progress_t = np.zeros(n_lanes)
        self.d = np.zeros(n_lanes)
        self.reset()

    def reset(self, lanes: np.ndarray | None = None) -> None:
        lanes = np.arange(self.n) if lanes is None else np.atleast_1d(lanes)
        if not len(lanes):
            return
        self.physics.set_lanes(lanes, self.board.start, tilt=np.zeros(2))
        self.t_s[lanes] = 0.0
        self.penalty_s[lanes] = 0.0
        self.falls[lanes] = 0
        self.stalls[lanes] = 0
        d0 = field_numpy(self.field, self.board.start)
        self.d[lanes] = d0
        self.best_d[lanes] = d0
        self.last_progress_t[lanes] = 0.0

    @property
    def game_time_s(self) -> np.ndarray:
        return self.t_s + self.penalty_s

    def forward_point(self, d_trouble: np.ndarray) -> np.ndarray:
        target = np.asarray(d_trouble) - self.rules.advance_cm
        ok = (self.path_d[None, :] <= target[:, None]) & self.safe[None, :]
        idx = np.where(ok.any(1), ok.argmax(1), len(self.path) - 1)
        return self.path[idx]

    def step(self, rates: np.ndarray) -> NumpyStep:
        rules = self.rules
        old = self.physics.pos
        _, _, _ = self.physics.step(rates)
        hole = hole_on_segment_numpy(self.board, old, self.physics.pos)
        self.t_s += self.dt
        d_new = field_numpy(self.field, self.physics.pos)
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
            d_trouble = np.where(fell[lanes], self.past_hole_d[np.maximum(hole[lanes], 0)],
                                 d_new[lanes])
            d_trouble = np.minimum(np.minimum(d_trouble, d_new[lanes]), self.best_d[lanes])
            self.physics.set_lanes(lanes, self.forward_point(d_trouble), tilt=np.zeros(2))
            self.penalty_s[lanes] += rules.penalty_s
            self.falls[lanes] += fell[lanes]
            self.stalls[lanes] += stalled[lanes]
            self.d[lanes] = field_numpy(self.field, self.physics.pos[lanes])
            self.best_d[lanes] = np.minimum(self.best_d[lanes], self.d[lanes])
            self.last_progress_t[lanes] = self.t_s[lanes]
        in_goal = self.board.in_goal(self.physics.pos)
        timed_out = ~in_goal & (self.game_time_s >= rules.max_game_s)
        return NumpyStep(progress, fell, stalled, in_goal | timed_out, timed_out)
