"""Geodesic distance-to-goal over a board, and the path line.

"Distance travelled along the path toward the goal" (the rewards of the paper's learners and the
no-progress rule) needs a distance in cm that respects walls everywhere on the board: Dijkstra
from the goal on an 8-connected grid of marble-centre positions, interpolated bilinearly between
cells. The path line (where a marble is put back after a fall) comes from a second Dijkstra in
which cells near holes and very close to walls cost more, so it keeps clear of holes and runs
down corridors the way the line printed on a Labyrinth board does.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra

from common.params import Params

from .board import Board, BoardError
from .kernels import field_values


class ProgressParams(Params):
    """Grid and cost shaping of the distance field (documented in the README)."""

    cell_cm: float = 0.25
    hole_margin_cm: float = 0.6  # beyond hole radius + marble radius, cells near holes cost more
    hole_cost: float = 8.0
    centre_pull_cm: float = 1.2  # cells closer than this to a wall (beyond contact) cost more
    centre_cost: float = 1.0


class ProgressField:
    """Geodesic distance (cm) from any marble position to the goal, respecting walls."""

    def __init__(self, board: Board, params: ProgressParams | None = None):
        self.board = board
        self.params = params = params or ProgressParams()
        h = params.cell_cm
        w_cm, h_cm = board.spec.size_cm
        self.nx, self.ny = int(round(w_cm / h)) + 1, int(round(h_cm / h)) + 1
        xs, ys = np.arange(self.nx) * h, np.arange(self.ny) * h
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        pts = np.stack([gx, gy], axis=-1)
        clearance = board.wall_distance(pts) - board.spec.marble_radius_cm
        free = clearance > 0.0
        cost = 1.0 + params.centre_cost * np.clip(1 - clearance / params.centre_pull_cm, 0, 1)
        if len(board.holes):
            dh = np.min(np.linalg.norm(pts[..., None, :] - board.holes, axis=-1), axis=-1)
            near = board.spec.hole_radius_cm + board.spec.marble_radius_cm + params.hole_margin_cm
            cost = cost + params.hole_cost * np.clip(1 - (dh - board.spec.hole_radius_cm)
                                                    / (near - board.spec.hole_radius_cm), 0, 1)
        self.free = free
        self._idx = np.full(free.shape, -1)  # grid cell -> graph node (free cells only)
        self._idx[free] = np.arange(free.sum())
        _, self._pred = self._dijkstra(free, cost, h)  # shaped costs: only the path is used
        dist, _ = self._dijkstra(free, np.ones_like(cost), h)
        if not np.isfinite(dist[self._cell(board.start)]):
            raise BoardError(f"{board.source}: goal: not reachable from start")
        # Outside the free region (inside walls, or cut-off pockets) use the nearest free cell's
        # value plus the straight distance to it, so the field is defined on the whole board.
        ok = np.isfinite(dist)
        edt, (ix, iy) = ndimage.distance_transform_edt(~ok, return_indices=True)
        self.dist = np.ascontiguousarray(np.where(ok, dist, dist[ix, iy] + edt * h))
        self.inv_cell = 1.0 / h

    def _cell(self, p: np.ndarray) -> tuple[int, int]:
        h = self.params.cell_cm
        i = int(np.clip(round(p[0] / h), 0, self.nx - 1))
        j = int(np.clip(round(p[1] / h), 0, self.ny - 1))
        return i, j

    def _dijkstra(self, free: np.ndarray, cost: np.ndarray, h: float
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Distance from the goal on the grid (inf off the free region) and node predecessors."""
        idx = self._idx
        rows, cols, wts = [], [], []
        for di, dj in [(1, 0), (0, 1), (1, 1), (1, -1)]:
            fa, fb = _shifted_pairs(free, di, dj)
            ia, ib = _shifted_pairs(idx, di, dj)
            ca, cb = _shifted_pairs(cost, di, dj)
            both = fa & fb
            rows.append(ia[both])
            cols.append(ib[both])
            wts.append(h * np.hypot(di, dj) * 0.5 * (ca[both] + cb[both]))
        n = int(free.sum())
        edges = (np.concatenate(rows), np.concatenate(cols))
        graph = sparse.coo_matrix((np.concatenate(wts), edges), shape=(n, n)).tocsr()
        gi, gj = self._cell(self.board.goal_center)
        if not free[gi, gj]:
            raise BoardError(f"{self.board.source}: goal.center: inside a wall")
        d, pred = dijkstra(graph, directed=False, indices=int(idx[gi, gj]),
                           return_predecessors=True)
        out = np.full(free.shape, np.inf)
        out[free] = d
        return out, pred

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """Distance to goal (cm) at points p (..., 2), bilinear between grid cells
        (``kernels.field_at``, the value the game rules use)."""
        p = np.asarray(p, dtype=float)
        flat = np.ascontiguousarray(p.reshape(-1, 2))
        out = np.empty(len(flat))
        field_values(self.dist, self.inv_cell, flat, out)
        return out.reshape(p.shape[:-1])

    def path_from(self, p: np.ndarray, spacing_cm: float = 0.5) -> np.ndarray:
        """Polyline (n, 2) of the shortest cost path from p to the goal, resampled evenly."""
        i, j = self._cell(np.asarray(p, dtype=float))
        node = self._idx[i, j]
        if node < 0:
            raise ValueError(f"point {p} is not on a free cell")
        cells = np.argwhere(self._idx >= 0)  # node number -> (i, j) in the same order
        nodes = [node]
        while self._pred[nodes[-1]] >= 0:
            nodes.append(self._pred[nodes[-1]])
        pts = cells[np.asarray(nodes)] * self.params.cell_cm
        return resample(pts.astype(float), spacing_cm)


def _shifted_pairs(arr: np.ndarray, di: int, dj: int) -> tuple[np.ndarray, np.ndarray]:
    """Views of arr at (i, j) and (i + di, j + dj) over all index pairs inside the grid."""
    nx, ny = arr.shape
    i0, i1, j0, j1 = max(0, -di), nx - max(0, di), max(0, -dj), ny - max(0, dj)
    return arr[i0:i1, j0:j1], arr[i0 + di:i1 + di, j0 + dj:j1 + dj]


def resample(poly: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a polyline at (about) even arc-length spacing, keeping both ends."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.ceil(s[-1] / spacing)) + 1)
    t = np.linspace(0, s[-1], n)
    return np.stack([np.interp(t, s, poly[:, 0]), np.interp(t, s, poly[:, 1])], axis=1)
