"""LWPR prediction and learning as scalar numba code, for agents that run a whole trial in one
compiled loop (``experiments.maze.practice_compiled``) and for ``LWPR(compiled=True)``.

Every fitted ``learn.lwpr.LWPR`` is one ``LWPRModel`` per output, each a float array with one
row per receptive field and a fixed column layout. :func:`pack` stacks the rows of many models
into one array (``Packed``); :func:`predict` evaluates one of them at one input exactly as
``LWPRModel.predict`` does (tested equal to ~1e-12: the sums run in another order).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from . import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
from .lwpr import _TINY, ACTIVE_W, LWPR, METRIC_MIN_MEMORY

# A field takes part (w = exp(-q / 2) > ACTIVE_W) only where q < ACTIVE_R2; above INACTIVE_Q
# it surely does not, whatever the rounding of exp.
ACTIVE_R2 = float(-2.0 * np.log(ACTIVE_W))
INACTIVE_Q = ACTIVE_R2 + 1e-6
# Column offsets of the fields of an ``LWPRModel`` row (``layout_of``), in this order.
FIELDS = ("c", "M", "alpha", "lam", "x0", "beta0", "E", "sum_e2", "n_reg", "stats", "beta",
          "H", "Rs", "U", "Un", "P", "SZ")
(F_C, F_M, F_ALPHA, F_LAM, F_X0, F_BETA0, F_E, F_SUM_E2, F_NREG, F_STATS, F_BETA, F_H, F_RS,
 F_U, F_UN, F_P, F_SZ) = range(len(FIELDS))
S_SS, S_SR, S_MSE, S_W, S_N = range(5)  # the columns of a projection's ``stats``


class Packed(NamedTuple):
    """Receptive fields of several single-output models, stacked.

    Model m owns rows ``start[m]:start[m + 1]`` of ``rf``; its inputs are divided by
    ``norm_in[m]`` and its output multiplied by ``norm_out[m]``. ``layout`` holds the column
    offsets of ``FIELDS``; ``diag`` whether each model's metric is diagonal.
    """

    rf: np.ndarray  # (rows, fields)
    act: np.ndarray  # (rows, 2 d): each field's centre and metric diagonal, compact
    local: np.ndarray  # (rows, d + 2 + R (2 d + 1)): each field's local model, compact
    start: np.ndarray  # (models + 1,) int64
    norm_in: np.ndarray  # (models, d)
    norm_out: np.ndarray  # (models,)
    diag: np.ndarray  # (models,) bool
    layout: np.ndarray  # (len(FIELDS),) int64
    n_in: int


def layout_of(model) -> np.ndarray:
    """Column offsets of ``FIELDS`` in an ``LWPRModel``'s rows."""
    where = {name: a for name, a, _, _ in model._layout}
    return np.array([where[f] for f in FIELDS], dtype=np.int64)


def pack(estimators: Sequence[LWPR | None], n_in: int) -> tuple[Packed, np.ndarray]:
    """Stack fitted LWPR estimators (None: absent). Returns the pack and, per estimator, the
    index of its first output's model (-1 for None); output j is model ``first + j``."""
    rows, start, nin, nout, diag, first = [], [0], [], [], [], []
    layout = None
    for est in estimators:
        if est is None:
            first.append(-1)
            continue
        first.append(len(nin))
        for j, m in enumerate(est.models_):
            layout = layout_of(m) if layout is None else layout
            rows.append(m.state)
            start.append(start[-1] + m.n_rf)
            nin.append(est.norm_in_)
            nout.append(est.norm_out_[j])
            diag.append(m.diag_only)
    if layout is None:  # nothing fitted: an empty pack of the right shape
        est = LWPR()
        est._init_models(n_in, 1)
        layout, width = layout_of(est.models_[0]), est.models_[0].state.shape[1]
    else:
        width = rows[0].shape[1]
    rf = np.concatenate(rows) if rows else np.zeros((0, width))
    d = n_in
    c, m = layout[F_C], layout[F_M]
    act = np.concatenate([rf[:, c:c + d], rf[:, m:m + d * d:d + 1]], axis=1)
    return (Packed(np.ascontiguousarray(rf), np.ascontiguousarray(act),
                   compact_local(rf, layout, d),
                   np.array(start, dtype=np.int64),
                   np.array(nin, dtype=float).reshape(-1, n_in), np.array(nout, dtype=float),
                   np.array(diag, dtype=np.bool_), layout, n_in),
            np.array(first, dtype=np.int64))


def local_width(d: int, n_proj: int) -> int:
    """Columns of a compact local model (:func:`write_local`) with room for n_proj projections."""
    return d + 2 + n_proj * (2 * d + 1)


def compact_local(rf: np.ndarray, layout: np.ndarray, d: int) -> np.ndarray:
    """Each field's local model in the order :func:`local_prediction` reads it (see
    :func:`write_local`). Prediction reads ~40 contiguous numbers per field instead of four
    runs scattered over a 317-column row."""
    n_reg = rf[:, layout[F_NREG]]
    out = np.zeros((len(rf), local_width(d, max(int(n_reg.max()) if len(rf) else 0, 1))))
    for k in range(len(rf)):
        write_local(rf, k, layout, d, out, 0)
    return out


@njit(cache=True)
def write_local(rf: np.ndarray, k: int, lay: np.ndarray, d: int, out: np.ndarray, o0: int
                ) -> None:
    """Field k's local model (d inputs) into row k of *out* from column o0 on: x0 (d), beta0,
    the number of projections R, then per projection u (d), beta, p (d) (the row must have
    room for them, :func:`local_width`)."""
    for i in range(d):
        out[k, o0 + i] = rf[k, lay[F_X0] + i]
    out[k, o0 + d], out[k, o0 + d + 1] = rf[k, lay[F_BETA0]], rf[k, lay[F_NREG]]
    for r in range(int(rf[k, lay[F_NREG]])):
        o = o0 + d + 2 + r * (2 * d + 1)
        for i in range(d):
            out[k, o + i] = rf[k, lay[F_UN] + r * d + i]
            out[k, o + d + 1 + i] = rf[k, lay[F_P] + r * d + i]
        out[k, o + d] = rf[k, lay[F_BETA] + r]


@njit(cache=True, inline="always")
def local_prediction(local: np.ndarray, k: int, o0: int, xn: np.ndarray, z: np.ndarray
                     ) -> float:
    """:func:`local_model` from the compact row k of *local* (columns from o0 on, as
    :func:`write_local` lays them out): the same sums in the same order, so the same value
    to the last bit."""
    d = xn.shape[0]
    for i in range(d):
        z[i] = xn[i] - local[k, o0 + i]
    yk = local[k, o0 + d]
    o = o0 + d + 2
    for _ in range(int(local[k, o0 + d + 1])):
        s = 0.0
        for i in range(d):
            s += z[i] * local[k, o + i]
        yk += s * local[k, o + d]
        for i in range(d):
            z[i] -= s * local[k, o + d + 1 + i]
        o += 2 * d + 1
    return yk


@njit(cache=True, inline="always")
def local_model(rf: np.ndarray, k: int, lay: np.ndarray, xn: np.ndarray, z: np.ndarray
                ) -> float:
    """Receptive field k's local linear (PLS) prediction at the normalised input xn (z:
    scratch of the same length; it may be xn itself, which is then overwritten)."""
    d = xn.shape[0]
    x0, b0, nreg = lay[F_X0], lay[F_BETA0], lay[F_NREG]
    un, beta, pp = lay[F_UN], lay[F_BETA], lay[F_P]
    for i in range(d):
        z[i] = xn[i] - rf[k, x0 + i]
    yk = rf[k, b0]
    for r in range(int(rf[k, nreg])):
        s = 0.0
        for i in range(d):
            s += z[i] * rf[k, un + r * d + i]
        yk += s * rf[k, beta + r]
        for i in range(d):
            z[i] -= s * rf[k, pp + r * d + i]
    return yk


@njit(cache=True)
def predict_rows(rf: np.ndarray, k0: int, k1: int, lay: np.ndarray, diag: bool,
                 norm_in: np.ndarray, x: np.ndarray, z: np.ndarray) -> tuple[float, float]:
    """(y, largest activation) of the model whose receptive fields are rows k0:k1 of rf, at
    input x (d,) before normalisation by norm_in (``LWPRModel.predict`` for one row); y is 0
    where no receptive field is active. ``lay``: offsets of FIELDS; z: scratch (d,)."""
    d = x.shape[0]
    c, mm = lay[F_C], lay[F_M]
    w_max, sw, swy = 0.0, 0.0, 0.0
    for k in range(k0, k1):
        q = 0.0
        for i in range(d):
            if diag:
                md = (x[i] / norm_in[i] - rf[k, c + i]) * rf[k, mm + i * d + i]
            else:
                md = 0.0
                for j in range(i, d):  # M is upper triangular
                    md += rf[k, mm + i * d + j] * (x[j] / norm_in[j] - rf[k, c + j])
            q += md * md
        w = np.exp(-0.5 * q)
        w_max = max(w_max, w)
        if w <= ACTIVE_W:
            continue
        for i in range(d):
            z[i] = x[i] / norm_in[i]
        sw += w
        swy += w * local_model(rf, k, lay, z, z)
    if sw <= 0.0:
        return 0.0, w_max
    return swy / sw, w_max


@njit(cache=True, inline="always")
def surely_inactive(act: np.ndarray, k: int, xn: np.ndarray) -> tuple[bool, float]:
    """For a diagonal-metric field k whose centre and metric diagonal are row k of ``act``
    (2 d columns): (whether its activation at the normalised input xn is surely below
    ACTIVE_W, the exponent q of w = exp(-q / 2)); the sum stops once that is sure."""
    d = xn.shape[0]
    q = 0.0
    for i in range(d):
        md = (xn[i] - act[k, i]) * act[k, d + i]
        q += md * md
        if q > INACTIVE_Q:
            return True, q
    return False, q


@njit(cache=True)
def predict(p: Packed, m: int, x: np.ndarray, z: np.ndarray) -> tuple[float, float]:
    """(y, largest activation) of model m of the pack at input x (d,), as
    ``LWPR.predict_unchecked`` for one output. ``z``: scratch of length d."""
    if not p.diag[m]:
        y, w = predict_rows(p.rf, p.start[m], p.start[m + 1], p.layout, False, p.norm_in[m],
                            x, z)
        return y * p.norm_out[m], w
    # Diagonal metric: activations from the compact centres and diagonals; exp only for
    # fields that can be active, the largest activation from the smallest distance.
    d, act, local, nin = p.n_in, p.act, p.local, p.norm_in[m]
    w_max, sw, swy = 0.0, 0.0, 0.0
    xn = np.empty(d)  # the normalised input (the same divisions as per field)
    for i in range(d):
        xn[i] = x[i] / nin[i]
    for k in range(p.start[m], p.start[m + 1]):
        off, q = surely_inactive(act, k, xn)
        if off:
            continue
        w = np.exp(-0.5 * q)
        w_max = max(w_max, w)
        if w <= ACTIVE_W:
            continue
        sw += w
        swy += w * local_prediction(local, k, 0, xn, z)
    if w_max == 0.0:  # no field near: the largest activation is the nearest field's
        q_min = np.inf
        for k in range(p.start[m], p.start[m + 1]):
            q = 0.0
            for i in range(d):
                md = (xn[i] - act[k, i]) * act[k, d + i]
                q += md * md
            q_min = min(q_min, q)
        w_max = np.exp(-0.5 * q_min)
    if sw <= 0.0:
        return 0.0, w_max
    return swy / sw * p.norm_out[m], w_max


# --- learning ---------------------------------------------------------------------------------


class FitParams(NamedTuple):
    """An ``LWPRModel``'s learning constants (diagonal metric, no meta learning, no pruning:
    the configurations this project uses; ``fit_supported`` says whether a model is one)."""

    d: int
    init_reg: int
    w_gen: float
    penalty: float
    update_D: bool
    init_lambda: float
    final_lambda: float
    tau_lambda: float
    add_threshold: float
    init_S2: float
    init_M: np.ndarray  # (d, d)
    init_alpha: np.ndarray  # (d, d)
    layout: np.ndarray  # offsets of FIELDS


def fit_supported(model) -> bool:
    """Whether :func:`update` learns exactly what ``LWPRModel.update`` does for this model."""
    return model.diag_only and not model.meta and model.w_prune >= 1.0


def fit_params(model) -> FitParams:
    """An ``LWPRModel``'s constants for :func:`update`."""
    return FitParams(model.n_in, model.init_reg, model.w_gen, model.penalty, model.update_D,
                     model.init_lambda, model.final_lambda, model.tau_lambda,
                     model.add_threshold, model.init_S2,
                     np.ascontiguousarray(model.init_M, dtype=float),
                     np.ascontiguousarray(model.init_alpha, dtype=float), layout_of(model))


@njit(cache=True)
def _add_rf(rf: np.ndarray, n: int, x: np.ndarray, template: int, fp: FitParams
            ) -> np.ndarray:
    """Append an empty receptive field centred at x as row n (``LWPRModel._add_rf``), growing
    the array when full; its metric and rates come from row ``template`` (-1: the initial)."""
    if n == rf.shape[0]:
        bigger = np.zeros((max(8, 2 * n), rf.shape[1]))
        bigger[:n] = rf[:n]
        rf = bigger
    lay, d = fp.layout, fp.d
    rf[n, :] = 0.0
    for i in range(d):
        rf[n, lay[F_C] + i] = x[i]
        for j in range(d):
            if template < 0:
                rf[n, lay[F_M] + i * d + j] = fp.init_M[i, j]
                rf[n, lay[F_ALPHA] + i * d + j] = fp.init_alpha[i, j]
            else:
                rf[n, lay[F_M] + i * d + j] = rf[template, lay[F_M] + i * d + j]
                rf[n, lay[F_ALPHA] + i * d + j] = rf[template, lay[F_ALPHA] + i * d + j]
    rf[n, lay[F_LAM]] = fp.init_lambda
    for r in range(d):
        rf[n, lay[F_STATS] + r * 5 + S_SS] = fp.init_S2
    rf[n, lay[F_NREG]] = fp.init_reg
    return rf


@njit(cache=True)
def _update_rf(rf: np.ndarray, k: int, x: np.ndarray, y: float, w: float, dx: np.ndarray,
               mdx: np.ndarray, fp: FitParams, z: np.ndarray, s_all: np.ndarray,
               ecv_all: np.ndarray, e_all: np.ndarray) -> None:
    """``LWPRModel._update_block`` and ``_update_metric`` for receptive field k (a diagonal
    metric). z, s_all, ecv_all, e_all: scratch of length d."""
    lay, d = fp.layout, fp.d
    st = lay[F_STATS]
    lam = rf[k, lay[F_LAM]] * fp.tau_lambda + fp.final_lambda * (1 - fp.tau_lambda)
    rf[k, lay[F_LAM]] = lam
    w_old = lam * rf[k, st + S_W]
    w_new = w_old + w
    for i in range(d):
        o = lay[F_X0] + i
        rf[k, o] = (w_old * rf[k, o] + w * x[i]) / w_new
    b0 = lay[F_BETA0]
    rf[k, b0] = (w_old * rf[k, b0] + w * y) / w_new
    for i in range(d):
        z[i] = x[i] - rf[k, lay[F_X0] + i]
    res = y - rf[k, b0]
    n_reg = int(rf[k, lay[F_NREG]])
    for r in range(n_reg):  # projections beyond n_reg hold zeros and stay so
        u, un, sz, p = lay[F_U] + r * d, lay[F_UN] + r * d, lay[F_SZ] + r * d, lay[F_P] + r * d
        norm = 0.0
        for i in range(d):
            rf[k, u + i] = rf[k, u + i] * lam + (w * res) * z[i]
            norm += rf[k, u + i] * rf[k, u + i]
        norm = np.sqrt(norm) + _TINY
        s = 0.0
        for i in range(d):
            rf[k, un + i] = rf[k, u + i] / norm
            s += rf[k, un + i] * z[i]
        ws = w * s
        ecv = res - s * rf[k, lay[F_BETA] + r]
        o = st + r * 5
        rf[k, o + S_SS] = rf[k, o + S_SS] * lam + ws * s
        rf[k, o + S_SR] = rf[k, o + S_SR] * lam + ws * res
        rf[k, o + S_MSE] = rf[k, o + S_MSE] * lam + w * (ecv * ecv)
        rf[k, o + S_W] = rf[k, o + S_W] * lam + w
        rf[k, o + S_N] = rf[k, o + S_N] * lam + 1.0
        ss = rf[k, o + S_SS]
        beta = rf[k, lay[F_BETA] + r] = rf[k, o + S_SR] / ss
        res = res - s * beta
        for i in range(d):
            rf[k, sz + i] = rf[k, sz + i] * lam + ws * z[i]
            rf[k, p + i] = rf[k, sz + i] / ss
            z[i] = z[i] - s * rf[k, p + i]
        s_all[r], ecv_all[r], e_all[r] = s, ecv, res
    e_cv = ecv_all[n_reg - 1]
    rf[k, lay[F_SUM_E2]] = lam * rf[k, lay[F_SUM_E2]] + w * (res * res)
    rf[k, lay[F_E]] = lam * rf[k, lay[F_E]] + w * (e_cv * e_cv)
    if not fp.update_D or not rf[k, st + S_N] * (1.0 - lam) > METRIC_MIN_MEMORY:
        return
    # --- metric: gradient step on the diagonal of M (see LWPRModel._update_metric)
    dj1dw = 0.0
    for r in range(n_reg):
        o = st + r * 5
        if not rf[k, o + S_N] * (1.0 - lam) > METRIC_MIN_MEMORY:
            continue
        ps = s_all[r] / rf[k, o + S_SS]
        inv_w = 1.0 / rf[k, o + S_W]
        dj1dw += (ecv_all[r] ** 2 - 2 * ps * (e_all[r] * rf[k, lay[F_H] + r]
                                              + ps * rf[k, lay[F_RS] + r])
                  - rf[k, o + S_MSE] * inv_w) * inv_w
    trans = min(1.0, (rf[k, lay[F_SUM_E2]] / (rf[k, lay[F_E]] + _TINY)) ** 4)
    w_w = w / rf[k, st + S_W]
    m_max = 0.0
    for i in range(d):
        for j in range(d):
            m_max = max(m_max, abs(rf[k, lay[F_M] + i * d + j]))
    for i in range(d):
        mi = lay[F_M] + i * d + i
        m = rf[k, mi]
        djdm = (-w * mdx[i] * dx[i]) * dj1dw + w_w * ((4.0 * fp.penalty / d) * m ** 3)
        ai = lay[F_ALPHA] + i * d + i
        delta = rf[k, ai] * (djdm * trans)
        if abs(delta) > 0.1 * m_max:  # too large a step for this rate: halve it, skip
            rf[k, ai] *= 0.5
        else:
            rf[k, mi] = m - delta
    for r in range(n_reg):
        o = st + r * 5
        if not rf[k, o + S_N] * (1.0 - lam) > METRIC_MIN_MEMORY:
            continue
        ps = s_all[r] / rf[k, o + S_SS]
        h = min(w * s_all[r] * ps, 0.99)
        tr = trans
        keep = lam if tr > 0 else 1.0
        wes = w * ecv_all[r] * s_all[r]
        a = wes * (tr / (1 - h))
        rf[k, lay[F_H] + r] = keep * rf[k, lay[F_H] + r] + a
        rf[k, lay[F_RS] + r] = keep * rf[k, lay[F_RS] + r] + a * wes


@njit(cache=True)
def update(rf: np.ndarray, n: int, x: np.ndarray, y: float, fp: FitParams, work: np.ndarray
           ) -> tuple[np.ndarray, int]:
    """``LWPRModel.update`` for one normalised sample on rows rf[:n] (diagonal metric, no
    pruning). Returns the rows (reallocated when a field was added to a full array) and their
    number. ``work``: scratch of at least (n + 1, 2 d + 1)."""
    lay, d = fp.layout, fp.d
    if n == 0:
        rf = _add_rf(rf, 0, x, -1, fp)
        n = 1
    # Activations; exp only where a field can take part (w > ACTIVE_W), 0 elsewhere: the
    # largest activation comes from the smallest q, and only its value matters beyond that.
    q_min, arg = np.inf, 0
    for k in range(n):
        q = 0.0
        for i in range(d):
            work[k, i] = x[i] - rf[k, lay[F_C] + i]  # dx
            work[k, d + i] = work[k, i] * rf[k, lay[F_M] + i * d + i]  # mdx
            q += work[k, d + i] * work[k, d + i]
        work[k, 2 * d] = np.exp(-0.5 * q) if q < INACTIVE_Q else 0.0
        if q < q_min:
            q_min, arg = q, k
    w_max = np.exp(-0.5 * q_min)
    if w_max == 0.0:  # every activation underflows: argmax picks the first (as numpy)
        arg = 0
    if w_max < fp.w_gen:
        rf = _add_rf(rf, n, x, arg, fp)
        work[n, :] = 0.0
        work[n, 2 * d] = 1.0
        n += 1
    z, s_all = np.zeros(d), np.zeros(d)
    ecv_all, e_all = np.zeros(d), np.zeros(d)
    st = lay[F_STATS]
    for k in range(n):
        w = work[k, 2 * d]
        if not w > ACTIVE_W:
            continue
        _update_rf(rf, k, x, y, w, work[k, 0:d], work[k, d:2 * d], fp, z, s_all, ecv_all,
                   e_all)
        # A projection is added where the last one still reduced the error enough.
        n_reg = int(rf[k, lay[F_NREG]])
        if fp.init_reg < d and n_reg < d:
            r = n_reg - 1
            o, o1 = st + r * 5, st + (r - 1) * 5
            mse_last = rf[k, o + S_MSE] / (rf[k, o + S_W] + _TINY)
            mse_prev = rf[k, o1 + S_MSE] / (rf[k, o1 + S_W] + _TINY)
            enough = (rf[k, o + S_N] / (rf[k, st + S_N] + _TINY) > 0.99
                      and rf[k, o + S_N] * (1.0 - rf[k, lay[F_LAM]]) > 0.5)
            if mse_last < fp.add_threshold * mse_prev and enough:
                rf[k, lay[F_NREG]] = n_reg + 1
    return rf, n


@njit(cache=True)
def fit_rows(rf: np.ndarray, n: int, X: np.ndarray, y: np.ndarray, order: np.ndarray,
             fp: FitParams) -> tuple[np.ndarray, int]:
    """Learn from normalised samples X[order], y[order] one at a time (``LWPR._learn`` for
    one output)."""
    work = np.zeros((max(8, 2 * n + 2), 2 * fp.d + 1))
    for i in order:
        if work.shape[0] < n + 2:
            work = np.zeros((2 * n + 2, 2 * fp.d + 1))
        rf, n = update(rf, n, X[i], y[i], fp, work)
    return rf, n


def learn(model, X: np.ndarray, y: np.ndarray, order: np.ndarray) -> None:
    """``LWPRModel.update`` for the normalised samples X[order], y[order] in one compiled
    loop (a model that :func:`fit_supported`); the model's rows are replaced."""
    rows, n = fit_rows(np.ascontiguousarray(model.state), model.n_rf,
                       np.ascontiguousarray(X, dtype=float),
                       np.ascontiguousarray(y, dtype=float), np.asarray(order, dtype=np.int64),
                       fit_params(model))
    model._set_state(np.ascontiguousarray(rows[:n]))
