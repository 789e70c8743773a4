"""The primitive agent's and its practice learner's pieces as scalar numba code, for one lane
at a time; :mod:`learn.maze.agent` puts them together into one control step.

- :func:`online_contact`: contact inferred from two observed states and the wall geometry,
  with per-wall hysteresis (the online form of ``learn.maze.segmentation.infer_contact``);
- :func:`corner_id`: resting in a corner (the practice reward's arrival);
- :func:`wall_normal`: the unit vector toward the nearest wall (the wall hold);
- :func:`relative_cell`, :func:`q_at`, :func:`q_update`: Q tables over the query's state
  relative to each experience;
- :func:`lwpr_q_at`, :func:`lwpr_q_update`: Q as one LWPR model per experience (``QModels``);
- :func:`q_of`, :func:`q_value`: the Q of one experience, and the kernel-weighted Q, of either;
- :func:`subgoal`: the memory's selection and kernel-regression subgoal, distances reshaped by Q.

Q travels as one ``QValues`` (tables or models, and their constants) with a ``QScratch``.

The numpy versions they replaced are the oracles in ``tests/oracles/``;
``tests/conformance/test_agent.py`` checks each against its oracle. Walls are capsules
(x0, y0, x1, y1, radius) rows, as ``Board.capsules``; the learner sees only observed states and
the geometry.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.typed import List

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
from common.jit_copy import copy_rows
from learn.direct_q_jit import QTable, grown, table_find, table_row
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

from .segmentation import DEFAULT_PARAMS, ROLL_ACC_CM_S2, SegmentParams

N_CELLS = 5
N_CELLS_6 = N_CELLS**6


# --- geometry and contact ---------------------------------------------------------------------
@njit(cache=True, inline="always")
def wall_surface(caps: np.ndarray, w: int, x: float, y: float) -> tuple[float, float, float]:
    """``Board.wall_surfaces`` for one point and one capsule: (signed distance to the
    surface, nearest surface point x, y)."""
    ax, ay, bx, by, r = caps[w, 0], caps[w, 1], caps[w, 2], caps[w, 3], caps[w, 4]
    abx, aby = bx - ax, by - ay
    t = ((x - ax) * abx + (y - ay) * aby) / (abx * abx + aby * aby)
    t = min(max(t, 0.0), 1.0)
    fx, fy = ax + t * abx, ay + t * aby
    vx, vy = x - fx, y - fy
    dist = np.sqrt(vx * vx + vy * vy)
    inv = 1.0 / max(dist, 1e-12)
    return dist - r, fx - vx * inv * -r, fy - vy * inv * -r


class ContactParams(NamedTuple):
    """``SegmentParams``' contact constants, the marble radius and the control period."""

    near_tol_cm: float
    res_tol_cm_s2: float
    mu_rr: float
    sep_speed_cm_s: float
    jump_cm: float
    marble_radius_cm: float
    dt: float


def contact_params(marble_radius_cm: float, dt: float, sp: SegmentParams = DEFAULT_PARAMS
                   ) -> ContactParams:
    """Segmentation's contact constants (``sp``) for the online kernel."""
    return ContactParams(near_tol_cm=sp.near_tol_cm, res_tol_cm_s2=sp.res_tol_cm_s2,
                         mu_rr=sp.mu_rr, sep_speed_cm_s=sp.sep_speed_cm_s, jump_cm=sp.jump_cm,
                         marble_radius_cm=float(marble_radius_cm), dt=float(dt))


@njit(cache=True)
def online_contact(caps: np.ndarray, prev: np.ndarray, now: np.ndarray, walls: np.ndarray,
                   p: ContactParams) -> bool:
    """Contact during the step from state prev to state now; ``walls`` (W,) bool is the lane's
    per-wall contact state, updated in place (``OnlineContact.__call__``)."""
    ax = (now[2] - prev[2]) / p.dt
    ay = (now[3] - prev[3]) / p.dt
    mx = ROLL_ACC_CM_S2 * (np.sin(now[4]) - p.mu_rr * np.cos(now[4]) * np.sign(prev[2]))
    my = ROLL_ACC_CM_S2 * (np.sin(now[5]) - p.mu_rr * np.cos(now[5]) * np.sign(prev[3]))
    jx = now[0] - prev[0] - now[2] * p.dt
    jy = now[1] - prev[1] - now[3] * p.dt
    jump = np.sqrt(jx * jx + jy * jy) > p.jump_cm
    anyc = False
    for w in range(caps.shape[0]):
        d0, _, _ = wall_surface(caps, w, prev[0], prev[1])
        d1, fx, fy = wall_surface(caps, w, now[0], now[1])
        near = min(d0, d1) - p.marble_radius_cm < p.near_tol_cm
        nx, ny = fx - now[0], fy - now[1]
        inv = 1.0 / max(np.sqrt(nx * nx + ny * ny), 1e-12)
        nx, ny = nx * inv, ny * inv
        res_n = (ax - mx) * nx + (ay - my) * ny
        v_n = now[2] * nx + now[3] * ny
        evidence = near and res_n < -p.res_tol_cm_s2 and not jump
        keep = near and v_n > -p.sep_speed_cm_s and not jump
        walls[w] = evidence or (walls[w] and keep)
        anyc = anyc or walls[w]
    return anyc


class CornerArrival(NamedTuple):
    """When a resting marble has arrived in a corner (practice's corner reward)."""

    speed_cm_s: float  # slower than this
    gap_cm: float  # within this of two walls' surfaces
    dot: float  # whose inward normals' dot product is below this


@njit(cache=True)
def corner_id(caps: np.ndarray, s: np.ndarray, radius: float, ca: CornerArrival,
              near: np.ndarray, nrm: np.ndarray) -> int:
    """``corner_contact`` for one state: the corner's id (two surfaces as one int) when the
    marble has arrived in a corner by ``ca``, else -1. ``near`` (W,) int64 and ``nrm`` (W, 2):
    scratch."""
    speed_cm_s, gap_cm, corner_dot = ca.speed_cm_s, ca.gap_cm, ca.dot
    if np.sqrt(s[2] * s[2] + s[3] * s[3]) >= speed_cm_s:
        return -1
    n_near = 0
    for w in range(caps.shape[0]):
        d, fx, fy = wall_surface(caps, w, s[0], s[1])
        if d < radius + gap_cm:
            vx, vy = s[0] - fx, s[1] - fy
            inv = 1.0 / max(np.sqrt(vx * vx + vy * vy), 1e-12)
            near[n_near] = w
            nrm[n_near, 0], nrm[n_near, 1] = vx * inv, vy * inv
            n_near += 1
    if n_near < 2:
        return -1
    best, ba, bb = np.inf, 0, 0
    for a in range(n_near):  # row-major first minimum, as np.argmin over the dot matrix
        for b in range(n_near):
            dot = nrm[a, 0] * nrm[b, 0] + nrm[a, 1] * nrm[b, 1]
            if dot < best:
                best, ba, bb = dot, a, b
    if best >= corner_dot:
        return -1
    lo, hi = min(near[ba], near[bb]), max(near[ba], near[bb])
    return lo * caps.shape[0] + hi


@njit(cache=True)
def wall_normal(caps: np.ndarray, x: float, y: float) -> tuple[float, float]:
    """Unit vector from (x, y) toward the nearest wall surface."""
    best, bx, by = np.inf, x, y
    for w in range(caps.shape[0]):
        d, fx, fy = wall_surface(caps, w, x, y)
        if d < best:
            best, bx, by = d, fx, fy
    vx, vy = bx - x, by - y
    inv = 1.0 / max(np.sqrt(vx * vx + vy * vy), 1e-12)
    return vx * inv, vy * inv


# --- Q tables over the state relative to each experience ---------------------------------------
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
    return QModels(rf, act, np.zeros(n_experiences, dtype=np.int64),
                   np.zeros(n_experiences),
                   np.full((n_experiences, 6), np.inf), np.full((n_experiences, 6), -np.inf),
                   fit_params(model), est.norm_in_.copy())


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


# --- memory: primitive selection and subgoal ----------------------------------------------------
class Memory(NamedTuple):
    """``PrimitiveMemory``'s fitted arrays."""

    X: np.ndarray  # (M, 6) start states
    w: np.ndarray  # (6,) distance weights in raw units (``WeightedDistance.w_``)
    xwx: np.ndarray  # (M,) sum_j w_j X_ij^2
    kinds: np.ndarray  # (M,) int64 primitive type index
    subgoals: np.ndarray  # (M, 6)
    n_neighbours: int
    kernel_width: float


@njit(cache=True, inline="always")
def _reshaped(lwpr: bool, t: QTable, has_cells: np.ndarray, acts: List, n_rf: np.ndarray,
              lo: np.ndarray, hi: np.ndarray, norm_in: np.ndarray, qp: QParams, q: np.ndarray,
              X: np.ndarray, i: int, di: float, x: np.ndarray, z: np.ndarray) -> float:
    """Distance di to experience i reshaped by its Q at q (``subgoal``'s one lookup)."""
    qv = models_q(acts, n_rf, lo, hi, norm_in, q, X, i, qp.C, x, z) if lwpr \
        else q_at(t, has_cells, q, X, i, qp)
    return di * scale_factor(qv, qp)


@njit(cache=True)
def subgoal(mem: Memory, t: QTable, qv: QValues, scaled: bool, q: np.ndarray, idx: np.ndarray,
            weight: np.ndarray, theta: np.ndarray, sc: QScratch) -> int:
    """Primitive type for query q (nearest experience under the reshaped distance) and the
    kernel-regression subgoal over the N nearest of that type: fills ``idx``, ``weight`` (N,)
    and ``theta`` (6,); returns the type. With ``scaled`` the distances are multiplied by the
    scale factors of Q from the tables or (``qv.lwpr``) the models.

    With scale version 2 only experiences that can matter are looked up: ``q_max[i]`` (tables)
    or C + ``qm.y_max[i]`` (models) bounds experience i's Q from above, so
    d_i * exp((C - bound) / b) bounds its reshaped distance from below, and one whose bound
    exceeds the best found so far is skipped (the same choice as looking all up, ties
    included). A query outside a model's box needs no bound: its Q is C."""
    M = mem.X.shape[0]
    lwpr, has_cells, q_max, qm, qp = qv.lwpr, qv.has_cells, qv.q_max, qv.qm, qv.qp
    d, x, z = sc.d, sc.x, sc.z
    prune = scaled and qp.version == 2
    # The models' arrays once, not per lookup (see ``model_q``).
    acts, n_rf, lo, hi = qm.act, qm.n_rf, qm.lo, qm.hi
    norm_in, y_max = qm.norm_in, qm.y_max
    s_c = scale_factor(qp.C, qp)  # the scale where nothing was learned
    wqq = 0.0
    for j in range(6):
        wqq += mem.w[j] * q[j] * q[j]
    for i in range(M):  # d[0]: the distance; d[1]: a lower bound of the reshaped one
        cross = 0.0
        for j in range(6):
            cross += mem.w[j] * q[j] * mem.X[i, j]
        di = max(wqq - 2.0 * cross + mem.xwx[i], 0.0)
        d[0, i] = di
        d[2, i] = np.nan  # the reshaped distance, once known
        if not scaled:
            d[1, i] = d[2, i] = di
        elif prune:
            if lwpr:
                known = n_rf[i] > 0 and in_box(lo, hi, i, q)
                top = qp.C + y_max[i]
            else:
                known, top = has_cells[i], q_max[i]
            d[1, i] = di * scale_factor(top, qp) if known else di * s_c
            if not known:
                d[2, i] = d[1, i]
        else:
            d[1, i] = d[2, i] = _reshaped(lwpr, t, has_cells, acts, n_rf, lo, hi, norm_in, qp,
                                          q, mem.X, i, di, x, z)
    best, arg = np.inf, 0
    for i in range(M):
        if d[1, i] > best:
            continue
        if np.isnan(d[2, i]):
            d[2, i] = _reshaped(lwpr, t, has_cells, acts, n_rf, lo, hi, norm_in, qp, q, mem.X,
                                i, d[0, i], x, z)
        if d[2, i] < best:
            best, arg = d[2, i], i
    kind = mem.kinds[arg]
    n = min(mem.n_neighbours, M)
    # The n nearest of the type, in order of distance (ties: lower index first).
    for j in range(n):
        idx[j], weight[j] = -1, np.inf
    for i in range(M):
        if mem.kinds[i] != kind or d[1, i] > weight[n - 1]:
            continue
        if np.isnan(d[2, i]):
            d[2, i] = _reshaped(lwpr, t, has_cells, acts, n_rf, lo, hi, norm_in, qp, q, mem.X,
                                i, d[0, i], x, z)
        di = d[2, i]
        if di < weight[n - 1]:
            j = n - 1
            while j > 0 and weight[j - 1] > di:
                weight[j], idx[j] = weight[j - 1], idx[j - 1]
                j -= 1
            weight[j], idx[j] = di, i
    total = 0.0
    for j in range(n):
        if idx[j] < 0:  # fewer experiences of the type than N: weight 0
            idx[j], weight[j] = idx[0], 0.0
        else:
            weight[j] = np.exp(-(weight[j] * weight[j]) / mem.kernel_width)
        total += weight[j]
    for j in range(n):
        weight[j] = weight[j] / total if total > 0 else (1.0 if j == 0 else 0.0)
    theta[:] = 0.0
    for j in range(n):
        for k in range(6):
            theta[k] += weight[j] * mem.subgoals[idx[j], k]
    return kind
