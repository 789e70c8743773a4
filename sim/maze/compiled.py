"""Compiled marble physics: the pymunk scene of ``physics.py`` re-implemented in numba.

Why: DIRECT (Fig 10) needs ~4e9 control steps at paper scale, and pymunk's own step of this
scene costs 3-5 us per lane-step (4 substeps), i.e. 1.5-2 h on 2 cores before any learning.
This module steps one marble against the board's capsule walls with Chipmunk's algorithm for
a single dynamic circle against static segments (Chipmunk 7 ``cpSpaceStep``: integrate
positions, collide, pre-step with slop and bias, integrate velocities, warm start, sequential
impulses with restitution and Coulomb friction), so it behaves like the pymunk scene;
``tests/conformance/test_compiled.py`` checks it against pymunk trajectory by trajectory (the
README also compares the teacher's games on both engines). It is not bit-identical: Chipmunk solves
arbiters in its broadphase order, we in wall order, and pymunk's lanes sit on tiles far from
the origin where floats round coarser.

Everything here is per lane (scalar numba code) over named tuples: the constants
(``PhysicsConsts``) and the board's arrays (``PhysicsArrays``), and what each lane's contacts
carry between steps (``Contacts``). ``CompiledMarbleLanes`` wraps it behind the
``MarbleLanes`` interface so ``MazeGames`` can run on either engine (``physics.engine``).
The game rules are not here: ``game_step`` (a whole lane step, for the compiled whole-run loops)
is this physics followed by ``kernels.rules_step``, the rules written once that ``MazeGames``
applies on either engine.
Rectangular walls (``Board.rects``) are not supported by this engine.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)

from .board import Board

# The game's own kernels are written once in kernels; the record and new_game are re-exported
# (``X as X``) for the whole-run loops that call game_step.
from .kernels import GameRecord as GameRecord
from .kernels import RuleArrays, hole_on_segment, rules_step
from .kernels import new_game as new_game
from .kernels import new_record as new_record
from .physics import G_CM_S2, ROLLING, PhysicsParams

# pymunk's default Space.collision_bias, (1 - 0.1f)^60 as Chipmunk computes it in float.
COLLISION_BIAS = 0.0017970074436457143
COLLISION_PERSISTENCE = 3  # pymunk steps (our substeps) a separated contact keeps its impulses


class PhysicsConsts(NamedTuple):
    """The constants the compiled step reads: ``PhysicsParams``', the board's and Chipmunk's
    (``constants``). They reach the kernels as an argument, not as globals: numba would freeze
    a global into its on-disk cache."""

    dt: float  # control period (s)
    substeps: int
    max_tilt_rad: float
    max_rate_rad_s: float  # tilt rate limit
    mu_rr: float  # rolling resistance
    restitution: float  # marble x wall, as pymunk multiplies the shapes' values
    friction: float  # marble x wall
    iterations: int  # solver iterations per substep
    slop_cm: float  # collision slop
    radius_cm: float  # the marble's
    roll_g: float  # (5/7) g, cm/s^2
    bias_coef: float  # Chipmunk's per-substep position correction
    hole_reach_cm: float  # ``Board.HOLE_REACH_CM``


def constants(board: Board, p: PhysicsParams) -> PhysicsConsts:
    """The physics constants the kernels read."""
    if len(board.rects):
        raise ValueError(f"{board.source}: rects: the compiled engine supports capsule walls "
                         "only; use physics.engine: pymunk")
    return PhysicsConsts(
        dt=float(p.dt), substeps=int(p.substeps), max_tilt_rad=float(p.max_tilt_rad),
        max_rate_rad_s=float(p.max_tilt_rate_rad_s), mu_rr=float(p.rolling_resistance),
        restitution=1.0 * p.wall_restitution, friction=1.0 * p.wall_friction,
        iterations=int(p.iterations), slop_cm=float(p.collision_slop_cm),
        radius_cm=float(board.spec.marble_radius_cm), roll_g=ROLLING * G_CM_S2,
        bias_coef=1.0 - COLLISION_BIAS ** (p.dt / p.substeps),
        hole_reach_cm=float(board.HOLE_REACH_CM))


class PhysicsArrays(NamedTuple):
    """Everything the compiled physics reads about a board (``physics_arrays``)."""

    consts: PhysicsConsts
    walls: np.ndarray  # (W, 10), see ``wall_table``
    holes: np.ndarray  # (H, 2)
    hole_r: float
    hole_near: np.ndarray  # Board.hole_grid: cells a short move ending there may cross a hole
    hole_inv_cell: float


class Contacts(NamedTuple):
    """Each lane's state carried between steps like Chipmunk's body and cached arbiters, and
    the solver's scratch (``new_contacts``)."""

    vbias: np.ndarray  # (L, 2) the pending bias velocity
    jacc: np.ndarray  # (L, W, 2) accumulated normal / tangent impulse per wall
    age: np.ndarray  # (L, W) int64, substeps since that wall last touched
    work: np.ndarray  # (W, 6) scratch: this substep's contacts
    iwork: np.ndarray  # (W,) int64 scratch: their walls


@njit(cache=True)
def new_contacts(n_lanes: int, n_walls: int) -> Contacts:
    """Lanes that have touched no wall."""
    return Contacts(vbias=np.zeros((n_lanes, 2)), jacc=np.zeros((n_lanes, n_walls, 2)),
                    age=np.full((n_lanes, n_walls), 1 << 30, dtype=np.int64),
                    work=np.empty((n_walls, 6)), iwork=np.empty(n_walls, dtype=np.int64))


def wall_table(board: Board) -> np.ndarray:
    """Per capsule wall: x0, y0, x1 - x0, y1 - y0, radius, 1 / length^2, and the bounding box
    x_lo, x_hi, y_lo, y_hi within which a marble centre can touch it."""
    caps = np.asarray(board.capsules, dtype=float)
    reach = caps[:, 4] + board.spec.marble_radius_cm
    seg = caps[:, 2:4] - caps[:, 0:2]
    return np.ascontiguousarray(np.column_stack([
        caps[:, 0:2], seg, caps[:, 4], 1.0 / (seg * seg).sum(1),
        np.minimum(caps[:, 0], caps[:, 2]) - reach, np.maximum(caps[:, 0], caps[:, 2]) + reach,
        np.minimum(caps[:, 1], caps[:, 3]) - reach, np.maximum(caps[:, 1], caps[:, 3]) + reach]))


@njit(cache=True, inline="always")
def tilt_acc(tilt: float, v: float, roll_g: float, mu_rr: float, dt: float) -> float:
    """One axis of ``physics.tilt_acceleration`` (same formula, same operation order);
    roll_g = (5/7) g."""
    drive = roll_g * np.sin(tilt)
    resist = (roll_g * mu_rr) * np.cos(tilt)
    acc = drive - resist * np.sign(v)
    if abs(drive) <= resist:
        stop = abs(v) / dt
        acc = min(max(acc, -stop), stop)
    return acc


# Called, not inlined (so is game_step): each caller that inlined its own copy spent ~2-4 s
# compiling it; a call per control step costs nothing measurable (DIRECT's compiled step
# 0.78-0.99 us either way, bench.direct_q).
@njit(cache=True)
def lane_step(state: np.ndarray, rate_x: float, rate_y: float, cs: Contacts, i: int,
              ph: PhysicsArrays) -> bool:
    """Advance lane i's marble one control period in place; True if it touched a wall.

    state: its [x, y, vx, vy, bx, by] (cm, cm/s, rad); cs: what its contacts carry between
    calls (lane i's rows), and scratch.
    """
    c, walls = ph.consts, ph.walls
    vbias, jacc, age, work, iwork = cs.vbias[i], cs.jacc[i], cs.age[i], cs.work, cs.iwork
    dt = c.dt
    n_sub = c.substeps
    r_max, t_max = c.max_rate_rad_s, c.max_tilt_rad
    rx = min(max(rate_x, -r_max), r_max)
    ry = min(max(rate_y, -r_max), r_max)
    bx = min(max(state[4] + rx * dt, -t_max), t_max)
    by = min(max(state[5] + ry * dt, -t_max), t_max)
    state[4], state[5] = bx, by
    ax = tilt_acc(bx, state[2], c.roll_g, c.mu_rr, dt)
    ay = tilt_acc(by, state[3], c.roll_g, c.mu_rr, dt)
    h = dt / n_sub
    bias_coef = c.bias_coef
    e, u, slop, r = c.restitution, c.friction, c.slop_cm, c.radius_cm
    n_iter = c.iterations
    n_w = walls.shape[0]
    x, y, vx, vy = state[0], state[1], state[2], state[3]
    bvx, bvy = vbias[0], vbias[1]
    touched = False
    # This substep's contacts, one row per touching wall in the scratch space work (columns:
    # normal x, y, bias, bounce, accumulated bias impulse, first contact) and iwork (the wall).
    # Indexed directly, not through slices: a view costs reference counting in the hot loop.
    for _ in range(n_sub):
        # 1. Integrate positions with the bias velocity of the last solve, then drop it.
        x = x + (vx + bvx) * h
        y = y + (vy + bvy) * h
        bvx, bvy = 0.0, 0.0
        # 2. Collide against every capsule (tiny scene: no broadphase needed).
        k = 0
        for w in range(n_w):
            # Bounding-box reject first (Chipmunk's broadphase does the same job).
            if x < walls[w, 6] or x > walls[w, 7] or y < walls[w, 8] or y > walls[w, 9]:
                continue
            sx, sy = walls[w, 2], walls[w, 3]
            t = (sx * (x - walls[w, 0]) + sy * (y - walls[w, 1])) * walls[w, 5]
            t = min(max(t, 0.0), 1.0)
            dx = walls[w, 0] + sx * t - x
            dy = walls[w, 1] + sy * t - y
            mind = r + walls[w, 4]
            d2 = dx * dx + dy * dy
            if d2 < mind * mind:
                d = np.sqrt(d2)
                if d > 0.0:
                    nx, ny = dx / d, dy / d
                else:  # coincident: push along the segment's normal
                    ln = np.sqrt(sx * sx + sy * sy)
                    nx, ny = sy / ln, -sx / ln
                # 3. Pre-step: n points from the marble into the wall.
                work[k, 0], work[k, 1] = nx, ny
                work[k, 2] = -bias_coef * min(0.0, d - mind + slop) / h
                work[k, 3] = -(vx * nx + vy * ny) * e
                work[k, 4] = 0.0
                # Not touching in the previous substep: no warm start; but like Chipmunk's cached
                # arbiter, the accumulated impulses are kept if the wall touches again within
                # COLLISION_PERSISTENCE substeps of its last contact.
                work[k, 5] = 1.0 if age[w] > 0 else 0.0
                if age[w] >= COLLISION_PERSISTENCE:
                    jacc[w, 0] = 0.0
                    jacc[w, 1] = 0.0
                iwork[k] = w
                k += 1
        for w in range(n_w):
            age[w] += 1
        for j in range(k):
            age[iwork[j]] = 0
        if k:
            touched = True
        # 4. Integrate velocities (unit mass: force = tilt acceleration).
        vx += ax * h
        vy += ay * h
        # 5. Warm start with the impulses cached from the last substep.
        for j in range(k):
            if work[j, 5] == 0.0:
                w = iwork[j]
                nx, ny = work[j, 0], work[j, 1]
                jx = nx * jacc[w, 0] - ny * jacc[w, 1]
                jy = ny * jacc[w, 0] + nx * jacc[w, 1]
                vx -= jx
                vy -= jy
        # 6. Sequential impulses (normal with bias, then friction), unit normal/tangent mass.
        for _it in range(n_iter):
            changed = False
            for j in range(k):
                w = iwork[j]
                nx, ny = work[j, 0], work[j, 1]
                vbn = -(bvx * nx + bvy * ny)
                vrn = -(vx * nx + vy * ny)
                vrt = -(vx * -ny + vy * nx)
                jbn_old = work[j, 4]
                work[j, 4] = max(jbn_old + (work[j, 2] - vbn), 0.0)
                jn_old = jacc[w, 0]
                jacc[w, 0] = max(jn_old + -(work[j, 3] + vrn), 0.0)
                jt_max = u * jacc[w, 0]
                jt_old = jacc[w, 1]
                jacc[w, 1] = min(max(jt_old + -vrt, -jt_max), jt_max)
                db = work[j, 4] - jbn_old
                djn, djt = jacc[w, 0] - jn_old, jacc[w, 1] - jt_old
                if db != 0.0 or djn != 0.0 or djt != 0.0:
                    changed = True
                    bvx -= nx * db
                    bvy -= ny * db
                    vx -= nx * djn - ny * djt
                    vy -= ny * djn + nx * djt
            if not changed:  # a fixed point: the remaining iterations would change nothing
                break
    state[0], state[1], state[2], state[3] = x, y, vx, vy
    vbias[0], vbias[1] = bvx, bvy
    return touched


@njit(cache=True, inline="always")
def lane_hole(x0: float, y0: float, state: np.ndarray, ph: PhysicsArrays) -> int:
    """The hole the marble crossed moving from (x0, y0) to where state is, or -1."""
    return hole_on_segment(x0, y0, state[0], state[1], ph.holes, ph.hole_r, ph.hole_near,
                           ph.hole_inv_cell, ph.consts.hole_reach_cm)


@njit(cache=True)
def lanes_step(states: np.ndarray, rates: np.ndarray, cs: Contacts, ph: PhysicsArrays,
               applied: np.ndarray, contact: np.ndarray, hole: np.ndarray) -> None:
    """``lane_step`` for every lane, writing applied rates, contact and hole index per lane."""
    dt = ph.consts.dt
    for i in range(states.shape[0]):
        x0, y0, b0x, b0y = states[i, 0], states[i, 1], states[i, 4], states[i, 5]
        contact[i] = lane_step(states[i], rates[i, 0], rates[i, 1], cs, i, ph)
        applied[i, 0] = (states[i, 4] - b0x) / dt
        applied[i, 1] = (states[i, 5] - b0y) / dt
        hole[i] = lane_hole(x0, y0, states[i], ph)


def physics_arrays(board: Board, p: PhysicsParams) -> PhysicsArrays:
    """The compiled physics' view of a board."""
    near, inv_cell = board.hole_grid
    return PhysicsArrays(consts=constants(board, p), walls=wall_table(board),
                         holes=np.ascontiguousarray(board.holes, dtype=float).reshape(-1, 2),
                         hole_r=float(board.spec.hole_radius_cm), hole_near=near,
                         hole_inv_cell=inv_cell)


class CompiledMarbleLanes:
    """``MarbleLanes``' interface (state, set_lanes, step, pos, vel, tilt) on the compiled
    engine. Lanes are independent arrays, so no tiles or shape filters are needed."""

    def __init__(self, board: Board, n_lanes: int, params: PhysicsParams | None = None):
        self.board = board
        self.params = p = params or PhysicsParams()
        self.n = n_lanes
        self.arrays = physics_arrays(board, p)
        self._s = np.zeros((n_lanes, 6))
        self._s[:, 0:2] = board.start
        self._contacts = new_contacts(n_lanes, len(self.arrays.walls))

    # Copies, as MarbleLanes' arrays are replaced (not changed in place) by each step.
    @property
    def pos(self) -> np.ndarray:
        return self._s[:, 0:2].copy()

    @property
    def vel(self) -> np.ndarray:
        return self._s[:, 2:4].copy()

    @property
    def tilt(self) -> np.ndarray:
        return self._s[:, 4:6].copy()

    def set_lanes(self, lanes: np.ndarray, pos: np.ndarray, vel: np.ndarray | None = None,
                  tilt: np.ndarray | None = None) -> None:
        """Teleport the given lanes (old contacts age out as a moved pymunk body's do)."""
        lanes = np.atleast_1d(lanes)
        self._s[lanes, 0:2] = np.broadcast_to(pos, (len(lanes), 2))
        self._s[lanes, 2:4] = 0.0 if vel is None else np.broadcast_to(vel, (len(lanes), 2))
        if tilt is not None:
            self._s[lanes, 4:6] = tilt

    def state(self) -> np.ndarray:
        """(n, 6) array mx, my, vx, vy, bx, by (cm, cm/s, rad)."""
        return self._s.copy()

    def step(self, rates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As ``MarbleLanes.step``: (applied rates, wall contact, hole index or -1) per lane."""
        applied = np.empty((self.n, 2))
        contact = np.empty(self.n, dtype=np.bool_)
        hole = np.empty(self.n, dtype=np.int64)
        rates = np.ascontiguousarray(np.broadcast_to(rates, (self.n, 2)), dtype=float)
        lanes_step(self._s, rates, self._contacts, self.arrays, applied, contact, hole)
        return applied, contact, hole


# --- a whole game step: the physics above, then the game's kernels ----------------------------

class GameArrays(NamedTuple):
    """Everything ``game_step`` reads about a board, its rules and its physics, taken from a
    ``MazeGames`` so both engines use the same preprocessed board (field, safe path points)."""

    physics: PhysicsArrays
    rules: RuleArrays


def game_arrays(games) -> GameArrays:  # games: MazeGames (import would be circular)
    """A ``MazeGames``' physics and rule arrays, for the compiled kernels."""
    return GameArrays(physics=physics_arrays(games.board, games.physics.params),
                      rules=games.arrays)


@njit(cache=True)
def game_step(state: np.ndarray, rate_x: float, rate_y: float, rec: GameRecord, cs: Contacts,
              i: int, ga: GameArrays) -> tuple[float, bool, bool, bool, bool]:
    """One control step of lane i's game (its state (6,), its entries of rec and cs): physics,
    then the paper's rules (``kernels.rules_step``, as ``MazeGames.step`` applies them per
    lane).

    Returns (progress cm along the path before any move, fell, stalled, done, timed out).
    """
    x0, y0 = state[0], state[1]
    lane_step(state, rate_x, rate_y, cs, i, ga.physics)
    return rules_step(state, lane_hole(x0, y0, state, ga.physics), rec, i, ga.rules)
