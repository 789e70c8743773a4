"""The synthetic trainer: a scripted driver with privileged knowledge of the whole course.

It stands in for the paper's human with the remote control. Most behaviours use a grid planner:
a cost-to-go field (Dijkstra from the finish) over the true map, with behaviour-specific cell
costs, followed by pure pursuit on a lookahead point found by descending the field.

- path / obstacles / general: cells near obstacles cost more (``centre_weight``), so the trainer
  keeps to the middle of paths and passes bins smoothly with room to spare; on path courses it
  keeps to the paths (the shortcut only when wide enough for the robot plus clearance).
- stealth: open ground costs more than ground within ``hug_m`` of cover (``exposure_weight``), so
  the trainer moves from cover to cover along large obstacles.
- slalom: no planner; pure pursuit through waypoints beside each barrel on alternating sides.

Human inconsistency: each session multiplies the cell costs by a smooth random field
(``side_noise``), so when an obstacle is dead ahead and both ways round cost about the same the
trainer passes it sometimes left, sometimes right; slalom starts on a random side.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from sim.params import Params

from .sim import LagrSim, wrap
from .world import Course, Grid, polyline_distance, rasterise

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class TrainerParams(Params):
    """How the scripted trainer drives (the paper's human, made explicit)."""

    cruise_m_s: float = Field(1.0, gt=0)
    speed_jitter: float = Field(0.1, ge=0, lt=1)  # per-session cruise factor 1 +- this
    control_hz: float = Field(10.0, gt=0)
    lookahead_m: float = Field(1.6, gt=0)
    plan_cell_m: float = Field(0.2, gt=0)
    clearance_m: float = Field(0.75, gt=0)  # centre closer than this to an obstacle: forbidden
    centre_weight: float = Field(3.0, ge=0)
    centre_range_m: float = Field(2.0, gt=0)  # beyond this clearance no extra cost
    hug_m: float = Field(1.5, gt=0)  # stealth: ground this close to cover counts as hidden
    stealth_hug: bool = True  # stealth: follow cover edges (else the planner alone)
    hug_enter_m: float = Field(1.6, gt=0)  # start following an obstacle this close to it
    follow_m: float = Field(1.2, gt=0)  # distance kept from the obstacle while following
    follow_gain: float = Field(1.5, ge=0)  # how hard to steer back to follow_m (per m)
    follow_lookahead_m: float = Field(1.0, gt=0)
    stealth_leave_deg: float = Field(90.0, gt=0)  # leave cover when the goal is this far aside
    exposure_weight: float = Field(0.0, ge=0)  # stealth: extra cost of open ground
    side_noise: float = Field(0.5, ge=0)
    noise_length_m: float = Field(1.5, gt=0)
    turn_in_place_deg: float = Field(75.0, gt=0)
    slalom_offset_m: float = Field(1.4, gt=0)
    slalom_lead_m: float = Field(3.5, gt=0)  # start swinging out this far before barrel 1
    slow_clearance_m: float = Field(1.2, gt=0)  # slow down closer than this to an obstacle


class Planner:
    """Cost-to-go toward the finish over a coarse grid, with a lookahead query."""

    def __init__(self, course: Course, p: TrainerParams, rng: np.random.Generator) -> None:
        self.p = p
        self.grid = grid = Grid.over(course.bounds, p.plan_cell_m)
        occ = rasterise(course.obstacles, grid)
        self.clearance = ndimage.distance_transform_edt(~occ) * grid.cell
        near = np.clip(1.0 - (self.clearance - p.clearance_m) / p.centre_range_m, 0.0, 1.0)
        cost = 1.0 + p.centre_weight * near ** 2
        if course.behaviour == "stealth":
            cost += p.exposure_weight * np.clip((self.clearance - p.hug_m) / p.hug_m, 0.0, 1.0)
        if p.side_noise > 0:
            field = ndimage.gaussian_filter(rng.standard_normal(grid.shape),
                                            p.noise_length_m / grid.cell, mode="wrap")
            field /= field.std() or 1.0
            cost *= np.exp(p.side_noise * np.clip(field, -2.5, 2.5) / 2)
        blocked = self.clearance < p.clearance_m
        gx, gy = grid.centres()
        if course.arena is not None:
            xmin, ymin, xmax, ymax = course.arena
            blocked |= (gx < xmin) | (gx > xmax) | (gy < ymin) | (gy > ymax)
        if course.behaviour == "path":
            pts = np.column_stack([gx.ravel(), gy.ravel()])
            inside = np.zeros(len(pts), bool)
            for line, width in course.corridors:
                inside |= polyline_distance(pts, line) <= width / 2
            blocked |= ~inside.reshape(grid.shape)
            goal = np.hypot(gx - course.goal[0], gy - course.goal[1]) < 1.0
        else:
            goal = gx >= course.finish_x_m
        # Forbidden cells stay reachable at a high price, so a robot pushed into one finds its
        # way out instead of facing an infinite field.
        cost = np.where(blocked, 200.0, cost)
        self.cost_to_go = self._dijkstra(cost, goal)

    def _dijkstra(self, cost: np.ndarray, goal: np.ndarray) -> np.ndarray:
        nx, ny = cost.shape
        ids = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, weights = [], [], []
        for di, dj in _NEIGHBOURS:
            a = ids[max(di, 0):nx + min(di, 0), max(dj, 0):ny + min(dj, 0)]
            b = ids[max(-di, 0):nx + min(-di, 0), max(-dj, 0):ny + min(-dj, 0)]
            step = np.hypot(di, dj) * self.grid.cell
            rows.append(a.ravel())
            cols.append(b.ravel())
            weights.append(step * (cost.ravel()[a.ravel()] + cost.ravel()[b.ravel()]) / 2)
        graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows),
                                                      np.concatenate(cols))),
                           shape=(nx * ny, nx * ny)).tocsr()
        # Edges are symmetric, so distances from the goal are costs-to-go.
        dist = dijkstra(graph, directed=False, indices=np.flatnonzero(goal.ravel()),
                        min_only=True)
        return dist.reshape(nx, ny)

    def lookahead(self, x: float, y: float, heading: float = 0.0) -> np.ndarray:
        """The point about ``lookahead_m`` ahead along the steepest descent of the cost-to-go."""
        grid, ctg = self.grid, self.cost_to_go
        i, j = self.cell(x, y)
        for _ in range(int(np.ceil(self.p.lookahead_m / grid.cell))):
            best, here = (i, j), ctg[i, j]
            for di, dj in _NEIGHBOURS:
                a, b = i + di, j + dj
                if 0 <= a < grid.shape[0] and 0 <= b < grid.shape[1] and ctg[a, b] < here:
                    best, here = (a, b), ctg[a, b]
            if best == (i, j):
                break
            i, j = best
        return np.array([grid.x0 + (i + 0.5) * grid.cell, grid.y0 + (j + 0.5) * grid.cell])

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """The planning-grid cell of (x, y), clamped into the grid."""
        i, j = (int(v) for v in self.grid.index(np.array([x, y])))
        return min(max(i, 0), self.grid.shape[0] - 1), min(max(j, 0), self.grid.shape[1] - 1)

    def clearance_at(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest obstacle (m), on the planning grid."""
        return float(self.clearance[self.cell(x, y)])


class SlalomRoute:
    """A smooth zigzag: a spline y(x) through points beside each barrel on alternating sides."""

    def __init__(self, course: Course, p: TrainerParams, rng: np.random.Generator,
                 start: tuple[float, float, float]) -> None:
        from scipy.interpolate import CubicSpline

        side = 1.0 if rng.random() < 0.5 else -1.0
        first = min(float(o.vertices[:, 0].mean()) for o in course.obstacles)
        # Straight at the first barrel until it is well in view, then swing out (a human
        # reacts to the barrel ahead, not to a plan made before seeing it).
        xs, ys = [start[0]], [start[1]]
        if first - p.slalom_lead_m > start[0] + 1.0:
            xs.append(first - p.slalom_lead_m)
            ys.append(start[1])
        for ob in sorted(course.obstacles, key=lambda o: float(o.vertices[:, 0].mean())):
            c = ob.vertices.mean(axis=0)
            xs.append(float(c[0]))
            ys.append(float(c[1] + side * p.slalom_offset_m))
            side = -side
        xs.append(course.finish_x_m + 10.0)
        ys.append(ys[-1])
        self.spline = CubicSpline(xs, ys, bc_type="clamped")
        self.p = p

    def lookahead(self, x: float, y: float, heading: float = 0.0) -> np.ndarray:
        """The route point one lookahead distance ahead in x."""
        ahead = x + self.p.lookahead_m
        return np.array([ahead, float(self.spline(ahead))])


class StealthRoute:
    """Cover to cover: hug an obstacle until the goal is at least 90 deg to the side.

    Between covers it follows the planner (open ground dear). Once within ``hug_enter_m`` of an
    obstacle it follows the obstacle's edge at ``follow_m``, going the way that leads toward the
    goal (either way, at random, when the face is square to the goal direction); it leaves when
    the goal's bearing reaches ``stealth_leave_deg`` and turns straight to the goal until clear of
    that cover, then follows the planner again.
    """

    def __init__(self, course: Course, p: TrainerParams, rng: np.random.Generator,
                 planner: Planner) -> None:
        self.p, self.rng, self.planner, self.goal = p, rng, planner, np.array(course.goal)
        grid = planner.grid
        occ = planner.clearance == 0
        self.labels, _ = ndimage.label(occ)
        _, (self.ni, self.nj) = ndimage.distance_transform_edt(~occ, return_indices=True)
        self.hugging: int | None = None  # label of the obstacle being followed
        self.done: set[int] = set()  # obstacles already left
        self.side = 1.0
        self.leaving = False  # just left cover: heading for the goal
        self.grid = grid
        self._tangent = np.zeros(2)

    def lookahead(self, x: float, y: float, heading: float = 0.0) -> np.ndarray:
        """Edge-following point while hugging, else the planner's lookahead point."""
        p = self.p
        i, j = self.planner.cell(x, y)
        ni, nj = int(self.ni[i, j]), int(self.nj[i, j])
        label = int(self.labels[ni, nj])
        dist = float(self.planner.clearance[i, j])
        to_goal = self.goal - (x, y)
        bearing = float(wrap(np.arctan2(to_goal[1], to_goal[0]) - heading))
        if self.hugging is None and label and label not in self.done and dist < p.hug_enter_m:
            self.hugging = label
            self._normal_tangent(x, y, ni, nj)
            t = self._tangent
            along = float(t @ to_goal) / (float(np.hypot(*to_goal)) or 1.0)
            if abs(along) < 0.2:
                self.side = 1.0 if self.rng.random() < 0.5 else -1.0
            else:
                self.side = float(np.sign(along))
        n, t = self._normal_tangent(x, y, ni, nj)
        if self.hugging is not None:
            goal_dir = to_goal / (float(np.hypot(*to_goal)) or 1.0)
            # Leave once the goal is far enough aside *and* the way to it is clear of this cover
            # (on a face square to the goal the bearing is 90 deg at once: follow on first).
            clear = self.planner.clearance_at(*(np.array([x, y]) + 2.0 * goal_dir)) >= p.follow_m
            if (abs(bearing) >= np.radians(p.stealth_leave_deg) and clear) \
                    or label != self.hugging:
                self.done.add(self.hugging)
                self.hugging = None
                self.leaving = True
            else:
                direction = self.side * t + p.follow_gain * (p.follow_m - dist) * n
                return self._safe(x, y, direction)
        if self.leaving and dist < p.hug_enter_m + 0.5:
            # Turn to the goal, keeping at least follow_m from the cover just left.
            goal_dir = to_goal / (float(np.hypot(*to_goal)) or 1.0)
            return self._safe(x, y, goal_dir + p.follow_gain * max(0.0, p.follow_m - dist) * n)
        self.leaving = False
        return self.planner.lookahead(x, y, heading)

    def _safe(self, x: float, y: float, direction: np.ndarray) -> np.ndarray:
        """A point ``follow_lookahead_m`` along *direction*, or the planner's if that is unsafe."""
        direction = direction / (np.hypot(*direction) or 1.0)
        target = np.array([x, y]) + self.p.follow_lookahead_m * direction
        # Never aim into the forbidden band (corners of small obstacles): plan instead.
        if self.planner.clearance_at(*target) >= self.p.clearance_m:
            return target
        return self.planner.lookahead(x, y)

    def _normal_tangent(self, x: float, y: float, ni: int, nj: int
                        ) -> tuple[np.ndarray, np.ndarray]:
        g = self.grid
        q = np.array([g.x0 + (ni + 0.5) * g.cell, g.y0 + (nj + 0.5) * g.cell])
        n = np.array([x, y]) - q
        n /= np.hypot(*n) or 1.0
        self._tangent = np.array([-n[1], n[0]])  # counter-clockwise around the obstacle
        return n, self._tangent


class Trainer:
    """The scripted driver for one course and session: ``command(sim)`` -> (v, w)."""

    def __init__(self, course: Course, p: TrainerParams, rng: np.random.Generator,
                 start: tuple[float, float, float]) -> None:
        self.p = p
        self.cruise = p.cruise_m_s * (1 + p.speed_jitter * rng.uniform(-1, 1))
        self.planner = Planner(course, p, rng)
        self.route: SlalomRoute | StealthRoute | None = None
        if course.behaviour == "slalom":
            self.route = SlalomRoute(course, p, rng, start)
        elif course.behaviour == "stealth" and p.stealth_hug:
            self.route = StealthRoute(course, p, rng, self.planner)

    def command(self, sim: LagrSim) -> tuple[float, float]:
        """Pure pursuit toward the lookahead point, slowing for sharp turns and near obstacles."""
        p, robot = self.p, sim.robot
        x, y, th = robot.pose
        target = (self.route or self.planner).lookahead(x, y, th)
        dx, dy = target[0] - x, target[1] - y
        dist = max(float(np.hypot(dx, dy)), 1e-6)
        alpha = float(wrap(np.arctan2(dy, dx) - th))
        wmax = robot.p.max_w_rad_s
        if abs(alpha) > np.radians(p.turn_in_place_deg):
            return 0.1 * self.cruise, float(np.sign(alpha) * 0.8 * wmax)
        v = self.cruise * (0.35 + 0.65 * np.cos(alpha) ** 2)
        v *= float(np.clip(self.planner.clearance_at(x, y) / p.slow_clearance_m, 0.5, 1.0))
        w = float(np.clip(2 * v * np.sin(alpha) / max(dist, 0.5), -wmax, wmax))
        return float(v), w
