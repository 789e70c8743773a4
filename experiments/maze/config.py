"""The maze experiments' config schemas (paper A): every key a config file may set, checked
when it loads (``experiments.config.load_config``), apart from the protocols that run them."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    Field,
    NonNegativeFloat,
    PositiveFloat,
    field_validator,
    model_validator,
)

from experiments.config import StrictModel, distinct
from experiments.maze.direct_q_fix_config import FixName, FixSettings
from experiments.maze.variant_config import VariantName, VariantSettings
from experiments.schema import cross_check, limit
from learn.maze.direct_q import DirectQParams
from learn.maze.execution import ExecutionParams
from learn.maze.policies import LwprParams
from learn.maze.practice import PracticeParams, PrimitiveReward
from sim.maze.board import MAX_BOARD_CM
from sim.maze.game import RuleParams
from sim.maze.physics import PhysicsParams
from sim.maze.teacher import TeacherParams

# Bounds (see experiments.schema): counts of games and trials at most 100-200x the paper's
# (50 database games, 30 trials, 300 practice and 20,000 DIRECT games), so a typo cannot queue
# a month of work or a million units; the physics as below.
SEED = Field(0, ge=0, le=2**32 - 1)
MAX_TRIALS = 1000
MAX_STEPS_PER_S = 10_000  # physics steps per simulated second (the default 240)

# The physics: a control rate and substeps the step arithmetic and the machine allow (a
# 600 s game at the bound is 6 million pymunk steps), a solver and slop pymunk can use.
limit(PhysicsParams, control_hz=(1.0, 1000.0), substeps=(1, 100), iterations=(1, 1000),
      max_tilt_rate_rad_s=(None, 100.0), rolling_resistance=(0.0, 1.0),
      wall_friction=(0.0, 10.0), collision_slop_cm=(0.0, 0.5))
cross_check(PhysicsParams, lambda p: None if p.control_hz * p.substeps <= MAX_STEPS_PER_S else (
    "substeps", f"control_hz x substeps = {p.control_hz * p.substeps:g} physics steps per "
                f"simulated second; at most {MAX_STEPS_PER_S:,}"))
limit(RuleParams, max_game_s=(None, 86_400.0), no_progress_s=(None, 3600.0),
      penalty_s=(0.0, 3600.0))
limit(LwprParams, n_epochs=(1, 1000))



Count = Annotated[int, Field(ge=1, le=MAX_TRIALS)]


class WeightsConfig(StrictModel):
    """The distance weights on marble position, velocity and board angle (paper: 100/10/1)."""

    position: float = Field(100.0, ge=0, le=1e6)  # Fig 9 sweeps 1-10,000
    velocity: float = Field(10.0, ge=0, le=1e6)
    angle: float = Field(1.0, ge=0, le=1e6)

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.position, self.velocity, self.angle)


class MemoryConfig(StrictModel):
    """Selection and subgoal generation (paper: weights 100/10/1, N = 4)."""

    weights: WeightsConfig = WeightsConfig()
    n_neighbours: int = Field(4, ge=1, le=100)
    kernel_width: float = Field(1.0, gt=0)
    # steps between the start points of shorter instances
    shorter_stride: int = Field(15, ge=1, le=100_000)


class PolicyConfig(StrictModel):
    """Action generation: LWPR as in the paper, or k-NN as a quick stand-in."""

    regressor: Literal["lwpr", "knn"] = "lwpr"
    knn_neighbours: int = Field(5, ge=1, le=1000)
    # The wall primitives' policy input: "along" the paper's wall frame (position, velocity,
    # board angle along the nearest wall relative to the subgoal; the action the tilt rate
    # along it, the wall hold the rate into it; every wall's data pooled), "none" the plain
    # relative state for every primitive.
    wall_frame: Literal["none", "along"] = "along"
    # Inputs divided by norm_in (cm, cm/s, rad) so every dimension, board angle included,
    # shapes the receptive fields; init_D 2 in those units (ours: the best held-out R^2 of
    # the teacher's rates of 0.5, 2 and 8, docs/deviations.md).
    lwpr: LwprParams = LwprParams(init_D=2.0, w_gen=0.2, norm_in=[2.0, 2.0, 5.0, 5.0, 0.01, 0.01])


class LfoConfig(StrictModel):
    """What every learning-from-observation experiment shares: board, teacher database,
    memory, policies, execution, physics and game rules, test games."""

    seed: int = SEED
    board: str = "configs/mazes/labyrinth.yaml"
    demos_dir: str = "results/maze-demos"
    n_observed: list[Count] = Field([1, 2, 3, 4, 5], min_length=1)
    n_trials: int = Field(30, ge=1, le=MAX_TRIALS)
    n_test_games: int = Field(5, ge=1, le=MAX_TRIALS)
    start_noise_cm: float = Field(0.2, ge=0, le=MAX_BOARD_CM)  # ours: test games start this
    # far from the start
    learn: MemoryConfig = MemoryConfig()
    policy: PolicyConfig = PolicyConfig()
    execution: ExecutionParams = ExecutionParams()
    physics: PhysicsParams = PhysicsParams()
    rules: RuleParams = RuleParams()
    # Beyond the paper: variants of the Guide's learning run beside the paper's learner
    # (experiments.maze.variants), on its observed games, test starts and seeds.
    variants: list[VariantName] = []
    variant: VariantSettings = VariantSettings()

    check_observed = field_validator("n_observed")(distinct)
    check_guide_variants = field_validator("variants")(distinct)


class Fig5Config(StrictModel):
    """Fig 5: velocity error at the end of rolling along a wall vs amount of training data."""

    kind: Literal["roll_off_wall", "roll_to_corner", "guide"] = "roll_off_wall"
    n_train: list[Annotated[int, Field(ge=0, le=100_000)]] = Field(
        [0, 1, 2, 5, 10, 20, 40], min_length=1)  # 0 = the default policy
    n_trials: int = Field(10, ge=0, le=MAX_TRIALS)
    n_test: int = Field(10, ge=1, le=MAX_TRIALS)  # held-out teacher instances giving starts
    # and subgoals
    max_steps: int = Field(300, ge=1, le=100_000)

    check_n_train = field_validator("n_train")(distinct)


class TrackingConfig(Fig5Config):
    """Guide tracking (ours, beside Fig 5): the position error when a learned Guide ends."""

    kind: Literal["guide"] = "guide"
    n_train: list[Annotated[int, Field(ge=0, le=100_000)]] = Field([0, 10, 40, 160, 640],
                                                                   min_length=1)
    n_trials: int = Field(5, ge=0, le=MAX_TRIALS)
    n_test: int = Field(20, ge=1, le=MAX_TRIALS)


class ObserveConfig(LfoConfig):
    """``maze observe``: Fig 7's learning-from-observation bars and Fig 5."""

    fig5: Fig5Config = Fig5Config()
    tracking: TrackingConfig = TrackingConfig()
    # policy fit report: rows of each primitive the held-out fits use (0: no report)
    fit_rows: int = Field(8000, ge=0, le=1_000_000)


METHODS = ("observe", "practice_table", "practice_lwpr")


class PracticeSettings(StrictModel):
    """Practice: how many games, how many at once, the Q representation's constants."""

    n_games: int = Field(300, ge=0, le=100_000)  # paper: results after 300 practice games
    lanes: int = Field(10, ge=1, le=1000)  # ours: games played at once, all updating one
    # learner
    q: PracticeParams = PracticeParams()
    reward: PrimitiveReward = PrimitiveReward()


class CurvesConfig(StrictModel):
    """Fig 10's primitive learning curves: 5 observed games, then practice."""

    n_trials: int = Field(30, ge=0, le=MAX_TRIALS)
    n_observed: int = Field(5, ge=1, le=MAX_TRIALS)
    n_games: int = Field(300, ge=1, le=100_000)
    methods: list[Literal["primitives", "primitives2"]] = ["primitives", "primitives2"]
    representation: Literal["table", "lwpr"] = "table"

    check_methods = field_validator("methods")(distinct)


class PracticeConfig(LfoConfig):
    """``maze practice``: Fig 7 (LfO, practice with tables, practice with LWPR), curves."""

    methods: list[Literal["observe", "practice_table", "practice_lwpr"]] = Field(
        list(METHODS), min_length=1)
    # The methods each variant of the Guide's learning runs (of ``methods``): its claims are
    # judged with tables, as on the paper's hardware; LWPR-encoded Q on top would double a
    # variant's cost.
    variant_methods: list[Literal["observe", "practice_table", "practice_lwpr"]] = Field(
        ["observe", "practice_table"], min_length=1)
    practice: PracticeSettings = PracticeSettings()
    curves: CurvesConfig = CurvesConfig()

    check_methods = field_validator("methods", "variant_methods")(distinct)

    def variant_methods_run(self) -> list[str]:
        """``variant_methods`` that ``methods`` runs, in ``methods``' order."""
        return [m for m in self.methods if m in self.variant_methods]


VARIANTS = ("direct", "direct_demo")


class DirectQConfig(StrictModel):
    """``maze direct-q``: Fig 10's DIRECT curves."""

    seed: int = SEED
    board: str = "configs/mazes/labyrinth.yaml"
    variants: list[Literal["direct", "direct_demo"]] = Field(list(VARIANTS), min_length=1)
    n_trials: int = Field(30, ge=1, le=MAX_TRIALS)
    n_games: int = Field(20000, ge=1, le=1_000_000)
    trials_per_unit: int = Field(1, ge=1, le=MAX_TRIALS)
    demo_games: int = Field(5, ge=1, le=MAX_TRIALS)
    demo_passes: int = Field(20, ge=0, le=MAX_TRIALS)
    demos_dir: str = "results/maze-demos"
    learner: DirectQParams = DirectQParams()
    # The compiled engine (the pymunk scene's physics in numba, a whole trial in one compiled
    # loop) is what makes the paper's scale practical; "pymunk" steps lanes of pymunk.
    physics: PhysicsParams = PhysicsParams(engine="compiled")
    rules: RuleParams = RuleParams()
    running_window: int = Field(100, ge=1, le=1_000_000)  # games in the trailing running
    # average of Fig 10
    # After a no-progress move: "bootstrap" from the state the marble is put down in (the
    # 15 s of -1 per step are its cost), or "terminal" (no bootstrap; then the stall's Q is ~-1,
    # far above Q_init, and DIRECT learns to sit still; see README).
    stall: Literal["bootstrap", "terminal"] = "bootstrap"
    # After a fall: "terminal" (the target is the fall's -1000 alone) or "bootstrap" (-1000 plus
    # the discounted value of the state the marble is put down in, further on; see README).
    fall: Literal["terminal", "bootstrap"] = "terminal"
    # `maze practice`'s learning curves to overlay ("" for none).
    practice_curves: str = "results/maze-practice/curves.csv"
    # Beyond the paper: `direct` again with one measured mechanism changed, beside Fig 10
    # (experiments.maze.direct_q_fixes; [] for none).
    fixes: list[FixName] = ["q_scale_temperature"]
    fix: FixSettings = FixSettings()

    check_variants = field_validator("variants")(distinct)
    check_fixes = field_validator("fixes")(distinct)

    def trial_blocks(self) -> list[list[int]]:
        """The trials in blocks of ``trials_per_unit``: one unit each (a variant's or a fix's)."""
        return [list(range(start, min(start + self.trials_per_unit, self.n_trials)))
                for start in range(0, self.n_trials, self.trials_per_unit)]


class Acceptance(StrictModel):
    """Which teacher games enter the database (the paper: no failures, 20-26 s).

    The window of playing times scales with the board: each end is ``min_time_s`` or
    ``max_time_s`` if given, else the board's ``teacher_window_s`` (the labyrinth: the paper's
    20-26 s), else ``relative`` times the teacher's own median time over ``pilot_games``
    games there.
    """

    max_falls: int = Field(0, ge=0, le=MAX_TRIALS)
    min_time_s: float | None = Field(None, ge=0, le=86_400)
    max_time_s: float | None = Field(None, gt=0, le=86_400)
    relative: tuple[NonNegativeFloat, PositiveFloat] = (0.9, 1.2)  # labyrinth: ~20-26 s
    pilot_games: int = Field(9, ge=1, le=MAX_TRIALS)

    @model_validator(mode="after")
    def _window(self) -> Acceptance:
        if self.min_time_s is not None and self.max_time_s is not None and \
                self.min_time_s >= self.max_time_s:
            raise ValueError(f"min_time_s {self.min_time_s:g} is not below max_time_s "
                             f"{self.max_time_s:g}")
        if self.relative[0] >= self.relative[1]:
            raise ValueError(f"relative: {self.relative[0]:g} is not below "
                             f"{self.relative[1]:g}")
        return self


class DemosConfig(StrictModel):
    """``maze demos``: the simulated teacher's game database for one board."""

    seed: int = SEED
    board: str = "configs/mazes/labyrinth.yaml"
    n_games: int = Field(50, ge=1, le=10_000)
    max_attempts: int = Field(10, ge=1, le=MAX_TRIALS)
    accept: Acceptance = Acceptance()
    physics: PhysicsParams = PhysicsParams()
    rules: RuleParams = RuleParams()
    teacher: TeacherParams = TeacherParams()
    gif_game: int = Field(0, ge=0, le=10_000)
    # learnability report: rows of each primitive the held-out fits use (0: no report)
    learnability_rows: int = Field(8000, ge=0, le=1_000_000)
