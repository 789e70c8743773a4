"""The hand-crafted baseline: basic controllers voting on travel directions (Wooden et al. 2007).

It sees only what the robot sees: the polar range rays and the perceived obstacle map (never the
true course). Every control tick, ``n_directions`` candidate headings (relative to the robot,
``spread_deg`` wide) collect votes:

- *goal*: ``(1 + cos(direction - goal heading)) / 2``, highest toward the goal;
- *avoid*: the free range around each direction (the minimum of the rays within
  ``avoid_window_deg``), divided by the ray range, so open directions score higher;
- *veto* (configuration space): the free travel along each direction is how far the robot's
  footprint (plus ``margin_m`` each side) could drive straight that way before touching a
  perceived obstacle cell (up to ``lookahead_m`` past the nose); a direction with less than
  ``veto_m`` is vetoed and cannot be chosen, and ``clear_weight`` votes for free travel.

The winner maximises ``goal_weight * goal + avoid_weight * avoid + clear_weight * free travel /
lookahead`` among the allowed directions. Speed comes from the free travel along the chosen
direction (``stop_m`` .. ``slow_m``) and the turn needed; the turn rate is proportional to
the chosen direction. A winner more than ``turn_in_place_deg`` aside (or every direction vetoed)
makes it turn in place, keeping that side until a way is well within reach; when the nose would
sweep into a perceived obstacle it reverses while turning (the veto covers straight travel).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from common.params import Params

from .sim import LagrSim


class VotingParams(Params):
    """Vote weights and geometry of the hand-coded behaviour (tuned once, then frozen)."""

    n_directions: int = Field(37, ge=3)
    spread_deg: float = Field(180.0, gt=0, le=360)
    goal_weight: float = Field(1.0, ge=0)
    avoid_weight: float = Field(1.0, ge=0)
    avoid_window_deg: float = Field(20.0, ge=0)
    lookahead_m: float = Field(3.0, gt=0)  # free travel counted up to this far past the nose
    veto_m: float = Field(0.4, ge=0)  # veto a direction with less free travel than this
    clear_weight: float = Field(1.5, ge=0)  # vote for free travel along the direction
    margin_m: float = Field(0.35, ge=0)
    cruise_m_s: float = Field(1.0, gt=0)
    stop_m: float = Field(0.3, ge=0)  # free travel at which speed reaches its minimum
    slow_m: float = Field(1.5, gt=0)  # free travel beyond which the robot cruises
    min_speed_frac: float = Field(0.15, ge=0, le=1)
    turn_gain: float = Field(3.0, gt=0)  # turn rate per rad of direction error (1/s)
    turn_in_place_deg: float = Field(60.0, gt=0)
    swing_margin_m: float = Field(0.1, ge=0)  # clearance kept by the nose when turning in place
    reverse_m_s: float = Field(0.3, gt=0)  # backing off when a turn in place would hit


class VotingController:
    """``command(sim) -> (v, w)`` from the robot's own perception."""

    def __init__(self, p: VotingParams) -> None:
        self.p = p
        half = np.radians(p.spread_deg) / 2
        self.directions = np.linspace(-half, half, p.n_directions)
        self.last_votes: np.ndarray | None = None
        self.last_veto: np.ndarray | None = None
        self.free_m = np.zeros(p.n_directions)
        self.turning = 0.0  # side of a turn in place under way (+1 left, -1 right, 0 none)

    def reset(self) -> None:
        """Forget the turn under way (start of a run or restart after a manoeuvre)."""
        self.turning = 0.0

    def votes(self, ranges: np.ndarray, ray_angles: np.ndarray, max_range: float,
              goal_heading: float, local_xy: np.ndarray, half_width: float,
              front: float) -> tuple[np.ndarray, np.ndarray]:
        """Combined vote and veto per candidate direction.

        *local_xy* are perceived obstacle points in the robot frame (x forward, y left);
        *half_width* and *front* the footprint's half width and nose distance from the centre.
        """
        p, dirs = self.p, self.directions
        goal = (1 + np.cos(dirs - goal_heading)) / 2
        # Free range around each direction: the worst ray within the window.
        diff = np.abs((ray_angles[None, :] - dirs[:, None] + np.pi) % (2 * np.pi) - np.pi)
        window = diff <= np.radians(p.avoid_window_deg) / 2 + 1e-9
        nearest = np.argmin(diff, axis=1)
        window[np.arange(len(dirs)), nearest] = True  # at least the closest ray
        free = np.where(window, ranges[None, :], np.inf).min(axis=1)
        avoid = free / max_range
        # Configuration space: the free travel (from the nose) along each direction before the
        # footprint, widened by the margin, would touch a perceived obstacle cell.
        free_m = free_travel(local_xy, dirs, half_width + p.margin_m, front, p.lookahead_m)
        veto = free_m < p.veto_m
        total = p.goal_weight * goal + p.avoid_weight * avoid \
            + p.clear_weight * free_m / p.lookahead_m
        self.free_m = free_m
        return total, veto

    def command(self, sim: LagrSim) -> tuple[float, float]:
        """Vote, pick the best allowed direction, and turn it into (v, w)."""
        p, robot = self.p, sim.robot
        rays = sim.p.rays
        ranges = sim.ranges()
        angles = rays.angles()
        local = local_obstacles(sim, p.lookahead_m + robot.p.length_m)
        total, veto = self.votes(ranges, angles, rays.max_range_m, sim.goal_heading(), local,
                                 robot.p.width_m / 2, robot.p.length_m / 2)
        self.last_votes, self.last_veto = total, veto
        wmax, vmax = robot.p.max_w_rad_s, min(p.cruise_m_s, robot.p.max_v_m_s)
        if veto.all():
            # Boxed in: turn in place toward the most open direction.
            open_dir = float(angles[int(np.argmax(ranges))])
            self.turning = self.turning or float(np.sign(open_dir or 1.0))
            return self._turn_in_place(self.turning, local, robot.p)
        k, self.turning, turn = pick_direction(total, ~veto, self.directions, self.turning,
                                               p.turn_in_place_deg)
        if turn:
            return self._turn_in_place(self.turning, local, robot.p)
        direction = float(self.directions[k])
        ahead = float(self.free_m[k])
        clear = np.clip((ahead - p.stop_m) / (p.slow_m - p.stop_m), 0.0, 1.0)
        frac = max(p.min_speed_frac, clear * np.cos(direction) ** 2)
        return float(vmax * frac), float(np.clip(p.turn_gain * direction, -wmax, wmax))

    def _turn_in_place(self, side: float, local: np.ndarray, robot) -> tuple[float, float]:
        return turn_in_place(side, local, robot, self.p.swing_margin_m, self.p.reverse_m_s)


def pick_direction(score: np.ndarray, allowed: np.ndarray, directions: np.ndarray,
                   turning: float, turn_in_place_deg: float) -> tuple[int, float, bool]:
    """The highest-scoring allowed direction (*allowed* has at least one True) and whether to
    turn in place rather than drive toward it: ``(k, turning, turn)``.

    It turns in place when ``directions[k]`` is more than *turn_in_place_deg* aside, or half
    that while a turn in place is under way (*turning*, the side: +1 left, -1 right, 0 none),
    so the robot does not rock between two equally bad ways out of a pocket. The returned
    *turning* keeps the side under way (else the direction's side) while turning, and is 0.0
    once it drives toward ``directions[k]`` (``turn`` False)."""
    k = int(np.argmax(np.where(allowed, score, -np.inf)))
    direction = float(directions[k])
    limit = np.radians(turn_in_place_deg) * (0.5 if turning else 1.0)
    if abs(direction) > limit:
        return k, turning or float(np.sign(direction)), True
    return k, 0.0, False


def turn_in_place(side: float, local: np.ndarray, robot, swing_margin_m: float,
                  reverse_m_s: float) -> tuple[float, float]:
    """Turn toward *side*; reversing while turning when an obstacle (*local*, robot frame) is
    inside the circle the front corners sweep (turning in place would hit it with the nose)."""
    hl, hw = robot.length_m / 2 + robot.bumper_depth_m, robot.width_m / 2
    swing = float(np.hypot(hl, hw)) + swing_margin_m
    w = float(side * 0.8 * robot.max_w_rad_s)
    if len(local) and np.any((local[:, 0] > 0) & (np.hypot(local[:, 0], local[:, 1]) < swing)):
        # Reverse while turning: the nose backs away and the heading still changes, so the
        # robot does not shuttle back and forth in front of the obstacle.
        return -reverse_m_s, w
    return 0.0, w


def free_travel(local_xy: np.ndarray, directions: np.ndarray, half_width: float, front: float,
                cap: float) -> np.ndarray:
    """How far the footprint (half width *half_width*, nose *front* ahead of the centre) could
    drive straight along each direction before touching one of *local_xy* (robot frame)."""
    if not len(local_xy):
        return np.full(len(directions), cap)
    c, s = np.cos(directions)[:, None], np.sin(directions)[:, None]
    along = c * local_xy[None, :, 0] + s * local_xy[None, :, 1]
    across = -s * local_xy[None, :, 0] + c * local_xy[None, :, 1]
    band = (along > 0) & (np.abs(across) < half_width)
    return np.clip(np.where(band, along, np.inf).min(axis=1) - front, 0.0, cap)


def local_obstacles(sim: LagrSim, radius_m: float,
                    pose: tuple[float, float, float] | None = None) -> np.ndarray:
    """Perceived obstacle cells within *radius_m* of *pose* (default: the robot's), as points in
    that pose's frame (x fwd, y left)."""
    g = sim.map.grid
    x, y, th = pose or sim.robot.pose
    n = int(np.ceil(radius_m / g.cell)) + 1
    i0, j0 = (int(v) for v in g.index(np.array([x, y])))
    ilo, ihi = max(i0 - n, 0), min(i0 + n + 1, g.shape[0])
    jlo, jhi = max(j0 - n, 0), min(j0 + n + 1, g.shape[1])
    if ilo >= ihi or jlo >= jhi:
        return np.zeros((0, 2))
    ii, jj = np.nonzero(sim.map.occ[ilo:ihi, jlo:jhi])
    px = g.x0 + (ii + ilo + 0.5) * g.cell - x
    py = g.y0 + (jj + jlo + 0.5) * g.cell - y
    c, s = np.cos(th), np.sin(th)
    pts = np.column_stack([c * px + s * py, -s * px + c * py])
    return pts[np.hypot(pts[:, 0], pts[:, 1]) <= radius_m]
