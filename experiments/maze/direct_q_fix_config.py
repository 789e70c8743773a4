"""The config of DIRECT's fixes (beyond the paper; ``experiments.maze.direct_q_fixes``): which run
beside Fig 10's DIRECT, and their settings. Each fix changes one mechanism the journal measured,
and is named by it."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from experiments.config import StrictModel

FIX_NAMES = ("q_scale_temperature",)
FixName = Literal["q_scale_temperature"]


class QScaleTemperature(StrictModel):
    """The softmax's temperature set to the scale of the Q differences it weighs: the mean
    spread max_a Q - min_a Q of a visited row over the actions no fall has taught (a fall's
    update alone takes its action 100 below the rest, already decisive at t = 10). Measured
    at the paper's t = 10 after 2,000 games on tuning seeds 100 and 200 (2 trials each): 0.72-0.74
    (median 0.40; with the fall-taught actions 3.1, in 2.4% of the rows;
    docs/journal/2026-12-25-direct-fix.md)."""

    temperature: float = Field(0.73, gt=0)


class FixSettings(StrictModel):
    """Every fix's settings (each used only when the fix runs)."""

    q_scale_temperature: QScaleTemperature = QScaleTemperature()
