"""The synthetic trainer: a practised operator driving from what they see around the robot.

It stands in for the paper's human with the remote control. The operator looks at the scene (the
true obstacles within ``sight_m`` of the robot, and where the goal is) and decides each command
from it, the same way every session (no per-session randomness in the decision):

- :class:`SceneDriver`: the local decision. Candidate travel directions are scored by how well
  they head for the aim direction and how far the robot's footprint (plus ``pass_margin_m`` each
  side) could drive along them before touching an obstacle; the score-weighted middle of the
  open way holding the best direction (with at least ``need_m`` of free travel) becomes a turn
  rate proportional to it and a speed that drops with the free travel and the turn. Ties go to
  the left (``side_bias``), the habit of one operator.
- The aim direction: the goal (obstacle fields, general); the route through the course (path
  courses: the operator knows which path leads on and that a dead end is one; a deterministic
  cost-to-go route, the same every session); the zigzag (slalom: a spline beside the barrels,
  first barrel always on its +y side, then alternating); cover to cover (stealth: along large
  obstacles until the goal is at least 90 deg aside, else for the goal).
- Human imprecision on the sticks: the executed (and recorded) command is the decision made
  ``reaction_s`` earlier (steered for where the robot will be by then: the operator leads its
  own delay) plus slowly varying (AR(1)) noise on v and w.

``sees: rays`` gives the operator only the learner's information (the end points of its range
rays), for ``lagr eval``'s ``operator_rays`` driver. Switches measured and not adopted (an
earlier planner-pursuit trainer, other scenes, lapses of attention, ...) were removed; the
journal (docs/journal/2026-12-24-removed-knobs.md) says what each showed.
"""

from __future__ import annotations

import functools
from collections import deque
from typing import Literal

import numpy as np
from pydantic import Field
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from common.params import Params

from .sim import LagrSim, wrap
from .voting import free_travel, pick_direction, turn_in_place
from .world import Course, Grid, in_arena, on_corridors, rasterise

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class TrainerParams(Params):
    """How the scripted trainer drives (the paper's human, made explicit)."""

    cruise_m_s: float = Field(1.0, gt=0)
    control_hz: float = Field(10.0, gt=0)
    lookahead_m: float = Field(1.6, gt=0)
    # The planning grid (path courses' route, stealth's cover): cells, the forbidden band
    # around obstacles and the extra cost near them (the route keeps to the middle of paths).
    plan_cell_m: float = Field(0.2, gt=0)
    clearance_m: float = Field(0.75, gt=0)  # centre closer than this to an obstacle: forbidden
    centre_weight: float = Field(3.0, ge=0)
    centre_range_m: float = Field(2.0, gt=0)  # beyond this clearance no extra cost
    hug_enter_m: float = Field(1.6, gt=0)  # stealth: start following an obstacle this close
    follow_m: float = Field(1.2, gt=0)  # distance kept from the obstacle while following
    follow_gain: float = Field(1.5, ge=0)  # how hard to steer back to follow_m (per m)
    follow_lookahead_m: float = Field(1.0, gt=0)
    stealth_leave_deg: float = Field(90.0, gt=0)  # leave cover when the goal is this far aside
    turn_in_place_deg: float = Field(75.0, gt=0)
    slalom_offset_m: float = Field(1.4, gt=0)
    slalom_lead_m: float = Field(3.5, gt=0)  # start swinging out this far before barrel 1
    # What the operator's scene is made of: the true obstacles ("truth": a person watching the
    # robot), or the learner's own range rays ("rays": the ray end points short of their range,
    # from the robot's pose; only the learner's information: lagr eval's operator_rays driver).
    sees: Literal["truth", "rays"] = "truth"
    aim: Literal["goal", "route"] = "goal"  # what the operator heads for between obstacles
    route_aim_m: float = Field(2.5, gt=0)  # route aim: a point this far along the route
    sight_m: float = Field(6.0, gt=0)  # how far ahead the operator judges free travel
    n_directions: int = Field(61, ge=3)
    spread_deg: float = Field(180.0, gt=0, le=360)
    pass_margin_m: float = Field(0.3, ge=0)  # clearance beyond the robot's half width
    need_m: float = Field(0.8, ge=0)  # a direction with less free travel is not taken
    goal_weight: float = Field(1.0, ge=0)
    # > 0: no pull toward the aim while the way that way is blocked closer than this (the
    # operator follows what is in the way instead of being drawn back into it)
    goal_open_m: float = Field(0.0, ge=0)
    free_weight: float = Field(1.0, ge=0)  # per sight_m of free travel
    turn_weight: float = Field(0.3, ge=0)  # per pi rad of turn: prefer keeping the heading
    # Direction choice: the mean direction of the open way holding the best-scoring direction
    # (the contiguous run of allowed directions), weighted by exp((score - best) / choice_temp);
    # 0 takes the best-scoring direction itself.
    choice_temp: float = Field(0.3, ge=0)
    side_bias: float = Field(0.02, ge=0)  # per rad to the left: a consistent way round ties
    turn_gain: float = Field(2.0, gt=0)  # rad/s per rad of direction
    stop_m: float = Field(0.3, ge=0)  # free travel at which the speed reaches its minimum
    slow_m: float = Field(2.5, gt=0)  # free travel beyond which the robot cruises
    min_speed_frac: float = Field(0.2, ge=0, le=1)
    swing_margin_m: float = Field(0.1, ge=0)  # turning in place: nose clearance kept
    reverse_m_s: float = Field(0.3, gt=0)  # backing off when a turn in place would hit
    # Human imprecision: reaction delay (the operator steers for where the robot will be
    # reaction_s from now at its present speed and turn rate: the lead of McRuer's crossover
    # model) and AR(1) stick noise (sd, correlation time).
    reaction_s: float = Field(0.3, ge=0)
    stick_v_m_s: float = Field(0.04, ge=0)
    stick_w_rad_s: float = Field(0.06, ge=0)
    stick_tau_s: float = Field(0.5, gt=0)


class Planner:
    """Cost-to-go toward the finish over a coarse grid, with a lookahead query; the clearance
    of every cell."""

    def __init__(self, course: Course, p: TrainerParams) -> None:
        self.p = p
        self.grid = grid = Grid.over(course.bounds, p.plan_cell_m)
        occ = rasterise(course.obstacles, grid)
        self.clearance = ndimage.distance_transform_edt(~occ) * grid.cell
        near = np.clip(1.0 - (self.clearance - p.clearance_m) / p.centre_range_m, 0.0, 1.0)
        cost = 1.0 + p.centre_weight * near ** 2
        blocked = self.clearance < p.clearance_m
        gx, gy = grid.centres()
        blocked |= ~in_arena(course, gx, gy)
        if course.behaviour == "path":
            pts = np.column_stack([gx.ravel(), gy.ravel()])
            blocked |= ~on_corridors(course, pts).reshape(grid.shape)
            goal = np.hypot(gx - course.goal[0], gy - course.goal[1]) < 1.0
        else:
            goal = gx >= course.finish_x_m
        # Forbidden cells stay reachable at a high price, so a robot pushed into one finds its
        # way out instead of facing an infinite field.
        self._cost, self._goal = np.where(blocked, 200.0, cost), goal

    @functools.cached_property
    def cost_to_go(self) -> np.ndarray:
        """Dijkstra from the goal, on first use: only the route aim (path courses) asks for it,
        and it is the costly part of a session's set-up."""
        return self._dijkstra(self._cost, self._goal)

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

    def lookahead(self, x: float, y: float, heading: float = 0.0,
                  distance: float | None = None) -> np.ndarray:
        """The point about ``lookahead_m`` (or *distance*) ahead along the steepest descent of
        the cost-to-go."""
        grid, ctg = self.grid, self.cost_to_go
        i, j = self.cell(x, y)
        for _ in range(int(np.ceil((distance or self.p.lookahead_m) / grid.cell))):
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

    def __init__(self, course: Course, p: TrainerParams,
                 start: tuple[float, float, float]) -> None:
        from scipy.interpolate import CubicSpline

        # The first barrel on its +y side, every session: a random first side would be a 50/50
        # ambiguity a memoryless learner cannot resolve.
        side = 1.0
        first = min(float(o.vertices[:, 0].mean()) for o in course.obstacles)
        # Straight at the first barrel until it is well in view, then swing out (a human
        # reacts to the barrel ahead, not to a plan made before seeing it).
        xs, ys = [start[0]], [start[1]]
        if first - p.slalom_lead_m > start[0] + 1.0:
            xs.append(first - p.slalom_lead_m)
            ys.append(start[1])
        for ob in sorted(course.obstacles, key=lambda o: float(o.vertices[:, 0].mean())):
            c = ob.vertices.mean(axis=0)
            # Barrel i is always passed on the same side (the pattern belongs to the course,
            # not to where this session starts); barrels behind a mid-course start are skipped.
            if c[0] > xs[-1] + 0.5:
                xs.append(float(c[0]))
                ys.append(float(c[1] + side * p.slalom_offset_m))
            side = -side
        xs.append(max(course.finish_x_m, xs[-1]) + 10.0)
        ys.append(ys[-1])
        self.spline = CubicSpline(xs, ys, bc_type="clamped")
        self.p = p

    def lookahead(self, x: float, y: float, heading: float = 0.0) -> np.ndarray:
        """The route point one lookahead distance ahead in x."""
        ahead = x + self.p.lookahead_m
        return np.array([ahead, float(self.spline(ahead))])

    def offset_m(self, x: float, y: float) -> float:
        """How far (m, across the course) (x, y) is off the zigzag."""
        return abs(y - float(self.spline(x)))


class StealthRoute:
    """Cover to cover: hug an obstacle until the goal is at least 90 deg to the side.

    Between covers it heads for the goal. Once within ``hug_enter_m`` of an obstacle it follows
    the obstacle's edge at ``follow_m``, going the way that leads toward the goal (counter-
    clockwise round the obstacle when the face is square to the goal direction: always the same
    way round); it leaves when the goal's bearing reaches ``stealth_leave_deg`` and turns
    straight to the goal until clear of that cover.
    """

    def __init__(self, course: Course, p: TrainerParams, planner: Planner) -> None:
        self.p, self.planner, self.goal = p, planner, np.array(course.goal)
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
        """Edge-following point while hugging, else a point toward the goal."""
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
            self.side = 1.0 if abs(along) < 0.2 else float(np.sign(along))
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
        return self._fallback(x, y)

    def _fallback(self, x: float, y: float) -> np.ndarray:
        """Away from cover: ``lookahead_m`` straight toward the goal."""
        to_goal = self.goal - (x, y)
        return np.array([x, y]) + self.p.lookahead_m * to_goal / (np.hypot(*to_goal) or 1.0)

    def _safe(self, x: float, y: float, direction: np.ndarray) -> np.ndarray:
        """A point ``follow_lookahead_m`` along *direction*, or toward the goal if that is
        unsafe."""
        direction = direction / (np.hypot(*direction) or 1.0)
        target = np.array([x, y]) + self.p.follow_lookahead_m * direction
        # Never aim into the forbidden band (corners of small obstacles): the goal instead.
        if self.planner.clearance_at(*target) >= self.p.clearance_m:
            return target
        return self._fallback(x, y)

    def _normal_tangent(self, x: float, y: float, ni: int, nj: int
                        ) -> tuple[np.ndarray, np.ndarray]:
        g = self.grid
        q = np.array([g.x0 + (ni + 0.5) * g.cell, g.y0 + (nj + 0.5) * g.cell])
        n = np.array([x, y]) - q
        n /= np.hypot(*n) or 1.0
        self._tangent = np.array([-n[1], n[0]])  # counter-clockwise around the obstacle
        return n, self._tangent


class SceneDriver:
    """The operator's local decision from the scene: (v, w) toward an aim direction.

    The scene is the true obstacles within ``sight_m`` (what a person watching the robot sees),
    so the decision depends only on the robot's surroundings and the aim, never on the session.
    """

    def __init__(self, p: TrainerParams) -> None:
        self.p = p
        half = np.radians(p.spread_deg) / 2
        self.directions = np.linspace(-half, half, p.n_directions)
        self._edges: np.ndarray | None = None  # the true obstacle boundary, on first use
        self.turning = 0.0  # side of a turn in place under way: kept until a way opens

    def scene(self, sim: LagrSim, radius: float,
              pose: tuple[float, float, float] | None = None) -> np.ndarray:
        """True obstacle boundary cells within *radius* (``sees = "rays"``: the learner's ray
        end points short of their range, as the robot sees them now), in the frame of *pose*
        (default: the robot's; x fwd, y left)."""
        if self.p.sees == "rays":  # what the robot sees now (world points), seen from *pose*
            r, a = sim.ranges(), sim.p.rays.angles()
            hit = r < sim.p.rays.max_range_m - 1e-9
            x0, y0, th0 = sim.robot.pose
            edges = np.column_stack([x0 + r[hit] * np.cos(th0 + a[hit]),
                                     y0 + r[hit] * np.sin(th0 + a[hit])])
        else:
            if self._edges is None:
                occ, g = sim.truth, sim.grid
                ii, jj = np.nonzero(occ & ~ndimage.binary_erosion(occ))
                self._edges = np.column_stack([g.x0 + (ii + 0.5) * g.cell,
                                               g.y0 + (jj + 0.5) * g.cell])
            edges = self._edges
        x, y, th = pose or sim.robot.pose
        d = edges - (x, y)
        d = d[(np.abs(d[:, 0]) <= radius) & (np.abs(d[:, 1]) <= radius)]
        c, s = np.cos(th), np.sin(th)
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])

    def command(self, sim: LagrSim, aim: float, cruise: float,
                pose: tuple[float, float, float] | None = None) -> tuple[float, float]:
        """Head for *aim* (rad, relative to the heading) round what is in the way (seen from
        *pose*, default the robot's)."""
        p, rp = self.p, sim.robot.p
        local = self.scene(sim, p.sight_m + rp.length_m, pose)
        dirs = self.directions
        half = rp.width_m / 2 + p.pass_margin_m
        free = free_travel(local, dirs, half, rp.length_m / 2, p.sight_m)
        pull = p.goal_weight
        if p.goal_open_m > 0 and free_travel(local, np.array([aim]), half, rp.length_m / 2,
                                             p.sight_m)[0] < p.goal_open_m:
            pull = 0.0  # the way toward the aim is blocked: go by the scene (along the wall)
        score = (pull * np.cos(dirs - aim) + p.free_weight * free / p.sight_m
                 - p.turn_weight * np.abs(dirs) / np.pi + p.side_bias * dirs)
        ok = free >= p.need_m
        wmax = rp.max_w_rad_s
        if not ok.any():
            # Boxed in: turn in place toward the aim, or the more open side (left when equal).
            self.turning = self.turning or float(np.sign(aim)) or (
                1.0 if free[dirs >= 0].mean() >= free[dirs < 0].mean() else -1.0)
            return self._turn_in_place(self.turning, local, rp)
        # Like a person, once turning in place it keeps that side until the way is well in
        # reach (half the threshold), instead of rocking between two equally bad ways out.
        k, self.turning, turn = pick_direction(score, ok, dirs, self.turning,
                                               p.turn_in_place_deg)
        if turn:
            return self._turn_in_place(self.turning, local, rp)
        th = float(dirs[k])
        if p.choice_temp > 0:
            # Graded, not all-or-nothing: the score-weighted mean direction over the open way
            # holding the best one, so nearly equal directions no longer make the turn rate jump
            # between them. An obstacle far ahead leaves the way open round it, so the operator
            # heads for the middle and turns off only once it closes the way (free travel under
            # need_m).
            lo, hi = k, k
            while lo > 0 and ok[lo - 1]:
                lo -= 1
            while hi < len(dirs) - 1 and ok[hi + 1]:
                hi += 1
            wts = np.exp((score[lo:hi + 1] - score[k]) / p.choice_temp)
            th = float((wts * dirs[lo:hi + 1]).sum() / wts.sum())
            k = int(np.argmin(np.abs(dirs - th)))
        clear = float(np.clip((free[k] - p.stop_m) / (p.slow_m - p.stop_m), 0.0, 1.0))
        v = cruise * max(p.min_speed_frac, clear) * (0.35 + 0.65 * np.cos(th) ** 2)
        return float(v), float(np.clip(p.turn_gain * th, -wmax, wmax))

    def _turn_in_place(self, side: float, local: np.ndarray, rp) -> tuple[float, float]:
        return turn_in_place(side, local, rp, self.p.swing_margin_m, self.p.reverse_m_s)


class Trainer:
    """The operator for one course and session: ``command(sim)`` -> (v, w) on the sticks."""

    def __init__(self, course: Course, p: TrainerParams, rng: np.random.Generator,
                 start: tuple[float, float, float]) -> None:
        self.p, self.rng = p, rng
        self.cruise = p.cruise_m_s
        # This draw once set a per-session pace (dropped: a practised operator keeps a steady
        # one); it is still drawn so that the session's later draws stay as they were.
        rng.uniform(-1, 1)
        self.planner = Planner(course, p)
        self.route: SlalomRoute | StealthRoute | None = None
        if course.behaviour == "slalom":
            self.route = SlalomRoute(course, p, start)
        elif course.behaviour == "stealth":
            self.route = StealthRoute(course, p, self.planner)
        self.driver = SceneDriver(p)
        self._decided: deque[tuple[float, float]] = deque(
            maxlen=int(round(p.reaction_s * p.control_hz)) + 1)
        self._a = float(np.exp(-1.0 / (p.control_hz * p.stick_tau_s)))
        self._noise = np.zeros(2)

    def reset(self) -> None:
        """The operator takes over afresh (a demonstration after a collision): no decisions
        queued from earlier driving, no turn in place under way."""
        self._decided.clear()
        self.driver.turning = 0.0

    def off_route_m(self, sim: LagrSim) -> float | None:
        """How far the robot is off this operator's zigzag (slalom; None: no line to be off)."""
        if not isinstance(self.route, SlalomRoute):
            return None
        x, y, _ = sim.robot.pose
        return self.route.offset_m(x, y)

    def command(self, sim: LagrSim) -> tuple[float, float]:
        """The command on the sticks now: the decision of ``reaction_s`` ago, imprecisely."""
        self._decided.append(self.decide(sim))
        v, w = self._decided[0]
        p, rp = self.p, sim.robot.p
        scale = np.array([p.stick_v_m_s, p.stick_w_rad_s])
        self._noise = self._a * self._noise + np.sqrt(1 - self._a ** 2) * scale * \
            self.rng.standard_normal(2)
        v = float(np.clip(v + self._noise[0], -rp.max_reverse_m_s, rp.max_v_m_s))
        w = float(np.clip(w + self._noise[1], -rp.max_w_rad_s, rp.max_w_rad_s))
        return v, w

    def decide(self, sim: LagrSim) -> tuple[float, float]:
        """What the operator means to do given the scene now (no delay, no stick noise)."""
        x, y, th = pose = sim.robot.pose
        # Where to go is decided from the present (routes keep their state: stealth leaves
        # cover by the goal's bearing now); the way to steer there from the anticipated pose.
        if self.route is not None:
            target = self.route.lookahead(x, y, th)
        elif self.p.aim == "route":
            target = self.planner.lookahead(x, y, th, self.p.route_aim_m)
        else:
            target = np.asarray(sim.course.goal, float)
        if self.p.reaction_s > 0:  # lead the delay: steer from the pose reaction_s ahead
            d, r = self.p.reaction_s, sim.robot
            mid = th + r.w * d / 2
            x, y, th = pose = (x + r.v * np.cos(mid) * d, y + r.v * np.sin(mid) * d, th + r.w * d)
        aim = float(wrap(np.arctan2(target[1] - y, target[0] - x) - th))
        return self.driver.command(sim, aim, self.cruise, pose)
