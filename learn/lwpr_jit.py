"""LWPR's learning and prediction, written once as scalar numba kernels: the estimator
``learn.lwpr.LWPR`` learns and predicts through them (every option: full or diagonal metric, meta
learning, pruning, a fixed metric), and agents that run a whole trial in one compiled loop
(``learn.maze.agent``, ``experiments.maze.play``) call them directly.
``tests/oracles/lwpr_numpy.py`` holds a vectorised numpy version of the same steps, the tests'
oracle.

Every fitted ``learn.lwpr.LWPR`` is one ``LWPRModel`` per output, each a float array with one
row per receptive field and a fixed column layout (``learn.lwpr_layout``). :func:`fit_rows`
learns samples on such rows one at a time (:func:`update`, then pruning), :func:`predict_one`
predicts at one input. :func:`pack` stacks
the rows of many models into one array (``Packed``); :func:`predict` evaluates one of them at
one input, for diagonal metrics from compact copies of the fields (equal to
:func:`predict_one` to ~1e-12: the sums run in another order).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
from common.jit_copy import copy_rows

from .lwpr_layout import ACTIVE_W, TINY, Columns, columns, state_layout

# A field takes part (w = exp(-q / 2) > ACTIVE_W) only where q < ACTIVE_R2; above INACTIVE_Q
# it surely does not, whatever the rounding of exp.
ACTIVE_R2 = float(-2.0 * np.log(ACTIVE_W))
INACTIVE_Q = ACTIVE_R2 + 1e-6
S_SS, S_SR, S_MSE, S_W, S_N = range(5)  # the columns of a projection's ``stats``


class Packed(NamedTuple):
    """Receptive fields of several single-output models, stacked.

    Model m owns rows ``start[m]:start[m + 1]`` of ``rf``; its inputs are divided by
    ``norm_in[m]`` and its output multiplied by ``norm_out[m]``. ``layout`` holds the rows'
    columns; ``diag`` whether each model's metric is diagonal.
    """

    rf: np.ndarray  # (rows, fields)
    act: np.ndarray  # (rows, 2 d): each field's centre and metric diagonal, compact
    local: np.ndarray  # (rows, d + 2 + R (2 d + 1)): each field's local model, compact
    start: np.ndarray  # (models + 1,) int64
    norm_in: np.ndarray  # (models, d)
    norm_out: np.ndarray  # (models,)
    diag: np.ndarray  # (models,) bool
    layout: Columns
    n_in: int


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
            layout = columns(m.n_in) if layout is None else layout
            rows.append(m.state)
            start.append(start[-1] + m.n_rf)
            nin.append(est.norm_in_)
            nout.append(est.norm_out_[j])
            diag.append(m.diag_only)
    if layout is None:  # nothing fitted: an empty pack of the right shape
        layout = columns(n_in)
        width = state_layout(n_in)[-1][2]
    else:
        width = rows[0].shape[1]
    rf = np.concatenate(rows) if rows else np.zeros((0, width))
    d = n_in
    c, m = layout.c, layout.M
    act = np.concatenate([rf[:, c:c + d], rf[:, m:m + d * d:d + 1]], axis=1)
    return (Packed(rf=np.ascontiguousarray(rf), act=np.ascontiguousarray(act),
                   local=compact_local(rf, layout, d), start=np.array(start, dtype=np.int64),
                   norm_in=np.array(nin, dtype=float).reshape(-1, n_in),
                   norm_out=np.array(nout, dtype=float), diag=np.array(diag, dtype=np.bool_),
                   layout=layout, n_in=n_in),
            np.array(first, dtype=np.int64))


def local_width(d: int, n_proj: int) -> int:
    """Columns of a compact local model (:func:`write_local`) with room for n_proj projections."""
    return d + 2 + n_proj * (2 * d + 1)


def compact_local(rf: np.ndarray, layout: Columns, d: int) -> np.ndarray:
    """Each field's local model in the order :func:`local_prediction` reads it (see
    :func:`write_local`). Prediction reads ~40 contiguous numbers per field instead of four
    runs scattered over a 317-column row."""
    n_reg = rf[:, layout.n_reg]
    out = np.zeros((len(rf), local_width(d, max(int(n_reg.max()) if len(rf) else 0, 1))))
    for k in range(len(rf)):
        write_local(rf, k, layout, d, out, 0)
    return out


@njit(cache=True, inline="always")
def n_predict(rf: np.ndarray, k: int, lay: Columns, d: int) -> int:
    """The number of projections field k's prediction uses, -1 if it does not predict
    (``LWPRModel.n_predict``)."""
    st = lay.stats
    if not rf[k, lay.trust] > 0:
        return -1
    n_reg = int(rf[k, lay.n_reg])
    return n_reg if rf[k, st + (n_reg - 1) * 5 + S_N] > 2 * d else n_reg - 1


@njit(cache=True)
def write_local(rf: np.ndarray, k: int, lay: Columns, d: int, out: np.ndarray, o0: int
                ) -> None:
    """Field k's local model (d inputs) into row k of *out* from column o0 on: x0 (d), beta0,
    the number of projections R its prediction uses (:func:`n_predict`; -1: the field does
    not predict), then per projection u (d), beta, p (d) (the row must have room for them,
    :func:`local_width`)."""
    for i in range(d):
        out[k, o0 + i] = rf[k, lay.x0 + i]
    n_use = n_predict(rf, k, lay, d)
    out[k, o0 + d], out[k, o0 + d + 1] = rf[k, lay.beta0], n_use
    for r in range(n_use):
        o = o0 + d + 2 + r * (2 * d + 1)
        for i in range(d):
            out[k, o + i] = rf[k, lay.Un + r * d + i]
            out[k, o + d + 1 + i] = rf[k, lay.P + r * d + i]
        out[k, o + d] = rf[k, lay.beta + r]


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
def local_model_lev(rf: np.ndarray, k: int, lay: Columns, xn: np.ndarray, z: np.ndarray
                    ) -> tuple[float, float]:
    """Receptive field k's local linear (PLS) prediction at the normalised input xn, and its
    leverage ``sum_r s_r^2 / SS_r`` over the projections it predicts with (z: scratch of the
    same length; it may be xn itself, which is then overwritten)."""
    d = xn.shape[0]
    x0, b0 = lay.x0, lay.beta0
    un, beta, pp, st = lay.Un, lay.beta, lay.P, lay.stats
    for i in range(d):
        z[i] = xn[i] - rf[k, x0 + i]
    yk, lev = rf[k, b0], 0.0
    for r in range(n_predict(rf, k, lay, d)):
        s = 0.0
        for i in range(d):
            s += z[i] * rf[k, un + r * d + i]
        yk += s * rf[k, beta + r]
        lev += s * s / rf[k, st + r * 5 + S_SS]
        for i in range(d):
            z[i] -= s * rf[k, pp + r * d + i]
    return yk, lev


@njit(cache=True, inline="always")
def local_model(rf: np.ndarray, k: int, lay: Columns, xn: np.ndarray, z: np.ndarray
                ) -> float:
    """Receptive field k's local linear (PLS) prediction at the normalised input xn
    (:func:`local_model_lev` without the leverage)."""
    return local_model_lev(rf, k, lay, xn, z)[0]


@njit(cache=True, inline="always")
def activation_q(rf: np.ndarray, k: int, lay: Columns, diag: bool, xn: np.ndarray,
                 out: np.ndarray, row: int) -> float:
    """The exponent q of field k's activation w = exp(-q / 2) at the normalised input xn,
    q = |M (xn - c)|^2 (M upper triangular, or diagonal with *diag*); row ``row`` of out
    receives dx = xn - c (columns 0:d) and M dx (d:2 d). (A row index, not views: slices of
    the caller's scratch cost the update's loop a third of its speed.)"""
    d = xn.shape[0]
    c, mm = lay.c, lay.M
    q = 0.0
    for i in range(d):
        out[row, i] = xn[i] - rf[k, c + i]
        if diag:
            md = out[row, i] * rf[k, mm + i * d + i]
        else:
            md = 0.0
            for j in range(i, d):  # M is upper triangular
                md += rf[k, mm + i * d + j] * (xn[j] - rf[k, c + j])
        out[row, d + i] = md
        q += md * md
    return q


@njit(cache=True, error_model="numpy")
def predict_one(rf: np.ndarray, k0: int, k1: int, lay: Columns, diag: bool,
                xn: np.ndarray, z: np.ndarray, keep: np.ndarray) -> tuple[float, float, float]:
    """(y, largest activation, standard deviation) of the model whose receptive fields are
    rows k0:k1 of rf at the normalised input xn (``LWPR.predict_unchecked`` for one row and
    output, before the output's scaling); y = 0 and std = inf where no trusted field is
    active (w > ACTIVE_W). ``z``: scratch (1, 2 d); ``keep``: scratch (k1 - k0, 4).

    y is the activation-weighted mean of the local models; the bounds are the reference's: per
    field sigma^2 = MSE / (W - SSp) (1 + w sum_r s_r^2 / SS_r) of its last predicting
    projection, combined as sqrt(sum w (sigma^2 + (y_k - y)^2)) / sum w."""
    d = xn.shape[0]
    st = lay.stats
    w_max, sw, swy, n = 0.0, 0.0, 0.0, 0
    for k in range(k0, k1):
        w = np.exp(-0.5 * activation_q(rf, k, lay, diag, xn, z, 0))
        w_max = max(w_max, w)
        n_use = n_predict(rf, k, lay, d)
        if w <= ACTIVE_W or n_use < 0:  # inactive or not trusted yet
            continue
        yk, lev = local_model_lev(rf, k, lay, xn, z[0])
        sw += w
        swy += w * yk
        last = st + max(n_use - 1, 0) * 5
        keep[n, 0], keep[n, 1], keep[n, 2] = w, yk, lev
        keep[n, 3] = rf[k, last + S_MSE] / (rf[k, last + S_W] - rf[k, lay.SSp])
        n += 1
    if sw <= 0.0:
        return 0.0, w_max, np.inf
    y = swy / sw
    var = 0.0
    for j in range(n):
        w, yk = keep[j, 0], keep[j, 1]
        var += w * (keep[j, 3] * (1 + w * keep[j, 2]) + (yk - y) ** 2)
    return y, w_max, np.sqrt(abs(var)) / sw


@njit(cache=True)
def predict_table(rf: np.ndarray, lay: Columns, diag: bool, X: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`predict_one` for every row of the normalised inputs X (n, d) of the model whose
    fields are the rows of rf (``LWPRModel.predict``): (y, largest activation, std), each (n,)."""
    n, d = X.shape
    y, w_max, std = np.zeros(n), np.zeros(n), np.full(n, np.inf)
    z, keep = np.empty((1, 2 * d)), np.empty((rf.shape[0], 4))
    for i in range(n):
        # np.int64: a literal 0 would compile a second predict_one beside predict_rows' one.
        y[i], w_max[i], std[i] = predict_one(rf, np.int64(0), rf.shape[0], lay, diag, X[i], z,
                                             keep)
    return y, w_max, std


@njit(cache=True)
def predict_rows(rf: np.ndarray, k0: int, k1: int, lay: Columns, diag: bool,
                 norm_in: np.ndarray, x: np.ndarray, z: np.ndarray) -> tuple[float, float]:
    """(y, largest activation) of the model whose receptive fields are rows k0:k1 of rf, at
    input x (d,) before normalisation by norm_in (:func:`predict_one`); y is 0 where no
    trusted receptive field is active. ``lay``: the rows' columns; z: scratch (d,)."""
    d = x.shape[0]
    for i in range(d):
        z[i] = x[i] / norm_in[i]
    y, w_max, _ = predict_one(rf, k0, k1, lay, diag, z, np.empty((1, 2 * d)),
                              np.empty((k1 - k0, 4)))
    return y, w_max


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
        y, w = predict_rows(p.rf, p.start[m], p.start[m + 1], p.layout, p.diag[m],
                            p.norm_in[m], x, z)  # diag[m] (False), not a literal: one compile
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
    """An ``LWPRModel``'s learning constants (:func:`fit_params`)."""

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
    layout: Columns
    # Defaults: a diagonal metric, no meta learning, no pruning unless set.
    diag: bool = True
    meta: bool = False
    meta_rate: float = 250.0
    w_prune: float = 1.0


def compact_diagonal(model: Any) -> bool:
    """Whether the model's fields suit the compact diagonal paths (``Packed.act``,
    :func:`surely_inactive`, ``learn.maze.q_values``' Q models): a diagonal metric, and rows that
    never move (no pruning). ``model``: an ``LWPRModel`` or anything with its attributes."""
    return bool(model.diag_only and model.w_prune >= 1.0)



def fit_params(model: Any) -> FitParams:
    """An ``LWPRModel``'s constants for :func:`update`."""
    return FitParams(d=model.n_in, init_reg=model.init_reg, w_gen=model.w_gen,
                     penalty=model.penalty, update_D=model.update_D,
                     init_lambda=model.init_lambda, final_lambda=model.final_lambda,
                     tau_lambda=model.tau_lambda, add_threshold=model.add_threshold,
                     init_S2=model.init_S2, init_M=np.ascontiguousarray(model.init_M, dtype=float),
                     init_alpha=np.ascontiguousarray(model.init_alpha, dtype=float),
                     layout=columns(model.n_in), diag=bool(model.diag_only),
                     meta=bool(model.meta), meta_rate=float(model.meta_rate),
                     w_prune=float(model.w_prune))


@njit(cache=True, inline="always")
def free_end(diag: bool, i: int, d: int) -> int:
    """The free parameters of row i of M are the columns i:free_end: the upper triangle, or
    the diagonal."""
    return i + 1 if diag else d


@njit(cache=True, error_model="numpy")
def _add_rf(rf: np.ndarray, n: int, x: np.ndarray, y: float, template: int, fp: FitParams
            ) -> np.ndarray:
    """Append an empty receptive field centred at x as row n, growing the array when full;
    its metric and rates come from row ``template`` (-1: init_D's factor and init_alpha).

    As the reference: means at the sample (its first update overwrites them anyway, since W
    starts at ~0), projections and input reductions along the axes (they are used, before
    they are first updated, to compute the projected input); a copy also takes the
    template's number of projections, since the neighbour's adapted metric is a better guess
    than init_D."""
    if n == rf.shape[0]:
        bigger = np.zeros((max(8, 2 * n), rf.shape[1]))
        copy_rows(bigger, rf, n)
        rf = bigger
    lay, d = fp.layout, fp.d
    st = lay.stats
    rf[n, :] = 0.0
    for i in range(d):
        rf[n, lay.c + i] = x[i]
        rf[n, lay.x0 + i] = x[i]
        for j in range(d):
            if template < 0:
                rf[n, lay.M + i * d + j] = fp.init_M[i, j]
                rf[n, lay.alpha + i * d + j] = fp.init_alpha[i, j]
            else:
                rf[n, lay.M + i * d + j] = rf[template, lay.M + i * d + j]
                rf[n, lay.alpha + i * d + j] = rf[template, lay.alpha + i * d + j]
    rf[n, lay.beta0] = y
    # Meta learning adapts log rates, starting from the rates the field starts with.
    for i in range(d):
        for j in range(i, free_end(fp.diag, i, d)):
            o = i * d + j
            rf[n, lay.meta_b + o] = np.log(rf[n, lay.alpha + o] + 1e-10)
    for r in range(d):
        rf[n, lay.lam + r] = fp.init_lambda
        rf[n, st + r * 5 + S_SS] = fp.init_S2
        rf[n, st + r * 5 + S_W] = TINY
        rf[n, st + r * 5 + S_N] = TINY
        rf[n, lay.Un + r * d + r] = 1.0
        rf[n, lay.P + r * d + r] = 1.0
    rf[n, lay.n_reg] = fp.init_reg if template < 0 else rf[template, lay.n_reg]
    return rf


@njit(cache=True, error_model="numpy")
def _update_rf(rf: np.ndarray, k: int, x: np.ndarray, y: float, w: float, dx: np.ndarray,
               mdx: np.ndarray, fp: FitParams, tmp: np.ndarray) -> None:
    """Update receptive field k, activated w at x (dx = x - c, mdx = M dx), with (x, y):
    the reference's order and statistics (lwpr_aux_update_one; equations in ``learn.lwpr``'s
    module docstring). tmp: scratch of at least d (4 d + 5).

    Means ``x0' = (lam_1 W x0 + w x) / (lam_1 W + w)``, beta0' likewise; projected inputs
    s_r and leave-one-out errors ``e_cv,r = res - sum_{j<=r} beta_j s_j`` with the *old*
    projections and regressions (lwpr_aux_compute_projection_r); the sufficient statistics
    ``u_r <- (0.9 + 0.1 lam_r) u_r + w t_r z_r``, ``SS_r, SR_r, SZ_r, W_r``, ``beta_r =
    SR_r / SS_r``, ``p_r = SZ_r / SS_r``; the error e with the new projections (the last one
    only once it has learned from more than 2 d samples); the error sums MSE_r and sum_e2
    once ``n_1 (1 - lam_1) > 0.1``; the metric (:func:`_update_metric`); a projection added
    where the last one still helps (:func:`_maybe_add_projection`); then the counts and
    forgetting factors (so each step uses those from before this sample)."""
    lay, d = fp.layout, fp.d
    st, lm = lay.stats, lay.lam
    n_reg = int(rf[k, lay.n_reg])
    # scratch: xres (R d), s_old, e_cv, ytarget, s_new (R each), xmz / z (d), metric (3 d d)
    xres = tmp[0:d * d]
    s_old, e_cv = tmp[d * d:d * d + d], tmp[d * d + d:d * d + 2 * d]
    ytarget, s_new = tmp[d * d + 2 * d:d * d + 3 * d], tmp[d * d + 3 * d:d * d + 4 * d]
    z = tmp[d * d + 4 * d:d * d + 5 * d]
    # --- means
    lam0 = rf[k, lm]
    w_old = lam0 * rf[k, st + S_W]
    w_new = w_old + w
    for i in range(d):
        o = lay.x0 + i
        rf[k, o] = (w_old * rf[k, o] + w * x[i]) / w_new
    b0 = lay.beta0
    rf[k, b0] = (w_old * rf[k, b0] + w * y) / w_new
    ymz = y - rf[k, b0]
    # --- old projections and leave-one-out errors
    for i in range(d):
        z[i] = x[i] - rf[k, lay.x0 + i]
    cum = 0.0
    for r in range(n_reg):
        un, p = lay.Un + r * d, lay.P + r * d
        s = 0.0
        for i in range(d):
            xres[r * d + i] = z[i]
            s += rf[k, un + i] * z[i]
        for i in range(d):
            z[i] = z[i] - s * rf[k, p + i]
        s_old[r] = s
        cum += rf[k, lay.beta + r] * s
        e_cv[r] = ymz - cum
        ytarget[r] = ymz if r == 0 else e_cv[r - 1]
    # --- sufficient statistics
    ssp = 0.0
    for r in range(n_reg):
        lam = rf[k, lm + r]
        slow = 0.9 + 0.1 * lam  # the directions forget more slowly (reference)
        u, un, sz, p = lay.U + r * d, lay.Un + r * d, lay.SZ + r * d, lay.P + r * d
        wyt = w * ytarget[r]
        norm2 = 0.0
        for i in range(d):
            rf[k, u + i] = rf[k, u + i] * slow + wyt * xres[r * d + i]
            norm2 += rf[k, u + i] * rf[k, u + i]
        if norm2 > 1e-24:  # else the old direction stays (reference)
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
        rf[k, lay.beta + r] = rf[k, o + S_SR] / ss
        ssp += ws * ws / ss
    # SSp: forgetting sum of sum_r (w s_r)^2 / SS_r, for the confidence bounds.
    rf[k, lay.SSp] = rf[k, lm + n_reg - 1] * rf[k, lay.SSp] + ssp
    # --- new projections; the last one counts once trusted
    for i in range(d):
        z[i] = x[i] - rf[k, lay.x0 + i]
    last = n_reg - 1
    last_ok = rf[k, st + last * 5 + S_N] > 2 * d
    e = ymz
    for r in range(n_reg):
        un, p = lay.Un + r * d, lay.P + r * d
        s = 0.0
        for i in range(d):
            s += rf[k, un + i] * z[i]
        for i in range(d):
            z[i] = z[i] - s * rf[k, p + i]
        s_new[r] = s
        if r < last or last_ok:
            e -= rf[k, lay.beta + r] * s
    r_cv = last if last_ok else max(last - 1, 0)
    e_cv_r = e_cv[r_cv]
    # --- error sums, once the field has learned from 10% of its memory length (reference)
    if rf[k, st + S_N] * (1.0 - lam0) > 0.1:
        for r in range(n_reg):
            o = st + r * 5
            rf[k, o + S_MSE] = rf[k, lm + r] * rf[k, o + S_MSE] + w * (e_cv[r] * e_cv[r])
        rf[k, lay.sum_e2] = rf[k, lm + last] * rf[k, lay.sum_e2] + w * (e * e)
    if rf[k, st + S_N] > 2 * d:  # trusted for good
        rf[k, lay.trust] = 1.0
    # E: the leave-one-out error sum of the last trusted projection.
    E = rf[k, lay.E] = rf[k, st + r_cv * 5 + S_MSE]
    if fp.update_D and rf[k, st + S_N] * (1.0 - lam0) > 0.1:
        _update_metric(rf, k, w, dx, mdx, fp, s_new, e_cv_r, e, E, n_reg, lam0,
                       tmp[d * (d + 5):])
    if fp.init_reg < d and n_reg < d:
        n_reg = _maybe_add_projection(rf, k, n_reg, fp)
    # --- counts and forgetting factors of the projections in use (after an addition)
    for r in range(n_reg):
        o = st + r * 5
        lam = rf[k, lm + r]
        rf[k, o + S_N] = rf[k, o + S_N] * lam + 1.0
        rf[k, lm + r] = fp.tau_lambda * lam + fp.final_lambda * (1 - fp.tau_lambda)


@njit(cache=True, inline="always")
def _maybe_add_projection(rf: np.ndarray, k: int, n_reg: int, fp: FitParams) -> int:
    """Add a PLS projection to field k where the last one still reduced the error enough
    (lwpr_aux_check_add_projection): ``MSE_R / W_R < add_threshold MSE_{R-1} / W_{R-1}`` and
    the last one has seen enough data (``n_R > 0.99 n_1``, ``n_R (1 - lam_R) > 0.5``).
    Returns the number of projections."""
    lay = fp.layout
    st, lm = lay.stats, lay.lam
    r = n_reg - 1
    o, o1 = st + r * 5, st + (r - 1) * 5
    mse_last = rf[k, o + S_MSE] / rf[k, o + S_W] + 1e-10
    mse_prev = rf[k, o1 + S_MSE] / rf[k, o1 + S_W] + 1e-10
    enough = (rf[k, o + S_N] > 0.99 * rf[k, st + S_N]
              and rf[k, o + S_N] * (1.0 - rf[k, lm + r]) > 0.5)
    if mse_last < fp.add_threshold * mse_prev and enough:
        n_reg += 1
        rf[k, lay.n_reg] = n_reg
        rf[k, lay.SSp] = 0.0  # restarts with the new projection (reference)
    return n_reg


@njit(cache=True, error_model="numpy")
def _update_metric(rf: np.ndarray, k: int, w: float, dx: np.ndarray, mdx: np.ndarray,
                   fp: FitParams, s: np.ndarray, e_cv: float, e: float, E: float, n_reg: int,
                   lam0: float, tmp: np.ndarray) -> None:
    """Gradient step on field k's metric factor M (lwpr_aux_update_distance_metric), which has
    learned from enough data (``n_1 (1 - lam_1) > 0.1``).

    Gradient descent on the penalised leave-one-out cost ``J = 1/W sum_i w_i e_cv,i^2 +
    penalty/d sum_ij D_ij^2``; with ``P_r = s_r / SS_r`` over the projections with
    ``n_r (1 - lam_1) > 0.1`` and ``h = w sum_r s_r P_r``::

        dJ1/dw = (-E/W + e_cv^2 - sum_r (2 P_r e H_r + 2 P_r^2 R_r)) / W
        dw/dM  = -w (M dx) dx^T                    (only the free elements move)
        dJ2/dM = 4 penalty/d M D                   (4 M^3 elementwise for a diagonal M)
        M     <- M - alpha t (dJ1/dw dw/dM + w/W dJ2/dM)
        H_r   <- lam_r H_r + t w s_r e_cv / (1 - h)
        R_r   <- lam_r R_r + t w^2 s_r^2 e_cv^2 / (1 - h)

    with the transient multiplier ``t = min(1, (sum_e2 / E)^4)``, which damps steps while a
    newly added projection makes e_cv temporarily large. A step that would shrink an element
    by more than 10% of max|M| (widen the field) means the rate is too high for this field:
    the element does not move and its rate is halved (reference; narrowing steps are not
    limited). With ``fp.meta`` the rates adapt first (:func:`_meta_step`).

    ``s``: projected inputs with the updated projections; ``e_cv``: the leave-one-out error
    of the last trusted projection; ``e``: the error after the update; tmp: scratch (3 d d)."""
    lay, d, diag = fp.layout, fp.d, fp.diag
    st, mm = lay.stats, lay.M
    h, acc = 0.0, 0.0
    for r in range(n_reg):
        o = st + r * 5
        if rf[k, o + S_N] * (1.0 - lam0) > 0.1:
            ps = s[r] / rf[k, o + S_SS]
            h += ps * s[r]
            acc += 2 * ps * e * rf[k, lay.H + r] + 2 * ps * ps * rf[k, lay.Rs + r]
    h *= w
    W = rf[k, st + S_W]
    dj1dw = (-E / W + e_cv * e_cv - acc) / W
    trans = min(1.0, (rf[k, lay.sum_e2] / (E + 1e-10)) ** 4)
    w_w = w / W
    m_max = 0.0
    for i in range(d):
        for j in range(d):
            m_max = max(m_max, abs(rf[k, mm + i * d + j]))
    # dJ/dM of the free elements, from M before the step.
    djdm, dmat = tmp[:d * d], tmp[d * d:2 * d * d]
    if not diag:  # D = M^T M
        for a in range(d):
            for b in range(d):
                acc_d = 0.0
                for i in range(d):
                    acc_d += rf[k, mm + i * d + a] * rf[k, mm + i * d + b]
                dmat[a * d + b] = acc_d
    for i in range(d):
        for j in range(i, free_end(diag, i, d)):
            m = rf[k, mm + i * d + j]
            if diag:
                mdm = m ** 3
            else:
                mdm = 0.0
                for a in range(d):
                    mdm += rf[k, mm + i * d + a] * dmat[a * d + j]
            djdm[i * d + j] = (-w * mdx[i] * dx[j]) * dj1dw + w_w * ((4.0 * fp.penalty / d) * mdm)
    if fp.meta:
        _meta_step(rf, k, w, dx, mdx, fp, s, e_cv, e, E, n_reg, lam0, h, W, dj1dw, trans,
                   djdm, tmp[2 * d * d:3 * d * d])
    for i in range(d):
        for j in range(i, free_end(diag, i, d)):
            mi, ai = mm + i * d + j, lay.alpha + i * d + j
            delta = rf[k, ai] * (djdm[i * d + j] * trans)
            if delta > 0.1 * m_max:
                rf[k, ai] *= 0.5
            else:
                rf[k, mi] -= delta
    # H and R: forgetting sums, conditioned on enough data for the projection.
    c = trans / (1 - h)
    we = w * e_cv
    for r in range(n_reg):
        o = st + r * 5
        if rf[k, o + S_N] * (1.0 - lam0) > 0.1:
            lam = rf[k, lay.lam + r]
            rf[k, lay.H + r] = lam * rf[k, lay.H + r] + c * we * s[r]
            rf[k, lay.Rs + r] = lam * rf[k, lay.Rs + r] + c * (we * we) * (s[r] * s[r])


@njit(cache=True, error_model="numpy")
def _meta_step(rf: np.ndarray, k: int, w: float, dx: np.ndarray, mdx: np.ndarray,
               fp: FitParams, s: np.ndarray, e_cv: float, e: float, E: float, n_reg: int,
               lam0: float, h: float, W: float, dj1dw: float, trans: float, djdm: np.ndarray,
               ddjdm: np.ndarray) -> None:
    """Incremental delta-bar-delta (Sutton 1992) on b = log(alpha) with the second
    derivatives of J, as the reference (lwpr_aux_update_distance_metric with meta learning),
    for field k: ``b <- clip(b - clip(meta_rate t g h_m, +-0.1), +-10)``, ``alpha = exp b``,
    ``h_m <- h_m max(1 - alpha d2J/dM2 t, 0) - alpha t g`` with g = dJ/dM (``djdm``, before
    the transient multiplier t), per free element. Arguments as in :func:`_update_metric`
    (H before its update); ddjdm: scratch (d d)."""
    lay, d, diag = fp.layout, fp.d, fp.diag
    st, mm = lay.stats, lay.M
    # d2J1/dw2
    spse = 0.0
    for r in range(n_reg):
        o = st + r * 5
        if rf[k, o + S_N] * (1.0 - lam0) > 0.1:
            ps = s[r] / rf[k, o + S_SS]
            spse += s[r] * (e * ps)
    acc = 0.0
    for r in range(n_reg):
        o = st + r * 5
        if rf[k, o + S_N] * (1.0 - lam0) > 0.1:
            ps = s[r] / rf[k, o + S_SS]
            acc += 4.0 * ((e * ps) / W + ps * spse) * rf[k, lay.H + r]
    dd1 = (2.0 * (e * e * h / w - e_cv * e_cv / W) + E / W ** 2 + acc) / W
    pen = 4.0 * fp.penalty / d
    for n in range(d):
        row2 = 0.0  # sum_i M_ni^2
        for i in range(d):
            row2 += rf[k, mm + n * d + i] ** 2
        for m in range(n, free_end(diag, n, d)):
            col2 = 0.0  # D_mm = sum_i M_im^2
            for i in range(d):
                col2 += rf[k, mm + i * d + m] ** 2
            # d2w/dM2 from q = |M dx|^2: dq/dM_nm = 2 (M dx)_n dx_m, dw/dq = -w/2,
            # d2w/dq2 = w/4; d2J2/dM2 of penalty/d sum D_ij^2: 4 penalty/d (D_mm +
            # sum_i M_ni^2 + M_nm^2).
            dqdm = 2.0 * mdx[n] * dx[m]
            ddw = 0.25 * w * dqdm ** 2 - w * dx[m] ** 2
            ddj2 = pen * (col2 + row2 + rf[k, mm + n * d + m] ** 2)
            dwdm = -0.5 * w * dqdm
            ddjdm[n * d + m] = w / W * ddj2 + ddw * dj1dw + dwdm ** 2 * dd1
    for n in range(d):
        for m in range(n, free_end(diag, n, d)):
            o = n * d + m
            g = djdm[o]
            mh, mb, ai = lay.meta_h + o, lay.meta_b + o, lay.alpha + o
            aux = min(max(fp.meta_rate * trans * g * rf[k, mh], -0.1), 0.1)
            b = min(max(rf[k, mb] - aux, -10.0), 10.0)
            alpha = np.exp(b)
            keep = max(1.0 - alpha * ddjdm[o] * trans, 0.0)
            rf[k, mb] = b
            rf[k, ai] = alpha
            rf[k, mh] = rf[k, mh] * keep - alpha * trans * g


@njit(cache=True, error_model="numpy")
def _prune(rf: np.ndarray, n: int, work: np.ndarray, fp: FitParams) -> int:
    """If the two most active fields (activations in ``work[:, 2 d]``, from before the
    update) are both activated above w_prune, remove the one with the larger error E / W
    (ours; the reference compares traces of D). Returns the number of rows."""
    d = fp.d
    lay = fp.layout
    if n < 2:
        return n
    # The two largest activations (ties: the later row ranks higher, as a stable sort).
    a, b = -1, -1
    for k in range(n):
        w = work[k, 2 * d]
        if b < 0 or w >= work[b, 2 * d]:
            a, b = b, k
        elif a < 0 or w >= work[a, 2 * d]:
            a = k
    if not work[a, 2 * d] > fp.w_prune:
        return n
    st = lay.stats
    err_a = rf[a, lay.E] / (rf[a, st + S_W] + TINY)
    err_b = rf[b, lay.E] / (rf[b, st + S_W] + TINY)
    gone = a if err_a >= err_b else b
    for k in range(gone, n - 1):  # the rows after it move up
        for j in range(rf.shape[1]):
            rf[k, j] = rf[k + 1, j]
        for j in range(work.shape[1]):
            work[k, j] = work[k + 1, j]
    return n - 1


@njit(cache=True, error_model="numpy")
def update(rf: np.ndarray, n: int, x: np.ndarray, y: float, fp: FitParams, work: np.ndarray
           ) -> tuple[np.ndarray, int]:
    """Learn from one normalised sample (x, y) on rows rf[:n]: every field activated above
    ACTIVE_W learns (:func:`_update_rf`); when none is activated above w_gen, a field is added
    at x after the others learned (it does not learn from this sample; the very first sample
    only creates the first field), copying the metric, rates and number of projections of the
    most active field when that one is activated above w_gen / 10 and trusted. Returns the
    rows (reallocated when a field was added to a full array) and their number. ``work``:
    scratch of at least (n + 1, 2 d + 1); row k holds field k's dx, M dx and activation (0
    where it took no part) afterwards.

    Pruning (``w_prune < 1``) is :func:`fit_rows`' step after this one (:func:`_prune`), not
    part of it: an agent that keeps per-field rows beside these (``learn.maze.q_values``) needs
    rows that never move, and the update's loop runs ~10% faster without the call in it."""
    lay, d = fp.layout, fp.d
    if n == 0:  # the first sample only creates the first field
        # n (0) and np.int64(-1), not literals, so that one compiled _add_rf serves both calls.
        return _add_rf(rf, n, x, y, np.int64(-1), fp), 1
    # Activations; exp only where a field can take part (w > ACTIVE_W), 0 elsewhere: the
    # largest activation comes from the smallest q, and only its value matters beyond that.
    q_min, arg = np.inf, 0
    for k in range(n):
        q = activation_q(rf, k, lay, fp.diag, x, work, k)
        work[k, 2 * d] = np.exp(-0.5 * q) if q < INACTIVE_Q else 0.0
        if q < q_min:
            q_min, arg = q, k
    w_max = np.exp(-0.5 * q_min)
    if w_max == 0.0:  # every activation underflows: argmax picks the first (as numpy)
        arg = 0
    tmp = np.zeros(d * (4 * d + 5))
    for k in range(n):
        w = work[k, 2 * d]
        if w > ACTIVE_W:
            _update_rf(rf, k, x, y, w, work[k, 0:d], work[k, d:2 * d], fp, tmp)
    if w_max <= fp.w_gen:  # a new field, which does not learn from this sample
        near = w_max > 0.1 * fp.w_gen and rf[arg, lay.trust] > 0
        rf = _add_rf(rf, n, x, y, arg if near else -1, fp)
        work[n, :] = 0.0
        n += 1
    return rf, n


@njit(cache=True)
def fit_rows(rf: np.ndarray, n: int, X: np.ndarray, y: np.ndarray, order: np.ndarray,
             fp: FitParams) -> tuple[np.ndarray, int]:
    """Learn from normalised samples X[order], y[order] one at a time: :func:`update`, then,
    where no field was added, :func:`_prune` (``LWPRModel.update`` of the numpy oracle)."""
    work = np.zeros((max(8, 2 * n + 2), 2 * fp.d + 1))
    for i in order:
        if work.shape[0] < n + 2:
            work = np.zeros((2 * n + 2, 2 * fp.d + 1))
        added = n
        rf, n = update(rf, n, X[i], y[i], fp, work)
        if fp.w_prune < 1.0 and n == added:  # no field was added: maybe one goes
            n = _prune(rf, n, work, fp)
    return rf, n
