"""One robot on one course with its perception: the loop every LAGR driver runs in.

:class:`LagrSim` advances physics in fixed ticks (``1 / physics_hz``), lets the stereo sensor take
frames at its own rate, and answers what the robot perceives: the range rays in its obstacle map
and the goal heading. Trainer, learner and the Gymnasium env all drive through it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import Field

from common.params import Params

from .perception import ObstacleMap, PerceptionParams, RayParams
from .robot import Robot, RobotParams
from .world import Course, Grid, rasterise


class SimParams(Params):
    """Robot, sensor and features of one behaviour, and the end-of-run rules."""

    robot: RobotParams = RobotParams()
    perception: PerceptionParams = PerceptionParams()
    rays: RayParams = RayParams()
    finish_radius_m: float = Field(2.5, gt=0)  # path courses: finished this close to the goal


def wrap(angle: float | np.ndarray) -> float | np.ndarray:
    """Angle wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


class LagrSim:
    """A course, its true occupancy grid, the robot and its perceived obstacle map."""

    def __init__(self, course: Course, params: SimParams, rng: np.random.Generator) -> None:
        self.course, self.p = course, params
        self.grid = Grid.over(course.bounds, params.perception.cell_m)
        self.truth = rasterise(course.obstacles, self.grid)
        self.robot = Robot(course.obstacles, params.robot, course.starts[0])
        self.map = ObstacleMap(self.truth, self.grid, params.perception, rng)
        self.ticks = 0
        self.touched = False  # any part of the robot touched an obstacle in the last advance

    @property
    def time_s(self) -> float:
        """Simulated seconds since the last reset."""
        return self.ticks * self.robot.dt

    def reset(self, pose: tuple[float, float, float], keep_map: bool = False) -> None:
        """Put the robot at rest at *pose*; a new run starts with an empty map unless kept."""
        self.robot.reset(pose)
        if not keep_map:
            self.map.reset()
        self.ticks = 0
        self.touched = False
        self.map.observe(self.robot.pose, 0.0)

    def advance(self, v_m_s: float, w_rad_s: float, ticks: int) -> bool:
        """Drive with command (v, w) for *ticks* physics steps; True if the bumper was pressed.

        Also sets :attr:`touched`: whether any part of the robot (body or bumper) touched an
        obstacle after any of these steps. Only measured: driving reacts to the bumper alone.
        """
        self.robot.command(v_m_s, w_rad_s)
        bumped = touched = False
        for _ in range(ticks):
            self.robot.step()
            self.ticks += 1
            self.map.observe(self.robot.pose, self.time_s)
            bumped = bumped or self.robot.bumped()
            # The body query only until the first contact of this advance (cheap).
            touched = touched or bumped or self.robot.touching()
        self.touched = touched
        return bumped

    def goal_heading(self) -> float:
        """Bearing of the goal relative to the robot's heading (rad, left positive)."""
        x, y, th = self.robot.pose
        gx, gy = self.course.goal
        return float(wrap(np.arctan2(gy - y, gx - x) - th))

    def ranges(self) -> np.ndarray:
        """The learner's range rays in the perceived obstacle map (m)."""
        return self.map.rays(self.robot.pose, self.p.rays)

    def finished(self) -> bool:
        """Past the finish line (or, on path courses, near the goal)."""
        x, y, _ = self.robot.pose
        if self.course.behaviour == "path":
            gx, gy = self.course.goal
            return bool(np.hypot(gx - x, gy - y) < self.p.finish_radius_m)
        return x >= self.course.finish_x_m

    def out_of_bounds(self) -> bool:
        """Left the mapped area (a run that can no longer be scored)."""
        return self.edge_m() < 0.0

    def edge_m(self) -> float:
        """Distance (m) from the robot's centre to the mapped area's edge (negative outside)."""
        x, y, _ = self.robot.pose
        xmin, ymin, xmax, ymax = self.course.bounds
        return float(min(x - xmin, xmax - x, y - ymin, ymax - y))


Policy = Callable[[LagrSim], tuple[float, float]]

# What interrupts a drive as a collision: the front bumper (the robot's own sensor, used when
# it runs fully autonomously) or any contact of the robot with an obstacle (what a person
# watching the run counts and reacts to).
Collision = Literal["bumper", "contact"]


@dataclass
class Drive:
    """What one stretch of driving produced."""

    records: list[tuple] = field(default_factory=list)  # t, goal_heading, v, w, speed, ranges
    # t, x, y, heading, v, w, bumped, touched (per control tick; bumped: the bumper was pressed
    # during the step that followed; touched: any part of the robot touched an obstacle then)
    path: list[tuple] = field(default_factory=list)
    bumped: bool = False
    touched: bool = False
    finished: bool = False
    stopped: bool = False  # ended by the caller's stop_if

    def collided(self, kind: Collision) -> bool:
        """Whether the drive met a collision of *kind*."""
        return self.bumped if kind == "bumper" else self.touched


def contact_episodes(d: Drive) -> int:
    """Contacts in one drive: runs of consecutive control ticks in which the robot touched an
    obstacle (a contact that lasts several ticks, or presses the bumper too, is one)."""
    flags = [p[7] for p in d.path]
    return sum(1 for i, f in enumerate(flags) if f and (i == 0 or not flags[i - 1]))


def drive(sim: LagrSim, policy: Policy, *, control_hz: float, until_s: float,
          record_hz: float | None = None, stop_on: Collision | None = "bumper",
          stop_if: Callable[[LagrSim], bool] | None = None) -> Drive:
    """Let *policy* drive at *control_hz* until finish, a collision of kind *stop_on* (None:
    never stop), *stop_if* (checked after every control tick; sets ``stopped``) or *until_s*.

    With *record_hz*, training instances (the perception before each command and the command)
    are recorded on the control tick at or after each multiple of 1 / record_hz.
    """
    ticks = max(int(round(sim.p.robot.physics_hz / control_hz)), 1)
    out = Drive()
    next_record = sim.time_s
    while sim.time_s < until_s - 1e-9:
        if sim.finished() or sim.out_of_bounds():
            out.finished = sim.finished()
            break
        v, w = policy(sim)
        t = sim.time_s
        if record_hz is not None and t + 1e-9 >= next_record:
            out.records.append((t, sim.goal_heading(), v, w, sim.robot.speed_m_s, sim.ranges()))
            next_record += 1.0 / record_hz
        x, y, th = sim.robot.pose
        bumped = sim.advance(v, w, ticks)
        out.path.append((t, x, y, th, v, w, int(bumped), int(sim.touched)))
        out.touched = out.touched or sim.touched
        out.bumped = out.bumped or bumped
        if stop_on is not None and out.collided(stop_on):
            break
        if stop_if is not None and stop_if(sim):
            out.stopped = True
            break
    else:
        out.finished = sim.finished()
    return out
