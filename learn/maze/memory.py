"""Memory-based primitive selection and subgoal generation (paper A, Sec. 2.2).

Every observed primitive instance is stored, indexed by the task state at its start. For a query
state q:

- the primitive type is the type of the nearest stored instance under the weighted distance
  d(x, q) = sum_j w_j (x_j - q_j)^2, each dimension first scaled to [-1, 1] over the database
  (weights 100 on marble position, 10 on velocity, 1 on board angle);
- the subgoal is kernel regression over the N nearest instances of that type,
  theta(q) = sum_i theta_i K(d_i) / sum_i K(d_i), K(d) = exp(-d^2 / s).

One :class:`WeightedDistance` object serves both steps. Learning from practice (paper Sec. 3)
reshapes it per stored experience: each experience's distance is multiplied by a factor of its
Q value at the query, and both selection and subgoal generation see the reshaped distances
(:func:`subgoal`, numba, the one implementation of the query; :class:`PrimitiveMemory` packs its
arrays, :class:`Memory`, and runs it without Q).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.typed import List
from sklearn.base import BaseEstimator

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)

from .q_values import (
    QParams,
    QScratch,
    QTable,
    QValues,
    in_box,
    models_q,
    new_scratch,
    new_table,
    no_q_models,
    q_at,
    scale_factor,
)


class WeightedDistance(BaseEstimator):
    """d(x, q) = sum_j w_j ((x_j - q_j) * 2 / range_j)^2 over database-scaled dimensions.

    ``fit(X)`` learns the per-dimension ranges of the database (``lo_``, ``hi_``); a dimension
    with no spread keeps unit scale. ``weights`` has one entry per dimension.
    """

    def __init__(self, weights: tuple[float, ...] = (100.0, 100.0, 10.0, 10.0, 1.0, 1.0)):
        self.weights = weights

    def fit(self, X: np.ndarray, y: None = None) -> WeightedDistance:
        X = np.asarray(X, dtype=float)
        self.lo_, self.hi_ = X.min(axis=0), X.max(axis=0)
        span = self.hi_ - self.lo_
        # Scaling to [-1, 1] maps a difference dx to 2 dx / span.
        self.factor_ = np.where(span > 0, 2.0 / np.where(span > 0, span, 1.0), 1.0)
        self.w_ = np.asarray(self.weights, dtype=float) * self.factor_**2
        if self.w_.shape != (X.shape[1],):
            raise ValueError(f"weights has {len(self.weights)} entries for {X.shape[1]} dims")
        return self


@dataclass(frozen=True)
class Neighbours:
    """The experiences used for one query's subgoal: indices, (scaled) distances, weights."""

    index: np.ndarray  # (k, N) indices into the memory
    distance: np.ndarray  # (k, N)
    weight: np.ndarray  # (k, N) normalised kernel weights (the practice learning rates)


class PrimitiveMemory(BaseEstimator):
    """Stored primitive instances: select a type and generate a subgoal for query states.

    Parameters: ``weights`` (position, velocity, board angle), ``n_neighbours`` N and
    ``kernel_width`` s of the subgoal regression. ``fit(start_states, kinds, subgoals)``.
    Queries run the kernel :func:`subgoal`, here without practice's Q values; the agent passes
    them (``learn.maze.agent``).
    """

    def __init__(self, weights: tuple[float, float, float] = (100.0, 10.0, 1.0),
                 n_neighbours: int = 4, kernel_width: float = 1.0):
        self.weights = weights
        self.n_neighbours = n_neighbours
        self.kernel_width = kernel_width

    def fit(self, start_states: np.ndarray, kinds: np.ndarray, subgoals: np.ndarray
            ) -> PrimitiveMemory:
        X = np.asarray(start_states, dtype=float)
        wp, wv, wa = self.weights
        self.distance_ = WeightedDistance((wp, wp, wv, wv, wa, wa)).fit(X)
        self.X_ = X
        self.kinds_ = np.asarray(kinds)
        self.subgoals_ = np.asarray(subgoals, dtype=float)
        self.kind_names_ = np.unique(self.kinds_)
        return self

    def packed(self, kind_names: Sequence[str] | None = None) -> Memory:
        """The fitted arrays for the kernels; types as indices into *kind_names*
        (default: ``kind_names_``)."""
        names = list(self.kind_names_ if kind_names is None else kind_names)
        X = np.ascontiguousarray(self.X_, dtype=float)
        w = np.ascontiguousarray(self.distance_.w_, dtype=float)
        return Memory(X=X, w=w, xwx=((X * w) * X).sum(1),
                      kinds=np.array([names.index(k) for k in self.kinds_], dtype=np.int64),
                      subgoals=np.ascontiguousarray(self.subgoals_, dtype=float),
                      n_neighbours=int(self.n_neighbours), kernel_width=float(self.kernel_width))

    def subgoal(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, Neighbours]:
        """(types (k,), subgoals (k, 6), neighbours) for each query row of Q (k, 6)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        mem, M, N = self.packed(), len(self.X_), int(self.n_neighbours)
        t, qv = new_table(1.0, 8, 1), _no_q(M)  # Q never read: nothing reshapes the distances
        sc = new_scratch(M, N)
        k = len(Q)
        kinds, theta = np.zeros(k, dtype=np.int64), np.zeros((k, 6))
        idx, weight, dist = np.zeros((k, N), np.int64), np.zeros((k, N)), np.zeros((k, N))
        for i, q in enumerate(Q):
            kinds[i] = subgoal(mem, t, qv, False, np.ascontiguousarray(q), idx[i], weight[i],
                               theta[i], sc)
            dist[i] = sc.d[2, idx[i]]
        return self.kind_names_[kinds], theta, Neighbours(idx, dist, weight)

    def select(self, Q: np.ndarray) -> np.ndarray:
        """Primitive type (k,) of the nearest stored instance to each query."""
        return self.subgoal(Q)[0]


def _no_q(n_experiences: int) -> QValues:
    """Q for a query that practice does not reshape (never read)."""
    return QValues(lwpr=False, has_cells=np.zeros(n_experiences, dtype=np.bool_),
                   q_max=np.zeros(n_experiences), qm=no_q_models(),
                   qp=QParams(version=2, C=1.0, b=1.0, discount=0.0, edges=np.zeros((6, 4))))


# --- the query, compiled ----------------------------------------------------------------------
class Memory(NamedTuple):
    """``PrimitiveMemory``'s fitted arrays."""

    X: np.ndarray  # (M, 6) start states
    w: np.ndarray  # (6,) distance weights in raw units (``WeightedDistance.w_``)
    xwx: np.ndarray  # (M,) sum_j w_j X_ij^2
    kinds: np.ndarray  # (M,) int64 primitive type index
    subgoals: np.ndarray  # (M, 6)
    n_neighbours: int
    kernel_width: float


@njit(cache=True, inline="always")
def _reshaped(lwpr: bool, t: QTable, has_cells: np.ndarray, acts: List, n_rf: np.ndarray,
              lo: np.ndarray, hi: np.ndarray, norm_in: np.ndarray, qp: QParams, q: np.ndarray,
              X: np.ndarray, i: int, di: float, x: np.ndarray, z: np.ndarray) -> float:
    """Distance di to experience i reshaped by its Q at q (``subgoal``'s one lookup)."""
    qv = models_q(acts, n_rf, lo, hi, norm_in, q, X, i, qp.C, x, z) if lwpr \
        else q_at(t, has_cells, q, X, i, qp)
    return di * scale_factor(qv, qp)


@njit(cache=True)
def subgoal(mem: Memory, t: QTable, qv: QValues, scaled: bool, q: np.ndarray, idx: np.ndarray,
            weight: np.ndarray, theta: np.ndarray, sc: QScratch) -> int:
    """Primitive type for query q (nearest experience under the reshaped distance) and the
    kernel-regression subgoal over the N nearest of that type: fills ``idx``, ``weight`` (N,)
    and ``theta`` (6,); returns the type. With ``scaled`` the distances are multiplied by the
    scale factors of Q from the tables or (``qv.lwpr``) the models.

    With scale version 2 only experiences that can matter are looked up: ``q_max[i]`` (tables)
    or C + ``qm.y_max[i]`` (models) bounds experience i's Q from above, so
    d_i * exp((C - bound) / b) bounds its reshaped distance from below, and one whose bound
    exceeds the best found so far is skipped (the same choice as looking all up, ties
    included). A query outside a model's box needs no bound: its Q is C."""
    M = mem.X.shape[0]
    lwpr, has_cells, q_max, qm, qp = qv.lwpr, qv.has_cells, qv.q_max, qv.qm, qv.qp
    d, x, z = sc.d, sc.x, sc.z
    prune = scaled and qp.version == 2
    # The models' arrays once, not per lookup (see ``model_q``).
    acts, n_rf, lo, hi = qm.act, qm.n_rf, qm.lo, qm.hi
    norm_in, y_max = qm.norm_in, qm.y_max
    s_c = scale_factor(qp.C, qp)  # the scale where nothing was learned
    wqq = 0.0
    for j in range(6):
        wqq += mem.w[j] * q[j] * q[j]
    for i in range(M):  # d[0]: the distance; d[1]: a lower bound of the reshaped one
        cross = 0.0
        for j in range(6):
            cross += mem.w[j] * q[j] * mem.X[i, j]
        di = max(wqq - 2.0 * cross + mem.xwx[i], 0.0)
        d[0, i] = di
        d[2, i] = np.nan  # the reshaped distance, once known
        if not scaled:
            d[1, i] = d[2, i] = di
        elif prune:
            if lwpr:
                known = n_rf[i] > 0 and in_box(lo, hi, i, q)
                top = qp.C + y_max[i]
            else:
                known, top = has_cells[i], q_max[i]
            d[1, i] = di * scale_factor(top, qp) if known else di * s_c
            if not known:
                d[2, i] = d[1, i]
        else:
            d[1, i] = d[2, i] = _reshaped(lwpr, t, has_cells, acts, n_rf, lo, hi, norm_in, qp,
                                          q, mem.X, i, di, x, z)
    best, arg = np.inf, 0
    for i in range(M):
        if d[1, i] > best:
            continue
        if np.isnan(d[2, i]):
            d[2, i] = _reshaped(lwpr, t, has_cells, acts, n_rf, lo, hi, norm_in, qp, q, mem.X,
                                i, d[0, i], x, z)
        if d[2, i] < best:
            best, arg = d[2, i], i
    kind = mem.kinds[arg]
    n = min(mem.n_neighbours, M)
    # The n nearest of the type, in order of distance (ties: lower index first).
    for j in range(n):
        idx[j], weight[j] = -1, np.inf
    for i in range(M):
        if mem.kinds[i] != kind or d[1, i] > weight[n - 1]:
            continue
        if np.isnan(d[2, i]):
            d[2, i] = _reshaped(lwpr, t, has_cells, acts, n_rf, lo, hi, norm_in, qp, q, mem.X,
                                i, d[0, i], x, z)
        di = d[2, i]
        if di < weight[n - 1]:
            j = n - 1
            while j > 0 and weight[j - 1] > di:
                weight[j], idx[j] = weight[j - 1], idx[j - 1]
                j -= 1
            weight[j], idx[j] = di, i
    total = 0.0
    for j in range(n):
        if idx[j] < 0:  # fewer experiences of the type than N: weight 0
            idx[j], weight[j] = idx[0], 0.0
        else:
            weight[j] = np.exp(-(weight[j] * weight[j]) / mem.kernel_width)
        total += weight[j]
    for j in range(n):
        weight[j] = weight[j] / total if total > 0 else (1.0 if j == 0 else 0.0)
    theta[:] = 0.0
    for j in range(n):
        for k in range(6):
            theta[k] += weight[j] * mem.subgoals[idx[j], k]
    return kind
