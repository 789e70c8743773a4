"""The config of the Guide's learning variants (beyond the paper; ``experiments.maze.variants``):
which run beside the paper's learner, and their settings. Where the methods' papers leave a
value open it is ours, and a config value."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from experiments.config import StrictModel

VARIANT_NAMES = ("dagger", "dart", "servo", "servo_dagger")
VariantName = Literal["dagger", "dart", "servo", "servo_dagger"]


class DaggerSettings(StrictModel):
    """DAgger (Ross, Gordon and Bagnell 2011): rounds of learner games labelled by the teacher
    (``dagger``: with the rates it would command; ``servo_dagger``: the tilts it wants)."""

    rounds: int = Field(3, ge=1, le=100)
    games: int = Field(3, ge=1, le=100)  # learner games per round, played at once
    # A labelled game stops here (simulated s): its states so far are labelled all the same.
    max_game_s: float = Field(120.0, gt=0, le=3600.0)


class DartSettings(StrictModel):
    """DART (Laskey et al. 2017): noise on the teacher's executed rates while it plays again."""

    # alpha: the noise's covariance is this x the covariance of the paper's learner's Guide
    # errors on its own training rows (the paper's choice of noise, at its alpha = 1)
    scale: float = Field(1.0, gt=0, le=100.0)


class ServoSettings(StrictModel):
    """A Guide that gives the tilt to hold, a servo of time constant ``lag_s`` producing the
    rate; the tilt it learns is the teacher's ``lag_s`` later (so on the teacher's own states
    the servo's rate is about the teacher's)."""

    # tuning database (seed 100): 0.05 s fell least of 0.017-0.15 s (docs/journal)
    lag_s: float = Field(0.05, gt=0, le=2.0)
    # The Guide sees its velocity relative to the subgoal's (the paper's Guide is "relative to
    # the end of the primitive"): on the tuning database its commands are better predicted and
    # it plays faster (docs/journal/2026-12-25-what-limits-practised-time.md)
    relative_velocity: bool = True
    # The other primitives whose policies give the tilt to hold too, through the same servo
    # (a wall primitive's: the tilt along the wall, in its wall frame): their rate clones fail
    # for the Guide's closed-loop reason (docs/journal/2026-12-25-the-servo-primitives.md)
    primitives: list[Literal["roll_to_corner", "corner", "roll_off_wall",
                             "roll_from_wall"]] = ["roll_to_corner", "corner", "roll_off_wall",
                                                   "roll_from_wall"]


class VariantSettings(StrictModel):
    """Every variant's settings (each used only when the variant runs)."""

    dagger: DaggerSettings = DaggerSettings()
    dart: DartSettings = DartSettings()
    servo: ServoSettings = ServoSettings()
