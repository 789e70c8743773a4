"""Simulated perception: a stereo-built obstacle map, and the learner's polar range rays.

The sensor looks forward from the robot centre with a limited field of view and range. Each
sensor frame casts fine rays through the *true* occupancy grid: cells up to and including the
first obstacle along a ray are observed (so obstacles hide what is behind them), with optional
false gaps (an obstacle cell reported free) and false obstacles (a free cell reported occupied),
drawn per cell and frame. Observations enter the robot's map only ``lag_s`` after they were
taken, and cells keep their last observation when out of view, like the LAGR map. The
learner's features are range rays cast in that perceived map (:func:`cast_rays`).

A ray is sampled every half cell and walked until its first occupied sample (compiled: a
sensor frame and the learner's rays ran on every physics tick's pose, and computing every
sample of every ray in numpy was a third of a LAGR run's time). The samples' coordinates are
the same floating-point operations as the numpy reference in the tests, so the maps and
ranges are the same bits.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numba import njit
from pydantic import Field

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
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


def _sample_ranges(grid: Grid, max_range: float) -> np.ndarray:
    """Sample distances along a ray (m): every half cell, the last capped at *max_range*."""
    step = grid.cell / 2
    r = np.arange(1, int(np.ceil(max_range / step)) + 1) * step
    r[-1] = min(r[-1], max_range)
    return r


@njit(cache=True)  # the cache is keyed by the compiled sources (common.jit_cache)
def _walk(occ: np.ndarray, nx: int, ny: int, bx: float, by: float, cos: np.ndarray,
          sin: np.ndarray, rc: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, int]:
    """Each ray's first occupied sample (len(rc) if none), and into *cells* the flat index of
    every sample inside the grid up to and including it, ray by ray (returns their count).
    Sample j of ray i is at cell coordinates (bx + cos[i] rc[j], by + sin[i] rc[j]); outside
    the grid counts as free; truncation is the floor inside it (coordinates >= 0)."""
    n_rays, n = cos.shape[0], rc.shape[0]
    first = np.full(n_rays, n, dtype=np.int64)
    k = 0
    for i in range(n_rays):
        for j in range(n):
            fx = bx + cos[i] * rc[j]
            fy = by + sin[i] * rc[j]
            if fx >= 0 and fx < nx and fy >= 0 and fy < ny:
                flat = int(fx) * ny + int(fy)
                cells[k] = flat
                k += 1
                if occ[flat]:
                    first[i] = j
                    break
    return first, k


def first_hits(occ: np.ndarray, grid: Grid, x: float, y: float, directions: np.ndarray,
               max_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index of the first occupied sample per ray (n_samples if none), the sample distances,
    and the flat indices of the grid cells the rays pass through up to their first hit."""
    r = _sample_ranges(grid, max_range)
    nx, ny = grid.shape
    cells = np.empty(len(directions) * len(r), dtype=np.int64)
    first, k = _walk(occ.ravel(), nx, ny, (x - grid.x0) / grid.cell, (y - grid.y0) / grid.cell,
                     np.cos(directions), np.sin(directions), r / grid.cell, cells)
    return first, r, cells[:k]


def cast_rays(occ: np.ndarray, grid: Grid, pose: tuple[float, float, float],
              angles: np.ndarray, max_range: float) -> np.ndarray:
    """Range (m) to the first occupied cell along each ray, *max_range* when nothing is hit.

    Rays start at the pose and are sampled every half cell, so a range is the distance to the
    first sample inside an occupied cell (exact to within half a cell of the cell boundary).
    Outside the grid counts as free.
    """
    x, y, th = pose
    first, r, _ = first_hits(occ, grid, x, y, th + np.asarray(angles), max_range)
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
        _, _, flat = first_hits(self.truth, self.grid, x, y, th + self._rel, self.p.range_m)
        value = self.truth.ravel()[flat]
        p = self.p
        if p.false_gap_p > 0 or p.false_obstacle_p > 0:
            u = self.rng.random(value.shape)  # one draw per cell: a gap or a false obstacle
            value = np.where(value, ~(u < p.false_gap_p), u < p.false_obstacle_p)
        return flat, value

    def rays(self, pose: tuple[float, float, float], rays: RayParams) -> np.ndarray:
        """The learner's range features at *pose* in the perceived map."""
        return cast_rays(self.occ, self.grid, pose, rays.angles(), rays.max_range_m)
