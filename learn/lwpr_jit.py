"""LWPR prediction as scalar numba code, for agents that run a whole trial in one compiled loop
(``experiments.maze.practice_compiled``).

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

from .lwpr import ACTIVE_W, LWPR

# Column offsets of the fields prediction reads, in the order of ``LAYOUT_FIELDS``.
LAYOUT_FIELDS = ("c", "M", "x0", "beta0", "n_reg", "Un", "beta", "P")
L_C, L_M, L_X0, L_BETA0, L_NREG, L_UN, L_BETA, L_P = range(len(LAYOUT_FIELDS))


class Packed(NamedTuple):
    """Receptive fields of several single-output models, stacked.

    Model m owns rows ``start[m]:start[m + 1]`` of ``rf``; its inputs are divided by
    ``norm_in[m]`` and its output multiplied by ``norm_out[m]``. ``layout`` holds the column
    offsets of ``LAYOUT_FIELDS``; ``diag`` whether each model's metric is diagonal.
    """

    rf: np.ndarray  # (rows, fields)
    start: np.ndarray  # (models + 1,) int64
    norm_in: np.ndarray  # (models, d)
    norm_out: np.ndarray  # (models,)
    diag: np.ndarray  # (models,) bool
    layout: np.ndarray  # (len(LAYOUT_FIELDS),) int64
    n_in: int


def layout_of(model) -> np.ndarray:
    """Column offsets of the fields prediction needs, from an ``LWPRModel``'s layout."""
    where = {name: a for name, a, _, _ in model._layout}
    return np.array([where[f] for f in LAYOUT_FIELDS], dtype=np.int64)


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
    return (Packed(np.ascontiguousarray(rf), np.array(start, dtype=np.int64),
                   np.array(nin, dtype=float).reshape(-1, n_in), np.array(nout, dtype=float),
                   np.array(diag, dtype=np.bool_), layout, n_in),
            np.array(first, dtype=np.int64))


@njit(cache=True)
def predict(p: Packed, m: int, x: np.ndarray, z: np.ndarray) -> tuple[float, float]:
    """(y, largest activation) of model m at input x (d,), as ``LWPR.predict_unchecked`` for
    one output; y is 0 where no receptive field is active. ``z``: scratch of length d."""
    d = p.n_in
    rf, lay = p.rf, p.layout
    c, mm, x0, b0, nreg = lay[L_C], lay[L_M], lay[L_X0], lay[L_BETA0], lay[L_NREG]
    un, beta, pp = lay[L_UN], lay[L_BETA], lay[L_P]
    w_max, sw, swy = 0.0, 0.0, 0.0
    for k in range(p.start[m], p.start[m + 1]):
        q = 0.0
        for i in range(d):
            if p.diag[m]:
                md = (x[i] / p.norm_in[m, i] - rf[k, c + i]) * rf[k, mm + i * d + i]
            else:
                md = 0.0
                for j in range(i, d):  # M is upper triangular
                    md += rf[k, mm + i * d + j] * (x[j] / p.norm_in[m, j] - rf[k, c + j])
            q += md * md
        w = np.exp(-0.5 * q)
        w_max = max(w_max, w)
        if w <= ACTIVE_W:
            continue
        for i in range(d):
            z[i] = x[i] / p.norm_in[m, i] - rf[k, x0 + i]
        yk = rf[k, b0]
        for r in range(int(rf[k, nreg])):
            s = 0.0
            for i in range(d):
                s += z[i] * rf[k, un + r * d + i]
            yk += s * rf[k, beta + r]
            for i in range(d):
                z[i] -= s * rf[k, pp + r * d + i]
        sw += w
        swy += w * yk
    if sw <= 0.0:
        return 0.0, w_max
    return swy / sw * p.norm_out[m], w_max
