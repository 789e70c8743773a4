"""The memory's query in numpy (weighted distances, selection, neighbours, kernel regression,
with a per-experience scale hook): the test oracle of ``learn.maze.memory.subgoal``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from learn.maze.memory import Neighbours, PrimitiveMemory, WeightedDistance

# Per-experience distance scale factors: (queries (k, 6), experience indices (k, n)) -> (k, n).
ScaleFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def pairwise(dist: WeightedDistance, Q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Distances (k, m) from each query row of Q (k, d) to each row of X (m, d)."""
    Q, X = np.atleast_2d(Q), np.atleast_2d(X)
    # sum_j w_j (q_j - x_j)^2 expanded; the cross term summed in dimension order (not by a
    # matrix product) so the compiled agent's loop gives the same bits, and near-ties
    # between experiences fall the same way in both.
    wq = Q * dist.w_
    cross = (wq[:, None, :] * X[None, :, :]).sum(-1)
    d = (wq * Q).sum(1)[:, None] - 2.0 * cross + ((X * dist.w_) * X).sum(1)[None, :]
    return np.maximum(d, 0.0)


def kernel(d: np.ndarray, width: float) -> np.ndarray:
    """K(d) = exp(-d^2 / s), the paper's kernel on the (already squared-form) distance."""
    return np.exp(-(d * d) / width)


class NumpyMemory(PrimitiveMemory):
    """A fitted :class:`PrimitiveMemory` queried in numpy; ``set_scale`` installs the Q-based
    scale factors (practice's reshaping) as a Python function."""

    scale_: ScaleFn | None = None

    @classmethod
    def of(cls, fitted: PrimitiveMemory) -> NumpyMemory:
        """The same fitted memory, queried by this oracle."""
        m = cls(fitted.weights, fitted.n_neighbours, fitted.kernel_width)
        m.__dict__.update({k: v for k, v in fitted.__dict__.items() if k.endswith("_")})
        m.scale_ = None
        return m

    def fit(self, *args) -> NumpyMemory:
        super().fit(*args)
        self.scale_ = None
        return self

    def set_scale(self, scale: ScaleFn | None) -> PrimitiveMemory:
        """Install the per-experience distance scale factors (None: all ones)."""
        self.scale_ = scale
        return self

    def distances(self, Q: np.ndarray) -> np.ndarray:
        """Reshaped distances (k, m) from queries to every stored experience."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        d = pairwise(self.distance_, Q, self.X_)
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
