"""Memory-based primitive selection and subgoal generation (paper A, Sec. 2.2).

Every observed primitive instance is stored, indexed by the task state at its start. For a query
state q:

- the primitive type is the type of the nearest stored instance under the weighted distance
  d(x, q) = sum_j w_j (x_j - q_j)^2, each dimension first scaled to [-1, 1] over the database
  (weights 100 on marble position, 10 on velocity, 1 on board angle);
- the subgoal is kernel regression over the N nearest instances of that type,
  theta(q) = sum_i theta_i K(d_i) / sum_i K(d_i), K(d) = exp(-d^2 / s).

One :class:`WeightedDistance` object serves both steps. Learning from practice (paper Sec. 3)
reshapes it per stored experience: ``scale`` multiplies each experience's distance by a factor
that may depend on the query (Q-value based in the paper), and both selection and subgoal
generation see the reshaped distances.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator

# Per-experience distance scale factors: (queries (k, 6), experience indices (k, n)) -> (k, n).
ScaleFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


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

    def pairwise(self, Q: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Distances (k, m) from each query row of Q (k, d) to each row of X (m, d)."""
        Q, X = np.atleast_2d(Q), np.atleast_2d(X)
        # sum_j w_j (q_j - x_j)^2 expanded; the cross term summed in dimension order (not by a
        # matrix product) so the compiled agent's loop gives the same bits, and near-ties
        # between experiences fall the same way in both.
        wq = Q * self.w_
        cross = (wq[:, None, :] * X[None, :, :]).sum(-1)
        d = (wq * Q).sum(1)[:, None] - 2.0 * cross + ((X * self.w_) * X).sum(1)[None, :]
        return np.maximum(d, 0.0)


def kernel(d: np.ndarray, width: float) -> np.ndarray:
    """K(d) = exp(-d^2 / s), the paper's kernel on the (already squared-form) distance."""
    return np.exp(-(d * d) / width)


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
    ``scale`` (set with :meth:`set_scale`) reshapes distances per experience.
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
        self.scale_: ScaleFn | None = None
        return self

    def set_scale(self, scale: ScaleFn | None) -> PrimitiveMemory:
        """Install the per-experience distance scale factors (None: all ones)."""
        self.scale_ = scale
        return self

    def distances(self, Q: np.ndarray) -> np.ndarray:
        """Reshaped distances (k, m) from queries to every stored experience."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        d = self.distance_.pairwise(Q, self.X_)
        if self.scale_ is not None:
            idx = np.broadcast_to(np.arange(len(self.X_)), d.shape)
            d = d * self.scale_(Q, idx)
        return d

    def select(self, Q: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """Primitive type (k,) of the nearest stored instance to each query (``d``: the
        queries' :meth:`distances`, when already computed)."""
        d = self.distances(Q) if d is None else d
        return self.kinds_[np.argmin(d, axis=1)]

    def neighbours(self, Q: np.ndarray, kinds: np.ndarray, d: np.ndarray | None = None
                   ) -> Neighbours:
        """The N nearest instances of each query's type, with normalised kernel weights."""
        d = self.distances(Q) if d is None else d
        d = np.where(self.kinds_[None, :] == np.asarray(kinds)[:, None], d, np.inf)
        n = min(self.n_neighbours, d.shape[1])
        # A stable sort: equal distances (every game starts at the same state) go to the
        # lower index, so the choice is defined (argpartition's is an accident of its pivots).
        idx = np.argsort(d, axis=1, kind="stable")[:, :n]
        dist = np.take_along_axis(d, idx, axis=1)
        # Fewer instances of the type than N: the empty places repeat the nearest, at weight 0
        # (as the compiled agent does), rather than naming an instance of another type.
        idx = np.where(np.isfinite(dist), idx, idx[:, :1])
        k = np.where(np.isfinite(dist), kernel(np.where(np.isfinite(dist), dist, 0.0),
                                               self.kernel_width), 0.0)
        total = k.sum(axis=1, keepdims=True)
        # Far from everything all kernels underflow: fall back to the single nearest.
        w = np.where(total > 0, k / np.where(total > 0, total, 1.0),
                     (np.arange(n)[None, :] == 0).astype(float))
        return Neighbours(idx, dist, w)

    def subgoal(self, Q: np.ndarray, kinds: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, Neighbours]:
        """(types (k,), subgoals (k, 6), neighbours) for each query; types default to select."""
        d = self.distances(Q)  # once: with practice scale factors this is the costly part
        kinds = self.select(Q, d) if kinds is None else np.asarray(kinds)
        nb = self.neighbours(Q, kinds, d)
        theta = np.einsum("kn,knd->kd", nb.weight, self.subgoals_[nb.index])
        return kinds, theta, nb
