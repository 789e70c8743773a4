"""LWPR prediction and learning as scalar numba code, for agents that run a whole trial in one
compiled loop (``experiments.maze.practice_compiled``) and for ``LWPR(compiled=True)``.

Every fitted ``learn.lwpr.LWPR`` is one ``LWPRModel`` per output, each a float array with one
row per receptive field and a fixed column layout. :func:`pack` stacks the rows of many models
into one array (``Packed``); :func:`predict` evaluates one of them at one input exactly as
``LWPRModel.predict`` does (tested equal to ~1e-12: the sums run in another order).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)

from .lwpr_layout import ACTIVE_W, TINY, state_layout

# A field takes part (w = exp(-q / 2) > ACTIVE_W) only where q < ACTIVE_R2; above INACTIVE_Q
# it surely does not, whatever the rounding of exp.
ACTIVE_R2 = float(-2.0 * np.log(ACTIVE_W))
INACTIVE_Q = ACTIVE_R2 + 1e-6
# Column offsets of the fields of an ``LWPRModel`` row (``offsets``), in this order.
FIELDS = ("c", "M", "alpha", "lam", "x0", "beta0", "E", "sum_e2", "n_reg", "stats", "beta",
          "H", "Rs", "U", "Un", "P", "SZ", "meta_b", "SSp", "trust")
(F_C, F_M, F_ALPHA, F_LAM, F_X0, F_BETA0, F_E, F_SUM_E2, F_NREG, F_STATS, F_BETA, F_H, F_RS,
 F_U, F_UN, F_P, F_SZ, F_META_B, F_SSP, F_TRUST) = range(len(FIELDS))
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


def offsets(n_in: int) -> np.ndarray:
    """Column offsets of ``FIELDS`` in the rows of an ``LWPRModel`` with *n_in* inputs (its
    rows are laid out by ``state_layout(n_in)``)."""
    where = {name: a for name, a, _, _ in state_layout(n_in)}
    return np.array([where[f] for f in FIELDS], dtype=np.int64)



def pack(estimators: Sequence[Any], n_in: int) -> tuple[Packed, np.ndarray]:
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
            layout = offsets(m.n_in) if layout is None else layout
            rows.append(m.state)
            start.append(start[-1] + m.n_rf)
            nin.append(est.norm_in_)
            nout.append(est.norm_out_[j])
            diag.append(m.diag_only)
    if layout is None:  # nothing fitted: an empty pack of the right shape
        layout = offsets(n_in)
        width = state_layout(n_in)[-1][2]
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


@njit(cache=True, inline="always")
def n_predict(rf: np.ndarray, k: int, lay: np.ndarray, d: int) -> int:
    """The number of projections field k's prediction uses, -1 if it does not predict
    (``LWPRModel.n_predict``)."""
    st = lay[F_STATS]
    if not rf[k, lay[F_TRUST]] > 0:
        return -1
    n_reg = int(rf[k, lay[F_NREG]])
    return n_reg if rf[k, st + (n_reg - 1) * 5 + S_N] > 2 * d else n_reg - 1


@njit(cache=True)
def write_local(rf: np.ndarray, k: int, lay: np.ndarray, d: int, out: np.ndarray, o0: int
                ) -> None:
    """Field k's local model (d inputs) into row k of *out* from column o0 on: x0 (d), beta0,
    the number of projections R its prediction uses (:func:`n_predict`; -1: the field does
    not predict), then per projection u (d), beta, p (d) (the row must have room for them,
    :func:`local_width`)."""
    for i in range(d):
        out[k, o0 + i] = rf[k, lay[F_X0] + i]
    n_use = n_predict(rf, k, lay, d)
    out[k, o0 + d], out[k, o0 + d + 1] = rf[k, lay[F_BETA0]], n_use
    for r in range(n_use):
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
    x0, b0 = lay[F_X0], lay[F_BETA0]
    un, beta, pp = lay[F_UN], lay[F_BETA], lay[F_P]
    for i in range(d):
        z[i] = xn[i] - rf[k, x0 + i]
    yk = rf[k, b0]
    for r in range(n_predict(rf, k, lay, d)):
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
    where no trusted receptive field is active. ``lay``: offsets of FIELDS; z: scratch (d,)."""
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
        if w <= ACTIVE_W or n_predict(rf, k, lay, d) < 0:  # inactive or not trusted yet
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
        if w <= ACTIVE_W or local[k, d + 1] < 0:  # inactive or not trusted yet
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
                     np.ascontiguousarray(model.init_alpha, dtype=float), offsets(model.n_in))


@njit(cache=True)
def _add_rf(rf: np.ndarray, n: int, x: np.ndarray, y: float, template: int, fp: FitParams
            ) -> np.ndarray:
    """Append an empty receptive field centred at x as row n (``LWPRModel._add_rf``), growing
    the array when full; its metric and rates come from row ``template`` (-1: the initial)."""
    if n == rf.shape[0]:
        bigger = np.zeros((max(8, 2 * n), rf.shape[1]))
        bigger[:n] = rf[:n]
        rf = bigger
    lay, d = fp.layout, fp.d
    st = lay[F_STATS]
    rf[n, :] = 0.0
    for i in range(d):
        rf[n, lay[F_C] + i] = x[i]
        rf[n, lay[F_X0] + i] = x[i]
        for j in range(d):
            if template < 0:
                rf[n, lay[F_M] + i * d + j] = fp.init_M[i, j]
                rf[n, lay[F_ALPHA] + i * d + j] = fp.init_alpha[i, j]
            else:
                rf[n, lay[F_M] + i * d + j] = rf[template, lay[F_M] + i * d + j]
                rf[n, lay[F_ALPHA] + i * d + j] = rf[template, lay[F_ALPHA] + i * d + j]
    rf[n, lay[F_BETA0]] = y
    for i in range(d):  # log rates (only meta learning uses them; the metric is diagonal)
        rf[n, lay[F_META_B] + i * d + i] = np.log(rf[n, lay[F_ALPHA] + i * d + i] + 1e-10)
    for r in range(d):
        rf[n, lay[F_LAM] + r] = fp.init_lambda
        rf[n, st + r * 5 + S_SS] = fp.init_S2
        rf[n, st + r * 5 + S_W] = TINY
        rf[n, st + r * 5 + S_N] = TINY
        rf[n, lay[F_UN] + r * d + r] = 1.0
        rf[n, lay[F_P] + r * d + r] = 1.0
    # A copy also takes the template's number of projections (as LWPRModel._add_rf).
    rf[n, lay[F_NREG]] = fp.init_reg if template < 0 else rf[template, lay[F_NREG]]
    return rf


@njit(cache=True)
def _update_rf(rf: np.ndarray, k: int, x: np.ndarray, y: float, w: float, dx: np.ndarray,
               mdx: np.ndarray, fp: FitParams, tmp: np.ndarray) -> None:
    """``LWPRModel._update_block`` (and ``_update_metric``, ``_maybe_add_projections``) for
    receptive field k (a diagonal metric). tmp: scratch of at least d (d + 5)."""
    lay, d = fp.layout, fp.d
    st, lm = lay[F_STATS], lay[F_LAM]
    n_reg = int(rf[k, lay[F_NREG]])
    # scratch: xres (R d), s_old, e_cv, ytarget, s_new (R each), xmz / z (d)
    xres = tmp[0:d * d]
    s_old, e_cv = tmp[d * d:d * d + d], tmp[d * d + d:d * d + 2 * d]
    ytarget, s_new = tmp[d * d + 2 * d:d * d + 3 * d], tmp[d * d + 3 * d:d * d + 4 * d]
    z = tmp[d * d + 4 * d:d * d + 5 * d]
    # --- means
    lam0 = rf[k, lm]
    w_old = lam0 * rf[k, st + S_W]
    w_new = w_old + w
    for i in range(d):
        o = lay[F_X0] + i
        rf[k, o] = (w_old * rf[k, o] + w * x[i]) / w_new
    b0 = lay[F_BETA0]
    rf[k, b0] = (w_old * rf[k, b0] + w * y) / w_new
    ymz = y - rf[k, b0]
    # --- old projections and leave-one-out errors
    for i in range(d):
        z[i] = x[i] - rf[k, lay[F_X0] + i]
    cum = 0.0
    for r in range(n_reg):
        un, p = lay[F_UN] + r * d, lay[F_P] + r * d
        s = 0.0
        for i in range(d):
            xres[r * d + i] = z[i]
            s += rf[k, un + i] * z[i]
        for i in range(d):
            z[i] = z[i] - s * rf[k, p + i]
        s_old[r] = s
        cum += rf[k, lay[F_BETA] + r] * s
        e_cv[r] = ymz - cum
        ytarget[r] = ymz if r == 0 else e_cv[r - 1]
    # --- sufficient statistics
    ssp = 0.0
    for r in range(n_reg):
        lam = rf[k, lm + r]
        slow = 0.9 + 0.1 * lam
        u, un, sz, p = lay[F_U] + r * d, lay[F_UN] + r * d, lay[F_SZ] + r * d, lay[F_P] + r * d
        wyt = w * ytarget[r]
        norm2 = 0.0
        for i in range(d):
            rf[k, u + i] = rf[k, u + i] * slow + wyt * xres[r * d + i]
            norm2 += rf[k, u + i] * rf[k, u + i]
        if norm2 > 1e-24:
            norm = np.sqrt(norm2)
            for i in range(d):
                rf[k, un + i] = rf[k, u + i] / norm
        ws = w * s_old[r]
        o = st + r * 5
        rf[k, o + S_SS] = lam * rf[k, o + S_SS] + ws * s_old[r]
        rf[k, o + S_SR] = lam * rf[k, o + S_SR] + ws * ytarget[r]
        rf[k, o + S_W] = lam * rf[k, o + S_W] + w
        ss = rf[k, o + S_SS]
        for i in range(d):
            rf[k, sz + i] = rf[k, sz + i] * lam + ws * xres[r * d + i]
            rf[k, p + i] = rf[k, sz + i] / ss
        rf[k, lay[F_BETA] + r] = rf[k, o + S_SR] / ss
        ssp += ws * ws / ss
    rf[k, lay[F_SSP]] = rf[k, lm + n_reg - 1] * rf[k, lay[F_SSP]] + ssp
    # --- new projections; the last one counts once trusted
    for i in range(d):
        z[i] = x[i] - rf[k, lay[F_X0] + i]
    last = n_reg - 1
    last_ok = rf[k, st + last * 5 + S_N] > 2 * d
    e = ymz
    for r in range(n_reg):
        un, p = lay[F_UN] + r * d, lay[F_P] + r * d
        s = 0.0
        for i in range(d):
            s += rf[k, un + i] * z[i]
        for i in range(d):
            z[i] = z[i] - s * rf[k, p + i]
        s_new[r] = s
        if r < last or last_ok:
            e -= rf[k, lay[F_BETA] + r] * s
    r_cv = last if last_ok else max(last - 1, 0)
    e_cv_r = e_cv[r_cv]
    # --- error sums
    if rf[k, st + S_N] * (1.0 - lam0) > 0.1:
        for r in range(n_reg):
            o = st + r * 5
            rf[k, o + S_MSE] = rf[k, lm + r] * rf[k, o + S_MSE] + w * (e_cv[r] * e_cv[r])
        rf[k, lay[F_SUM_E2]] = rf[k, lm + last] * rf[k, lay[F_SUM_E2]] + w * (e * e)
    if rf[k, st + S_N] > 2 * d:  # trusted for good
        rf[k, lay[F_TRUST]] = 1.0
    E = rf[k, lay[F_E]] = rf[k, st + r_cv * 5 + S_MSE]
    if fp.update_D and rf[k, st + S_N] * (1.0 - lam0) > 0.1:
        _update_metric(rf, k, w, dx, mdx, fp, s_new, e_cv_r, e, E, n_reg, lam0)
    # --- a projection is added where the last one still reduced the error enough
    if fp.init_reg < d and n_reg < d:
        r = n_reg - 1
        o, o1 = st + r * 5, st + (r - 1) * 5
        mse_last = rf[k, o + S_MSE] / rf[k, o + S_W] + 1e-10
        mse_prev = rf[k, o1 + S_MSE] / rf[k, o1 + S_W] + 1e-10
        enough = (rf[k, o + S_N] > 0.99 * rf[k, st + S_N]
                  and rf[k, o + S_N] * (1.0 - rf[k, lm + r]) > 0.5)
        if mse_last < fp.add_threshold * mse_prev and enough:
            n_reg += 1
            rf[k, lay[F_NREG]] = n_reg
            rf[k, lay[F_SSP]] = 0.0
    # --- counts and forgetting factors
    for r in range(n_reg):
        o = st + r * 5
        lam = rf[k, lm + r]
        rf[k, o + S_N] = rf[k, o + S_N] * lam + 1.0
        rf[k, lm + r] = fp.tau_lambda * lam + fp.final_lambda * (1 - fp.tau_lambda)


@njit(cache=True)
def _update_metric(rf: np.ndarray, k: int, w: float, dx: np.ndarray, mdx: np.ndarray,
                   fp: FitParams, s: np.ndarray, e_cv: float, e: float, E: float, n_reg: int,
                   lam0: float) -> None:
    """``LWPRModel._update_metric`` for receptive field k (a diagonal metric), which has
    learned from enough data (its first projection's derivatives are usable)."""
    lay, d = fp.layout, fp.d
    st = lay[F_STATS]
    h, acc = 0.0, 0.0
    for r in range(n_reg):
        o = st + r * 5
        if rf[k, o + S_N] * (1.0 - lam0) > 0.1:
            ps = s[r] / rf[k, o + S_SS]
            h += ps * s[r]
            acc += 2 * ps * e * rf[k, lay[F_H] + r] + 2 * ps * ps * rf[k, lay[F_RS] + r]
    h *= w
    W = rf[k, st + S_W]
    dj1dw = (-E / W + e_cv * e_cv - acc) / W
    trans = min(1.0, (rf[k, lay[F_SUM_E2]] / (E + 1e-10)) ** 4)
    w_w = w / W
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
        if delta > 0.1 * m_max:  # too large a widening step for this rate: halve it, skip
            rf[k, ai] *= 0.5
        else:
            rf[k, mi] = m - delta
    c = trans / (1 - h)
    we = w * e_cv
    for r in range(n_reg):
        o = st + r * 5
        if rf[k, o + S_N] * (1.0 - lam0) > 0.1:
            lam = rf[k, lay[F_LAM] + r]
            rf[k, lay[F_H] + r] = lam * rf[k, lay[F_H] + r] + c * we * s[r]
            rf[k, lay[F_RS] + r] = lam * rf[k, lay[F_RS] + r] + c * (we * we) * (s[r] * s[r])


@njit(cache=True)
def update(rf: np.ndarray, n: int, x: np.ndarray, y: float, fp: FitParams, work: np.ndarray
           ) -> tuple[np.ndarray, int]:
    """``LWPRModel.update`` for one normalised sample on rows rf[:n] (diagonal metric, no
    pruning). Returns the rows (reallocated when a field was added to a full array) and their
    number. ``work``: scratch of at least (n + 1, 2 d + 1); row k holds field k's dx, M dx and
    activation (0 where it took no part) afterwards."""
    lay, d = fp.layout, fp.d
    if n == 0:  # the first sample only creates the first field
        return _add_rf(rf, 0, x, y, -1, fp), 1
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
    tmp = np.zeros(d * (d + 5))
    for k in range(n):
        w = work[k, 2 * d]
        if w > ACTIVE_W:
            _update_rf(rf, k, x, y, w, work[k, 0:d], work[k, d:2 * d], fp, tmp)
    if w_max <= fp.w_gen:  # a new field, which does not learn from this sample
        near = w_max > 0.1 * fp.w_gen and rf[arg, lay[F_TRUST]] > 0
        rf = _add_rf(rf, n, x, y, arg if near else -1, fp)
        work[n, :] = 0.0
        n += 1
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
