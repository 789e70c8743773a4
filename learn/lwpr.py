"""Locally Weighted Projection Regression (LWPR).

Implements the incremental algorithm of

    S. Vijayakumar, A. D'Souza and S. Schaal, "Incremental Online Learning in High
    Dimensions", Neural Computation 17(12):2602-2634, 2005.

written from the published equations; where they leave a step open, it follows the steps of
the reference library (LWPR 1.2 by Klanke, Vijayakumar & Schaal), re-expressed here (none of
its LGPL code is copied). ``docs/lwpr.md`` lists what still differs.

Model
-----
The function is represented by K receptive fields (RFs). RF k has a centre ``c_k``, a
distance metric ``D_k = M_k^T M_k`` (``M_k`` upper triangular, its Cholesky factor) and a
Gaussian activation ``w_k = exp(-0.5 (x - c_k)^T D_k (x - c_k))``. Inside an RF the data
are modelled by a locally linear model fitted with incremental partial least squares
(PLS) in ``R_k`` projection directions. The prediction is the activation-weighted mean
``y = sum_k w_k y_k / sum_k w_k`` over RFs with ``w_k > 0.001`` that have learned from
more than 2 d samples (as the reference; a last projection with that few samples is left
out of y_k too).

Update for one sample (x, y), for every RF with activation w > 0.001
--------------------------------------------------------------------
The steps, their order and the statistics follow the paper and, where it is silent, the
reference library (``lwpr_aux_update_one`` of Klanke & Vijayakumar's LWPR 1.2; see
``docs/lwpr.md``). Each projection r has its own forgetting factor ``lam_r``, which starts
at ``init_lambda`` and moves, after each update of the RF, as
``lam_r <- tau_lambda lam_r + final_lambda (1 - tau_lambda)``; counts and factors are
those from before the current sample until the RF's update is complete.

Means (W the forgetting-weighted sum of activations of projection 1)::

    x0' = (lam_1 W x0 + w x) / (lam_1 W + w)     beta0' likewise with y
    z = x - x0',  res = y - beta0'

Projected inputs ``s_r`` and input residuals ``z_r`` from the projections u_r and input
reductions p_r *before* the update; the leave-one-out errors use the old regressions::

    e_cv,r = res - sum_{j<=r} beta_j s_j          (target of projection r: e_cv,r-1)

Sufficient statistics (per projection; ``t_r`` its target)::

    u_r  <- (0.9 + 0.1 lam_r) u_r + w t_r z_r     (direction, normalised)
    SS_r <- lam_r SS_r + w s_r^2      SR_r <- lam_r SR_r + w s_r t_r
    SZ_r <- lam_r SZ_r + w s_r z_r    W_r  <- lam_r W_r + w
    beta_r = SR_r / SS_r,  p_r = SZ_r / SS_r

The error after the update ``e`` uses the new projections; the last projection takes part
(there and in the leave-one-out error e_cv used below) only once it has learned from more
than 2 d samples. Once ``n_1 (1 - lam_1) > 0.1`` (the RF has seen 10% of its memory
length; earlier errors of a fresh RF say nothing about its width)::

    MSE_r <- lam_r MSE_r + w e_cv,r^2      sum_e2 <- lam_R sum_e2 + w e^2

and E is the MSE of the last trusted projection.

Distance metric, once ``n_1 (1 - lam_1) > 0.1``: gradient descent on the penalised
leave-one-out cost ``J = 1/W sum_i w_i e_cv,i^2 + penalty/d sum_ij D_ij^2``; with
``P_r = s_r / SS_r`` over the projections with ``n_r (1 - lam_1) > 0.1``,
``h = w sum_r s_r P_r``::

    dJ1/dw = (-E/W + e_cv^2 - sum_r (2 P_r e H_r + 2 P_r^2 R_r)) / W
    dw/dM  = -w (M (x - c)) (x - c)^T               (only the upper triangle is free)
    dJ2/dM = 4 penalty/d M D
    M     <- M - alpha t (dJ1/dw dw/dM + w/W dJ2/dM)
    H_r   <- lam_r H_r + t w s_r e_cv / (1 - h)
    R_r   <- lam_r R_r + t w^2 s_r^2 e_cv^2 / (1 - h)

with the transient multiplier ``t = min(1, (sum_e2 / E)^4)``. An element whose step would
*shrink* it by more than 10% of ``max|M|`` (widen the RF) is not moved and has its learning
rate halved.

A projection is added when ``MSE_R / W_R < add_threshold * MSE_{R-1} / W_{R-1}`` and the
last projection has seen enough data (``n_R > 0.99 n_1``, ``n_R (1 - lam_R) > 0.5``); then
the counts ``n_r <- lam_r n_r + 1`` and the factors move.

Receptive fields: when no RF is activated above ``w_gen``, one is added at x after the
others learned (it does not learn from this sample; the very first sample only creates the
first RF). It copies the metric, rates and number of projections of the most active RF when
that RF is activated above ``w_gen / 10`` and has learned from more than 2 d samples, and
starts from ``init_D``/``init_alpha`` otherwise. When two RFs are both activated above
``w_prune`` the one with the larger error ``E / W`` is removed.

Implementation notes (choices that are ours, not the paper's)
-------------------------------------------------------------
* Written once, compiled: the update and the prediction are the numba kernels of
  :mod:`learn.lwpr_jit` (their docstrings cite the steps above), which work on one float
  array per model with one row per RF (column layout: :mod:`learn.lwpr_layout`). A
  vectorised numpy version of the same steps is kept as the tests' oracle
  (``tests/oracles/lwpr_numpy.py``).
* Pruning removes the RF with the larger error; the reference compares traces of D.
* ``meta=True`` (off by default): the reference's incremental delta-bar-delta (Sutton,
  1992) on ``b = log(alpha)`` with the second derivatives of J.
* Confidence (the reference's bounds): RF k's variance ``sigma_k^2 = MSE_R / (W_R - SSp)
  (1 + w_k sum_r s_r^2 / SS_r)`` (R its last predicting projection, SSp the forgetting sum
  of ``sum_r (w s_r)^2 / SS_r``), combined as
  ``sqrt(sum_k w_k (sigma_k^2 + (y_k - y)^2)) / sum_k w_k``.
* Normalisation: inputs and outputs are divided by ``norm_in``/``norm_out`` (default 1,
  like the reference) before learning; init_D is in normalised units.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted, validate_data

from learn.lwpr_jit import FitParams, fit_params, fit_rows, predict_table
from learn.lwpr_layout import ACTIVE_W, TINY, state_layout

__all__ = ["ACTIVE_W", "LWPR", "LWPRModel"]  # ACTIVE_W: imported from here by the agents


def _as_matrix(value: Any, d: int, name: str, scalar_fill: np.ndarray) -> np.ndarray:
    """Return ``value`` as a (d, d) matrix: a scalar means ``value * scalar_fill``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr) * scalar_fill
    if arr.shape != (d, d):
        raise ValueError(f"{name} must be a scalar or a ({d}, {d}) matrix, got {arr.shape}")
    return arr.copy()


def _as_norm(value: Any, size: int, name: str) -> np.ndarray:
    """Return a normaliser as a positive vector of length ``size`` (None means 1)."""
    if value is None:
        return np.ones(size)
    arr = np.broadcast_to(np.asarray(value, dtype=float), (size,)).copy()
    if np.any(arr <= 0) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be positive and finite")
    return arr


class LWPRModel:
    """One single-output LWPR model on normalised data, without input validation.

    The estimator :class:`LWPR` wraps one of these per output. All receptive-field
    parameters live in one float array ``state`` of shape (n_rf, n_fields): RF k is row
    k, and each named parameter is a block of columns (see :meth:`field`). The compiled
    kernels of :mod:`learn.lwpr_jit` learn (:meth:`learn`) and predict (:meth:`predict`) on
    these rows.
    """

    def __init__(
        self,
        n_in: int,
        *,
        init_D: np.ndarray,
        init_alpha: np.ndarray,
        w_gen: float,
        w_prune: float,
        penalty: float,
        diag_only: bool,
        update_D: bool,
        meta: bool,
        meta_rate: float,
        init_lambda: float,
        final_lambda: float,
        tau_lambda: float,
        add_threshold: float,
        init_S2: float = TINY,
    ) -> None:
        """Create an empty model for ``n_in`` inputs; matrices are (n_in, n_in)."""
        d = n_in
        self.n_in = d
        self.w_gen, self.w_prune = float(w_gen), float(w_prune)
        self.penalty = float(penalty)
        self.diag_only, self.update_D = bool(diag_only), bool(update_D)
        self.meta, self.meta_rate = bool(meta), float(meta_rate)
        self.init_lambda, self.final_lambda = float(init_lambda), float(final_lambda)
        self.tau_lambda, self.add_threshold = float(tau_lambda), float(add_threshold)
        self.init_S2 = float(init_S2)
        # Elements of M that are free parameters: the upper triangle, or the diagonal.
        self.free = np.eye(d) if diag_only else np.triu(np.ones((d, d)))
        if diag_only:
            self.init_M = np.diag(np.sqrt(np.diag(init_D)))
        else:
            self.init_M = np.linalg.cholesky(init_D).T  # upper: M^T M = init_D
        self.init_alpha = init_alpha * self.free
        # PLS starts with 2 projections (1 for 1-D input); at most d are possible.
        self.n_proj = d
        self.init_reg = 1 if d == 1 else 2
        self._layout = state_layout(d)  # fields and columns: see learn.lwpr_layout
        start = self._layout[-1][2]
        self._fit_params: FitParams | None = None
        self._set_state(np.zeros((0, start)))

    # ------------------------------------------------------------------ storage
    def _views(self, block: np.ndarray) -> SimpleNamespace:
        """Named views (not copies) of the fields of a block of state rows."""
        n = block.shape[0]
        v = SimpleNamespace(**{
            name: block[:, a] if not shape else block[:, a:b].reshape((n, *shape))
            for name, a, b, shape in self._layout
        })
        for i, name in enumerate(("SS", "SR", "mse", "W", "n_data")):
            setattr(v, name, v.stats[:, :, i])
        return v

    def _set_state(self, state: np.ndarray) -> None:
        """Replace the state array and refresh the cached views into it."""
        self.state = state
        self.v = self._views(state)

    def field(self, name: str) -> np.ndarray:
        """View of one parameter for all RFs, e.g. ``field("M")`` has shape (K, d, d)."""
        return getattr(self.v, name)

    def __getstate__(self) -> dict[str, Any]:
        skip = ("v", "_fit_params")
        return {k: val for k, val in self.__dict__.items() if k not in skip}

    def __setstate__(self, d: dict[str, Any]) -> None:
        # Views do not survive pickling as views: rebuild them on the unpickled state.
        self.__dict__.update(d)
        self._fit_params = None
        self._set_state(self.state)

    @property
    def n_rf(self) -> int:
        """Number of receptive fields."""
        return self.state.shape[0]

    @property
    def D(self) -> np.ndarray:
        """Distance metrics ``D = M^T M`` of all RFs, shape (K, d, d)."""
        m = self.field("M")
        return np.einsum("kji,kjl->kil", m, m)

    def fit_params(self) -> FitParams:
        """The constants the kernels learn with (:func:`learn.lwpr_jit.fit_params`), made once:
        incremental calls with a sample or two stay cheap."""
        if self._fit_params is None:
            self._fit_params = fit_params(self)
        return self._fit_params

    # ------------------------------------------------------------------ learning
    def learn(self, X: np.ndarray, y: np.ndarray, order: np.ndarray) -> None:
        """Learn from the normalised samples X[order], y[order], one at a time, in one
        compiled loop (:func:`learn.lwpr_jit.fit_rows`: update, add or prune RFs)."""
        rows, n = fit_rows(np.ascontiguousarray(self.state), self.n_rf,
                           np.ascontiguousarray(X, dtype=float),
                           np.ascontiguousarray(y, dtype=float),
                           np.asarray(order, dtype=np.int64), self.fit_params())
        self._set_state(np.ascontiguousarray(rows[:n]))

    def update(self, x: np.ndarray, y: float) -> None:
        """Learn from one (normalised) sample: update, add or prune RFs."""
        self.learn(np.asarray(x, dtype=float)[None], np.array([float(y)]), np.zeros(1, int))

    # ---------------------------------------------------------------- prediction
    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predict normalised outputs for rows of ``X`` (:func:`learn.lwpr_jit.predict_one`).

        Returns ``(y, max_activation, std)``; ``y = 0`` and ``std = inf`` where no trusted RF is
        active (activation <= 0.001).
        """
        return predict_table(self.state, self.fit_params().layout, self.diag_only,
                             np.ascontiguousarray(X, dtype=float))

    def receptive_fields(self) -> list[dict[str, Any]]:
        """A per-RF view (copies) of the main parameters, for inspection."""
        v, dist = self.v, self.D
        out = []
        for k in range(self.n_rf):
            nr = int(v.n_reg[k])
            out.append({
                "c": v.c[k].copy(), "D": dist[k], "n_reg": nr, "x0": v.x0[k].copy(),
                "beta0": float(v.beta0[k]), "U": v.Un[k, :nr].copy(),
                "P": v.P[k, :nr].copy(), "beta": v.beta[k, :nr].copy(),
                "lambda": float(v.lam[k, 0]), "n_data": float(v.n_data[k, 0]),
            })
        return out


class LWPR(RegressorMixin, BaseEstimator):
    """Locally Weighted Projection Regression (Vijayakumar, D'Souza & Schaal 2005).

    Parameters
    ----------
    init_D : float or array of shape (n_features, n_features)
        Initial distance metric of new RFs (a scalar means ``init_D * I``), in normalised
        input units.
    init_alpha : float or array of shape (n_features, n_features)
        Initial elementwise learning rate of the metric's Cholesky factor M (a scalar
        is used for every element).
    w_gen : float
        A new RF is created at x when no RF has activation above this.
    w_prune : float
        When two RFs are activated above this, the one with the larger error is removed
        (the default 1.0 disables pruning).
    penalty : float
        Weight of the ``sum D_ij^2`` penalty that stops the metric from shrinking the
        RFs indefinitely.
    diag_only : bool
        Restrict D to a diagonal matrix.
    update_D : bool
        Learn the distance metric (otherwise D stays at its initial value).
    meta : bool
        Adapt the learning rates with incremental delta-bar-delta (see module docstring).
    meta_rate : float
        IDBD step size.
    init_lambda, final_lambda, tau_lambda : float
        Forgetting factor schedule ``lam <- tau*lam + final*(1 - tau)`` from init_lambda.
    add_threshold : float
        Add a PLS projection when the last projection's MSE is below this times the
        previous one's.
    init_S2 : float
        Initial sum of squared projected inputs per projection (the reference library's
        ``init_S2``, 1e-10 there): a ridge on the projections' regressions, forgotten as
        data comes in. A larger value keeps a field whose inputs barely spread from fitting
        an enormous slope to targets that vary (practice's Q values do).
    n_epochs : int
        Passes over the data in :meth:`fit`.
    shuffle : bool
        Shuffle the data every epoch in :meth:`fit` (with ``random_state``).
    random_state : int, RandomState or None
        Seed for the shuffling.
    norm_in : None, float or array of shape (n_features,)
        Inputs are divided by this before learning (None means 1, as in the reference).
        Set it to roughly the data range when inputs are not of order 1, since init_D is
        expressed in normalised units.
    norm_out : None, float or array of shape (n_outputs,)
        Outputs are divided by this (None means 1).

    Attributes
    ----------
    n_features_in_ : int
    n_outputs_ : int
    models_ : list of LWPRModel
        One independent model per output (as the reference does).
    n_receptive_fields_ : int or ndarray of int
        Number of RFs (per output, as an array, when ``y`` is 2-D).
    """

    # The class of the per-output models (a test oracle substitutes its own).
    model_class: type[LWPRModel] = LWPRModel

    def __init__(
        self,
        init_D: Any = 25.0,
        init_alpha: Any = 50.0,
        w_gen: float = 0.1,
        w_prune: float = 1.0,
        penalty: float = 1e-6,
        diag_only: bool = True,
        update_D: bool = True,
        meta: bool = False,
        meta_rate: float = 250.0,
        init_lambda: float = 0.999,
        final_lambda: float = 0.99999,
        tau_lambda: float = 0.9999,
        add_threshold: float = 0.5,
        init_S2: float = TINY,
        n_epochs: int = 1,
        shuffle: bool = True,
        random_state: Any = None,
        norm_in: Any = None,
        norm_out: Any = None,
    ) -> None:
        self.init_D = init_D
        self.init_alpha = init_alpha
        self.w_gen = w_gen
        self.w_prune = w_prune
        self.penalty = penalty
        self.diag_only = diag_only
        self.update_D = update_D
        self.meta = meta
        self.meta_rate = meta_rate
        self.init_lambda = init_lambda
        self.final_lambda = final_lambda
        self.tau_lambda = tau_lambda
        self.add_threshold = add_threshold
        self.init_S2 = init_S2
        self.n_epochs = n_epochs
        self.shuffle = shuffle
        self.random_state = random_state
        self.norm_in = norm_in
        self.norm_out = norm_out

    def __sklearn_tags__(self):  # noqa: D105 - sklearn protocol
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        # A local learner with init_D tuned for inputs of order 1 cannot reach the
        # generic R^2 > 0.5 on sklearn's 10-D, 200-sample check data in one pass.
        tags.regressor_tags.poor_score = True
        return tags

    # ------------------------------------------------------------------ fitting
    def empty(self, n_features: int, n_outputs: int) -> LWPR:
        """No data yet, but shaped for it: models with no receptive field, for learners that
        feed the kernels their own samples (practice's Q models)."""
        self._init_models(n_features, n_outputs)
        return self

    def _init_models(self, n_features: int, n_outputs: int) -> None:
        """Reset the learned state for the given data shape."""
        d = n_features
        init_D = _as_matrix(self.init_D, d, "init_D", np.eye(d))
        if not np.allclose(init_D, init_D.T) or np.any(np.linalg.eigvalsh(init_D) <= 0):
            raise ValueError("init_D must be symmetric positive definite")
        # A scalar rate applies to every element of M (identity would freeze the
        # off-diagonal elements when diag_only=False).
        init_alpha = _as_matrix(self.init_alpha, d, "init_alpha", np.ones((d, d)))
        if int(self.n_epochs) < 1:
            raise ValueError("n_epochs must be >= 1")
        if not float(self.init_S2) > 0:
            raise ValueError("init_S2 must be > 0")
        self.norm_in_ = _as_norm(self.norm_in, d, "norm_in")
        self.norm_out_ = _as_norm(self.norm_out, n_outputs, "norm_out")
        self.n_outputs_ = n_outputs
        self.models_ = [
            self.model_class(
                d, init_D=init_D, init_alpha=init_alpha, w_gen=self.w_gen,
                w_prune=self.w_prune, penalty=self.penalty, diag_only=self.diag_only,
                update_D=self.update_D, meta=self.meta, meta_rate=self.meta_rate,
                init_lambda=self.init_lambda, final_lambda=self.final_lambda,
                tau_lambda=self.tau_lambda, add_threshold=self.add_threshold,
                init_S2=self.init_S2,
            )
            for _ in range(n_outputs)
        ]

    def _validate_xy(self, X: Any, y: Any, reset: bool) -> tuple[np.ndarray, np.ndarray]:
        """Validate and normalise training data; y comes back 2-D."""
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, reset=reset,
                             dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if reset:
            self._y_1d = y.ndim == 1
        y2 = y.reshape(len(y), -1)
        if reset:
            self._init_models(X.shape[1], y2.shape[1])
        elif y2.shape[1] != self.n_outputs_:
            raise ValueError(f"y has {y2.shape[1]} outputs, expected {self.n_outputs_}")
        return X / self.norm_in_, y2 / self.norm_out_

    def _learn(self, X: np.ndarray, Y: np.ndarray, order: np.ndarray) -> None:
        """Feed the samples in ``order`` to every output's model."""
        for j, model in enumerate(self.models_):
            model.learn(X, Y[:, j], order)
        counts = [m.n_rf for m in self.models_]
        self.n_receptive_fields_ = counts[0] if self._y_1d else np.array(counts)

    def fit(self, X: Any, y: Any) -> LWPR:
        """Reset, then learn from ``n_epochs`` (shuffled) passes over ``(X, y)``."""
        X, Y = self._validate_xy(X, y, reset=True)
        rng = check_random_state(self.random_state)
        for _ in range(int(self.n_epochs)):
            order = rng.permutation(len(X)) if self.shuffle else np.arange(len(X))
            self._learn(X, Y, order)
        return self

    def partial_fit(self, X: Any, y: Any) -> LWPR:
        """Learn incrementally from one pass over ``(X, y)`` in the given order."""
        first = not hasattr(self, "models_")
        X, Y = self._validate_xy(X, y, reset=first)
        self._learn(X, Y, np.arange(len(X)))
        return self

    # ---------------------------------------------------------------- prediction
    def predict_with_info(self, X: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predict and report support: returns ``(y, max_activation, confidence)``.

        ``max_activation`` is the largest RF activation at each input (near 0 means no
        training data nearby); ``confidence`` is the predictive standard deviation (inf
        where no RF is active, where y is 0). Shapes follow :meth:`predict`.
        """
        check_is_fitted(self, "models_")
        return self.predict_unchecked(validate_data(self, X, reset=False, dtype=np.float64))

    def predict_unchecked(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`predict_with_info` without scikit-learn's input validation, for hot loops
        (an agent querying every control step). X must be a float (n, n_features) array."""
        X = X / self.norm_in_
        outs = [m.predict(X) for m in self.models_]
        y, w, conf = (np.stack([o[i] for o in outs], axis=1) for i in range(3))
        y, conf = y * self.norm_out_, conf * self.norm_out_
        if self._y_1d:
            return y[:, 0], w[:, 0], conf[:, 0]
        return y, w, conf

    def predict(self, X: Any, return_activation: bool = False) -> Any:
        """Predict y, shape (n,) for 1-D training targets, else (n, n_outputs).

        With ``return_activation=True`` returns ``(y, max_activation)``.
        """
        y, w, _ = self.predict_with_info(X)
        return (y, w) if return_activation else y

    @property
    def receptive_fields_(self) -> list[list[dict[str, np.ndarray]]]:
        """Per output, a list of dicts describing each RF (normalised units)."""
        check_is_fitted(self, "models_")
        return [m.receptive_fields() for m in self.models_]
