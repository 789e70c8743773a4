"""The maze game's per-lane kernels, written once (numba) for both physics engines.

pymunk (``physics.MarbleLanes``) and its checked copy in ``compiled`` are the maze's only twins.
Everything else a game step does is here, once: the hole a move crosses (``hole_on_segment``),
the progress field's bilinear value (``field_at``), and the paper's game rules (``new_game``,
``rules_step``: a fall or 15 s without progress moves the marble forward along the path and adds
a penalty; the game ends at the goal or the time cap). ``game.MazeGames`` runs them over its
lanes after either engine's physics step (``lanes_rules``); ``compiled.game_step`` inlines them
after its own physics, for the whole-run loops. ``tests/oracles/maze_rules_numpy.py`` keeps the
former numpy version as a reference.

What they read and write travels in named tuples: the board and rules (``RuleArrays``, its
``Rules``), every lane's game so far (``GameRecord``), a step's outcome (``StepEvents``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)


class Rules(NamedTuple):
    """``game.RuleParams`` as the kernels read them, with the control period."""

    no_progress_s: float  # a stall: this long without progress
    penalty_s: float  # added per fall or stall
    progress_eps_cm: float  # a new best distance by this much is progress
    advance_cm: float  # how far past the trouble the marble is put down
    max_game_s: float  # time cap (simulated + penalties)
    dt: float  # control period (s)


class RuleArrays(NamedTuple):
    """What the rules read about a board, built once by ``game.rule_arrays``."""

    field: np.ndarray  # progress field grid (cm to goal), ``ProgressField.dist``
    inv_cell: float
    path: np.ndarray  # (P, 2) path points
    path_d: np.ndarray  # (P,) field value at each path point
    safe: np.ndarray  # (P,) bool, a marble may be put down there
    past_hole_d: np.ndarray  # (H,) field value "past" each hole
    goal: np.ndarray  # cx, cy, radius
    consts: Rules
    start: np.ndarray  # (2,)


class GameRecord(NamedTuple):
    """Every lane's game so far, one (L,) array per quantity; the kernels update lane i's
    entries in place (``new_game``, ``rules_step``)."""

    t_s: np.ndarray  # simulated time (s)
    penalty_s: np.ndarray  # penalty time (s)
    falls: np.ndarray  # int64
    stalls: np.ndarray  # int64
    best_d: np.ndarray  # least distance to goal so far (cm)
    last_progress_t: np.ndarray  # simulated time of the last progress (s)
    d: np.ndarray  # distance to goal now (cm)


class StepEvents(NamedTuple):
    """What one step's rules did to each lane, (L,) arrays (``lanes_rules`` fills them)."""

    progress_cm: np.ndarray  # along the path toward the goal (before any move)
    fell: np.ndarray  # bool, fell into a hole (and was moved forward)
    stalled: np.ndarray  # bool, no progress for no_progress_s (and was moved forward)
    done: np.ndarray  # bool, reached the goal or the time cap
    timed_out: np.ndarray  # bool, the time cap


@njit(cache=True)
def new_record(n_lanes: int) -> GameRecord:
    """A record of n_lanes games, all zero (``new_game`` starts each)."""
    return GameRecord(t_s=np.zeros(n_lanes), penalty_s=np.zeros(n_lanes),
                      falls=np.zeros(n_lanes, dtype=np.int64),
                      stalls=np.zeros(n_lanes, dtype=np.int64), best_d=np.zeros(n_lanes),
                      last_progress_t=np.zeros(n_lanes), d=np.zeros(n_lanes))


# --- holes -------------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def hole_on_segment(x0: float, y0: float, x1: float, y1: float, holes: np.ndarray,
                    hole_r: float, near: np.ndarray, inv_cell: float, reach: float) -> int:
    """Index of the first hole the centre passes over moving straight p0 -> p1, or -1.

    The exact segment-disc test runs only for a move ending in a cell of *near*
    (``Board.hole_grid``) or longer than *reach*: every other move is too far from any hole.
    """
    i = min(max(int(x1 * inv_cell), 0), near.shape[0] - 1)
    j = min(max(int(y1 * inv_cell), 0), near.shape[1] - 1)
    dx, dy = x1 - x0, y1 - y0
    if not near[i, j] and dx * dx + dy * dy <= reach * reach:
        return -1
    dd = max(dx * dx + dy * dy, 1e-18)
    r2 = hole_r * hole_r
    for k in range(holes.shape[0]):
        rx, ry = holes[k, 0] - x0, holes[k, 1] - y0
        t = min(max((rx * dx + ry * dy) / dd, 0.0), 1.0)
        gx, gy = rx - t * dx, ry - t * dy
        if gx * gx + gy * gy < r2:
            return k
    return -1


@njit(cache=True)
def holes_on_segments(p0: np.ndarray, p1: np.ndarray, holes: np.ndarray, hole_r: float,
                      near: np.ndarray, inv_cell: float, reach: float, out: np.ndarray) -> None:
    """``hole_on_segment`` for every row of p0, p1 (M, 2), into out (M,)."""
    for m in range(p1.shape[0]):
        out[m] = hole_on_segment(p0[m, 0], p0[m, 1], p1[m, 0], p1[m, 1], holes, hole_r, near,
                                 inv_cell, reach)


# --- progress field ----------------------------------------------------------------------------

@njit(cache=True, inline="always")
def field_at(field: np.ndarray, inv_cell: float, x: float, y: float) -> float:
    """Bilinear progress-field value at (x, y) cm, clamped at the edges (the grid's edge value
    outside it, as ``ndimage.map_coordinates(order=1, mode="nearest")`` gives)."""
    nx, ny = field.shape
    fx = min(max(x * inv_cell, 0.0), nx - 1.0)
    fy = min(max(y * inv_cell, 0.0), ny - 1.0)
    i = min(int(np.floor(fx)), nx - 2)
    j = min(int(np.floor(fy)), ny - 2)
    wx, wy = fx - i, fy - j
    return (field[i, j] * (1 - wx) * (1 - wy) + field[i, j + 1] * (1 - wx) * wy
            + field[i + 1, j] * wx * (1 - wy) + field[i + 1, j + 1] * wx * wy)


@njit(cache=True)
def field_values(field: np.ndarray, inv_cell: float, pts: np.ndarray, out: np.ndarray) -> None:
    """``field_at`` for every row of pts (M, 2), into out (M,)."""
    for m in range(pts.shape[0]):
        out[m] = field_at(field, inv_cell, pts[m, 0], pts[m, 1])


# --- game rules --------------------------------------------------------------------------------

@njit(cache=True)
def new_game(state: np.ndarray, rec: GameRecord, i: int, ra: RuleArrays) -> None:
    """Start lane i's game: marble at rest at the start (into its state (6,)), board level,
    clocks and counters zero."""
    state[0], state[1] = ra.start[0], ra.start[1]
    state[2:6] = 0.0
    rec.t_s[i], rec.penalty_s[i], rec.falls[i], rec.stalls[i] = 0.0, 0.0, 0, 0
    rec.last_progress_t[i] = 0.0
    d0 = field_at(ra.field, ra.inv_cell, ra.start[0], ra.start[1])
    rec.d[i], rec.best_d[i] = d0, d0


@njit(cache=True, inline="always")
def forward_point(ra: RuleArrays, d_trouble: float) -> int:
    """Index of the first safe path point at least advance_cm closer to the goal than
    d_trouble (the last point if none is)."""
    target = d_trouble - ra.consts.advance_cm
    for k in range(ra.path.shape[0]):
        if ra.path_d[k] <= target and ra.safe[k]:
            return k
    return ra.path.shape[0] - 1


@njit(cache=True, inline="always")
def rules_step(state: np.ndarray, hole: int, rec: GameRecord, i: int, ra: RuleArrays
               ) -> tuple[float, bool, bool, bool, bool]:
    """The paper's rules for lane i after its physics step.

    state: the lane's [x, y, vx, vy, bx, by] after the step; hole: the hole its move crossed, or
    -1; rec: the games, lane i's entries updated. A fall or stall puts the marble down at rest,
    level, on the path past the trouble: written into state, for the caller to hand to its
    physics. Returns (progress cm along the path before any move, fell, stalled, done, timed
    out).
    """
    rules = ra.consts
    rec.t_s[i] += rules.dt
    d_new = field_at(ra.field, ra.inv_cell, state[0], state[1])
    progress = rec.d[i] - d_new
    rec.d[i] = d_new
    if d_new < rec.best_d[i] - rules.progress_eps_cm:
        rec.best_d[i] = d_new
        rec.last_progress_t[i] = rec.t_s[i]
    fell = hole >= 0
    stalled = (not fell) and (rec.t_s[i] - rec.last_progress_t[i] >= rules.no_progress_s)
    if fell or stalled:
        # Past the hole itself for a fall, past the current position for a stall.
        d_trouble = ra.past_hole_d[hole] if fell else d_new
        d_trouble = min(d_trouble, d_new)
        # ... and past the game's best progress, so a player who wandered back and fell is not
        # put down behind where it already was
        d_trouble = min(d_trouble, rec.best_d[i])
        k = forward_point(ra, d_trouble)
        state[0], state[1] = ra.path[k, 0], ra.path[k, 1]
        state[2:6] = 0.0
        rec.penalty_s[i] += rules.penalty_s
        if fell:
            rec.falls[i] += 1
        else:
            rec.stalls[i] += 1
        rec.d[i] = field_at(ra.field, ra.inv_cell, state[0], state[1])
        rec.best_d[i] = min(rec.best_d[i], rec.d[i])
        rec.last_progress_t[i] = rec.t_s[i]
    gx, gy = state[0] - ra.goal[0], state[1] - ra.goal[1]
    in_goal = gx * gx + gy * gy < ra.goal[2] * ra.goal[2]
    timed_out = (not in_goal) and (rec.t_s[i] + rec.penalty_s[i] >= rules.max_game_s)
    return progress, fell, stalled, in_goal or timed_out, timed_out


@njit(cache=True)
def lanes_rules(states: np.ndarray, hole: np.ndarray, rec: GameRecord, ra: RuleArrays,
                out: StepEvents) -> None:
    """``rules_step`` for every lane (states (n, 6), hole (n,)), writing the results per lane
    into out; a lane that fell or stalled has its new state in states."""
    for i in range(states.shape[0]):
        (out.progress_cm[i], out.fell[i], out.stalled[i], out.done[i],
         out.timed_out[i]) = rules_step(states[i], hole[i], rec, i, ra)


@njit(cache=True)
def new_games(states: np.ndarray, rec: GameRecord, lanes: np.ndarray, ra: RuleArrays) -> None:
    """``new_game`` for the given lanes of rec; states (len(lanes), 6) receives their new
    physics state."""
    for k in range(lanes.shape[0]):
        new_game(states[k], rec, lanes[k], ra)


@njit(cache=True)
def forward_points(ra: RuleArrays, d_trouble: np.ndarray, out: np.ndarray) -> None:
    """``forward_point`` for every value of d_trouble, into out (path indices)."""
    for m in range(d_trouble.shape[0]):
        out[m] = forward_point(ra, d_trouble[m])
