"""A learner that generalises where the paper's copies: gradient-boosted commands.

Beyond the paper, as a yardstick beside its 1-NN (``lagr eval``'s drivers table): fitted on the
same rows ``[ranges..., goal_heading_rad]`` -> ``[v_m_s, w_rad_s]``, it predicts each command
from all the rays and the goal heading's sine and cosine, one histogram gradient-boosting model
per command (scikit-learn), instead of copying the single nearest example in a heading bin.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.ensemble import HistGradientBoostingRegressor
from sklearn.utils.validation import check_is_fitted, validate_data
from threadpoolctl import threadpool_limits


def _features(X: np.ndarray) -> np.ndarray:
    """Ranges as they are, the goal heading (last column) as its cosine and sine."""
    h = X[:, -1]
    return np.column_stack([X[:, :-1], np.cos(h), np.sin(h)])


class BoostedCommands(RegressorMixin, BaseEstimator):
    """Histogram gradient boosting per output column on ranges and the goal heading.

    Parameters
    ----------
    max_iter : boosting iterations per output.
    learning_rate : shrinkage.
    random_state : seed of the boosting's own randomness (fixed: the fit is reproducible).
    """

    def __init__(self, max_iter: int = 300, learning_rate: float = 0.1,
                 random_state: int = 0) -> None:
        self.max_iter = max_iter
        self.learning_rate = learning_rate
        self.random_state = random_state

    def fit(self, X, y) -> BoostedCommands:
        """One model per column of *y* (a 1-d *y* is one column)."""
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        if X.shape[1] < 2:
            raise ValueError(f"BoostedCommands needs range columns before the goal heading; "
                             f"got {X.shape[1]} feature(s)")
        Y = y.reshape(len(y), -1)
        F = _features(X)
        # One OpenMP thread: the engine already runs one unit per core, and a fixed thread
        # count keeps the fit independent of the machine.
        with threadpool_limits(1, user_api="openmp"):
            # No early stopping: scikit-learn's "auto" would hold out 10% of the rows from
            # 10,000 on, and every row should be learned from.
            self.models_ = [HistGradientBoostingRegressor(
                max_iter=self.max_iter, learning_rate=self.learning_rate, early_stopping=False,
                random_state=self.random_state).fit(F, Y[:, j]) for j in range(Y.shape[1])]
        self.n_iter_ = max(m.n_iter_ for m in self.models_)  # boosting iterations run
        self.single_output_ = y.ndim == 1
        self._flatten()
        return self

    def _flatten(self) -> None:
        """Every model's trees as flat node arrays, for :meth:`predict_one`: scikit-learn's
        predict walks its trees one Python call each (~3 ms per row for 300 trees), far too
        slow for an 8 Hz control loop run over thousands of ticks."""
        feature, threshold, left, right, leaf, value = [], [], [], [], [], []
        roots, output = [], []
        base = 0
        for j, m in enumerate(self.models_):
            for (tree,) in m._predictors:  # one predictor per iteration (a single output)
                n = tree.nodes
                feature.append(n["feature_idx"])
                threshold.append(n["num_threshold"])
                left.append(n["left"].astype(np.intp) + base)
                right.append(n["right"].astype(np.intp) + base)
                leaf.append(n["is_leaf"].astype(bool))
                value.append(n["value"])
                roots.append(base)
                output.append(j)
                base += len(n)
        self.tree_feature_ = np.concatenate(feature)
        self.tree_threshold_ = np.concatenate(threshold)
        self.tree_left_ = np.concatenate(left)
        self.tree_right_ = np.concatenate(right)
        self.tree_leaf_ = np.concatenate(leaf)
        self.tree_value_ = np.concatenate(value)
        self.tree_roots_ = np.array(roots, np.intp)
        self.tree_output_ = np.array(output, np.intp)
        self.baseline_ = np.array([float(np.ravel(m._baseline_prediction)[0])
                                   for m in self.models_])

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        F = _features(X)
        with threadpool_limits(1, user_api="openmp"):
            out = np.column_stack([m.predict(F) for m in self.models_])
        return out[:, 0] if self.single_output_ else out

    def predict_one(self, ranges: np.ndarray, heading_rad: float) -> np.ndarray:
        """The commands for one perception, without input validation (control loops): every
        tree walked at once on the flat arrays, a level per step (the inputs have no missing
        values, so a split is ``x[feature] <= threshold``: left)."""
        x = np.concatenate([ranges, [np.cos(heading_rad), np.sin(heading_rad)]])
        node = self.tree_roots_.copy()
        inner = ~self.tree_leaf_[node]
        while inner.any():
            k = node[inner]
            go_left = x[self.tree_feature_[k]] <= self.tree_threshold_[k]
            node[inner] = np.where(go_left, self.tree_left_[k], self.tree_right_[k])
            inner = ~self.tree_leaf_[node]
        return self.baseline_ + np.bincount(self.tree_output_, self.tree_value_[node],
                                            minlength=len(self.models_))

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags


class BoostedController:
    """The control-loop face of :class:`BoostedCommands`, as ``ExampleController`` is of the
    paper's learner: ``act`` -> the command for one perception, clipped to ``low``-``high``
    (the robot's limits); stateless, so ``reset`` does nothing."""

    def __init__(self, model: BoostedCommands, low: tuple[float, float],
                 high: tuple[float, float]) -> None:
        self.model = model
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)

    def reset(self) -> None:
        pass

    def act(self, ranges: np.ndarray, heading_rad: float, speed_m_s: float | None = None
            ) -> np.ndarray:
        return np.clip(self.model.predict_one(ranges, heading_rad), self.low, self.high)
