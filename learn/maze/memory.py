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
(:func:`learn.maze.agent_jit.subgoal`, which is the one implementation of the query).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator

from learn.direct_q_jit import new_table
from learn.maze.agent_jit import Memory, QParams, QValues, new_scratch, no_q_models, subgoal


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
    Queries run the agent's kernel (:func:`learn.maze.agent_jit.subgoal`), here without practice's
    Q values; the agent passes them (``learn.maze.agent``).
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
        return Memory(X, w, ((X * w) * X).sum(1),
                      np.array([names.index(k) for k in self.kinds_], dtype=np.int64),
                      np.ascontiguousarray(self.subgoals_, dtype=float), int(self.n_neighbours),
                      float(self.kernel_width))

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
