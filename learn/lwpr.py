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
* All RF parameters are rows of one array; an update gathers the active RFs
  (activation > 0.001) with one indexing operation, updates them together with
  vectorised numpy code, and writes them back. Activations of all RFs are one numpy
  expression.
* Pruning removes the RF with the larger error; the reference compares traces of D.
* ``meta=True`` (off by default): the reference's incremental delta-bar-delta (Sutton,
  1992) on ``b = log(alpha)`` with the second derivatives of J; numpy only.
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

from learn.lwpr_layout import ACTIVE_W, TINY, state_layout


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
    k, and each named parameter is a block of columns (see :meth:`field`). One row per
    RF makes gathering the active RFs for an update, and writing them back, a single
    numpy operation each; the update itself is vectorised over the active RFs.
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
        self.n_proj = r = d
        self.init_reg = 1 if d == 1 else 2
        self._proj_index = np.arange(r)
        self._layout = state_layout(d)  # fields and columns: see learn.lwpr_layout
        start = self._layout[-1][2]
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
        # Scratch rows for the active RFs of an update, with views cached per row count:
        # building ~20 views costs more than most of the arithmetic of an update.
        self._scratch = np.empty_like(state)
        self._scratch_views: dict[int, SimpleNamespace] = {}

    def _gather(self, idx: np.ndarray) -> tuple[np.ndarray, SimpleNamespace]:
        """Copy the rows ``idx`` into scratch; return the scratch block and its views."""
        n = len(idx)
        block = self._scratch[:n]
        np.take(self.state, idx, axis=0, out=block)
        views = self._scratch_views.get(n)
        if views is None:
            views = self._scratch_views[n] = self._views(block)
        return block, views

    def _m_diag(self) -> np.ndarray:
        """The diagonal of every RF's M (K, d), as a contiguous array."""
        return np.ascontiguousarray(np.diagonal(self.v.M, axis1=1, axis2=2))

    def field(self, name: str) -> np.ndarray:
        """View of one parameter for all RFs, e.g. ``field("M")`` has shape (K, d, d)."""
        return getattr(self.v, name)

    def __getstate__(self) -> dict[str, Any]:
        skip = ("v", "_scratch", "_scratch_views")
        return {k: val for k, val in self.__dict__.items() if k not in skip}

    def __setstate__(self, d: dict[str, Any]) -> None:
        # Views do not survive pickling as views: rebuild them on the unpickled state.
        self.__dict__.update(d)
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

    def _add_rf(self, x: np.ndarray, y: float, template: int | None) -> None:
        """Append an empty RF centred at ``x`` (metric copied from ``template`` if any)."""
        row = np.zeros((1, self.state.shape[1]))
        new, old = self._views(row), self.v
        new.c[0] = x
        if template is None:
            new.M[0], new.alpha[0] = self.init_M, self.init_alpha
        else:
            # The neighbour's adapted metric is a better guess than init_D (reference).
            new.M[0], new.alpha[0] = old.M[template], old.alpha[template]
        # Meta learning adapts log rates, starting from the rates the RF starts with.
        new.meta_b[0] = np.log(new.alpha[0] + 1e-10) * self.free
        # As the reference: means at the sample (its first update overwrites them anyway,
        # since W starts at ~0), projections and input reductions along the axes (they are
        # used, before they are first updated, to compute the projected input).
        new.x0[0], new.beta0[0] = x, y
        new.lam[0] = self.init_lambda
        new.SS[0] = self.init_S2
        new.W[0] = new.n_data[0] = TINY
        eye = np.eye(self.n_in, self.n_proj).T
        new.Un[0], new.P[0] = eye, eye
        # A copy also takes the template's number of projections (reference).
        new.n_reg[0] = self.init_reg if template is None else old.n_reg[template]
        self._set_state(np.concatenate([self.state, row]))

    def _remove_rf(self, k: int) -> None:
        """Delete RF ``k``."""
        self._set_state(np.delete(self.state, k, axis=0))

    # ------------------------------------------------------------------ learning
    def update(self, x: np.ndarray, y: float) -> None:
        """Learn from one (normalised) sample: update, add or prune RFs."""
        if self.n_rf == 0:
            # The reference's first sample only creates the first RF.
            self._add_rf(x, float(y), None)
            return
        v = self.v
        dx = x - v.c
        if self.diag_only:  # M is diagonal: a product is much cheaper than einsum
            mdx = dx * np.diagonal(v.M, axis1=1, axis2=2)
        else:
            mdx = np.einsum("kij,kj->ki", v.M, dx)
        w = np.exp(-0.5 * np.einsum("ki,ki->k", mdx, mdx))
        idx = np.flatnonzero(w > ACTIVE_W)
        if idx.size:
            block, views = self._gather(idx)
            self._update_block(views, x, float(y), w[idx], dx[idx], mdx[idx])
            self.state[idx] = block
        nearest = int(np.argmax(w))
        if w[nearest] <= self.w_gen:
            # No RF covers x well: recruit one here, after the others learned from (x, y)
            # and without learning from it itself (reference). It copies the nearest RF's
            # metric only when that RF is near (w > w_gen / 10) and trustworthy.
            near = w[nearest] > 0.1 * self.w_gen and self._trustworthy(nearest)
            self._add_rf(x, float(y), nearest if near else None)
        else:
            self._maybe_prune(w)

    def _trustworthy(self, k: int) -> bool:
        """The reference's trust in RF k: it had learned from more than 2 d samples before
        one of its updates."""
        return bool(self.v.trust[k] > 0)

    def n_predict(self, v: SimpleNamespace | None = None) -> np.ndarray:
        """Per RF (of the views ``v``, default all), the number of projections its
        prediction uses: all but a last one that has learned from 2 d samples or fewer, and
        -1 for an RF not trusted yet (:meth:`_trustworthy`), which does not predict (both as
        the reference)."""
        v = self.v if v is None else v
        n_reg = v.n_reg.astype(int)
        lim = 2 * self.n_in
        last_new = v.n_data[np.arange(len(n_reg)), n_reg - 1] <= lim
        return np.where(v.trust > 0, n_reg - last_new, -1)

    def _update_block(
        self, v: SimpleNamespace, x: np.ndarray, y: float, w: np.ndarray,
        dx: np.ndarray, mdx: np.ndarray,
    ) -> None:
        """Update the RFs whose state views are ``v`` (in place) with activations w.

        The order and the statistics are the reference library's (lwpr_aux_update_one):
        means, regression, metric, projection addition, then the data counts and the
        forgetting factors (so each step uses the counts and factors before this sample).
        """
        n, d = len(w), self.n_in
        lam = v.lam  # (n, R): one forgetting factor per projection
        n_reg = v.n_reg.astype(int)
        on = self._proj_index < n_reg[:, None]  # projections in use
        onf = on.astype(float)
        rows = np.arange(n)

        # --- means, with the count and factor of the first projection
        w_old = lam[:, 0] * v.W[:, 0]
        w_new = w_old + w
        v.x0[:] = (w_old[:, None] * v.x0 + w[:, None] * x) / w_new[:, None]
        v.beta0[:] = (w_old * v.beta0 + w * y) / w_new
        xmz = x - v.x0
        ymz = y - v.beta0

        # --- projected inputs and leave-one-out errors with the *old* projections and
        # regressions (lwpr_aux_compute_projection_r)
        R = int(n_reg.max())
        xres = np.zeros((n, R, d))
        s_old = np.zeros((n, R))
        z = xmz.copy()
        for r in range(R):
            xres[:, r] = z
            s_old[:, r] = np.einsum("ki,ki->k", v.Un[:, r], z) * onf[:, r]
            z = z - s_old[:, r, None] * v.P[:, r]
        e_cv = ymz[:, None] - np.cumsum(v.beta[:, :R] * s_old, axis=1)
        ytarget = np.concatenate([ymz[:, None], e_cv[:, :-1]], axis=1)

        # --- sufficient statistics (projections not in use keep theirs: weight 0, factor 1)
        lr = np.where(on[:, :R], lam[:, :R], 1.0)
        wr = w[:, None] * onf[:, :R]
        # The projection directions forget more slowly (reference: 0.9 + 0.1 lambda).
        slow = np.where(on[:, :R], 0.9 + 0.1 * lam[:, :R], 1.0)
        u = v.U[:, :R]
        u *= slow[:, :, None]
        u += (wr * ytarget)[:, :, None] * xres
        unorm2 = np.einsum("kri,kri->kr", u, u)
        renorm = (unorm2 > 1e-24) & on[:, :R]  # else keep the old direction (reference)
        un = v.Un[:, :R]
        un[renorm] = u[renorm] / np.sqrt(unorm2[renorm])[:, None]
        ws = wr * s_old
        st = v.stats[:, :R]  # SS, SR, MSE, W, n_data
        st[:, :, 0] = lr * st[:, :, 0] + ws * s_old
        st[:, :, 1] = lr * st[:, :, 1] + ws * ytarget
        st[:, :, 3] = lr * st[:, :, 3] + wr
        sz = v.SZ[:, :R]
        sz *= lr[:, :, None]
        sz += ws[:, :, None] * xres
        ss = st[:, :, 0]
        v.beta[:, :R] = np.where(on[:, :R], st[:, :, 1] / ss, v.beta[:, :R])
        v.P[:, :R] = np.where(on[:, :R, None], sz / ss[:, :, None], v.P[:, :R])

        # SSp: forgetting sum of sum_r (w s_r)^2 / SS_r, for the confidence bounds.
        v.SSp[:] = lam[rows, n_reg - 1] * v.SSp + np.sum(ws**2 / ss, axis=1)

        # --- projected inputs with the new projections; the last projection counts only
        # once it has learned from more than 2 d samples (reference)
        s_new = np.zeros((n, R))
        z = xmz.copy()
        for r in range(R):
            s_new[:, r] = np.einsum("ki,ki->k", v.Un[:, r], z) * onf[:, r]
            z = z - s_new[:, r, None] * v.P[:, r]
        last = n_reg - 1
        last_ok = v.n_data[rows, last] > 2 * d
        use = on[:, :R] & ~((self._proj_index[:R] == last[:, None]) & ~last_ok[:, None])
        e = ymz - np.sum(v.beta[:, :R] * s_new * use, axis=1)
        r_cv = np.where(last_ok, last, np.maximum(last - 1, 0))
        e_cv_r = e_cv[rows, r_cv]

        # --- error sums, once the RF has learned from 10% of its memory length (reference)
        grown = v.n_data[:, 0] * (1.0 - lam[:, 0]) > 0.1
        g = grown[:, None] & on[:, :R]
        st[:, :, 2] = np.where(g, lam[:, :R] * st[:, :, 2] + w[:, None] * e_cv**2, st[:, :, 2])
        v.sum_e2[:] = np.where(grown, lam[rows, last] * v.sum_e2 + w * e**2, v.sum_e2)
        # Trusted (for good) once it had learned from more than 2 d samples before this one.
        v.trust[:] = np.maximum(v.trust, v.n_data[:, 0] > 2 * d)
        # E: the leave-one-out error sum of the last trusted projection.
        v.E[:] = v.mse[rows, r_cv]
        if self.update_D:
            self._update_metric(v, w, dx, mdx, s_new[:, :R], e_cv_r, e)
        if self.init_reg < self.n_proj:
            self._maybe_add_projections(v)
        # --- counts and forgetting factors of the projections in use (after an addition)
        on = self._proj_index < v.n_reg[:, None]
        v.n_data[:] = np.where(on, v.n_data * lam + 1.0, v.n_data)
        lam[:] = np.where(on, self.tau_lambda * lam + self.final_lambda * (1 - self.tau_lambda),
                          lam)

    def _update_metric(
        self, v: SimpleNamespace, w: np.ndarray, dx: np.ndarray, mdx: np.ndarray,
        s: np.ndarray, e_cv: np.ndarray, e: np.ndarray,
    ) -> None:
        """Gradient step on M (lwpr_aux_update_distance_metric; see the docstring).

        ``s``: projected inputs with the updated projections (n, R); ``e_cv``: the
        leave-one-out error of the last trusted projection; ``e``: the error after the
        update.
        """
        R = s.shape[1]
        lam0 = v.lam[:, 0]
        # Projections whose statistics cover 10% of the memory length (reference).
        ok = ((v.n_data[:, :R] * (1.0 - lam0)[:, None] > 0.1)
              & (self._proj_index[:R] < v.n_reg[:, None]))
        upd = ok[:, 0]
        if not upd.any():
            return
        ss = v.SS[:, :R]
        ps = np.where(ok, s / ss, 0.0)
        h = w * np.sum(ps * s, axis=1)
        W = v.W[:, 0]
        E = v.E
        # dJ1/dw = (-E/W + e_cv^2 - sum_r (2 P_r e H_r + 2 P_r^2 R_r)) / W
        dj1dw = (-E / W + e_cv**2
                 - np.sum(2 * ps * e[:, None] * v.H[:, :R] + 2 * ps**2 * v.Rs[:, :R], axis=1)
                 ) / W
        dwdm = -w[:, None, None] * mdx[:, :, None] * dx[:, None, :]
        m = v.M
        # d/dM of sum_ij D_ij^2 is 4 M D (= 4 M^3 elementwise for a diagonal M).
        mdm = m**3 if self.diag_only else np.matmul(m, np.matmul(m.transpose(0, 2, 1), m))
        dj2dm = (4.0 * self.penalty / self.n_in) * mdm
        djdm = dwdm * dj1dw[:, None, None] + (w / W)[:, None, None] * dj2dm
        # Damps steps while a newly added projection makes e_cv temporarily large.
        trans = np.minimum(1.0, (v.sum_e2 / (E + 1e-10)) ** 4) * upd
        grad = djdm * (self.free * trans[:, None, None])
        if self.meta:
            self._meta_step(v, upd, w, dx, mdx, s, ps, h, e_cv, e, W, E, dj1dw, djdm, trans)
        delta = v.alpha * grad
        # A step that would shrink M (widen the RF) by more than 10% of max|M| means the
        # rate is too high for this RF: halve it and skip the step (reference; steps that
        # narrow the RF are not limited).
        too_big = delta > 0.1 * np.abs(m).max(axis=(1, 2))[:, None, None]
        if too_big.any():
            v.alpha[too_big] *= 0.5
            delta[too_big] = 0.0
        m -= delta

        # H and R: forgetting sums, conditioned on enough data for the projection.
        lr = v.lam[:, :R]
        c = (trans / (1 - h))[:, None]
        v.H[:, :R] = np.where(ok, lr * v.H[:, :R] + c * (w * e_cv)[:, None] * s, v.H[:, :R])
        v.Rs[:, :R] = np.where(ok, lr * v.Rs[:, :R] + c * (w * e_cv)[:, None] ** 2 * s**2,
                               v.Rs[:, :R])

    def _meta_step(
        self, v: SimpleNamespace, upd: np.ndarray, w: np.ndarray, dx: np.ndarray,
        mdx: np.ndarray, s: np.ndarray, ps: np.ndarray, h: np.ndarray, e_cv: np.ndarray,
        e: np.ndarray, W: np.ndarray, E: np.ndarray, dj1dw: np.ndarray, djdm: np.ndarray,
        trans: np.ndarray,
    ) -> None:
        """Incremental delta-bar-delta (Sutton 1992) on b = log(alpha) with the second
        derivatives of J, as the reference; only RFs ``upd`` whose derivatives are usable.
        Arguments as in :meth:`_update_metric` (djdm: the gradient before the transient
        multiplier; v.H before its update)."""
        k = np.flatnonzero(upd)
        w, W, E, t = w[k], W[k], E[k], trans[k]
        pse = e[k, None] * ps[k]
        spse = np.sum(s[k] * pse, axis=1)
        # d2J1/dw2
        dd1 = (2.0 * (e[k]**2 * h[k] / w - e_cv[k]**2 / W) + E / W**2
               + np.sum(4.0 * (pse / W[:, None] + ps[k] * spse[:, None]) * v.H[k, :ps.shape[1]],
                        axis=1)) / W
        # d2w/dM2 from q = |M dx|^2: dq/dM_nm = 2 (M dx)_n dx_m, dw/dq = -w/2, d2w/dq2 = w/4.
        dqdm = 2.0 * mdx[k, :, None] * dx[k, None, :]
        ddw = 0.25 * w[:, None, None] * dqdm**2 - w[:, None, None] * dx[k, None, :]**2
        # d2J2/dM2 of penalty/d sum D_ij^2: 4 penalty/d (D_mm + sum_i M_ni^2 + M_nm^2).
        m = v.M[k]
        m2 = m**2
        d_mm = np.einsum("kim,kim->km", m, m)  # diagonal of D = M^T M
        ddj2 = (4.0 * self.penalty / self.n_in) * (d_mm[:, None, :] + m2.sum(2)[:, :, None]
                                                    + m2)
        dwdm = -0.5 * w[:, None, None] * dqdm
        ddjdm = ((w / W)[:, None, None] * ddj2 + ddw * dj1dw[k, None, None]
                 + dwdm**2 * dd1[:, None, None])
        g = djdm[k] * self.free
        tt = t[:, None, None]
        aux = np.clip(self.meta_rate * tt * g * v.meta_h[k], -0.1, 0.1)
        b = np.clip(v.meta_b[k] - aux, -10.0, 10.0) * self.free
        alpha = np.exp(b) * self.free
        keep = np.maximum(1.0 - alpha * ddjdm * tt, 0.0)
        v.meta_b[k] = b
        v.alpha[k] = alpha
        v.meta_h[k] = (v.meta_h[k] * keep - alpha * tt * g) * self.free

    def _maybe_add_projections(self, v: SimpleNamespace) -> None:
        """Add a PLS projection where the last one still reduced the error enough
        (lwpr_aux_check_add_projection)."""
        k = np.flatnonzero(v.n_reg < self.n_proj)
        if k.size == 0:
            return
        r = v.n_reg[k].astype(int) - 1
        mse_last = v.mse[k, r] / v.W[k, r] + 1e-10
        mse_prev = v.mse[k, r - 1] / v.W[k, r - 1] + 1e-10
        enough = ((v.n_data[k, r] > 0.99 * v.n_data[k, 0])
                  & (v.n_data[k, r] * (1.0 - v.lam[k, r]) > 0.5))
        add = k[(mse_last < self.add_threshold * mse_prev) & enough]
        v.n_reg[add] += 1
        v.SSp[add] = 0.0  # restarts with the new projection (reference)

    def _maybe_prune(self, w: np.ndarray) -> None:
        """If two RFs overlap above w_prune, remove the one with the larger error."""
        if self.n_rf < 2 or self.w_prune >= 1.0:
            return
        a, b = np.argsort(w)[-2:]
        if w[a] > self.w_prune:
            v = self.v
            err = v.E[[a, b]] / (v.W[[a, b], 0] + TINY)
            self._remove_rf(int(a if err[0] >= err[1] else b))

    # ---------------------------------------------------------------- prediction
    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predict normalised outputs for rows of ``X``.

        Returns ``(y, max_activation, std)``; ``y = 0`` and ``std = inf`` where no trusted RF is
        active (activation <= 0.001).
        """
        n = X.shape[0]
        y, w_max, std = np.zeros(n), np.zeros(n), np.full(n, np.inf)
        if self.n_rf == 0:
            return y, w_max, std
        # Rows per chunk so the (rows, K, d) temporaries stay around 8 MB.
        step = max(1, 2**20 // (self.n_rf * self.n_in))
        for lo in range(0, n, step):
            sl = slice(lo, lo + step)
            y[sl], w_max[sl], std[sl] = self._predict_chunk(X[sl])
        return y, w_max, std

    def _predict_chunk(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`predict` for one chunk of rows."""
        v = self.v
        dx = X[:, None, :] - v.c[None]
        if self.diag_only:  # M is diagonal: a product is much cheaper than einsum
            mdx = dx * self._m_diag()[None]
        else:
            mdx = np.einsum("kij,nkj->nki", v.M, dx)
        w = np.exp(-0.5 * np.einsum("nki,nki->nk", mdx, mdx))
        w_max = w.max(axis=1)
        # Only trusted RFs active for some row predict (the reference: more than 2 d
        # samples learned; the largest activation counts them all); for few rows that is
        # a small subset.
        n_use = self.n_predict()
        act = (w > ACTIVE_W) & (n_use >= 0)[None]
        keep = np.flatnonzero(act.any(axis=0))
        if keep.size == 0:
            return np.zeros(len(X)), w_max, np.full(len(X), np.inf)
        if keep.size < self.n_rf:
            v = self._gather(keep)[1]
            act = act[:, keep]
            w = w[:, keep]
            n_use = n_use[keep]
        z = X[:, None, :] - v.x0[None]
        yk = np.repeat(v.beta0[None], len(X), axis=0)
        lev = np.zeros_like(w)
        for r in range(int(n_use.max())):
            s = np.einsum("nki,ki->nk", z, v.Un[:, r]) * (r < n_use)
            yk += s * v.beta[:, r]
            lev += s**2 / v.SS[:, r]
            z -= s[:, :, None] * v.P[None, :, r]
        wa = np.where(act, w, 0.0)
        sw = wa.sum(axis=1)
        has = sw > 0
        sw_safe = np.where(has, sw, 1.0)
        y = np.einsum("nk,nk->n", wa, yk) / sw_safe
        # The reference's bounds: per RF sigma^2 = MSE / (W - SSp) (1 + w sum s^2 / SS) of
        # its last predicting projection, combined as sqrt(sum w (sigma^2 + (y_k - y)^2))
        # / sum w.
        last = np.arange(len(n_use)), np.maximum(n_use - 1, 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            gamma = np.where(n_use >= 0, v.mse[last] / (v.W[last] - v.SSp), 0.0)
        sigma2 = gamma * (1 + wa * lev)
        var = np.einsum("nk,nk->n", wa, sigma2 + (yk - y[:, None]) ** 2)
        return y, w_max, np.where(has, np.sqrt(np.abs(var)) / sw_safe, np.inf)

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
    compiled : bool
        Learn in one numba loop (:mod:`learn.lwpr_jit`; 10-50x faster, equal to ~1e-12)
        where the model allows it: a diagonal metric, no meta learning, no pruning.

    Attributes
    ----------
    n_features_in_ : int
    n_outputs_ : int
    models_ : list of LWPRModel
        One independent model per output (as the reference does).
    n_receptive_fields_ : int or ndarray of int
        Number of RFs (per output, as an array, when ``y`` is 2-D).
    """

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
        compiled: bool = False,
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
        self.compiled = compiled

    def __sklearn_tags__(self):  # noqa: D105 - sklearn protocol
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        # A local learner with init_D tuned for inputs of order 1 cannot reach the
        # generic R^2 > 0.5 on sklearn's 10-D, 200-sample check data in one pass.
        tags.regressor_tags.poor_score = True
        return tags

    # ------------------------------------------------------------------ fitting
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
            LWPRModel(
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
        if self.compiled:
            from .lwpr_jit import fit_supported, learn
        for j, model in enumerate(self.models_):
            yj = Y[:, j]
            if self.compiled and fit_supported(model):
                learn(model, X, yj, order)
                continue
            for i in order:
                model.update(X[i], yj[i])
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
