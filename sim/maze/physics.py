"""Marble physics: many independent games ("lanes") stepping in lockstep in one pymunk Space.

Units are cm, s, rad. The board is seen from above, so pymunk's gravity is zero; each lane's
tilt accelerates its marble like a rolling sphere, a = (5/7) g (sin(tilt) -/+ mu_rr cos(tilt))
per axis, applied as a velocity change before every physics substep. Walls are static shapes with
low restitution; marbles share one ShapeFilter group so lanes never touch each other. All lanes
are read and written with ``pymunk.batch`` using offsets from ``get_body_layout``.

Each lane rolls on its own copy of the walls, laid out as tiles side by side in the Space. Lanes
in lockstep tend to be in the same place (every game starts at the start); on one shared board
their marbles would overlap in pymunk's broadphase and every overlapping pair costs time even
though the group filter rejects it (300 lanes at the start: ~25x slower per step, see
``make bench``). On tiles the broadphase never pairs two marbles. Public positions are board
coordinates; the tile offset is internal.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pymunk
import pymunk.batch as pb
from pydantic import Field

from common.params import Params

from .board import Board

G_CM_S2 = 981.0
ROLLING = 5.0 / 7.0  # solid sphere rolling without slipping: a = (5/7) g sin(tilt)

MARBLE_GROUP = 1
_VEL = pb.BodyFields.VELOCITY
_POS_VEL = pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
_FORCE = pb.BodyFields.FORCE
_TILES_PER_AXIS = 32
_IDS = pb.BodyFields.BODY_ID
_ARB = (pb.ArbiterFields.BODY_A_ID | pb.ArbiterFields.BODY_B_ID
        | pb.ArbiterFields.CONTACT_COUNT)


class PhysicsParams(Params):
    """Physical constants (stand-ins from measured BRIO boards, docs/deviations.md)."""

    # Bounds: what the step arithmetic needs (dt = 1 / control_hz, dt / substeps) and what is
    # physical; a tilt limit above 90 degrees is not a board.
    control_hz: float = Field(60.0, gt=0)
    substeps: int = Field(4, ge=1)
    max_tilt_rad: float = Field(0.14, gt=0, lt=np.pi / 2)
    max_tilt_rate_rad_s: float = Field(2.0, gt=0)  # board actuator limit
    rolling_resistance: float = Field(0.0012, ge=0)  # mu_rr
    wall_restitution: float = Field(0.11, ge=0, le=1)
    wall_friction: float = Field(0.002, ge=0)
    iterations: int = Field(10, ge=1)
    collision_slop_cm: float = Field(0.01, ge=0)  # pymunk's 0.1 is a sixth of the marble radius
    tile_lanes: bool = True  # each lane on its own copy of the walls (see module docstring)
    # "pymunk" (this module) or "compiled" (sim.maze.compiled: the same algorithm in numba,
    # ~5x faster per lane-step, not bit-identical; capsule walls only).
    engine: Literal["pymunk", "compiled"] = "pymunk"

    @property
    def dt(self) -> float:
        return 1.0 / self.control_hz


def tilt_acceleration(tilt: np.ndarray, vel: np.ndarray, mu_rr: float, dt: float) -> np.ndarray:
    """Acceleration (cm/s^2) per axis over the next dt from tilt, with rolling resistance.

    a = (5/7) g (sin(tilt) - mu_rr cos(tilt) sign(v)). Where the tilt is too small to beat the
    resistance, the marble slows to rest within dt and then stays at rest (static case).
    """
    drive = (ROLLING * G_CM_S2) * np.sin(tilt)
    resist = (ROLLING * G_CM_S2 * mu_rr) * np.cos(tilt)
    acc = drive - resist * np.sign(vel)
    stop = np.abs(vel) / dt
    # np.minimum/np.maximum: np.clip costs several times more on small arrays (hot path).
    return np.where(np.abs(drive) <= resist, np.minimum(np.maximum(acc, -stop), stop), acc)


class MarbleLanes:
    """N marbles on one board, one per lane, in a single pymunk Space.

    State per lane: position (cm), velocity (cm/s), tilt (rad). ``step(rates)`` advances every lane
    by one control period. The single-game case is ``MarbleLanes(board, 1)``.
    """

    def __init__(self, board: Board, n_lanes: int, params: PhysicsParams | None = None):
        self.board = board
        self.params = p = params or PhysicsParams()
        self.n = n_lanes
        self.space = space = pymunk.Space()
        space.iterations = p.iterations
        space.collision_slop = p.collision_slop_cm
        # Pinned: a later pymunk may default to a vectorised solver with another contact order,
        # and sim.maze.compiled follows this one.
        space.solver_mode = pymunk.SolverMode.BASELINE
        self.offset = self._tile_offsets(n_lanes) if p.tile_lanes else np.zeros((n_lanes, 2))
        for off in np.unique(self.offset, axis=0):
            self._add_walls(space, off)
        r = board.spec.marble_radius_cm
        self.bodies: list[pymunk.Body] = []
        for lane in range(n_lanes):
            body = pymunk.Body(mass=1.0, moment=float("inf"))  # rolling handled by the 5/7 factor
            body.position = tuple(board.start + self.offset[lane])
            shape = pymunk.Circle(body, r)
            shape.elasticity = 1.0  # pymunk multiplies: wall elasticity carries the restitution
            shape.friction = 1.0
            shape.filter = pymunk.ShapeFilter(group=MARBLE_GROUP)
            space.add(body, shape)
            self.bodies.append(body)
        self._buf = pb.Buffer()
        self._arb_buf = pb.Buffer()
        pl = pb.get_body_layout(_POS_VEL)
        pos_off, vel_off = pl[pb.BodyFields.POSITION][0], pl[_VEL][0]
        self._pos_cols = slice(pos_off, pos_off + 2)
        self._vel_cols = slice(vel_off, vel_off + 2)
        # Batch records follow native body order, which also holds the space's static body: map
        # each lane to its record once. The static body's record keeps zero velocity.
        pb.get_space_bodies(space, _IDS, self._buf)
        ids = np.frombuffer(self._buf.int_buf(), dtype=np.uintp)
        record_of_id = {int(i): k for k, i in enumerate(ids)}
        rec = np.array([record_of_id[b.id] for b in self.bodies])
        self._n_rec = len(ids)
        # Lanes normally occupy consecutive records; then plain slices (views) replace fancy
        # indexing in the hot loop.
        contiguous = bool(np.all(np.diff(rec) == 1))
        self._rec = slice(int(rec[0]), int(rec[0]) + n_lanes) if contiguous else rec
        fl = pb.get_body_layout(_FORCE)
        self._force_in = np.zeros((self._n_rec, fl.float_stride))
        self._force_cols = slice(fl[_FORCE][0], fl[_FORCE][0] + 2)
        self._set_buf = pb.Buffer()
        self._set_buf.set_float_buf(self._force_in.reshape(-1))
        lane_ids = np.array([b.id for b in self.bodies], dtype=np.uintp)
        self._sorted_lane = np.argsort(lane_ids)  # arbiter body id -> lane by binary search
        self._sorted_ids = lane_ids[self._sorted_lane]
        self.pos = (board.start + self.offset) - self.offset
        self.vel = np.zeros((n_lanes, 2))
        self.tilt = np.zeros((n_lanes, 2))

    def _tile_offsets(self, n: int) -> np.ndarray:
        """Offsets (n, 2) of a 32 x 32 grid of board copies.

        Tile pitch is a power of two and every tile lies in [32 p, 64 p) on both axes, one
        binary exponent range: adding or removing an offset is then exact and pymunk rounds the
        same way on every tile, so a lane gives bit-identical results on any tile, in any lane
        count (a tile near 0 would carry finer rounding than one far away). Lanes beyond 1024
        share tiles round-robin (correct, only slower in the broadphase).
        """
        span = float(self.board.size.max()) + 4 * self.board.spec.wall_thickness_cm + 1.0
        pitch = 2.0 ** np.ceil(np.log2(span))
        k = np.arange(n) % (_TILES_PER_AXIS**2)
        grid = np.stack([k % _TILES_PER_AXIS, k // _TILES_PER_AXIS], axis=1)
        return (_TILES_PER_AXIS + grid) * pitch

    def _add_walls(self, space: pymunk.Space, off: np.ndarray) -> None:
        p, b = self.params, self.board
        static = space.static_body
        dx, dy = float(off[0]), float(off[1])
        shapes: list[pymunk.Shape] = []
        for x0, y0, x1, y1, r in b.capsules:
            shapes.append(pymunk.Segment(static, (x0 + dx, y0 + dy), (x1 + dx, y1 + dy), r))
        for x0, y0, x1, y1 in b.rects:
            x0, y0, x1, y1 = x0 + dx, y0 + dy, x1 + dx, y1 + dy
            shapes.append(pymunk.Poly(static, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]))
        for s in shapes:
            s.elasticity = p.wall_restitution
            s.friction = p.wall_friction
        space.add(*shapes)

    # --- state access ------------------------------------------------------------------------
    def set_lanes(self, lanes: np.ndarray, pos: np.ndarray, vel: np.ndarray | None = None,
                  tilt: np.ndarray | None = None) -> None:
        """Teleport the given lanes (a reset, a move past a hole); rare, so per-body is fine."""
        lanes = np.atleast_1d(lanes)
        pos = np.broadcast_to(pos, (len(lanes), 2))
        vel = np.zeros((len(lanes), 2)) if vel is None else np.broadcast_to(vel, (len(lanes), 2))
        inside = pos + self.offset[lanes]  # rounded to the tile's precision ...
        for k, lane in enumerate(lanes):
            body = self.bodies[lane]
            body.position = (float(inside[k, 0]), float(inside[k, 1]))
            body.velocity = (float(vel[k, 0]), float(vel[k, 1]))
            self.space.reindex_shapes_for_body(body)
        self.pos[lanes] = inside - self.offset[lanes]  # ... so report what pymunk holds
        self.vel[lanes] = vel
        if tilt is not None:
            self.tilt[lanes] = tilt

    def state(self) -> np.ndarray:
        """(n, 6) array mx, my, vx, vy, bx, by (cm, cm/s, rad)."""
        return np.concatenate([self.pos, self.vel, self.tilt], axis=1)

    # --- stepping ----------------------------------------------------------------------------
    def step(self, rates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance all lanes one control period with tilt rates (n, 2) rad/s.

        Returns (applied rates after the rate limit and tilt clip, wall contact per lane, index of
        the hole each lane's marble entered, -1 if none). Contact is ground truth from pymunk
        arbiters touching after any substep; holes are checked along the straight line moved
        during the period so a fast marble cannot skip over one.
        """
        p = self.params
        r_max, t_max = p.max_tilt_rate_rad_s, p.max_tilt_rad
        rates = np.minimum(np.maximum(np.reshape(rates, (self.n, 2)), -r_max), r_max)
        new_tilt = np.minimum(np.maximum(self.tilt + rates * p.dt, -t_max), t_max)
        applied = (new_tilt - self.tilt) / p.dt
        self.tilt = new_tilt
        # The tilt force is constant over the period, so it is written once and re-applied before
        # each substep (pymunk clears forces after every step); no per-substep reads are needed.
        acc = tilt_acceleration(new_tilt, self.vel, p.rolling_resistance, p.dt)
        self._force_in[self._rec, self._force_cols] = acc  # unit mass: force = acceleration
        h = p.dt / p.substeps
        self._arb_buf.clear()
        for _ in range(p.substeps):
            pb.set_space_bodies(self.space, _FORCE, self._set_buf)
            self.space.step(h)
            pb.get_space_arbiters(self.space, _ARB, self._arb_buf)  # appends; read once below
        contact = self._contacts()
        self._buf.clear()
        pb.get_space_bodies(self.space, _POS_VEL, self._buf)
        raw = np.frombuffer(self._buf.float_buf(), dtype=np.float64)
        raw = raw.reshape(self._n_rec, -1)[self._rec]
        old = self.pos
        self.pos, self.vel = raw[:, self._pos_cols] - self.offset, raw[:, self._vel_cols]
        return applied, contact, self.board.hole_on_segment(old, self.pos)

    def _contacts(self) -> np.ndarray:
        """Per lane: did its marble touch a wall in any substep (arbiters with contact points)."""
        rec = np.frombuffer(self._arb_buf.int_buf(), dtype=np.uintp).reshape(-1, 3)
        hit = np.zeros(self.n, dtype=bool)
        if len(rec):
            # Cached arbiters linger a few steps after separation with zero contact points.
            ids = rec[rec[:, 2] > 0, :2].ravel()
            k = np.clip(np.searchsorted(self._sorted_ids, ids), 0, self.n - 1)
            hit[self._sorted_lane[k[self._sorted_ids[k] == ids]]] = True
        return hit
