"""LAGR courses: seeded generators for the paper's five behaviours, and their occupancy grids.

Every course runs along +x: the robot starts near x = 0 heading +x, the run is over at the finish
line ``finish_x_m``, and the goal point (what the robot's goal heading points at) may lie far past
it, as the paper's "goal far away as a compass". Obstacles are convex polygons in metres (discs
are 16-gons), so one representation serves pymunk, the rasteriser and the plots.

The generators' parameters live in ``configs/lagr/worlds.yaml`` (one section per behaviour);
the same parameters and seed give the same course.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import Field, ValidationError

from common.params import Params
from common.yaml_safe import YamlError, load_yaml_file

BEHAVIOURS: tuple[str, ...] = ("slalom", "stealth", "path", "obstacles", "general")


class WorldError(ValueError):
    """Invalid world file; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class Obstacle:
    """A static convex obstacle: ``kind`` (barrel, container, brush, bin, ...) and its vertices."""

    kind: str
    vertices: np.ndarray  # (k, 2) counter-clockwise, m


@dataclass
class Course:
    """One generated course: obstacles, start poses, goal, finish line, extent, drivable area."""

    behaviour: str
    obstacles: list[Obstacle]
    starts: list[tuple[float, float, float]]  # x_m, y_m, heading_rad
    goal: tuple[float, float]
    finish_x_m: float
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax of the mapped area
    # Centre lines and widths of paths the trainer keeps to (path courses), else empty.
    corridors: list[tuple[np.ndarray, float]] = field(default_factory=list)
    # The rectangle the trainer keeps to (obstacle fields: the arena), or None.
    arena: tuple[float, float, float, float] | None = None


# --------------------------------------------------------------------------- shapes


def rect(cx: float, cy: float, length: float, width: float, angle: float = 0.0) -> np.ndarray:
    """Vertices of a *length* x *width* rectangle centred at (cx, cy), long side at *angle*."""
    hx, hy = length / 2, width / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = np.cos(angle), np.sin(angle)
    return local @ np.array([[c, s], [-s, c]]) + (cx, cy)


def disc(cx: float, cy: float, r: float, n: int = 16) -> np.ndarray:
    """A regular *n*-gon of circumradius *r* standing in for a disc (barrels, bushes)."""
    a = np.arange(n) * 2 * np.pi / n
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


def blob(rng: np.random.Generator, cx: float, cy: float, r: float) -> np.ndarray:
    """An irregular convex polygon (scrap pile): the convex hull of random points in a disc."""
    from scipy.spatial import ConvexHull

    a = rng.uniform(0, 2 * np.pi, 12)
    rad = r * np.sqrt(rng.uniform(0.3, 1.0, 12))
    pts = np.column_stack([cx + rad * np.cos(a), cy + rad * np.sin(a)])
    return pts[ConvexHull(pts).vertices]  # ConvexHull orders 2-D vertices counter-clockwise


# --------------------------------------------------------------------------- generator params


class SlalomWorld(Params):
    """Barrels in a rough line; the trainer zigzags between them."""

    n_barrels: int = Field(7, ge=2)
    barrel_radius_m: float = Field(0.3, gt=0)
    spacing_m: tuple[float, float] = (3.0, 4.5)  # x gap between barrels, drawn per gap
    lateral_jitter_m: float = Field(0.6, ge=0)
    first_x_m: float = 6.0
    run_out_m: float = Field(6.0, gt=0)  # finish line this far past the last barrel
    goal_ahead_m: float = Field(100.0, gt=0)  # the compass goal, past the finish
    half_width_m: float = Field(8.0, gt=0)


class StealthWorld(Params):
    """Large obstacles (containers, sheds, scrap piles, bushes) to hide beside."""

    length_m: float = Field(40.0, gt=10)
    half_width_m: float = Field(10.0, gt=2)
    n_obstacles: int = Field(8, ge=1)
    min_gap_m: float = Field(2.5, gt=0)  # clearance between obstacles
    goal_ahead_m: float = Field(100.0, gt=0)


class PathWorld(Params):
    """A brush-bounded path with sharp turns: a detour, a straight shortcut across it, a dead end.

    The path runs ahead, turns sharply off to one side, back, and back again to rejoin its first
    line, then makes a last sharp turn to the goal. A straight side path (the shortcut) joins the
    two ends of the detour: it heads more directly to the goal and the trainer takes it when it is
    wide enough for the robot. A dead-end branch leaves the first leg on the other side.
    """

    leg_length_m: tuple[float, float] = (7.0, 11.0)  # first and last legs
    detour_m: tuple[float, float] = (5.0, 8.0)  # how far the detour leaves the first line
    turn_deg: tuple[float, float] = (45.0, 100.0)  # magnitude of each sharp turn
    width_m: tuple[float, float] = (2.6, 3.4)
    shortcut_width_m: tuple[float, float] = (1.1, 3.0)  # the trainer needs >= 2 x clearance
    brush_radius_m: float = Field(0.25, gt=0)
    brush_spacing_m: float = Field(0.6, gt=0)
    brush_missing: float = Field(0.1, ge=0, lt=1)  # share of brush clumps left out (gaps)
    margin_m: float = Field(6.0, gt=0)  # mapped area beyond the path


class ObstacleField(Params):
    """The paper's random obstacle field: 20 bins, 10 x 15 m arena, 5 starts, goal far past."""

    n_bins: int = Field(20, ge=1)
    bin_size_m: tuple[float, float] = (1.0, 0.7)
    arena_m: tuple[float, float] = (15.0, 10.0)  # along x, across y
    clear_start_m: float = Field(2.5, ge=0)  # no bins this close to the start line
    min_gap_m: float = Field(0.3, ge=0)  # bins do not overlap (gap between bounding discs)
    n_starts: int = Field(5, ge=1)
    goal_past_m: float = Field(15.0, gt=0)


class GeneralWorld(Params):
    """A mixture: a brush-walled path section, an obstacle group and shallow cul-de-sacs."""

    half_width_m: float = Field(7.0, gt=3)
    path_length_m: tuple[float, float] = (10.0, 16.0)
    path_width_m: tuple[float, float] = (2.6, 3.4)
    n_group: int = Field(6, ge=0)
    group_length_m: float = Field(10.0, gt=0)
    n_culdesacs: int = Field(2, ge=0)
    culdesac_m: tuple[float, float] = (3.0, 2.0)  # inner width, depth (shallow)
    # Extra starts at each cul-de-sac's mouth, facing in, so training shows the way out.
    culdesac_starts: bool = True
    brush_radius_m: float = Field(0.25, gt=0)
    brush_spacing_m: float = Field(0.6, gt=0)
    goal_ahead_m: float = Field(30.0, gt=0)


class Worlds(Params):
    """All generators' parameters (``configs/lagr/worlds.yaml``)."""

    slalom: SlalomWorld = SlalomWorld()
    stealth: StealthWorld = StealthWorld()
    path: PathWorld = PathWorld()
    obstacles: ObstacleField = ObstacleField()
    general: GeneralWorld = GeneralWorld()

    @classmethod
    def load(cls, path: str | Path) -> Worlds:
        """Read and validate a world file (errors: :class:`WorldError`, one line)."""
        try:  # duplicate keys, depth, aliases and size bounded, like configs and boards
            data = load_yaml_file(path)[0] or {}
        except (OSError, UnicodeDecodeError, YamlError) as exc:
            raise WorldError(f"{path}: cannot read: {' '.join(str(exc).split())}") from None
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            err = exc.errors()[0]
            key = ".".join(str(p) for p in err["loc"])
            msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
            raise WorldError(f"{path}: {key}: {msg}") from None


def _u(rng: np.random.Generator, lohi: tuple[float, float]) -> float:
    return float(rng.uniform(*lohi))


# --------------------------------------------------------------------------- generators


def slalom_course(p: SlalomWorld, rng: np.random.Generator) -> Course:
    """Barrels along +x with random gaps and lateral jitter (rearranged each course)."""
    xs = [p.first_x_m]
    for _ in range(p.n_barrels - 1):
        xs.append(xs[-1] + _u(rng, p.spacing_m))
    ys = rng.uniform(-p.lateral_jitter_m, p.lateral_jitter_m, p.n_barrels)
    obstacles = [Obstacle("barrel", disc(x, y, p.barrel_radius_m)) for x, y in zip(xs, ys,
                                                                                  strict=True)]
    finish = xs[-1] + p.run_out_m
    return Course("slalom", obstacles, [(0.0, 0.0, 0.0)], (finish + p.goal_ahead_m, 0.0), finish,
                  (-3.0, -p.half_width_m, finish + 3.0, p.half_width_m))


def _disjoint(centres: list[tuple[float, float, float]], x: float, y: float, r: float,
              gap: float) -> bool:
    return all(np.hypot(x - cx, y - cy) >= r + cr + gap for cx, cy, cr in centres)


def stealth_course(p: StealthWorld, rng: np.random.Generator) -> Course:
    """Large non-overlapping obstacles scattered between start and finish."""
    kinds = ("container", "shed", "scrap", "bush")
    placed: list[tuple[float, float, float]] = []
    obstacles: list[Obstacle] = []
    for _ in range(200 * p.n_obstacles):
        if len(obstacles) == p.n_obstacles:
            break
        kind = kinds[int(rng.integers(len(kinds)))]
        x = rng.uniform(5.0, p.length_m - 3.0)
        y = rng.uniform(-p.half_width_m + 3.0, p.half_width_m - 3.0)
        angle = rng.uniform(0, np.pi)
        if kind == "container":
            size, verts_fn = (6.0, 2.4), None
        elif kind == "shed":
            size, verts_fn = (4.0, 3.0), None
        elif kind == "scrap":
            size, verts_fn = (3.0, 3.0), "blob"
        else:
            size, verts_fn = (2.4, 2.4), "disc"
        r = float(np.hypot(*size) / 2)
        if not _disjoint(placed, x, y, r, p.min_gap_m) or np.hypot(x, y) < r + 3.0:
            continue
        if verts_fn == "blob":
            verts = blob(rng, x, y, size[0] / 2)
        elif verts_fn == "disc":
            verts = disc(x, y, size[0] / 2)
        else:
            verts = rect(x, y, size[0], size[1], angle)
        placed.append((x, y, r))
        obstacles.append(Obstacle(kind, verts))
    return Course("stealth", obstacles, [(0.0, 0.0, 0.0)], (p.length_m + p.goal_ahead_m, 0.0),
                  p.length_m, (-3.0, -p.half_width_m, p.length_m + 3.0, p.half_width_m))


def polyline_distance(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each of *points* (n, 2) to the polyline *line* (m, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("nmk,mk->nm", points[:, None, :] - a[None], ab) / np.einsum("mk,mk->m", ab, ab)
    t = np.clip(t, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


def on_corridors(course: Course, pts: np.ndarray) -> np.ndarray:
    """Whether each of *pts* (n, 2) is on one of the course's corridors: within half its width
    of its centre line (edge included). All False on a course without corridors."""
    inside = np.zeros(len(pts), bool)
    for line, width in course.corridors:
        inside |= polyline_distance(pts, line) <= width / 2
    return inside


def in_arena(course: Course, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Whether each point (*x*, *y*) is inside the course's arena (edges included). All True on
    a course without an arena."""
    if course.arena is None:
        return np.ones(np.shape(x), bool)
    xmin, ymin, xmax, ymax = course.arena
    return (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax)


def _brush_along(line: np.ndarray, width: float, corridors: list[tuple[np.ndarray, float]],
                 radius: float, spacing: float, missing: float,
                 rng: np.random.Generator) -> list[Obstacle]:
    """Brush clumps along both edges of a corridor, leaving out those inside any corridor."""
    out = []
    off = width / 2 + radius
    for a, b in zip(line[:-1], line[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        u = d / length
        n = np.array([-u[1], u[0]])
        ts = np.arange(0.0, length + 1e-9, spacing)
        for side in (-1.0, 1.0):
            pts = a + ts[:, None] * u + side * off * n
            inside = np.zeros(len(pts), bool)
            for cl, cw in corridors:
                inside |= polyline_distance(pts, cl) < cw / 2 + radius * 0.5
            for pt, bad in zip(pts, inside, strict=True):
                if not bad and rng.random() >= missing:
                    out.append(Obstacle("brush", disc(pt[0], pt[1], radius, 8)))
    return out


def path_course(p: PathWorld, rng: np.random.Generator) -> Course:
    """The path with a detour, its shortcut and a dead end (see :class:`PathWorld`)."""
    side = 1.0 if rng.random() < 0.5 else -1.0
    a = _u(rng, p.leg_length_m)
    height = _u(rng, p.detour_m)
    up = np.radians(float(np.clip(_u(rng, p.turn_deg), 45.0, 90.0)))  # detour legs' slope
    run = height / np.tan(up) if up < np.radians(89.9) else 0.0
    top = _u(rng, (4.0, 8.0))
    p1 = np.array([a, 0.0])
    p2 = p1 + [run, side * height]
    p3 = p2 + [top, 0.0]
    p4 = p3 + [run, -side * height]
    turn = side * np.radians(_u(rng, p.turn_deg)) * (1.0 if rng.random() < 0.5 else -1.0)
    p5 = p4 + _u(rng, p.leg_length_m) * np.array([np.cos(turn), np.sin(turn)])
    main = np.array([[0.0, 0.0], p1, p2, p3, p4, p5])
    width = _u(rng, p.width_m)
    corridors = [(main, width), (np.array([p1, p4]), _u(rng, p.shortcut_width_m))]
    dead = np.array([a / 2, 0.0])
    corridors.append((np.array([dead, dead + [0.0, -side * 6.0]]), width))
    obstacles: list[Obstacle] = []
    for line, w in corridors:
        obstacles += _brush_along(line, w, corridors, p.brush_radius_m, p.brush_spacing_m,
                                  p.brush_missing, rng)
    end_dir = p5 - p4
    goal = p5 + 2.0 * end_dir / np.hypot(*end_dir)
    allpts = np.vstack([line for line, _ in corridors])
    lo, hi = allpts.min(axis=0) - p.margin_m, allpts.max(axis=0) + p.margin_m
    return Course("path", obstacles, [(0.0, 0.0, 0.0)], (float(goal[0]), float(goal[1])),
                  float(p5[0]), (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
                  corridors)


def obstacle_field(p: ObstacleField, rng: np.random.Generator) -> Course:
    """20 bins at random positions and orientations; 5 starts at x = 0; goal past the far end."""
    length, width = p.arena_m
    r = float(np.hypot(*p.bin_size_m) / 2)
    placed: list[tuple[float, float, float]] = []
    obstacles = []
    for _ in range(500 * p.n_bins):
        if len(obstacles) == p.n_bins:
            break
        x = rng.uniform(p.clear_start_m, length)
        y = rng.uniform(0.0, width)
        if _disjoint(placed, x, y, r, p.min_gap_m):
            placed.append((x, y, r))
            obstacles.append(Obstacle("bin", rect(x, y, *p.bin_size_m, rng.uniform(0, np.pi))))
    ys = (np.arange(p.n_starts) + 0.5) * width / p.n_starts
    starts = [(0.0, float(y), 0.0) for y in ys]
    return Course("obstacles", obstacles, starts, (length + p.goal_past_m, width / 2), length,
                  (-3.0, -4.0, length + 3.0, width + 4.0), arena=(-3.0, 0.0, length + 3.0, width))


def general_course(p: GeneralWorld, rng: np.random.Generator) -> Course:
    """Path section (brush walls closing the arena), then an obstacle group, then cul-de-sacs."""
    hw = p.half_width_m
    obstacles: list[Obstacle] = []
    # Arena sides: brush lines so runs stay in the mapped area.
    x0, plen = 4.0, _u(rng, p.path_length_m)
    pw = _u(rng, p.path_width_m)
    y_path = rng.uniform(-hw + pw, hw - pw)
    bend = rng.uniform(-2.0, 2.0)
    line = np.array([[x0, y_path], [x0 + plen / 2, y_path + bend], [x0 + plen, y_path]])
    corridors = [(line, pw)]
    obstacles += _brush_along(line, pw, corridors, p.brush_radius_m, p.brush_spacing_m, 0.0, rng)
    # Walls from the path mouth and exit out to the arena sides (the path is the way through).
    for x in (x0, x0 + plen):
        for lo, hi in ((-hw, y_path - pw / 2 - p.brush_radius_m),
                       (y_path + pw / 2 + p.brush_radius_m, hw)):
            for y in np.arange(lo, hi, p.brush_spacing_m):
                obstacles.append(Obstacle("brush", disc(x, y, p.brush_radius_m, 8)))
    gx0 = x0 + plen + 4.0
    placed: list[tuple[float, float, float]] = []
    for _ in range(300 * max(p.n_group, 1)):
        if len(placed) == p.n_group:
            break
        x, y = rng.uniform(gx0, gx0 + p.group_length_m), rng.uniform(-hw + 1.5, hw - 1.5)
        if _disjoint(placed, x, y, 0.7, 1.0):
            placed.append((x, y, 0.7))
            obstacles.append(Obstacle("bin", rect(x, y, 1.0, 0.7, rng.uniform(0, np.pi))))
    cx = gx0 + p.group_length_m + 4.0
    inner, depth = p.culdesac_m
    t = 0.4
    starts = [(0.0, float(rng.uniform(-hw / 2, hw / 2)), 0.0)]
    for _ in range(p.n_culdesacs):
        cy = rng.uniform(-hw + inner, hw - inner)
        if p.culdesac_starts:
            starts.append((float(cx - 1.0), float(cy), 0.0))
        # A U open toward the start: back wall across, two side walls pointing back at the robot.
        obstacles.append(Obstacle("wall", rect(cx + depth, cy, t, inner + 2 * t)))
        for s in (-1, 1):
            obstacles.append(Obstacle("wall", rect(cx + depth / 2, cy + s * (inner + t) / 2,
                                                   depth + t, t)))
        cx += depth + 5.0
    finish = cx + 2.0
    for x in np.arange(-2.0, finish + 2.0, p.brush_spacing_m * 2):
        for y in (-hw, hw):
            obstacles.append(Obstacle("brush", disc(x, y, p.brush_radius_m, 8)))
    return Course("general", obstacles, starts, (finish + p.goal_ahead_m, 0.0), finish,
                  (-3.0, -hw - 1.0, finish + 3.0, hw + 1.0), corridors)


def make_course(behaviour: str, worlds: Worlds, rng: np.random.Generator) -> Course:
    """A fresh course for *behaviour* drawn with *rng*."""
    gen = {"slalom": (slalom_course, worlds.slalom), "stealth": (stealth_course, worlds.stealth),
           "path": (path_course, worlds.path), "obstacles": (obstacle_field, worlds.obstacles),
           "general": (general_course, worlds.general)}
    if behaviour not in gen:
        raise ValueError(f"unknown behaviour {behaviour!r} (expected one of "
                         f"{', '.join(BEHAVIOURS)})")
    fn, params = gen[behaviour]
    return fn(params, rng)


# --------------------------------------------------------------------------- rasterising


@dataclass(frozen=True)
class Grid:
    """A square-cell grid over ``bounds``; cell (i, j) covers x from x0 + i*cell."""

    x0: float
    y0: float
    cell: float
    shape: tuple[int, int]  # (nx, ny)

    @classmethod
    def over(cls, bounds: tuple[float, float, float, float], cell: float) -> Grid:
        """The grid covering *bounds* with *cell*-sized squares."""
        xmin, ymin, xmax, ymax = bounds
        return cls(xmin, ymin, cell, (int(np.ceil((xmax - xmin) / cell)),
                                      int(np.ceil((ymax - ymin) / cell))))

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x and y of every cell centre, each shaped like the grid."""
        xs = self.x0 + (np.arange(self.shape[0]) + 0.5) * self.cell
        ys = self.y0 + (np.arange(self.shape[1]) + 0.5) * self.cell
        return np.meshgrid(xs, ys, indexing="ij")

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices of points (may be outside the grid)."""
        xy = np.asarray(xy, float)
        return (np.floor((xy[..., 0] - self.x0) / self.cell).astype(int),
                np.floor((xy[..., 1] - self.y0) / self.cell).astype(int))


def rasterise(obstacles: list[Obstacle], grid: Grid) -> np.ndarray:
    """Boolean occupancy: a cell is occupied when its centre lies inside an obstacle."""
    occ = np.zeros(grid.shape, bool)
    for ob in obstacles:
        v = ob.vertices
        (i0, j0), (i1, j1) = (grid.index(v.min(axis=0)), grid.index(v.max(axis=0)))
        i0, j0 = max(int(i0), 0), max(int(j0), 0)
        i1, j1 = min(int(i1) + 1, grid.shape[0]), min(int(j1) + 1, grid.shape[1])
        if i0 >= i1 or j0 >= j1:
            continue
        xs = grid.x0 + (np.arange(i0, i1) + 0.5) * grid.cell
        ys = grid.y0 + (np.arange(j0, j1) + 0.5) * grid.cell
        px, py = np.meshgrid(xs, ys, indexing="ij")
        inside = np.ones(px.shape, bool)
        for a, b in zip(v, np.roll(v, -1, axis=0), strict=True):
            # Left of every counter-clockwise edge = inside a convex polygon.
            inside &= (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]) >= 0
        occ[i0:i1, j0:j1] |= inside
    return occ
