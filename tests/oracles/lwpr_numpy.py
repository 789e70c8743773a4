"""The numpy LWPR: the tests' oracle for the compiled kernels of :mod:`learn.lwpr_jit`.

The same algorithm (the steps in :mod:`learn.lwpr`'s docstring), written with vectorised numpy
over the active receptive fields: an update gathers the active RFs (activation > 0.001) with
one indexing operation, updates them together and writes them back; a prediction evaluates a
chunk of rows against all RFs at once. It was the library's implementation before the
kernels; it stays here, unchanged in what it computes, so the tests compare the kernels with
an independent version of every step (to a tolerance: the sums run in another order).

:class:`NumpyLWPR` is :class:`learn.lwpr.LWPR` with these models in place of the kernels'.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from learn.lwpr import LWPR, LWPRModel
from learn.lwpr_layout import ACTIVE_W, TINY


class NumpyModel(LWPRModel):
    """:class:`learn.lwpr.LWPRModel` that learns and predicts with numpy."""

    def _set_state(self, state: np.ndarray) -> None:
        super()._set_state(state)
        # Scratch rows for the active RFs of an update, with views cached per row count:
        # building ~20 views costs more than most of the arithmetic of an update.
        self._scratch = np.empty_like(state)
        self._scratch_views: dict[int, SimpleNamespace] = {}

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        return {k: v for k, v in state.items() if k not in ("_scratch", "_scratch_views")}

    @property
    def _proj_index(self) -> np.ndarray:
        return np.arange(self.n_proj)

    def learn(self, X: np.ndarray, y: np.ndarray, order: np.ndarray) -> None:
        """``update`` for each sample in order."""
        for i in order:
            self.update(X[i], y[i])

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


class NumpyLWPR(LWPR):
    """:class:`learn.lwpr.LWPR` on :class:`NumpyModel`: the oracle estimator."""

    model_class = NumpyModel
