"""Q values, the learning from practice's and DIRECT's: one sparse table, and Q over the state
relative to each stored experience as tables or as LWPR models (numba, one query at a time).

- The sparse table (:class:`QTable`): open addressing with linear probing over int64 keys, rows
  of values (DIRECT: a state's 9 actions; practice: one cell's Q); :func:`table_row` returns -1
  when a new key needs a larger table (:func:`grown`), :func:`visit` does both,
  :func:`table_find` looks up without inserting.
- Practice's Q tables (paper A, Sec. 3): per experience, 5 cells per dimension of the query's
  state relative to it (:func:`relative_cell`), Q = C where never updated (:func:`q_at`), the
  update of eqs. 5-6 (:func:`q_update`), and the distance multiplier (:func:`scale_factor`).
- Q as one LWPR model per experience (:class:`QModels`, :func:`lwpr_q_at`,
  :func:`lwpr_q_update`), so the discretisation is learned.
- Either: :func:`q_of` (one experience) and :func:`q_value` (the kernel-weighted Q).

Practice's Q travels as one :class:`QValues` (tables or models, and their constants) with a
:class:`QScratch`; the table is passed apart, as growing it replaces it. The numpy versions these
replaced are the oracles in ``tests/oracles/`` (``practice_numpy``, ``direct_q_numpy``), and
``tests/conformance/test_agent.py`` and ``tests/unit/test_direct_q.py`` check them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.typed import List

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
from common.jit_copy import copy_rows
from learn.lwpr import ACTIVE_W, LWPR
from learn.lwpr_jit import (
    ACTIVE_R2,
    FitParams,
    compact_diagonal,
    fit_params,
    local_prediction,
    local_width,
    n_predict,
    surely_inactive,
    update,
    write_local,
)
from learn.lwpr_layout import Columns

# --- the sparse table ---------------------------------------------------------------------------
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # Fibonacci hashing's multiplier
_EMPTY = -1
KEY_LIMIT = 2**31  # keys are stored as int32


class QTable(NamedTuple):
    """A sparse table (DIRECT: one per trial, keyed by state; practice: one, keyed by
    experience and relative cell): slots (capacity, 2) of key and row (capacity a power of two;
    key and row side by side in 32 bits each, so a probe touches one cache line and the slots
    stay small: the probes are cache misses once the table is large), values (rows, n_values).
    Keys must be below 2^31 (``KEY_LIMIT``; DIRECT's grid has 52,684,800 states)."""

    slots: np.ndarray
    values: np.ndarray
    n_rows: np.ndarray  # (1,) int64, rows in use


def new_table(q_init: float, capacity: int = 1 << 16, n_values: int = 9) -> QTable:
    """An empty table with n_values values per row (DIRECT: one per action; practice: one)."""
    return QTable(slots=np.full((capacity, 2), _EMPTY, dtype=np.int32),
                  values=np.full((capacity // 2, n_values), q_init),
                  n_rows=np.zeros(1, dtype=np.int64))


@njit(cache=True, inline="always")
def _home(key: int, capacity: int) -> int:
    bits = np.uint64(64 - int(np.log2(capacity)))
    return np.int64((np.uint64(key) * _GOLDEN) >> bits)


@njit(cache=True)
def grown(t: QTable, q_init: float) -> QTable:
    """A copy of the table with twice the slots (rows keep their numbers)."""
    cap = t.slots.shape[0] * 2
    slots = np.full((cap, 2), _EMPTY, dtype=np.int32)
    mask = cap - 1
    for s in range(t.slots.shape[0]):
        k = t.slots[s, 0]
        if k != _EMPTY:
            h = _home(k, cap)
            while slots[h, 0] != _EMPTY:
                h = (h + 1) & mask
            slots[h, 0], slots[h, 1] = k, t.slots[s, 1]
    values = np.full((cap // 2, t.values.shape[1]), q_init)
    copy_rows(values, t.values, t.n_rows[0])
    return QTable(slots=slots, values=values, n_rows=t.n_rows)


@njit(cache=True, inline="always")
def table_row(t: QTable, key: int) -> int:
    """The key's row, inserted (values at Q_init) if new; -1 if the key is new and inserting it
    would push the load over one half: then retry on ``grown(t)`` (growing only on a miss).
    Rows are numbered in insertion order."""
    cap = t.slots.shape[0]
    mask = cap - 1
    h = _home(key, cap)
    while True:
        k = t.slots[h, 0]
        if k == key:
            return t.slots[h, 1]
        if k == _EMPTY:
            break
        h = (h + 1) & mask
    if 2 * (t.n_rows[0] + 1) > cap:
        return -1
    row = t.n_rows[0]
    t.slots[h, 0], t.slots[h, 1] = key, row
    t.n_rows[0] = row + 1
    return row


@njit(cache=True, inline="always")
def table_find(t: QTable, key: int) -> int:
    """The key's row, or -1 if it was never inserted (a lookup that inserts nothing)."""
    mask = t.slots.shape[0] - 1
    h = _home(key, t.slots.shape[0])
    while True:
        k = t.slots[h, 0]
        if k == key:
            return t.slots[h, 1]
        if k == _EMPTY:
            return -1
        h = (h + 1) & mask


@njit(cache=True, inline="always")
def visit(t: QTable, key: int, q_init: float) -> tuple[QTable, int]:
    """The key's table row, growing the table first when it must (rare)."""
    row = table_row(t, key)
    if row < 0:
        t = grown(t, q_init)
        row = table_row(t, key)
    return t, row


# --- Q tables over the state relative to each experience ---------------------------------------
N_CELLS = 5
N_CELLS_6 = N_CELLS**6


class QParams(NamedTuple):
    """``PracticeParams`` for the compiled loop: scale version and constants, cell edges."""

    version: int
    C: float
    b: float
    discount: float
    edges: np.ndarray  # (6, 4) cell boundaries per relative-state dimension


@njit(cache=True, inline="always")
def relative_cell(q: np.ndarray, X: np.ndarray, i: int, edges: np.ndarray) -> int:
    """``RelativeCells.index`` of query q relative to experience i (a value on an edge goes
    up, as searchsorted side="right")."""
    cell = 0
    for j in range(6):
        rel = q[j] - X[i, j]
        c = 0
        for e in range(edges.shape[1]):
            if edges[j, e] <= rel:
                c += 1
        cell = cell * N_CELLS + c
    return cell


@njit(cache=True, inline="always")
def q_at(t: QTable, has_cells: np.ndarray, q: np.ndarray, X: np.ndarray, i: int,
         qp: QParams) -> float:
    """Q(q, x_i): C where the cell was never updated (``has_cells[i]``: whether experience i
    has any cell; one without needs no lookup)."""
    if not has_cells[i]:
        return qp.C
    row = table_find(t, i * N_CELLS_6 + relative_cell(q, X, i, qp.edges))
    return qp.C if row < 0 else t.values[row, 0]


@njit(cache=True, inline="always")
def scale_factor(qv: float, qp: QParams) -> float:
    """The distance multiplier of Q: C / Q (version 1) or exp((C - Q) / b), clipped (so a very
    bad experience moves e^50 times away instead of overflowing)."""
    if qp.version == 1:
        return qp.C / qv
    return np.exp(min(max((qp.C - qv) / qp.b, -50.0), 50.0))


@njit(cache=True)
def q_update(t: QTable, qv: QValues, q: np.ndarray, X: np.ndarray, idx: np.ndarray,
             weight: np.ndarray, reward: float, future: float) -> QTable:
    """``QTables.update`` for one query: Q += weight (reward + discount future - Q) for the
    experiences idx (cells created on first update). ``q_max[i]`` keeps the largest Q ever
    stored for experience i (C at first). Returns the (possibly grown) table."""
    has_cells, q_max, qp = qv.has_cells, qv.q_max, qv.qp
    target = reward + qp.discount * future
    for j in range(idx.shape[0]):
        i = idx[j]
        key = i * N_CELLS_6 + relative_cell(q, X, i, qp.edges)
        row = table_row(t, key)
        if row < 0:
            t = grown(t, qp.C)
            row = table_row(t, key)
        has_cells[i] = True
        v = t.values[row, 0]
        t.values[row, 0] = v + weight[j] * (target - v)
        q_max[i] = max(q_max[i], t.values[row, 0])
    return t


# --- Q as one LWPR model per experience ---------------------------------------------------------
# Columns of ``QModels.act`` after the 6 centres and 6 metric diagonals: the field's bound of
# its local model (``field_bound``), its box (normalised offsets times norm_in), and its local
# model, compact (``lwpr_jit.write_local``, room for all 6 projections).
A_BOUND = 12
A_LO, A_HI = 13, 19
A_LOCAL = 25
ACT_COLS = A_LOCAL + local_width(6, 6)


class QModels(NamedTuple):
    """``QLwpr``: per experience e an LWPR model of Q - C over the relative state, its
    receptive fields rows ``rf[e][:n_rf[e]]`` (no model while 0), and the absolute-state box
    ``lo[e]..hi[e]`` outside which none of them is active."""

    rf: List
    act: List  # per experience (fields, ACT_COLS): centres, metric diagonals, bound, box,
    # local model
    n_rf: np.ndarray  # (M,) int64
    y_max: np.ndarray  # (M,) an upper bound of each model's prediction
    lo: np.ndarray  # (M, 6)
    hi: np.ndarray  # (M, 6)
    fp: FitParams
    norm_in: np.ndarray  # (6,) ``PracticeParams.lwpr_input_scale``


def new_q_models(n_experiences: int, lwpr: dict, input_scale) -> QModels:
    """Empty models with ``QLwpr``'s LWPR settings (a diagonal fixed metric, no pruning)."""
    est = LWPR(**{**lwpr, "norm_in": np.asarray(input_scale, dtype=float)}).empty(6, 1)
    model = est.models_[0]
    if not compact_diagonal(model):
        raise ValueError("practice.q.lwpr: LWPR-encoded Q needs diag_only: true and "
                         "w_prune >= 1")
    width = model.state.shape[1]
    rf = List.empty_list(types.Array(types.float64, 2, "C"))
    act = List.empty_list(types.Array(types.float64, 2, "C"))
    for _ in range(n_experiences):
        rf.append(np.zeros((0, width)))
        act.append(np.zeros((0, ACT_COLS)))
    return QModels(rf=rf, act=act, n_rf=np.zeros(n_experiences, dtype=np.int64),
                   y_max=np.zeros(n_experiences), lo=np.full((n_experiences, 6), np.inf),
                   hi=np.full((n_experiences, 6), -np.inf), fp=fit_params(model),
                   norm_in=est.norm_in_.copy())


def no_q_models() -> QModels:
    """Models for no experience: what the kernels take where Q lives in tables, or nowhere
    (never read)."""
    return new_q_models(0, {}, np.ones(6))


class QValues(NamedTuple):
    """Q as practice holds it, for the lookups and updates: tables (``has_cells``,
    ``q_max``; the table is passed apart, as growing it replaces it) or, with ``lwpr``, the
    models ``qm``; ``qp`` the constants."""

    lwpr: bool
    has_cells: np.ndarray  # (M,) bool, experience has a table cell
    q_max: np.ndarray  # (M,) the largest Q its cells ever held
    qm: QModels
    qp: QParams


class QScratch(NamedTuple):
    """Scratch of the memory's query and the Q lookups (``new_scratch``)."""

    d: np.ndarray  # (3, M) distances
    x: np.ndarray  # (6,)
    z: np.ndarray  # (6,)
    v: np.ndarray  # (N,)


def new_scratch(n_experiences: int, n_neighbours: int) -> QScratch:
    """Scratch for a memory of n_experiences, n_neighbours per subgoal."""
    return QScratch(d=np.empty((3, n_experiences)), x=np.zeros(6), z=np.zeros(6),
                    v=np.zeros(n_neighbours))


@njit(cache=True)
def model_q(act: np.ndarray, n_rf: int, norm_in: np.ndarray, q: np.ndarray, X: np.ndarray,
            i: int, C: float, x: np.ndarray, z: np.ndarray) -> float:
    """C + experience i's model prediction at q - x_i from its fields' compact rows ``act``
    (n_rf of them; q inside the model's box). Arrays, not ``QModels``: a call with the tuple
    of typed Lists costs ~0.3 us of reference counting, many times the work when the query
    is far from the model. x, z: scratch (6,)."""
    for j in range(6):
        x[j] = (q[j] - X[i, j]) / norm_in[j]  # as LWPR normalises: (q - x_i) / norm_in
    # The fields' activations from the compact centres and diagonals, then the local models
    # of those that take part.
    sw, swy = 0.0, 0.0
    for k in range(n_rf):
        off, qk = surely_inactive(act, k, x)
        if off:
            continue
        w = np.exp(-0.5 * qk)
        if w <= ACTIVE_W or act[k, A_LOCAL + 7] < 0:  # inactive or not trusted (R < 0)
            continue
        sw += w
        swy += w * local_prediction(act, k, A_LOCAL, x, z)
    return C + (swy / sw if sw > 0.0 else 0.0)


@njit(cache=True, inline="always")
def in_box(lo: np.ndarray, hi: np.ndarray, i: int, q: np.ndarray) -> bool:
    """Whether q lies in experience i's box (outside it no field of its model is active)."""
    for j in range(6):
        if not (lo[i, j] <= q[j] <= hi[i, j]):
            return False
    return True


@njit(cache=True, inline="always")
def models_q(acts: List, n_rf: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             norm_in: np.ndarray, q: np.ndarray, X: np.ndarray, i: int, C: float,
             x: np.ndarray, z: np.ndarray) -> float:
    """``QLwpr.values`` for one query and experience from ``QModels``' arrays: C + the
    model's prediction at q - x_i (C without a model or outside its box)."""
    if n_rf[i] == 0 or not in_box(lo, hi, i, q):
        return C
    return model_q(acts[i], n_rf[i], norm_in, q, X, i, C, x, z)


@njit(cache=True)
def lwpr_q_at(qm: QModels, q: np.ndarray, X: np.ndarray, i: int, C: float, x: np.ndarray,
              z: np.ndarray) -> float:
    """:func:`models_q` from the models themselves. x, z: scratch (6,)."""
    return models_q(qm.act, qm.n_rf, qm.lo, qm.hi, qm.norm_in, q, X, i, C, x, z)


@njit(cache=True)
def field_bound(rf: np.ndarray, k: int, lay: Columns, r2: float, g: np.ndarray) -> float:
    """An upper bound of receptive field k's local model where it is active.

    Its prediction is linear in the (normalised) input, y_k = beta0 + g . (x - x0), and the
    field takes part only inside the ellipsoid (x - c)^T D (x - c) < r2, so
    y_k <= beta0 + g . (c - x0) + sqrt(r2 g^T D^-1 g). g comes from the PLS recursion run
    backwards; a small margin covers rounding; -inf for a field that does not predict yet
    (``lwpr_jit.n_predict``). ``g``: scratch (d,)."""
    d = g.shape[0]
    n_use = n_predict(rf, k, lay, d)
    if n_use < 0:  # the field does not predict yet
        return -np.inf
    g[:] = 0.0
    for r in range(n_use - 1, -1, -1):  # dy/dz_{r-1} from dy/dz_r
        un, p = lay.Un + r * d, lay.P + r * d
        pg = 0.0
        for i in range(d):
            pg += rf[k, p + i] * g[i]
        for i in range(d):
            g[i] += rf[k, un + i] * (rf[k, lay.beta + r] - pg)
    top, spread = rf[k, lay.beta0], 0.0
    for i in range(d):
        m = rf[k, lay.M + i * d + i]
        top += g[i] * (rf[k, lay.c + i] - rf[k, lay.x0 + i])
        spread += g[i] * g[i] / (m * m) if m != 0 else (np.inf if g[i] != 0 else 0.0)
    top += np.sqrt((r2 + 1e-6) * spread)
    return top + 1e-6 + 1e-9 * abs(top)


@njit(cache=True)
def lwpr_q_update(qv: QValues, q: np.ndarray, X: np.ndarray, idx: np.ndarray,
                  weight: np.ndarray, reward: float, future: float, sc: QScratch) -> None:
    """``QLwpr.update`` for one query: each experience with weight > 0 learns its updated
    value v + weight (reward + discount future - v) at q (its model created by the first),
    then its box is refreshed."""
    qm, qp, v, x, z = qv.qm, qv.qp, sc.v, sc.x, sc.z
    target = reward + qp.discount * future
    for j in range(idx.shape[0]):
        v[j] = lwpr_q_at(qm, q, X, idx[j], qp.C, x, z)
    fp, lay = qm.fp, qm.fp.layout
    d = x.shape[0]  # 6; not a literal, so write_local is compiled once
    for j in range(idx.shape[0]):
        if not weight[j] > 0:
            continue
        e = idx[j]
        for k in range(d):
            x[k] = (q[k] - X[e, k]) / qm.norm_in[k]
        n_old = qm.n_rf[e]
        work = np.zeros((n_old + 2, 2 * d + 1))  # update leaves each field's activation here
        rf, n = update(qm.rf[e], n_old, x, v[j] + weight[j] * (target - v[j]) - qp.C, fp,
                       work)
        qm.rf[e] = rf
        qm.n_rf[e] = n
        a = qm.act[e]
        if a.shape[0] < n:
            grown_act = np.zeros((rf.shape[0], ACT_COLS))
            copy_rows(grown_act, a, n_old)
            a = grown_act
            qm.act[e] = a
        y_max = 0.0  # no active field: y = 0
        qm.lo[e, :] = np.inf
        qm.hi[e, :] = -np.inf
        for r in range(n):
            if r >= n_old or work[r, 2 * d] > ACTIVE_W:  # only these fields changed
                for k in range(d):
                    a[r, k] = rf[r, lay.c + k]
                    m = a[r, d + k] = rf[r, lay.M + k * d + k]
                    # Its box: |dx_k| < sqrt(r2 / D_kk) around the centre.
                    half = np.sqrt(ACTIVE_R2 * (1.0 / (m * m))) if m != 0 else np.inf
                    a[r, A_LO + k] = (a[r, k] - half) * qm.norm_in[k]
                    a[r, A_HI + k] = (a[r, k] + half) * qm.norm_in[k]
                a[r, A_BOUND] = field_bound(rf, r, lay, ACTIVE_R2, z)
                write_local(rf, r, lay, d, a, np.int64(A_LOCAL))  # np.int64: not a literal
            y_max = max(y_max, a[r, A_BOUND])
            for k in range(d):
                qm.lo[e, k] = min(qm.lo[e, k], a[r, A_LO + k])
                qm.hi[e, k] = max(qm.hi[e, k], a[r, A_HI + k])
        qm.y_max[e] = y_max
        for k in range(d):  # relative to the experience -> absolute state
            qm.lo[e, k] += X[e, k]
            qm.hi[e, k] += X[e, k]


# --- either ---------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def q_of(t: QTable, qv: QValues, q: np.ndarray, X: np.ndarray, i: int, sc: QScratch) -> float:
    """Q(q, x_i) from the tables, or with ``qv.lwpr`` from the models."""
    if qv.lwpr:
        return lwpr_q_at(qv.qm, q, X, i, qv.qp.C, sc.x, sc.z)
    return q_at(t, qv.has_cells, q, X, i, qv.qp)


@njit(cache=True)
def q_value(t: QTable, qv: QValues, q: np.ndarray, X: np.ndarray, idx: np.ndarray,
            weight: np.ndarray, sc: QScratch) -> float:
    """``QTables.value`` / ``QLwpr.value``: the kernel-weighted average Q of the experiences
    selected at q."""
    acc = 0.0
    for j in range(idx.shape[0]):
        acc += weight[j] * q_of(t, qv, q, X, idx[j], sc)
    return acc
