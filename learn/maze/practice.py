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
so the discretisation is learned.

This module holds practice whole: its constants (:class:`PracticeParams`,
:class:`PrimitiveReward`), what it learns (:class:`QState`), and the kernels the agent's step
calls (:mod:`learn.maze.agent`): the reward of an ended primitive (:func:`reward`), the update
(:func:`update`) and the corner arrival that earns the corner's reward (:func:`corner_id`). The
Q values themselves are :mod:`learn.maze.q_values`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from pydantic import Field, field_validator

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
from common.params import Params

from .contact import wall_surface
from .q_values import (
    QModels,
    QParams,
    QScratch,
    QTable,
    QValues,
    lwpr_q_update,
    new_q_models,
    new_table,
    no_q_models,
    q_update,
)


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
    # given), as does one the game's stall ends.
    no_progress_cm: float = 0.0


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


# --- the reward, for the kernels ------------------------------------------------------------------
class RewardTerms(NamedTuple):
    """``PrimitiveReward`` for the kernels (:func:`reward`)."""

    per_cm: float
    per_second: float
    no_progress: float
    timeout: float
    corner: float
    hole: float
    goal: float
    no_progress_cm: float


def reward_terms(r: PrimitiveReward) -> RewardTerms:
    """The reward terms for the kernels."""
    return RewardTerms(per_cm=r.per_cm, per_second=r.per_second, no_progress=r.no_progress,
                       timeout=r.timeout, corner=r.corner, hole=r.hole, goal=r.goal,
                       no_progress_cm=r.no_progress_cm)


@njit(inline="always")
def reward(rw: RewardTerms, progress: float, duration: float, no_progress: bool,
           timeout: bool, corner_first: bool, hole: bool, goal: bool) -> float:
    """An ended primitive's reward (paper Sec. 3): the sum of its terms; one that moved at
    most ``rw.no_progress_cm`` cm along the path made no progress."""
    if progress <= rw.no_progress_cm:
        no_progress = True
    return (rw.per_cm * progress + rw.per_second * duration + rw.no_progress * no_progress
            + rw.timeout * timeout + rw.corner * corner_first + rw.hole * hole
            + rw.goal * goal)


# --- the update -----------------------------------------------------------------------------------
class Learner(NamedTuple):
    """What practice learns into (Q, with the table passed apart as growing it replaces it)
    and how."""

    q: QValues
    rw: RewardTerms
    scaled: bool  # selection reshapes distances by Q
    learn: bool  # update Q from the games


def learner_arrays(state: QState, reward: PrimitiveReward, *, learn: bool, scaled: bool
                   ) -> Learner:
    """The kernels' view of *state*: with *learn* the games update it, with *scaled* its Q
    reshapes the memory's distances (both off: observation alone)."""
    lwpr = state.models is not None
    q = QValues(lwpr=lwpr, has_cells=state.has_cells, q_max=state.q_max,
                qm=state.models if lwpr else no_q_models(), qp=q_params(state.q))
    return Learner(q=q, rw=reward_terms(reward), scaled=scaled, learn=learn)


@njit(inline="always")
def update(t: QTable, lr: Learner, X: np.ndarray, query: np.ndarray, idx: np.ndarray,
           weight: np.ndarray, r: float, future: float, sc: QScratch) -> QTable:
    """Paper eqs. 5-6 for a primitive selected at *query* that ended with reward r: every
    experience X[idx] its subgoal came from moves toward r + discount * future by its kernel
    weight (tables or models). Returns the (possibly grown) table."""
    if lr.q.lwpr:
        lwpr_q_update(lr.q, query, X, idx, weight, r, future, sc)
        return t
    return q_update(t, lr.q, query, X, idx, weight, r, future)


# --- the corner arrival (the corner's reward) -----------------------------------------------------
class CornerArrival(NamedTuple):
    """When a resting marble has arrived in a corner (practice's corner reward)."""

    speed_cm_s: float  # slower than this
    gap_cm: float  # within this of two walls' surfaces
    dot: float  # whose inward normals' dot product is below this


def corner_arrival(q: PracticeParams) -> CornerArrival:
    """The corner arrival's constants for the kernels."""
    return CornerArrival(speed_cm_s=q.corner_speed_cm_s, gap_cm=q.corner_gap_cm, dot=q.corner_dot)


@njit(cache=True)
def corner_id(caps: np.ndarray, s: np.ndarray, radius: float, ca: CornerArrival,
              near: np.ndarray, nrm: np.ndarray) -> int:
    """``corner_contact`` for one state: the corner's id (two surfaces as one int) when the
    marble has arrived in a corner by ``ca``, else -1. ``near`` (W,) int64 and ``nrm`` (W, 2):
    scratch."""
    speed_cm_s, gap_cm, corner_dot = ca.speed_cm_s, ca.gap_cm, ca.dot
    if np.sqrt(s[2] * s[2] + s[3] * s[3]) >= speed_cm_s:
        return -1
    n_near = 0
    for w in range(caps.shape[0]):
        d, fx, fy = wall_surface(caps, w, s[0], s[1])
        if d < radius + gap_cm:
            vx, vy = s[0] - fx, s[1] - fy
            inv = 1.0 / max(np.sqrt(vx * vx + vy * vy), 1e-12)
            near[n_near] = w
            nrm[n_near, 0], nrm[n_near, 1] = vx * inv, vy * inv
            n_near += 1
    if n_near < 2:
        return -1
    best, ba, bb = np.inf, 0, 0
    for a in range(n_near):  # row-major first minimum, as np.argmin over the dot matrix
        for b in range(n_near):
            dot = nrm[a, 0] * nrm[b, 0] + nrm[a, 1] * nrm[b, 1]
            if dot < best:
                best, ba, bb = dot, a, b
    if best >= corner_dot:
        return -1
    lo, hi = min(near[ba], near[bb]), max(near[ba], near[bb])
    return lo * caps.shape[0] + hi
