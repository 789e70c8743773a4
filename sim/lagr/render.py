"""A LAGR run seen from above, drawn with pygame onto an off-screen surface (``LagrNav-v0``'s
``render``).

The course's true obstacles (grey), the cells the robot's map holds as obstacles (red: what it
perceives, false obstacles included, missed cells not), the finish line, the robot (its bumper
darker), the learner's range rays and the goal heading (yellow). pygame is imported by the
caller (``sim.viewer.require_pygame``) before this module.
"""

from __future__ import annotations

import numpy as np
import pygame

from .sim import LagrSim

GROUND = (200, 196, 170)
OBSTACLE = (110, 110, 110)
PERCEIVED = (205, 60, 50)
ROBOT = (40, 80, 170)
BUMPER = (20, 30, 70)
RAY = (90, 140, 220)
GOAL = (230, 190, 30)
FINISH = (40, 140, 60)
MAX_PX = (800, 500)  # the picture fits in this many pixels (width, height)


class CoursePainter:
    """Frames of one course: the ground and true obstacles drawn once, the rest per frame."""

    def __init__(self, sim: LagrSim) -> None:
        xmin, ymin, xmax, ymax = sim.course.bounds
        self.x0, self.y1 = xmin, ymax
        self.scale = min(MAX_PX[0] / (xmax - xmin), MAX_PX[1] / (ymax - ymin))
        size = (int(np.ceil((xmax - xmin) * self.scale)), int(np.ceil((ymax - ymin) * self.scale)))
        self.background = pygame.Surface(size)
        self.background.fill(GROUND)
        for ob in sim.course.obstacles:
            pygame.draw.polygon(self.background, OBSTACLE, [self.px(v) for v in ob.vertices])
        if sim.course.behaviour != "path":
            x = self.px((sim.course.finish_x_m, ymin))[0]
            pygame.draw.line(self.background, FINISH, (x, 0), (x, size[1]), 2)
        self.surface = pygame.Surface(size)
        self.grid_size = sim.grid.shape

    def px(self, p) -> tuple[int, int]:
        """World metres (x right, y up) -> pixels (y down)."""
        return (int(round((p[0] - self.x0) * self.scale)),
                int(round((self.y1 - p[1]) * self.scale)))

    def draw(self, sim: LagrSim) -> pygame.Surface:
        """The surface showing *sim* now (overwritten by the next call)."""
        s = self.surface
        s.blit(self.background, (0, 0))
        occ = sim.map.occ
        if occ.any():  # the perceived map: its obstacle cells over the ground, scaled up
            rgb = np.zeros(occ.shape + (3,), dtype=np.uint8)
            rgb[occ] = PERCEIVED
            layer = pygame.surfarray.make_surface(rgb[:, ::-1])  # grid rows run up
            layer.set_colorkey((0, 0, 0))
            g = sim.grid
            top_left = self.px((g.x0, g.y0 + g.shape[1] * g.cell))
            size = (int(round(g.shape[0] * g.cell * self.scale)),
                    int(round(g.shape[1] * g.cell * self.scale)))
            s.blit(pygame.transform.scale(layer, size), top_left)
        x, y, th = sim.robot.pose
        c, sn = np.cos(th), np.sin(th)
        for angle, r in zip(sim.p.rays.angles(), sim.ranges(), strict=True):
            a = th + angle
            pygame.draw.line(s, RAY, self.px((x, y)), self.px((x + r * np.cos(a),
                                                               y + r * np.sin(a))), 1)
        rp = sim.p.robot
        hl, hw = rp.length_m / 2, rp.width_m / 2
        body = [(x + c * u - sn * v, y + sn * u + c * v)
                for u, v in ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw))]
        pygame.draw.polygon(s, ROBOT, [self.px(p) for p in body])
        pygame.draw.line(s, BUMPER, self.px(body[1]), self.px(body[2]), 3)
        g = th + sim.goal_heading()
        pygame.draw.line(s, GOAL, self.px((x, y)),
                         self.px((x + 2.0 * np.cos(g), y + 2.0 * np.sin(g))), 3)
        return s
