"""What the numpy LWPR (:mod:`learn.lwpr`) and its compiled kernels (:mod:`learn.lwpr_jit`)
share: the activation threshold, the division guard and the column layout of a receptive
field's row (``state_layout``; the kernels read it as ``Columns``). Apart from both so that
neither imports the other.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# RFs with an activation below this take no part in updates or predictions (as the
# reference does); it keeps the cost of far-away RFs out of the statistics.
ACTIVE_W = 0.001
# Guards against division by zero in fresh statistics.
TINY = 1e-10

Layout = list[tuple[str, int, int, tuple[int, ...]]]


def state_layout(d: int) -> Layout:
    """(name, first column, end column, shape) of every per-RF field of an ``LWPRModel`` with
    ``d`` inputs, in row order; the last end column is the row width."""
    r = d  # PLS projections: at most d are possible
    # Per-RF fields: centre c; M, the Cholesky factor of D; elementwise rates alpha
    # and, for meta learning, their logarithms meta_b and the traces meta_h;
    # forgetting factors lam (per projection); means x0, beta0; E, the leave-one-out
    # error sum of the last trusted projection, and sum_e2, the forgetting sum of w e^2;
    # n_reg, the number of projections in use. Per projection r: sufficient
    # statistics, beta_r, H_r, R_r, the direction u_r (raw and normalised), p_r, SZ_r.
    shapes: dict[str, tuple[int, ...]] = {
        "c": (d,), "M": (d, d), "alpha": (d, d), "meta_h": (d, d), "meta_b": (d, d),
        "lam": (r,), "x0": (d,), "beta0": (), "E": (), "sum_e2": (), "n_reg": (),
        "SSp": (), "trust": (),
        # Per projection: SS, SR, MSE, W (sum of weights), n_data, packed together
        # so one update touches all five at once.
        "stats": (r, 5), "beta": (r,), "H": (r,), "Rs": (r,),
        "U": (r, d), "Un": (r, d), "P": (r, d), "SZ": (r, d),
    }
    layout: Layout = []
    start = 0
    for name, shape in shapes.items():
        size = int(np.prod(shape))
        layout.append((name, start, start + size, shape))
        start += size
    return layout


class Columns(NamedTuple):
    """The first column of each per-RF field in an ``LWPRModel``'s rows (``columns``), named
    as in ``state_layout``, for the kernels."""

    c: int
    M: int
    alpha: int
    meta_h: int
    meta_b: int
    lam: int
    x0: int
    beta0: int
    E: int
    sum_e2: int
    n_reg: int
    SSp: int
    trust: int
    stats: int
    beta: int
    H: int
    Rs: int
    U: int
    Un: int
    P: int
    SZ: int


def columns(d: int) -> Columns:
    """``Columns`` of a model with ``d`` inputs."""
    return Columns(**{name: start for name, start, _, _ in state_layout(d)})
