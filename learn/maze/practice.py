"""Learning from practice (paper A, Sec. 3): Q values that reshape the memory's distance.

Each stored experience x_i carries Q(q, x_i), a value that depends on the query q *relative* to
the experience. The memory's distance to that experience is scaled by

- version 1: d' = d * C / Q
- version 2: d' = d * exp((C - Q) / b), b typically 20,000 (allows zero and negative Q),

so experiences that worked well from here come closer and bad ones move away, for primitive
selection and subgoal generation alike. Q starts at C everywhere (scale factor 1).

Q is either a sparse table per experience over the 6-D relative state, 5 cells per dimension
(position boundaries -0.4, -0.1, 0.1, 0.4 cm as in the paper; velocity and board-angle
boundaries are ours, smaller near the centre), cells created on first update. The update (paper
eqs. 5-6) for every experience x_m used in a subgoal computation:

    Q(q_t, x_m) <- Q + a [r + g Q(q', x') - Q],   a = K(d_m) / sum_i K(d_i),  g = 0.8,

with Q(q', x') the kernel-weighted average of Q over the experiences selected at the next state
(0 for a hole), or an LWPR model per experience (``QModels``) over the same relative state,
so the discretisation is learned. The learner itself runs inside the agent's step
(:mod:`learn.maze.agent`: the reward when a primitive ends, the update of eqs. 5-6) on the
kernels of
:mod:`learn.maze.agent_jit`; this module holds its constants and what it learns (:class:`QState`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field, field_validator

from common.params import Params
from learn.direct_q_jit import QTable, new_table
from learn.maze.agent import Learner, RewardTerms
from learn.maze.agent_jit import QModels, QParams, QValues, new_q_models, no_q_models


class PracticeParams(Params):
    """Constants of learning from practice (paper's where given)."""

    version: int = Field(2, ge=1, le=2)  # the simulations used version 2
    C: float = Field(10_000.0, gt=0)
    b: float = Field(20_000.0, gt=0)
    discount: float = Field(0.8, ge=0, le=1)
    position_edges_cm: tuple[float, float, float, float] = (-0.4, -0.1, 0.1, 0.4)
    velocity_edges_cm_s: tuple[float, float, float, float] = (-4.0, -1.0, 1.0, 4.0)
    angle_edges_rad: tuple[float, float, float, float] = (-0.02, -0.005, 0.005, 0.02)
    # LWPR representation (ours): relative state divided by these before the model sees it.
    lwpr_input_scale: tuple[float, ...] = (0.4, 0.4, 4.0, 4.0, 0.02, 0.02)
    # Fixed receptive-field size: the Q targets are non-stationary and span +-50,000, and
    # adapting the metric to them let fields grow without bound (every model then covers
    # every query and practice slows ~10x). init_S2 = 1 (a ridge of one sample's spread over
    # a field's width; LWPR's own 1e-10 is none): a field is updated at nearly the same
    # relative state again and again with targets that move, and without it the slopes it
    # fits predicted Q - C of +-1e9 a field's width away (the targets span +-6e4).
    lwpr: dict = Field(default_factory=lambda: {"init_D": 1.0, "w_gen": 0.2,
                                                "diag_only": True, "update_D": False,
                                                "init_S2": 1.0})
    # Corner arrival (the +30,000 reward): slower than this, touching two walls of a corner.
    corner_speed_cm_s: float = Field(1.0, gt=0)

    @field_validator("lwpr")
    @classmethod
    def _lwpr(cls, value: dict) -> dict:
        # Checked as LWPR constants when the config loads (unknown keys, ranges); kept a dict
        # so the models are made exactly as before. norm_in is lwpr_input_scale's.
        from pydantic import ValidationError

        from learn.maze.policies import LwprParams

        try:
            LwprParams.model_validate(value)
        except ValidationError as exc:
            err = exc.errors()[0]
            key = ".".join(str(p) for p in err["loc"] if not str(p).startswith(("constrained",
                                                                                   "list[")))
            msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
            raise ValueError(f"{key}: {msg.removeprefix('Value error, ')}") from None
        if "norm_in" in value:
            raise ValueError("norm_in: set by lwpr_input_scale")
        return value
    corner_gap_cm: float = Field(0.3, ge=0)
    # Ours: two walls make a corner when their inward normals' dot product is below this (0.5:
    # they differ by more than 60 degrees, as segmentation's corners).
    corner_dot: float = Field(0.5, ge=-1, le=1)


class PrimitiveReward(Params):
    """The primitives' reward terms (paper Sec. 3), summed when a primitive ends."""

    per_cm: float = 1.0  # distance along the path toward the goal (negative when moving away)
    per_second: float = -10.0
    no_progress: float = -50_000.0
    timeout: float = -20_000.0  # not finished within 4 s
    corner: float = 30_000.0  # first stable arrival in a corner
    hole: float = -50_000.0
    goal: float = 10_000.0
    # A primitive that ends having moved at most this far along the path (cm) made no
    # progress and earns ``no_progress`` (the paper's term, per primitive; its threshold is not
    # given). None: only the game's 15 s stall earns it (before issue 15).
    no_progress_cm: float | None = 0.0


@dataclass
class QState:
    """What practice learned: Q as tables (``table``, ``has_cells`` per experience) or as
    LWPR models per experience (``models``)."""

    q: PracticeParams
    table: QTable
    has_cells: np.ndarray
    q_max: np.ndarray  # per experience, the largest Q its table cells ever held
    models: QModels | None = None

    @classmethod
    def new(cls, representation: str, n_experiences: int, q: PracticeParams) -> QState:
        """Nothing learned yet (Q = C everywhere)."""
        models = new_q_models(n_experiences, q.lwpr, q.lwpr_input_scale) \
            if representation == "lwpr" else None
        return cls(q, new_table(q.C, 1 << 12, n_values=1),
                   np.zeros(n_experiences, dtype=np.bool_),
                   np.full(n_experiences, q.C), models)

    @property
    def size(self) -> int:
        """Table cells, or LWPR models."""
        if self.models is not None:
            return int((self.models.n_rf > 0).sum())
        return int(self.table.n_rows[0])


def q_params(q: PracticeParams) -> QParams:
    """The Q tables' constants for the kernels."""
    edges = np.array([q.position_edges_cm] * 2 + [q.velocity_edges_cm_s] * 2
                     + [q.angle_edges_rad] * 2, dtype=float)
    return QParams(version=q.version, C=q.C, b=q.b, discount=q.discount, edges=edges)


def reward_terms(r: PrimitiveReward) -> RewardTerms:
    """The reward terms for the kernels (no no-progress threshold: NaN)."""
    return RewardTerms(per_cm=r.per_cm, per_second=r.per_second, no_progress=r.no_progress,
                       timeout=r.timeout, corner=r.corner, hole=r.hole, goal=r.goal,
                       no_progress_cm=np.nan if r.no_progress_cm is None else r.no_progress_cm)


def learner_arrays(state: QState, reward: PrimitiveReward, *, learn: bool, scaled: bool
                   ) -> Learner:
    """The kernels' view of *state*: with *learn* the games update it, with *scaled* its Q
    reshapes the memory's distances (both off: observation alone)."""
    lwpr = state.models is not None
    q = QValues(lwpr=lwpr, has_cells=state.has_cells, q_max=state.q_max,
                qm=state.models if lwpr else no_q_models(), qp=q_params(state.q))
    return Learner(q=q, rw=reward_terms(reward), scaled=scaled, learn=learn)
