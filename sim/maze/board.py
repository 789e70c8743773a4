"""Marble-maze boards: YAML description, validation and geometry queries.

Coordinates are cm with the origin at the lower-left inner corner of the field; x to the right,
y up. A wall is a capsule (segment centre line plus half the wall thickness) or an axis-aligned
rectangle; the outer frame is always added. Holes are discs: the marble falls when its centre is
inside one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, ValidationError

# Params: finite numbers only (an inf or NaN coordinate makes every geometry query NaN).
from common.params import Params
from common.suggest import did_you_mean
from common.yaml_safe import YamlError, load_yaml_file

from .kernels import holes_on_segments

Point = tuple[float, float]
# A board is a table-top game (the BRIO labyrinth: 28 x 23.5 cm): at most 2 m a side, so the
# reachability and progress grids (0.25 cm cells) stay a few hundred MB at worst.
MAX_BOARD_CM = 200.0
Length = Annotated[float, Field(gt=0, le=MAX_BOARD_CM)]
MAX_ITEMS = 1000  # walls, rects, holes, route steps (the labyrinth: 17 holes, 20 walls)


class BoardError(ValueError):
    """Invalid board file; the message is one line naming the file and the key."""


class GoalSpec(Params):
    """Goal region: a disc the marble centre must enter."""

    center: Point
    radius: Length


class RouteStep(Params):
    """One waypoint of the teacher's plan (privileged knowledge of a human who knows the board).

    ``guide``: roll to the point without seeking walls; ``wall``: roll there held against the
    nearest wall; ``corner``: roll into the corner at the point and wait until the marble is still.
    """

    at: Point
    mode: Literal["guide", "wall", "corner"] = "guide"


class BoardSpec(Params):
    """The YAML schema of a board."""

    name: str = Field(max_length=200)
    size_cm: tuple[Length, Length] = (28.0, 23.5)
    wall_thickness_cm: float = Field(0.5, gt=0, le=10)
    marble_radius_cm: float = Field(0.6, gt=0, le=10)
    hole_radius_cm: float = Field(0.75, gt=0, le=10)
    walls: list[tuple[float, float, float, float]] = Field(
        default_factory=list, max_length=MAX_ITEMS,
        description="capsule walls: x0, y0, x1, y1 of the centre line"
    )
    rects: list[tuple[float, float, float, float]] = Field(
        default_factory=list, max_length=MAX_ITEMS,
        description="rectangular walls: x0, y0, x1, y1 corners"
    )
    holes: list[Point] = Field(default_factory=list, max_length=MAX_ITEMS)
    start: Point
    goal: GoalSpec
    path: list[Point] | None = Field(None, max_length=10 * MAX_ITEMS)
    teacher_route: list[RouteStep] | None = Field(None, max_length=MAX_ITEMS)
    # The window of playing times (s) a teacher game needs to enter the database on this
    # board (``maze demos``); None: relative to the teacher's own median time here.
    teacher_window_s: tuple[float, float] | None = None


_GRID_CM = 0.25  # reachability grid: the cell of sim.maze.progress.ProgressField


def _fmt(p: Iterable[float]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in p) + ")"


def board_problem(board: Board) -> tuple[str, str] | None:
    """The first reason *board* cannot be played, as (key path, what), or None.

    Checked at load time so a bad board fails before any game runs: every coordinate inside
    the field, holes apart, the start and the goal clear of walls and holes, and the goal
    reachable from the start for the marble (a flood fill on a grid of free space).
    """
    s = board.spec
    w, h = s.size_cm
    r_m, r_h = s.marble_radius_cm, s.hole_radius_cm

    def inside(p: Iterable[float], closed: bool) -> bool:
        x, y = p
        return (0 <= x <= w and 0 <= y <= h) if closed else (0 < x < w and 0 < y < h)

    field = f"the {w:g} x {h:g} cm field"
    for key, (x, y) in [("start", s.start), ("goal.center", s.goal.center)]:
        if not inside((x, y), closed=False):
            return key, f"{_fmt((x, y))} lies outside {field}"
    for kind, items in (("walls", s.walls), ("rects", s.rects)):
        for i, (x0, y0, x1, y1) in enumerate(items):
            for end in ((x0, y0), (x1, y1)):
                if not inside(end, closed=True):
                    return f"{kind}.{i}", f"end {_fmt(end)} lies outside {field}"
            if kind == "rects" and (x0 == x1 or y0 == y1):
                return f"{kind}.{i}", "has zero width or height"
    for i, (x0, y0, x1, y1) in enumerate(s.walls):
        if x0 == x1 and y0 == y1:
            return f"walls.{i}", "has zero length (both ends at the same point)"
    for i, p in enumerate(s.holes):
        if not inside(p, closed=False):
            return f"holes.{i}", f"{_fmt(p)} lies outside {field}"
    holes = board.holes
    if len(holes) > 1:
        d = np.linalg.norm(holes[:, None] - holes[None], axis=-1)
        d[np.tril_indices(len(holes))] = np.inf
        i, j = np.unravel_index(np.argmin(d), d.shape)
        if d[i, j] < 2 * r_h:
            return f"holes.{j}", (f"overlaps holes.{i} (centres {d[i, j]:.2f} cm apart, "
                                  f"hole radius {r_h:g} cm)")
    for key, p in (("start", board.start), ("goal.center", board.goal_center)):
        clear = float(board.wall_distance(p[None])[0])
        if clear < r_m:
            return key, (f"{_fmt(p)} is inside or against a wall ({clear:.2f} cm from it; "
                         f"the marble's radius is {r_m:g} cm)")
        hole = int(board.hole_index(p[None])[0])
        if hole >= 0:
            return key, f"{_fmt(p)} is in holes.{hole} {_fmt(s.holes[hole])}"
    for kind, pts in (("path", s.path or []),
                      ("teacher_route", [st.at for st in s.teacher_route or []])):
        for i, p in enumerate(pts):
            if not inside(p, closed=True):
                return f"{kind}.{i}", f"{_fmt(p)} lies outside {field}"
    lo, hi = s.teacher_window_s or (0.0, 1.0)
    if not 0 <= lo < hi <= 86_400:
        return "teacher_window_s", f"expected 0 <= min < max <= 86400, got {_fmt((lo, hi))}"
    # A start inside (or touching) the goal makes one-step "games": nothing to learn from.
    gap = float(np.linalg.norm(board.start - board.goal_center)) - s.goal.radius
    if gap <= r_m:
        return "start", (f"{_fmt(s.start)} is inside or against the goal (goal.center "
                         f"{_fmt(s.goal.center)}, radius {s.goal.radius:g} cm): a game would "
                         "end at once")
    if not _reachable(board):
        return "goal", (f"not reachable from the start for a {r_m:g} cm marble (walls and "
                        "holes close every way)")
    return None


def _reachable(board: Board) -> bool:
    """Whether some free grid cell in the goal disc connects to the start's cell.

    Free: the marble's centre at least its radius from every wall surface and outside every
    hole; cells 8-connected, as the progress field's graph.
    """
    from scipy import ndimage

    w, h = board.spec.size_cm
    nx, ny = int(round(w / _GRID_CM)) + 1, int(round(h / _GRID_CM)) + 1
    gx, gy = np.meshgrid(np.arange(nx) * _GRID_CM, np.arange(ny) * _GRID_CM, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    free = (board.wall_distance(pts) > board.spec.marble_radius_cm) & (board.hole_index(pts) < 0)
    labels, _ = ndimage.label(free.reshape(nx, ny), structure=np.ones((3, 3)))
    # The start's cell, or a free neighbour (a start just clear of a wall may round onto one).
    i, j = np.clip(np.round(board.start / _GRID_CM).astype(int), 0, [nx - 1, ny - 1])
    near = labels[max(i - 1, 0): i + 2, max(j - 1, 0): j + 2]
    starts = set(near[near > 0].tolist())
    in_goal = board.in_goal(pts).reshape(nx, ny)
    return bool(starts & set(labels[in_goal & (labels > 0)].tolist()))


@dataclass(frozen=True)
class Board:
    """A validated board with vectorised geometry queries (all numpy, no pymunk)."""

    spec: BoardSpec
    source: str = "<memory>"

    # --- loading ---------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> Board:
        """Read and validate a board YAML file; raises BoardError with file and key."""
        path = Path(path)
        try:
            # Duplicate keys, deep nesting, aliases and size bounded (common.yaml_safe).
            raw, _ = load_yaml_file(path)
        except FileNotFoundError:
            raise BoardError(f"{path}: board file not found") from None
        except IsADirectoryError:
            raise BoardError(f"{path}: is a directory, not a board file") from None
        except YamlError as exc:
            raise BoardError(f"{path}: {exc}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise BoardError(f"{path}: cannot read: {' '.join(str(exc).split())}") from None
        if not isinstance(raw, dict):
            raise BoardError(f"{path}: (top level): expected a mapping of board keys, got "
                             f"{type(raw).__name__}")
        try:
            spec = BoardSpec.model_validate(raw)
        except ValidationError as exc:
            err = exc.errors()[0]
            key = ".".join(str(p) for p in err["loc"]) or "(top level)"
            msg = err["msg"]
            if err.get("type") == "extra_forbidden":
                holder = GoalSpec if err["loc"][:1] == ("goal",) else BoardSpec
                msg = "unknown key" + did_you_mean(str(err["loc"][-1]), holder.model_fields)
            raise BoardError(f"{path}: {key}: {msg}") from None
        board = cls(spec, str(path))
        problem = board_problem(board)
        if problem is not None:
            raise BoardError(f"{path}: {problem[0]}: {problem[1]}")
        return board

    # --- geometry --------------------------------------------------------------------------
    @property
    def size(self) -> np.ndarray:
        return np.asarray(self.spec.size_cm, dtype=float)

    @cached_property
    def capsules(self) -> np.ndarray:
        """(n, 5) array x0, y0, x1, y1, radius of every capsule wall, frame included."""
        w, h = self.spec.size_cm
        r = self.spec.wall_thickness_cm / 2
        # Frame centre lines sit half a thickness outside the field so its inner faces are 0, w, h.
        frame = [(-r, -r, w + r, -r), (w + r, -r, w + r, h + r),
                 (w + r, h + r, -r, h + r), (-r, h + r, -r, -r)]
        rows = [(*seg, r) for seg in frame + list(self.spec.walls)]
        return np.asarray(rows, dtype=float)

    @cached_property
    def rects(self) -> np.ndarray:
        """(n, 4) array x_min, y_min, x_max, y_max of rectangular walls."""
        out = [(min(a, c), min(b, d), max(a, c), max(b, d)) for a, b, c, d in self.spec.rects]
        return np.asarray(out, dtype=float).reshape(-1, 4)

    @cached_property
    def holes(self) -> np.ndarray:
        return np.asarray(self.spec.holes, dtype=float).reshape(-1, 2)

    @property
    def start(self) -> np.ndarray:
        return np.asarray(self.spec.start, dtype=float)

    @property
    def goal_center(self) -> np.ndarray:
        return np.asarray(self.spec.goal.center, dtype=float)

    def wall_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance (cm) from points p (..., 2) to the nearest wall surface (negative inside)."""
        d, _ = self.nearest_wall_point(p)
        return d

    def wall_surfaces(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (P, W) from each point to each wall surface and the nearest points
        (P, W, 2) on those surfaces, for points p (P, 2); negative distances are inside a wall."""
        flat = np.asarray(p, dtype=float).reshape(-1, 2)
        c = self.capsules
        a, b, r = c[:, 0:2], c[:, 2:4], c[:, 4]
        ab = b - a
        t = np.einsum("pwk,wk->pw", flat[:, None, :] - a[None], ab) / np.einsum("wk,wk->w", ab, ab)
        foot = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]  # closest centre-line points
        vec = flat[:, None, :] - foot
        dist_c = np.linalg.norm(vec, axis=-1)
        surf_d = dist_c - r[None]
        surf_p = foot - vec / np.maximum(dist_c, 1e-12)[..., None] * -r[None, :, None]
        if len(self.rects):
            lo, hi = self.rects[None, :, 0:2], self.rects[None, :, 2:4]
            q = np.clip(flat[:, None, :], lo, hi)  # closest point of each box
            outside = np.linalg.norm(flat[:, None, :] - q, axis=-1)
            depth = np.minimum(flat[:, None] - lo, hi - flat[:, None]).min(-1)
            surf_d = np.concatenate([surf_d, np.where(outside > 0, outside, -depth)], axis=1)
            surf_p = np.concatenate([surf_p, q], axis=1)
        return surf_d, surf_p

    def nearest_wall_point(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance to the nearest wall surface and the nearest surface point, per point."""
        p = np.asarray(p, dtype=float)
        surf_d, surf_p = self.wall_surfaces(p)
        idx = np.argmin(surf_d, axis=1)
        rows = np.arange(len(idx))
        return (surf_d[rows, idx].reshape(p.shape[:-1]), surf_p[rows, idx].reshape(p.shape))

    def hole_index(self, p: np.ndarray) -> np.ndarray:
        """Index of the hole whose radius contains each point's centre, or -1."""
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        if not len(self.holes):
            return np.full(len(p), -1)
        d2 = ((p[:, None, :] - self.holes[None]) ** 2).sum(-1)
        inside = d2 < self.spec.hole_radius_cm**2
        return np.where(inside.any(1), inside.argmax(1), -1)

    def hole_on_segment(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Index of a hole the centre passes over moving straight from p0 to p1 (M, 2), or -1.

        Hot path (every control step, every lane): ``kernels.hole_on_segment``, the test the
        compiled engine runs too; ``hole_grid`` tells it which moves can have crossed a hole.
        """
        p0 = np.ascontiguousarray(p0, dtype=float).reshape(-1, 2)
        p1 = np.ascontiguousarray(p1, dtype=float).reshape(-1, 2)
        out = np.empty(len(p1), dtype=np.int64)
        near, inv_cell = self.hole_grid
        holes_on_segments(p0, p1, self.holes, float(self.spec.hole_radius_cm), near, inv_cell,
                          self.HOLE_REACH_CM, out)
        return out

    HOLE_REACH_CM = 1.0  # moves longer than this (60 cm/s at 60 Hz) always get the exact test

    @cached_property
    def hole_grid(self) -> tuple[np.ndarray, float]:
        """Cells (bool grid) from which a move of up to HOLE_REACH_CM could end having crossed
        a hole, and the inverse cell size; one False cell on a board without holes."""
        if not len(self.holes):
            return np.zeros((1, 1), dtype=bool), 1.0
        cell, reach = 0.25, self.HOLE_REACH_CM
        nx, ny = (self.size / cell).astype(int) + 2
        c = (np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), -1) + 0.5) * cell
        d = np.linalg.norm(c[..., None, :] - self.holes, axis=-1).min(-1)
        grid = d < self.spec.hole_radius_cm + reach + cell
        return np.ascontiguousarray(grid), 1.0 / cell

    def in_goal(self, p: np.ndarray) -> np.ndarray:
        """Whether each point (P, 2) is inside the goal disc."""
        d = np.asarray(p, dtype=float).reshape(-1, 2) - self.goal_center
        return np.einsum("pk,pk->p", d, d) < self.spec.goal.radius**2
