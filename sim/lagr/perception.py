"""Simulated perception: a stereo-built obstacle map, and the learner's polar range rays.

The sensor looks forward from the robot centre with a limited field of view and range. Each
sensor frame casts fine rays through the *true* occupancy grid: cells up to and including the
first obstacle along a ray are observed (so obstacles hide what is behind them), with optional
false gaps (an obstacle cell reported free) and false obstacles (a free cell reported occupied),
drawn per cell and frame. Observations enter the robot's map only ``lag_s`` after they were
taken, and cells keep their last observation when out of view, like the LAGR map. The
learner's features are range rays cast in that perceived map (:func:`cast_rays`, vectorised
numpy: every sample point of every ray at once).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from pydantic import Field

from common.params import Params

from .world import Grid


class PerceptionParams(Params):
    """The stereo sensor and the map it builds (all noise terms default to the paper's trouble)."""

    cell_m: float = Field(0.1, gt=0)
    fov_deg: float = Field(120.0, gt=0, le=360)
    range_m: float = Field(7.0, gt=0)
    sensor_hz: float = Field(5.0, gt=0)
    sensor_ray_deg: float = Field(0.75, gt=0)  # angular spacing of the visibility rays
    lag_s: float = Field(0.4, ge=0)
    false_gap_p: float = Field(0.05, ge=0, le=1)  # per observed obstacle cell per frame
    false_obstacle_p: float = Field(0.0005, ge=0, le=1)  # per observed free cell per frame

    def noiseless(self) -> PerceptionParams:
        """The same sensor without lag, false gaps or false obstacles."""
        return self.model_copy(update={"lag_s": 0.0, "false_gap_p": 0.0, "false_obstacle_p": 0.0})


class RayParams(Params):
    """The learner's features: *n_rays* evenly spread over *spread_deg*, capped at max range."""

    n_rays: int = Field(60, ge=2)
    spread_deg: float = Field(180.0, gt=0, le=360)
    max_range_m: float = Field(5.0, gt=0)

    def angles(self) -> np.ndarray:
        """Ray directions relative to the heading (rad), right to left, centres of equal bins."""
        step = np.radians(self.spread_deg) / self.n_rays
        return (np.arange(self.n_rays) + 0.5) * step - np.radians(self.spread_deg) / 2


def _samples(grid: Grid, x: float, y: float, directions: np.ndarray, max_range: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample distances along rays, flat cell index of each sample, and which are in the grid."""
    step = grid.cell / 2
    r = np.arange(1, int(np.ceil(max_range / step)) + 1) * step
    r[-1] = min(r[-1], max_range)
    # In cell units; truncation equals floor wherever the sample is inside the grid (>= 0).
    fx = (x - grid.x0) / grid.cell + np.cos(directions)[:, None] * (r / grid.cell)
    fy = (y - grid.y0) / grid.cell + np.sin(directions)[:, None] * (r / grid.cell)
    nx, ny = grid.shape
    valid = (fx >= 0) & (fx < nx) & (fy >= 0) & (fy < ny)
    flat = fx.astype(np.intp) * ny + fy.astype(np.intp)
    return r, np.where(valid, flat, 0), valid


def first_hits(occ: np.ndarray, grid: Grid, x: float, y: float, directions: np.ndarray,
               max_range: float) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Index of the first occupied sample per ray (n_samples if none), and the sample arrays."""
    r, flat, valid = _samples(grid, x, y, directions, max_range)
    hit = occ.ravel()[flat] & valid
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(r))
    return first, (r, flat, valid)


def cast_rays(occ: np.ndarray, grid: Grid, pose: tuple[float, float, float],
              angles: np.ndarray, max_range: float) -> np.ndarray:
    """Range (m) to the first occupied cell along each ray, *max_range* when nothing is hit.

    Rays start at the pose and are sampled every half cell, so a range is the distance to the
    first sample inside an occupied cell (exact to within half a cell of the cell boundary).
    Outside the grid counts as free.
    """
    x, y, th = pose
    first, (r, *_rest) = first_hits(occ, grid, x, y, th + np.asarray(angles), max_range)
    return np.where(first < len(r), r[np.minimum(first, len(r) - 1)], max_range)


class ObstacleMap:
    """The robot's perceived obstacle map, updated from sensor frames with lag and noise."""

    def __init__(self, truth: np.ndarray, grid: Grid, params: PerceptionParams,
                 rng: np.random.Generator) -> None:
        self.truth, self.grid, self.p, self.rng = truth, grid, params, rng
        self.occ = np.zeros(truth.shape, bool)  # unknown counts as free
        # Cells some applied frame covered, whatever it reported: where the robot has looked.
        self.seen = np.zeros(truth.shape, bool)
        n = max(int(round(params.fov_deg / params.sensor_ray_deg)), 1)
        half = np.radians(params.fov_deg) / 2
        self._rel = (np.arange(n) + 0.5) * (2 * half / n) - half
        self._pending: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._next_frame = 0.0

    def reset(self) -> None:
        """Forget everything (a new course or a new run)."""
        self.occ[:] = False
        self.seen[:] = False
        self._pending.clear()
        self._next_frame = 0.0

    def observe(self, pose: tuple[float, float, float], t: float) -> None:
        """Take a sensor frame if one is due at time *t*, and apply observations older than lag."""
        if t + 1e-9 >= self._next_frame:
            self._next_frame = t + 1.0 / self.p.sensor_hz
            self._pending.append((t, *self._frame(pose)))
        while self._pending and t + 1e-9 >= self._pending[0][0] + self.p.lag_s:
            _, flat, value = self._pending.popleft()
            self.occ.ravel()[flat] = value  # occ is C-contiguous, so ravel() is a view
            self.seen.ravel()[flat] = True

    def _frame(self, pose: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Cells seen in one frame and what the sensor reports for them."""
        x, y, th = pose
        first, (r, flat, valid) = first_hits(self.truth, self.grid, x, y, th + self._rel,
                                             self.p.range_m)
        seen = (np.arange(len(r))[None, :] <= first[:, None]) & valid
        flat = flat[seen]
        value = self.truth.ravel()[flat]
        p = self.p
        if p.false_gap_p > 0 or p.false_obstacle_p > 0:
            u = self.rng.random(value.shape)  # one draw per cell: a gap or a false obstacle
            value = np.where(value, ~(u < p.false_gap_p), u < p.false_obstacle_p)
        return flat, value

    def rays(self, pose: tuple[float, float, float], rays: RayParams) -> np.ndarray:
        """The learner's range features at *pose* in the perceived map."""
        return cast_rays(self.occ, self.grid, pose, rays.angles(), rays.max_range_m)
