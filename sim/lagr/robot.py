"""The LAGR robot in pymunk: a differential-drive box driven by (v, w) with acceleration limits.

Top-down, no gravity. A kinematic *control body* carries the commanded velocity; a pivot joint
(velocity only, ``max_bias = 0``) and a gear joint drag the dynamic robot body after it with
bounded force and torque, so the robot stops against obstacles instead of passing through them,
and the pivot at the body centre removes sideways slip (differential drive). The front bumper is a
thin sensor strip on the nose; it is pressed when it overlaps a static obstacle.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from pydantic import Field

from common.params import Params

from .world import Obstacle

OBSTACLE = 1  # collision type of static obstacles


class RobotParams(Params):
    """Body size, speed and acceleration limits, and the physics rate."""

    length_m: float = Field(1.2, gt=0)
    width_m: float = Field(0.75, gt=0)
    mass_kg: float = Field(100.0, gt=0)
    max_v_m_s: float = Field(1.3, gt=0)  # LAGR's top speed
    max_reverse_m_s: float = Field(0.5, gt=0)
    max_w_rad_s: float = Field(1.5, gt=0)
    accel_m_s2: float = Field(1.0, gt=0)
    ang_accel_rad_s2: float = Field(3.0, gt=0)
    max_force_n: float = Field(3000.0, gt=0)
    max_torque_nm: float = Field(3000.0, gt=0)
    bumper_depth_m: float = Field(0.05, gt=0)  # how far the bumper strip reaches past the nose
    physics_hz: float = Field(40.0, gt=0)


def _approach(current: float, target: float, max_step: float) -> float:
    # Plain min/max, not np.clip: this runs twice per physics tick, where np.clip on a scalar
    # costs ~10x more (same value for finite floats).
    return current + min(max(target - current, -max_step), max_step)


NEAR_M = 1.0  # cell of the coarse grid of obstacle boxes (robot.py: _obstacle_hits)


def _cells(bb: pymunk.BB) -> list[tuple[int, int]]:
    """The NEAR_M cells (floor of x / NEAR_M, of y / NEAR_M) the closed box *bb* meets: two
    boxes that meet share a point, and so one of these cells (floor is monotone)."""
    i0, i1 = math.floor(bb.left / NEAR_M), math.floor(bb.right / NEAR_M)
    j0, j1 = math.floor(bb.bottom / NEAR_M), math.floor(bb.top / NEAR_M)
    return [(i, j) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)]


class Robot:
    """One robot in a world of static obstacles.

    ``command(v, w)`` sets the target; ``step()`` advances one physics step (1 / physics_hz s),
    moving the actual (v, w) toward the target within the acceleration limits.
    """

    def __init__(self, obstacles: list[Obstacle], params: RobotParams | None = None,
                 pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.p = p = params or RobotParams()
        self.dt = 1.0 / p.physics_hz
        self.space = pymunk.Space()
        self._near: set[tuple[int, int]] = set()  # NEAR_M cells an obstacle's box meets
        for ob in obstacles:
            shape = pymunk.Poly(self.space.static_body, [tuple(v) for v in ob.vertices])
            shape.collision_type = OBSTACLE
            shape.friction = 0.5
            self.space.add(shape)
            self._near.update(_cells(shape.cache_bb()))
        hl, hw = p.length_m / 2, p.width_m / 2
        box = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]
        self.body = pymunk.Body(p.mass_kg, pymunk.moment_for_poly(p.mass_kg, box))
        self.shape = pymunk.Poly(self.body, box)
        self.shape.friction = 0.5
        front, bw = hl + p.bumper_depth_m, hw - 0.05  # inset: a side scrape is not a bump
        self.bumper = pymunk.Poly(self.body, [(hl - 0.02, -bw), (front, -bw), (front, bw),
                                              (hl - 0.02, bw)])
        self.bumper.sensor = True
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        pivot = pymunk.PivotJoint(self.control, self.body, (0, 0), (0, 0))
        pivot.max_bias = 0.0  # velocity matching only: never yank the robot back into place
        pivot.max_force = p.max_force_n
        gear = pymunk.GearJoint(self.control, self.body, 0.0, 1.0)
        gear.error_bias = 0.0
        gear.max_bias = 1.2  # rad/s: keep the heading of the control body
        gear.max_force = p.max_torque_nm
        self.space.add(self.body, self.shape, self.bumper, self.control, pivot, gear)
        self.target = (0.0, 0.0)
        self.v = 0.0
        self.w = 0.0
        self.time_s = 0.0
        self.reset(pose)

    def reset(self, pose: tuple[float, float, float]) -> None:
        """Place the robot at rest at *pose* (x_m, y_m, heading_rad)."""
        x, y, th = pose
        for b in (self.body, self.control):
            b.position = (x, y)
            b.angle = th
            b.velocity = (0, 0)
            b.angular_velocity = 0
        self.target, self.v, self.w = (0.0, 0.0), 0.0, 0.0
        self.space.reindex_shapes_for_body(self.body)

    def halt(self) -> None:
        """Stop dead where the robot is. A collision stops it: pressed against an obstacle its
        wheels do not keep the speed they were commanded, so a manoeuvre after a collision
        starts from rest (without this a 1 s back-off from cruise only cancelled the speed)."""
        self.reset(self.pose)

    def command(self, v_m_s: float, w_rad_s: float) -> None:
        """Set the target forward velocity (m/s) and turn rate (rad/s), clipped to the limits."""
        p = self.p
        self.target = (float(np.clip(v_m_s, -p.max_reverse_m_s, p.max_v_m_s)),
                       float(np.clip(w_rad_s, -p.max_w_rad_s, p.max_w_rad_s)))

    def step(self) -> None:
        """Advance one physics step."""
        p = self.p
        self.v = _approach(self.v, self.target[0], p.accel_m_s2 * self.dt)
        self.w = _approach(self.w, self.target[1], p.ang_accel_rad_s2 * self.dt)
        th = self.body.angle
        self.control.velocity = (self.v * np.cos(th), self.v * np.sin(th))
        self.control.angular_velocity = self.w
        self.space.step(self.dt)
        self.time_s += self.dt

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, heading_rad) of the body centre."""
        x, y = self.body.position
        return float(x), float(y), float(self.body.angle)

    @property
    def speed_m_s(self) -> float:
        """Forward speed actually achieved (body velocity along the heading)."""
        th = self.body.angle
        vx, vy = self.body.velocity
        return float(vx * np.cos(th) + vy * np.sin(th))

    def _obstacle_hits(self, shape: pymunk.Shape) -> list[pymunk.ShapeQueryInfo]:
        """What *shape* (the body or the bumper) overlaps among the obstacles."""
        # Chipmunk's query visits only shapes whose box meets *shape*'s box at its body's
        # current pose (what cache_bb computes, as the query itself does), and it reports the
        # robot's other shape on every call: building those reports from Python was most of
        # the cost of a physics tick. No cell of an obstacle's box met: nothing to report.
        near = self._near
        if not any(c in near for c in _cells(shape.cache_bb())):
            return []
        return [info for info in self.space.shape_query(shape)
                if info.shape is not None and info.shape.collision_type == OBSTACLE]

    def bumped(self) -> bool:
        """Whether the front bumper touches an obstacle."""
        return bool(self._obstacle_hits(self.bumper))

    def obstacles_touched(self) -> set[pymunk.Shape]:
        """The obstacle shapes any part of the body touches."""
        return {info.shape for info in self._obstacle_hits(self.shape)}

    def contact_ahead(self) -> bool:
        """Whether what the robot touches lies ahead of its centre (True when it touches
        nothing): which way it must move to get off it."""
        x, y, th = self.pose
        ahead = [(q.point_a.x - x) * np.cos(th) + (q.point_a.y - y) * np.sin(th)
                 for info in self._obstacle_hits(self.shape)
                 for q in info.contact_point_set.points]
        return not ahead or float(np.mean(ahead)) >= 0

    def touching(self) -> bool:
        """Whether any part of the body touches an obstacle (bumper or not)."""
        return bool(self._obstacle_hits(self.shape))
