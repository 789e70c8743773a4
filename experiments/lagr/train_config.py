"""The ``lagr train`` config schema and the config helpers every LAGR command shares.

Apart from :mod:`experiments.lagr.train` (the training protocol) so that the eval schema
(:mod:`experiments.lagr.eval_config`), the scorecards and the CLI read the training config
without importing the protocol.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import Field, field_validator, model_validator
from threadpoolctl import threadpool_limits

from experiments.config import ConfigError, StrictModel, distinct
from experiments.lagr.protocol import Protocol
from experiments.paths import resolve_path
from experiments.schema import bound_errors, limit
from sim.lagr.perception import PerceptionParams, RayParams
from sim.lagr.robot import RobotParams
from sim.lagr.sim import Collision, SimParams
from sim.lagr.trainer import TrainerParams
from sim.lagr.world import (
    BEHAVIOURS,
    GeneralWorld,
    ObstacleField,
    PathWorld,
    SlalomWorld,
    StealthWorld,
    WorldError,
    Worlds,
)

M = TypeVar("M", bound=StrictModel)

# Bounds (see experiments.schema): rates the simulated robot, sensor and trainer can run at
# (the paper records at 3 and 10 Hz, the robot steps at 40 Hz), counts of courses, sessions and
# runs at most 100x the paper's, grid cells of at least 2 cm (a course's map stays a few MB),
# courses of at most 500 m.
SEED = Field(0, ge=0, le=2**32 - 1)
MAX_RATE_HZ = 100.0
limit(RobotParams, physics_hz=(1.0, 1000.0), max_v_m_s=(None, 10.0),
      max_reverse_m_s=(None, 10.0), max_w_rad_s=(None, 20.0))
limit(PerceptionParams, cell_m=(0.02, 5.0), range_m=(None, 100.0),
      sensor_hz=(None, MAX_RATE_HZ), sensor_ray_deg=(0.05, 90.0))
limit(RayParams, n_rays=(2, 1000), max_range_m=(None, 100.0))
limit(SimParams, finish_radius_m=(None, 100.0))
limit(TrainerParams, control_hz=(None, MAX_RATE_HZ), plan_cell_m=(0.02, 5.0),
      n_directions=(3, 1000), cruise_m_s=(None, 10.0), sight_m=(None, 100.0),
      lookahead_m=(None, 100.0))
limit(Protocol, control_hz=(None, MAX_RATE_HZ), run_cap_s=(None, 3600.0),
      max_collisions=(1, 1000), shift_backoffs=(1, 100), shift_step_m=(0.001, 10.0))
# The course generators (configs/lagr/worlds.yaml).
limit(SlalomWorld, n_barrels=(2, 1000), spacing_m=(0.1, 100.0), first_x_m=(0.0, 100.0),
      run_out_m=(None, 100.0), goal_ahead_m=(None, 1000.0), half_width_m=(None, 100.0))
limit(StealthWorld, length_m=(None, 500.0), half_width_m=(None, 100.0),
      n_obstacles=(1, 1000), goal_ahead_m=(None, 1000.0))
limit(PathWorld, leg_length_m=(0.1, 100.0), detour_m=(0.0, 100.0), width_m=(0.1, 50.0),
      shortcut_width_m=(0.1, 50.0), margin_m=(None, 100.0), brush_spacing_m=(0.05, 10.0))
limit(ObstacleField, n_bins=(1, 1000), bin_size_m=(0.05, 20.0), arena_m=(1.0, 500.0),
      n_starts=(1, 100), goal_past_m=(None, 1000.0))
limit(GeneralWorld, half_width_m=(None, 100.0), path_length_m=(0.1, 100.0),
      path_width_m=(0.1, 50.0), n_group=(0, 1000), group_length_m=(None, 100.0),
      n_culdesacs=(0, 100), culdesac_m=(0.1, 50.0))


class LearnerConfig(StrictModel):
    """The learner (the paper: 6 components, 8 bins, 1 neighbour; the rest are extensions)."""

    n_components: int = Field(6, ge=1, le=1000)
    n_bins: int = Field(8, ge=1, le=360)
    n_neighbors: int = Field(1, ge=1, le=1000)
    use_speed: bool = False
    speed_scale: float = Field(1.0, gt=0, le=1e3)
    hysteresis: float = Field(0.0, ge=0)
    hysteresis_candidates: int = Field(5, ge=1, le=1000)
    control_hz: float = Field(8.0, gt=0, le=MAX_RATE_HZ)
    # The paper's exact k-NN ("nearest"; the fields above) or, beyond the paper and for
    # lagr eval's variants only, gradient-boosted commands (learn/lagr/boosted.py; "boost").
    kind: Literal["nearest", "boost"] = "nearest"


class Corrective(StrictModel):
    """The paper's corrective protocol: trainer sessions on initial courses, then corrective
    training courses (``courses: 0``: the trainer's sessions only)."""

    initial_courses: int = Field(2, ge=1, le=100)
    courses: int = Field(6, ge=0, le=1000)
    max_attempts: int = Field(4, ge=1, le=100)
    successes: int = Field(2, ge=1, le=100)  # move on to the next start after this many
    # clean runs
    starts: int | None = Field(None, ge=1, le=100)  # use only the first N starts (smoke runs)
    back_away_s: float = Field(1.5, gt=0, le=60)
    back_away_m_s: float = Field(0.4, gt=0, le=10)
    demo_s: float = Field(5.0, gt=0, le=600)  # trainer demonstration after each collision
    # What interrupts an autonomous run: any contact (the paper's trainers interrupted "every
    # time the robot collided with an obstacle"), or the bumper only.
    collision: Collision = "contact"
    # DAgger-style (beyond the paper): the trainer also labels every state the learner visits
    # on its autonomous runs (at record_hz), not only the demonstrations after collisions.
    dagger: bool = False
    # Confidence-based requests (beyond the paper; its future work: "recognize online when the
    # current training is insufficient and ... [request] additional training examples", after
    # Chernova & Veloso 2007): the learner also hands over (no back-away) when its latent
    # distance to the nearest example exceeds this quantile of the examples' distances to
    # their nearest other example (``ExampleNN.spacing``, at the attempt's start). None: never.
    request_quantile: float | None = Field(None, gt=0, lt=1)
    # Slalom: the trainer also takes over (no back-away) when the robot is this far (m) off its
    # zigzag, about to skip a barrel, and demonstrates for demo_s. None: collisions only.
    off_route_m: float | None = Field(None, gt=0)
    # The trainer also takes over (no back-away) when the robot comes this close (m) to the
    # edge of the course's mapped area, about to drive off the course. None: never.
    edge_m: float | None = Field(None, gt=0)


class BehaviourConfig(StrictModel):
    """Training of one behaviour."""

    record_hz: float = Field(3.0, gt=0, le=MAX_RATE_HZ)
    max_session_s: float = Field(180.0, gt=0, le=3600)
    # Trainer sessions start this far (uniformly, +-) from the course's start pose, so the
    # examples cover more than one line through the state space (the paper's "grooves").
    start_jitter_m: float = Field(0.5, ge=0)
    start_jitter_deg: float = Field(15.0, ge=0, le=180)
    # Trainer sessions start turned away from the course by these angles in turn (deg, cycled
    # by session), so the demonstrations include recovering from large heading errors and
    # populate every goal-heading bin the learner queries (after a collision and back-away the
    # robot can face anywhere). Issue 16: with [0] slalom's bins 2-6 stayed empty.
    turned_starts_deg: list[Annotated[float, Field(ge=-360, le=360)]] = Field(
        default_factory=lambda: [0.0, 165.0, 0.0, -165.0], min_length=1)
    sim: SimParams = SimParams()
    trainer: TrainerParams = TrainerParams()
    corrective: Corrective = Corrective()


class Behaviours(StrictModel):
    """One section per behaviour."""

    slalom: BehaviourConfig = BehaviourConfig()
    stealth: BehaviourConfig = BehaviourConfig()
    path: BehaviourConfig = BehaviourConfig()
    obstacles: BehaviourConfig = BehaviourConfig()
    general: BehaviourConfig = BehaviourConfig()

    @model_validator(mode="after")
    def _zigzag_only(self) -> Behaviours:
        for name in ("stealth", "path", "obstacles", "general"):
            if getattr(self, name).corrective.off_route_m is not None:
                raise ValueError(f"{name}.corrective.off_route_m: only slalom has a zigzag to "
                                 "be off")
        return self


class TrainConfig(StrictModel):
    """``lagr train``."""

    seed: int = SEED
    worlds: str = "configs/lagr/worlds.yaml"
    behaviours: Behaviours = Behaviours()
    learner: LearnerConfig = LearnerConfig()
    course_setup_s: float = Field(300.0, ge=0)  # operator: set up / rearrange a course
    run_reset_s: float = Field(45.0, ge=0)  # operator: bring the robot back to a start
    demo_run_s: float = Field(120.0, gt=0, le=3600)  # cap of each autonomous run after
    # training
    # What an autonomous run after training does on a collision: the measured runs' manoeuvre
    # (its run_cap_s is not used: demo_run_s caps these runs).
    protocol: Protocol = Protocol()
    demo_courses: int = Field(3, ge=1, le=100)  # fresh courses the final model drives (first
    # plotted)
    loo_components: list[Annotated[int, Field(ge=1, le=1000)]] = Field(
        default_factory=lambda: list(range(1, 13)), min_length=1)
    timing_repeats: int = Field(20, ge=1, le=1000)

    check_loo = field_validator("loo_components")(distinct)

    @model_validator(mode="after")
    def _model_files(self) -> TrainConfig:
        # What the model file's loader will check (learner_problem), checked before training:
        # lagr train must not write a model it cannot read.
        for name in BEHAVIOURS:
            b: BehaviourConfig = getattr(self.behaviours, name)
            # (the instances are an outcome of the protocol: their count is checked after
            # training, before the model file is written)
            found = learner_problem(self.learner.model_dump(), b.sim.rays.n_rays, None)
            if found is not None:
                key, msg = found
                raise ValueError(f"learner.{key}: {msg} (behaviours.{name}: "
                                 f"{b.sim.rays.n_rays} rays)")
            if max(self.loo_components) > b.sim.rays.n_rays:
                raise ValueError(f"loo_components: {max(self.loo_components)} components, more "
                                 f"than the {b.sim.rays.n_rays} rays of behaviours.{name}")
        return self


def learner_problem(learner: Mapping[str, Any], n_rays: int, n: int | None
                    ) -> tuple[str, str] | None:
    """The first reason a model file's learner cannot be fitted on *n* instances of *n_rays*
    rays, as (key, what), or None: the rule the loader (:mod:`experiments.lagr.model`) and
    ``lagr train``'s config share. ``n`` None: the count is not known yet."""
    for key in ("n_components", "n_bins", "n_neighbors"):
        value = learner.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            return key, f"{value!r} is not a positive integer"
    if learner["n_components"] > n_rays:
        # the learner would quietly cap it at the rays it projects, and report the cap
        return "n_components", (f"{learner['n_components']} is more than the {n_rays} range "
                                "rays it projects")
    if n is not None and learner["n_neighbors"] > n:
        return "n_neighbors", (f"{learner['n_neighbors']} is more than the {n} training "
                               "instances")
    if not isinstance(learner.get("use_speed"), bool):
        return "use_speed", f"{learner.get('use_speed')!r} is not true or false"
    scale = learner.get("speed_scale")
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not (
            0 < scale < float("inf")):
        return "speed_scale", f"{scale!r} is not a positive number"
    return None


# Beside unit_inputs, which every LAGR unit (training, evaluation, scorecards) starts with.
def single_threaded_blas() -> None:
    """Run BLAS on one thread in this process: the learner's matrices are small (2,560 x 60), and
    multithreaded OpenBLAS on two shared cores made one PCA fit ~50x slower (`make bench`)."""
    threadpool_limits(1)


def load_worlds(worlds: str, config_file: Path) -> Worlds:
    """The config's world file, its errors reported as config errors naming the key."""
    try:
        loaded = Worlds.load(resolve_path(worlds))
    except WorldError as exc:
        raise ConfigError(f"{config_file}: worlds: {exc}") from None
    for err in bound_errors(loaded):
        raise ConfigError(f"{config_file}: worlds: {worlds}: {'.'.join(err['loc'])}: "
                          f"{err['msg']}")
    return loaded


def unit_inputs(params: dict, config_model: type[M]) -> tuple[M, Worlds]:
    """A LAGR unit's config and worlds from its params (BLAS set to one thread first)."""
    single_threaded_blas()
    return config_model.model_validate(params["config"]), Worlds.model_validate(params["worlds"])


def check_behaviours(names: list[str]) -> list[str]:
    """Expand ``all`` and reject unknown behaviour names (ValueError, one line)."""
    out: list[str] = []
    for i, name in enumerate(names):
        if name in names[:i]:
            raise ValueError(f"{name!r} given twice")
        if name == "all":
            if len(names) > 1:
                raise ValueError("all already names every behaviour")
            out += list(BEHAVIOURS)
        elif name in BEHAVIOURS:
            out.append(name)
        else:
            raise ValueError(f"unknown behaviour {name!r} (expected one of "
                             f"{', '.join(BEHAVIOURS)} or all)")
    return out
