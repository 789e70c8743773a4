"""Learning by example (Roberts, Pippin & Balch): PCA on range rays + heading-bin nearest neighbour.

Input rows are ``[range_0 .. range_{n-1}, goal_heading_rad]`` (optionally
``[ranges.., speed_m_s, goal_heading_rad]`` with ``use_speed``); targets are the trainer's
commands, usually ``[v_m_s, w_rad_s]``. PCA is fitted on the range vectors of all examples; the
goal heading is discretised into ``n_bins`` equal sectors (bin 0 centred straight ahead) and each
bin gets its own exact nearest-neighbour learner (a KD-tree over the projected ranges), so the
heading acts as an attribute of overriding importance. A query returns the command of the single
nearest example in the robot's bin (``n_neighbors=1``, the paper).

Beyond the paper, off by default: ``n_neighbors > 1`` averages the neighbours' commands (voting),
``use_speed`` adds the robot's speed to the latent state, and :class:`ExampleController` adds
hysteresis toward the previous command. No pymunk here: the learner sees only what the robot saw.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.decomposition import PCA
from sklearn.utils.validation import check_is_fitted, validate_data


def heading_bins(heading_rad: np.ndarray, n_bins: int) -> np.ndarray:
    """Bin index of each goal heading: equal sectors, bin 0 centred on straight ahead."""
    width = 2 * np.pi / n_bins
    shifted = np.mod(np.asarray(heading_rad, float) + width / 2, 2 * np.pi)
    return np.minimum((shifted // width).astype(np.intp), n_bins - 1)


class ExampleNN(RegressorMixin, BaseEstimator):
    """PCA + goal-heading bins + exact k-NN per bin (the paper: 6 components, 8 bins, k = 1).

    Parameters
    ----------
    n_components : PCA components kept (capped by the data's size).
    n_bins : number of goal-heading sectors.
    n_neighbors : neighbours whose commands are averaged (1 = the paper).
    use_speed : the second-to-last input column is the robot's speed, appended to the latent
        state after scaling by ``speed_scale`` (the paper's proposed fix for its dynamics).
    speed_scale : weight of speed (m/s) against projected ranges (m) in the distance.
    """

    def __init__(self, n_components: int = 6, n_bins: int = 8, n_neighbors: int = 1,
                 use_speed: bool = False, speed_scale: float = 1.0) -> None:
        self.n_components = n_components
        self.n_bins = n_bins
        self.n_neighbors = n_neighbors
        self.use_speed = use_speed
        self.speed_scale = speed_scale

    # ------------------------------------------------------------------ fitting

    def _split(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        extra = 2 if self.use_speed else 1
        if X.shape[1] <= extra:
            raise ValueError(f"ExampleNN needs range columns before the last {extra} column(s); "
                             f"got {X.shape[1]} feature(s)")
        ranges = X[:, :-extra]
        speed = X[:, -2] if self.use_speed else None
        return ranges, speed, X[:, -1]

    def fit(self, X, y) -> ExampleNN:
        """Fit PCA on the range columns and build one KD-tree per heading bin."""
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        for name, value, lo in (("n_components", self.n_components, 1),
                                ("n_bins", self.n_bins, 1), ("n_neighbors", self.n_neighbors, 1)):
            if not isinstance(value, int | np.integer) or value < lo:
                raise ValueError(f"{name} must be an int >= {lo}, got {value!r}")
        ranges, speed, heading = self._split(X)
        if len(X) < 2:
            raise ValueError("ExampleNN needs at least 2 examples for PCA (n_samples = 1)")
        self.n_components_ = min(self.n_components, ranges.shape[0], ranges.shape[1])
        # Exact PCA via the covariance's eigenvectors: the fast solver when n_samples >> n_rays.
        self.pca_ = PCA(n_components=self.n_components_, svd_solver="covariance_eigh").fit(ranges)
        # Projection by hand: PCA.transform's validation costs more than the query itself.
        self.mean_ = self.pca_.mean_
        self.components_ = self.pca_.components_
        latent = self._latent(ranges, speed)
        self.y_ = np.asarray(y, float)
        self.bin_ = heading_bins(heading, self.n_bins)
        self.trees_, self.members_ = [], []
        for b in range(self.n_bins):
            idx = np.flatnonzero(self.bin_ == b)
            self.members_.append(idx)
            self.trees_.append(cKDTree(latent[idx]) if len(idx) else None)
        self.latent_ = latent
        # Where a bin has no examples, its queries go to the nearest bin (circularly) that has.
        filled = [b for b in range(self.n_bins) if len(self.members_[b])]
        self.fallback_ = np.array([min(filled, key=lambda f, b=b: (min((f - b) % self.n_bins,
                                                                      (b - f) % self.n_bins), f))
                                   for b in range(self.n_bins)])
        return self

    def spacing(self) -> np.ndarray:
        """Each training example's latent distance to its nearest other example in its bin
        (inf for an example alone in its bin): how densely the examples cover their space, the
        scale a query's distance to its nearest example can be judged by."""
        check_is_fitted(self)
        out = np.full(len(self.y_), np.inf)
        for idx, tree in zip(self.members_, self.trees_, strict=True):
            if len(idx) > 1:
                d, _ = tree.query(self.latent_[idx], k=2)
                out[idx] = d[:, 1]
        return out

    def _latent(self, ranges: np.ndarray, speed: np.ndarray | None) -> np.ndarray:
        z = (ranges - self.mean_) @ self.components_.T
        if speed is not None:
            z = np.column_stack([z, self.speed_scale * speed])
        return z

    # ------------------------------------------------------------------ queries

    def kneighbors(self, X, n_neighbors: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Distances and training-row indices of each row's nearest examples in its bin."""
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        ranges, speed, heading = self._split(X)
        k = n_neighbors or self.n_neighbors
        z = self._latent(ranges, speed)
        bins = self.fallback_[heading_bins(heading, self.n_bins)]
        dist = np.full((len(X), k), np.inf)
        ind = np.full((len(X), k), -1, dtype=np.intp)
        for b in np.unique(bins):
            rows = np.flatnonzero(bins == b)
            kk = min(k, len(self.members_[b]))
            d, i = self.trees_[b].query(z[rows], k=kk)
            d, i = d.reshape(len(rows), kk), i.reshape(len(rows), kk)
            dist[rows, :kk], ind[rows, :kk] = d, self.members_[b][i]
        return dist, ind

    def predict(self, X) -> np.ndarray:
        """The (mean) command of the nearest example(s) in each row's heading bin."""
        _, ind = self.kneighbors(X)
        valid = ind >= 0
        ys = self.y_[np.where(valid, ind, 0)]
        if ys.ndim == 2:  # single-output y: (n, k)
            return (ys * valid).sum(axis=1) / valid.sum(axis=1)
        return (ys * valid[..., None]).sum(axis=1) / valid.sum(axis=1)[:, None]

    def _bin_one(self, heading_rad: float) -> int:
        width = 2 * math.pi / self.n_bins
        b = int(((heading_rad + width / 2) % (2 * math.pi)) // width)
        return int(self.fallback_[min(b, self.n_bins - 1)])

    def query_one(self, ranges: np.ndarray, heading_rad: float, speed_m_s: float | None = None,
                  k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Fast path for control loops (no input validation): distances, training indices."""
        z = self.components_ @ (ranges - self.mean_)
        if self.use_speed:
            z = np.append(z, self.speed_scale * (speed_m_s or 0.0))
        b = self._bin_one(heading_rad)
        k = min(k or self.n_neighbors, len(self.members_[b]))
        d, i = self.trees_[b].query(z, k=k)
        return np.atleast_1d(d), self.members_[b][np.atleast_1d(i)]

    def predict_one(self, ranges: np.ndarray, heading_rad: float,
                    speed_m_s: float | None = None) -> np.ndarray:
        """The command for one perception (ranges, goal heading), without input validation."""
        if self.n_neighbors == 1 and not self.use_speed:  # the paper's case, kept lean
            b = self._bin_one(heading_rad)
            _, i = self.trees_[b].query(self.components_ @ (ranges - self.mean_))
            return self.y_[self.members_[b][i]]
        _, idx = self.query_one(ranges, heading_rad, speed_m_s)
        return self.y_[idx].mean(axis=0)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags


class ExampleController:
    """A stateful wrapper for autonomous runs: optional hysteresis toward the previous command.

    With ``hysteresis = 0`` it returns exactly ``model.predict_one``. Otherwise it takes the
    ``candidates`` nearest examples in the bin and picks the one minimising
    ``latent distance + hysteresis * |command - previous command|`` (commands scaled by
    ``command_scale``), which damps the left/right flipping the paper calls oscillation.
    """

    def __init__(self, model: ExampleNN, hysteresis: float = 0.0, candidates: int = 5,
                 command_scale: tuple[float, ...] = (1.0, 1.0)) -> None:
        self.model, self.hysteresis, self.candidates = model, hysteresis, candidates
        self.scale = np.asarray(command_scale, float)
        self.previous: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous command (start of a run)."""
        self.previous = None

    def act(self, ranges: np.ndarray, heading_rad: float, speed_m_s: float | None = None
            ) -> np.ndarray:
        """The command to execute now."""
        if self.hysteresis <= 0 or self.previous is None:
            cmd = self.model.predict_one(ranges, heading_rad, speed_m_s)
        else:
            d, idx = self.model.query_one(ranges, heading_rad, speed_m_s, k=self.candidates)
            cmds = self.model.y_[idx]
            cost = d + self.hysteresis * np.linalg.norm((cmds - self.previous) / self.scale,
                                                        axis=1)
            cmd = cmds[int(np.argmin(cost))]
        self.previous = np.asarray(cmd, float)
        return self.previous


def loo_curve(ranges: np.ndarray, heading_rad: np.ndarray, commands: np.ndarray,
              components: list[int], n_bins: int = 8) -> list[dict]:
    """Leave-one-out error of the 1-NN learner for each number of PCA components.

    Each example is predicted by its nearest *other* example in its heading bin (PCA fitted once
    on all examples, as PCA is unsupervised; an example alone in its bin is skipped). Returns one
    row per component count: RMSE of each command column and the mean normalised MSE
    (MSE / variance of that command), the quantity minimised to choose the component count.
    """
    commands = np.asarray(commands, float)
    var = commands.var(axis=0)
    var[var == 0] = 1.0
    bins = heading_bins(heading_rad, n_bins)
    rows = []
    full = PCA(n_components=min(max(components), *ranges.shape),
               svd_solver="covariance_eigh").fit(ranges)
    centred = ranges - full.mean_
    for n in components:
        z = centred @ full.components_[:n].T
        err = np.full(commands.shape, np.nan)
        for b in range(n_bins):
            idx = np.flatnonzero(bins == b)
            if len(idx) < 2:
                continue
            _, nb = cKDTree(z[idx]).query(z[idx], k=2)
            # Duplicates may list the example itself second; then take the other one.
            other = np.where(nb[:, 0] == np.arange(len(idx)), nb[:, 1], nb[:, 0])
            err[idx] = commands[idx[other]] - commands[idx]
        ok = ~np.isnan(err[:, 0])
        mse = (err[ok] ** 2).mean(axis=0)
        rows.append({"n_components": n, **{f"rmse_{i}": float(np.sqrt(m))
                                           for i, m in enumerate(mse)},
                     "nmse": float((mse / var).mean()), "n_examples": int(ok.sum())})
    return rows
