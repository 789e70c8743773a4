"""The ``lagr eval`` config schema: learner variants, scorecards, the obstacle-field protocol.

Apart from :mod:`experiments.lagr.evaluate` (the protocol) so that the scorecards, which the
evaluation runs, can read the config without importing the evaluation back.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from experiments.config import StrictModel, distinct
from experiments.lagr.protocol import Protocol
from experiments.lagr.train_config import (
    SEED,
    BehaviourConfig,
    Behaviours,
    Corrective,
    LearnerConfig,
    TrainConfig,
)
from experiments.schema import limit
from sim.lagr.voting import VotingParams

limit(VotingParams, n_directions=(3, 1000), lookahead_m=(None, 100.0), cruise_m_s=(None, 10.0))

SCORECARD_BEHAVIOURS = ("slalom", "stealth", "path", "general")
FIRST_MEASURED = 3  # the paper's Table II starts at course 3


class Variant(StrictModel):
    """A learner variant: learner overrides, whether corrective training is DAgger-style and
    whether the learner requests demonstrations when unsure (``Corrective.request_quantile``)."""

    learner: dict = Field(default_factory=dict)
    dagger: bool = False
    request_quantile: float | None = Field(None, gt=0, lt=1)  # Corrective.request_quantile


def _default_variants() -> dict[str, Variant]:
    return {"paper": Variant()}


class ScorecardConfig(StrictModel):
    """Saved models of the other behaviours driven on fresh courses."""

    behaviours: list[str] = Field(default_factory=lambda: ["slalom", "stealth", "path",
                                                           "general"])
    courses: int = Field(3, ge=1, le=100)
    run_cap_s: float = Field(120.0, gt=0, le=3600)
    slalom_max_skips: int = Field(2, ge=0, le=100)  # paper: skip at most one or two,
    # non-consecutive
    stealth_near_m: float = Field(1.5, gt=0)  # "near a large obstacle": within this clearance
    culdesac_escape_m: float = Field(4.0, gt=0)  # escaped: this far past the start in x

    check_behaviours = field_validator("behaviours")(distinct)

    @model_validator(mode="after")
    def _check(self) -> ScorecardConfig:
        bad = [b for b in self.behaviours if b not in SCORECARD_BEHAVIOURS]
        if bad:
            raise ValueError(f"behaviours: unknown {bad[0]!r} (expected one of "
                             f"{', '.join(SCORECARD_BEHAVIOURS)})")
        return self


class EvalConfig(StrictModel):
    """``lagr eval``."""

    seed: int = SEED
    worlds: str = "configs/lagr/worlds.yaml"
    training_courses: int = Field(4, ge=0, le=100)  # corrective courses after the 2 initial
    test_courses: int = Field(2, ge=0, le=100)  # measured, no further training
    runs_per_start: int = Field(2, ge=1, le=100)
    starts: int | None = Field(None, ge=1, le=100)  # use only the first N starts (smoke runs)
    obstacles: BehaviourConfig = BehaviourConfig(
        record_hz=3.0, max_session_s=90.0, corrective=Corrective())
    learner: LearnerConfig = LearnerConfig()
    variants: dict[str, Variant] = Field(default_factory=_default_variants)
    run_variants: list[str] | None = None  # run only these variants (None: all)
    protocol: Protocol = Protocol()
    voting: VotingParams = VotingParams()
    bootstrap_resamples: int = Field(2000, ge=100, le=1_000_000)
    confidence: float = Field(0.9, gt=0, lt=1)
    scorecards: ScorecardConfig = ScorecardConfig()
    # The paper's learner and the hand-coded robot on the obstacle fields again with each of
    # these seeds (courses, training and runs all drawn anew, as `lagr eval --seed S` would),
    # reported beside `seed` (which is skipped here): how much the headline depends on the draw.
    more_seeds: list[Annotated[int, Field(ge=0, le=2**32 - 1)]] = Field(default_factory=list)
    # Beyond the paper: other drivers of the measured runs, on the paper's learner's training
    # (the same runs, on `seed` and every more_seeds seed; experiments/lagr/drivers.py).
    drivers: list[Literal["operator_rays", "raw", "boost"]] = Field(default_factory=list)

    check_lists = field_validator("more_seeds", "drivers", "run_variants")(distinct)

    @model_validator(mode="after")
    def _check_variants(self) -> EvalConfig:
        if "paper" not in self.variants:
            raise ValueError("variants: needs the paper's learner, named 'paper'")
        for name, v in self.variants.items():
            try:
                LearnerConfig.model_validate({**self.learner.model_dump(), **v.learner})
            except ValueError as exc:
                msg = " ".join(str(exc).split())
                raise ValueError(f"variants.{name}.learner: {msg}") from None
            if v.learner.get("kind") == "boost" and v.request_quantile is not None:
                # its requests are judged by the 1-NN's distance to its nearest example
                raise ValueError(f"variants.{name}.request_quantile: needs the 1-NN learner "
                                 "(kind nearest)")
            try:  # what its training's config checks (the learner against the rays)
                self.train_config(v)
            except ValidationError as exc:
                err = exc.errors()[0]
                where = "".join(f"{p}." for p in err["loc"])
                msg = str(err["msg"]).removeprefix("Value error, ")
                raise ValueError(f"variants.{name}.{where}{msg}") from None
        for name in self.run_variants or []:
            if name not in self.variants:
                raise ValueError(f"run_variants: {name!r} is not in variants")
        return self

    def selected(self) -> list[str]:
        """The variants this run trains and measures (the paper's learner always first)."""
        names = self.run_variants or list(self.variants)
        return ["paper"] + [n for n in names if n != "paper"]

    def other_seeds(self) -> list[int]:
        """``more_seeds`` without ``seed`` itself (``--seed 1`` with more_seeds [1, 2]: [2])."""
        return [sd for sd in self.more_seeds if sd != self.seed]

    def plot_course(self) -> int:
        """The course whose runs are plotted: the first without further training, else the
        last measured."""
        n = self.course_numbers()
        return n[min(self.training_courses, len(n) - 1)] if n else FIRST_MEASURED

    def course_numbers(self) -> list[int]:
        """Numbers of the measured courses (3, 4, ...)."""
        n = 2 + self.training_courses + self.test_courses
        return list(range(FIRST_MEASURED, n + 1))

    def train_config(self, variant: Variant) -> TrainConfig:
        """The part-1 training config for one variant's obstacle-field training."""
        learner = LearnerConfig.model_validate({**self.learner.model_dump(), **variant.learner})
        corrective = self.obstacles.corrective.model_copy(
            update={"dagger": variant.dagger, "request_quantile": variant.request_quantile,
                    "starts": self.starts})
        bcfg = self.obstacles.model_copy(update={"corrective": corrective})
        return TrainConfig(seed=self.seed, worlds=self.worlds,
                           behaviours=Behaviours(obstacles=bcfg),
                           learner=learner, protocol=self.protocol)
