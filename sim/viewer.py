"""The envs' ``render()`` plumbing: pygame surfaces as RGB arrays, and a window to show them.

The envs draw with pygame (``sim.maze.render``, ``sim.lagr.render``) onto off-screen surfaces,
so ``render_mode="rgb_array"`` opens no window and needs no display; ``"human"`` shows the same
surfaces in a window. pygame is optional (imported only when a picture is wanted):
``require_pygame`` says how to install it.
"""

from __future__ import annotations

import os
import time
from types import ModuleType

import numpy as np


def require_pygame() -> ModuleType:
    """The pygame module, or gymnasium's DependencyNotInstalled saying how to get it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled("rendering needs pygame: pip install pygame") from None
    return pygame


def warn_no_mode() -> None:
    """What render() does without a render mode (Gymnasium's convention: warn, return None)."""
    from gymnasium import logger

    logger.warn("render() without a render_mode: pass render_mode='rgb_array' or 'human' to "
                "the env")


def to_rgb(surface) -> np.ndarray:
    """An (H, W, 3) uint8 copy of a pygame surface."""
    pg = require_pygame()
    return np.ascontiguousarray(pg.surfarray.array3d(surface).swapaxes(0, 1))


class Window:
    """A pygame window showing surfaces at up to *fps* frames per second."""

    def __init__(self, title: str, fps: float) -> None:
        self.pygame, self.title, self.fps = require_pygame(), title, fps
        self.screen = None
        self.last = 0.0

    def show(self, surface) -> None:
        pg = self.pygame
        if self.screen is None or self.screen.get_size() != surface.get_size():
            pg.display.init()
            pg.display.set_caption(self.title)
            self.screen = pg.display.set_mode(surface.get_size())  # a new course: its size
        pg.event.pump()  # keeps the window responsive
        self.screen.blit(surface, (0, 0))
        pg.display.flip()
        wait = self.last + 1.0 / self.fps - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        self.last = time.perf_counter()

    def close(self) -> None:
        if self.screen is not None:
            self.pygame.display.quit()
            self.screen = None


class Renderer:
    """What an env's ``render()`` does with the surface it drew: an RGB array
    (``"rgb_array"``), or the surface shown in a window opened on first use (``"human"``)."""

    def __init__(self, mode: str, title: str, fps: float) -> None:
        self.mode, self.title, self.fps = mode, title, fps
        self.window: Window | None = None

    def output(self, surface) -> np.ndarray | None:
        if self.mode == "rgb_array":
            return to_rgb(surface)
        if self.window is None:
            self.window = Window(self.title, self.fps)
        self.window.show(surface)
        return None

    def close(self) -> None:
        if self.window is not None:
            self.window.close()
            self.window = None
