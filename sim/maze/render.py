"""A marble-maze board drawn onto a pygame Surface: the ``maze record`` window and its
screenshots; usable for any view of a game (e.g. an environment's rendering).

pygame is an optional extra (``pip install -e '.[record]'``) and this module imports it, so
import it only where a picture is wanted. Nothing here opens a window: every function draws
onto a Surface it is given (a display or an off-screen one alike).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on every command
import pygame  # noqa: E402

from .board import Board  # noqa: E402

Colour = tuple[int, int, int]
FIELD: Colour = (226, 204, 160)  # wood
WALL: Colour = (112, 74, 40)
HOLE: Colour = (28, 22, 18)
GOAL: Colour = (96, 170, 96)
PATH: Colour = (200, 60, 60)
MARBLE: Colour = (150, 160, 175)
SHINE: Colour = (235, 238, 245)
BACKDROP: Colour = (40, 40, 44)
GAUGE: Colour = (70, 70, 76)
TARGET: Colour = (240, 200, 60)


@dataclass(frozen=True)
class BoardView:
    """Where the board lies in a window: board cm (x right, y up) to pixels (y down).

    The field fills ``size_cm * px_per_cm`` pixels, ``margin_px`` in from the window's left,
    right and bottom edges and ``top_px + margin_px`` below its top (room for a text strip).
    """

    size_cm: tuple[float, float]
    px_per_cm: float
    margin_px: int = 16
    top_px: int = 0

    @classmethod
    def of(cls, board: Board, px_per_cm: float, top_px: int = 0) -> BoardView:
        """A view with a margin wide enough for the outer frame's walls."""
        frame = int(np.ceil(board.spec.wall_thickness_cm * px_per_cm)) + 6
        return cls(tuple(float(v) for v in board.size), px_per_cm, frame, top_px)

    @property
    def window_px(self) -> tuple[int, int]:
        """(width, height) of the window that holds the view."""
        w, h = self.size_cm
        return (int(round(w * self.px_per_cm)) + 2 * self.margin_px,
                int(round(h * self.px_per_cm)) + 2 * self.margin_px + self.top_px)

    def to_px(self, p_cm: np.ndarray) -> np.ndarray:
        """Board points (..., 2) in cm -> window pixels (..., 2), as floats."""
        p = np.asarray(p_cm, dtype=float)
        x = self.margin_px + p[..., 0] * self.px_per_cm
        y = self.top_px + self.margin_px + (self.size_cm[1] - p[..., 1]) * self.px_per_cm
        return np.stack([x, y], axis=-1)

    def to_cm(self, p_px: np.ndarray) -> np.ndarray:
        """Window pixels (..., 2) -> board points (..., 2) in cm (the inverse of ``to_px``)."""
        p = np.asarray(p_px, dtype=float)
        x = (p[..., 0] - self.margin_px) / self.px_per_cm
        y = self.size_cm[1] - (p[..., 1] - self.top_px - self.margin_px) / self.px_per_cm
        return np.stack([x, y], axis=-1)

    @property
    def centre_cm(self) -> np.ndarray:
        return np.asarray(self.size_cm, dtype=float) / 2


def _pt(view: BoardView, p_cm: np.ndarray) -> tuple[int, int]:
    x, y = view.to_px(p_cm)
    return int(round(float(x))), int(round(float(y)))


def draw_board(surface: pygame.Surface, board: Board, view: BoardView,
               path: np.ndarray | None = None) -> None:
    """The field, holes, goal, the path line (if given) and the walls, frame included."""
    surface.fill(BACKDROP)
    s = board.spec
    w, h = s.size_cm
    x0, y0 = _pt(view, np.array([0.0, h]))
    field = pygame.Rect(x0, y0, int(round(w * view.px_per_cm)), int(round(h * view.px_per_cm)))
    pygame.draw.rect(surface, FIELD, field)
    k = view.px_per_cm
    for hole in board.holes:
        pygame.draw.circle(surface, HOLE, _pt(view, hole), max(2, int(round(s.hole_radius_cm * k))))
    pygame.draw.circle(surface, GOAL, _pt(view, board.goal_center),
                       max(3, int(round(s.goal.radius * k))), width=max(2, int(k / 8)))
    if path is not None and len(path) > 1:
        pygame.draw.lines(surface, PATH, False, [_pt(view, p) for p in path],
                          max(1, int(k / 15)))
    for xa, ya, xb, yb, r in board.capsules:
        a, b = _pt(view, np.array([xa, ya])), _pt(view, np.array([xb, yb]))
        radius = max(1, int(round(r * k)))
        pygame.draw.line(surface, WALL, a, b, 2 * radius)
        pygame.draw.circle(surface, WALL, a, radius)  # round ends, as the physics' capsules
        pygame.draw.circle(surface, WALL, b, radius)
    for xa, ya, xb, yb in board.rects:
        left, top = _pt(view, np.array([xa, yb]))
        right, bottom = _pt(view, np.array([xb, ya]))
        pygame.draw.rect(surface, WALL, pygame.Rect(left, top, right - left, bottom - top))


def draw_marble(surface: pygame.Surface, board: Board, view: BoardView,
                pos_cm: np.ndarray) -> None:
    """The marble at *pos_cm*, with a highlight so it reads as a ball."""
    r = max(3, int(round(board.spec.marble_radius_cm * view.px_per_cm)))
    c = _pt(view, pos_cm)
    pygame.draw.circle(surface, MARBLE, c, r)
    pygame.draw.circle(surface, SHINE, (c[0] - r // 3, c[1] - r // 3), max(1, r // 3))


def draw_tilt(surface: pygame.Surface, view: BoardView, tilt: np.ndarray,
              target: np.ndarray | None, max_tilt_rad: float,
              gauge_cm: float | None = None) -> None:
    """Where level is (a cross at the board's centre), the board's tilt (a line from it) and
    the tilt asked for (a ring), the full tilt on the edge of a square *gauge_cm* from the
    centre (default: half the board's shorter side). With the scale of a mouse that sets
    the tilt, each mark lies where the mouse would be to ask for that tilt."""
    c = _pt(view, view.centre_cm)
    half = int(round((gauge_cm or min(view.size_cm) / 2) * view.px_per_cm))
    pygame.draw.line(surface, GAUGE, (c[0] - 8, c[1]), (c[0] + 8, c[1]), 2)
    pygame.draw.line(surface, GAUGE, (c[0], c[1] - 8), (c[0], c[1] + 8), 2)

    def mark(t: np.ndarray) -> tuple[int, int]:
        u = np.clip(np.asarray(t, dtype=float) / max_tilt_rad, -1.0, 1.0)
        return int(round(c[0] + u[0] * half)), int(round(c[1] - u[1] * half))

    pygame.draw.line(surface, TARGET if target is None else GAUGE, c, mark(tilt), 3)
    if target is not None:
        pygame.draw.circle(surface, TARGET, mark(target), 7, width=2)


def draw_scene(surface: pygame.Surface, board: Board, view: BoardView, state: np.ndarray,
               path: np.ndarray | None = None, target: np.ndarray | None = None,
               max_tilt_rad: float = 0.14, gauge_cm: float | None = None,
               background: pygame.Surface | None = None) -> None:
    """One frame of a game: the board (or a *background* drawn by ``draw_board`` before,
    which saves redrawing the walls every frame), the tilt gauge and the marble of *state*
    (mx, my, vx, vy, bx, by); the gauge as ``draw_tilt``."""
    if background is not None:
        surface.blit(background, (0, 0))
    else:
        draw_board(surface, board, view, path)
    draw_tilt(surface, view, state[4:6], target, max_tilt_rad, gauge_cm)
    draw_marble(surface, board, view, state[0:2])
