"""The primitive agent's per-step pieces and its practice learner's Q tables as scalar numba
code, for one lane at a time (the compiled practice loop, ``experiments.maze.practice_compiled``).

Each function is the twin of a numpy one, for one state instead of an array of them:

- :func:`online_contact`: ``learn.segmentation.OnlineContact`` (contact inferred from two
  observed states and the wall geometry, with per-wall hysteresis);
- :func:`corner_id`: ``learn.practice.corner_contact``;
- :func:`wall_normal`: ``experiments.maze.observe.wall_normals``;
- :func:`relative_cell`, :func:`q_value`, :func:`q_update`: ``learn.practice.QTables``;
- :func:`subgoal`: ``learn.memory.PrimitiveMemory.subgoal`` with the Q tables' scale factors.

``tests/test_agent_jit.py`` checks each against its twin. Walls are capsules (x0, y0, x1, y1,
radius) rows, as ``Board.capsules``; the learner sees only observed states and the geometry.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .direct_q_jit import QTable, grown, table_row
from .segmentation import ROLL_ACC_CM_S2

_EMPTY = -1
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


@njit(cache=True)
def corner_id(caps: np.ndarray, s: np.ndarray, radius: float, speed_cm_s: float,
              gap_cm: float, corner_dot: float, near: np.ndarray, nrm: np.ndarray) -> int:
    """``corner_contact`` for one state: the corner's id (two surfaces as one int) when the
    marble rests slower than ``speed_cm_s`` within ``gap_cm`` of two differently oriented
    walls, else -1. ``near`` (W,) int64 and ``nrm`` (W, 2): scratch."""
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
def table_find(t: QTable, key: int) -> int:
    """The key's row, or -1 if the key was never inserted (no insertion)."""
    cap = t.slots.shape[0]
    mask = cap - 1
    bits = np.uint64(64 - int(np.log2(cap)))
    h = np.int64((np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> bits)
    while True:
        k = t.slots[h, 0]
        if k == key:
            return t.slots[h, 1]
        if k == _EMPTY:
            return -1
        h = (h + 1) & mask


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
    """``learn.practice.scale_factor``: C / Q (version 1) or exp((C - Q) / b), clipped."""
    if qp.version == 1:
        return qp.C / qv
    return np.exp(min(max((qp.C - qv) / qp.b, -50.0), 50.0))


@njit(cache=True)
def q_update(t: QTable, has_cells: np.ndarray, q: np.ndarray, X: np.ndarray, idx: np.ndarray,
             weight: np.ndarray, reward: float, future: float, qp: QParams) -> QTable:
    """``QTables.update`` for one query: Q += weight (reward + discount future - Q) for the
    experiences idx (cells created on first update). Returns the (possibly grown) table."""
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
    return t


@njit(cache=True)
def q_value(t: QTable, has_cells: np.ndarray, q: np.ndarray, X: np.ndarray, idx: np.ndarray,
            weight: np.ndarray, qp: QParams) -> float:
    """``QTables.value``: the kernel-weighted average Q of the experiences selected at q."""
    acc = 0.0
    for j in range(idx.shape[0]):
        acc += weight[j] * q_at(t, has_cells, q, X, idx[j], qp)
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


@njit(cache=True)
def subgoal(mem: Memory, t: QTable, has_cells: np.ndarray, qp: QParams, scaled: bool,
            q: np.ndarray, d: np.ndarray, idx: np.ndarray, weight: np.ndarray,
            theta: np.ndarray) -> int:
    """Primitive type for query q (nearest experience under the reshaped distance) and the
    kernel-regression subgoal over the N nearest of that type: fills ``idx``, ``weight`` (N,)
    and ``theta`` (6,); returns the type. ``d`` (M,): scratch. With ``scaled`` the distances
    are multiplied by the Q tables' scale factors (practice)."""
    M = mem.X.shape[0]
    wqq = 0.0
    for j in range(6):
        wqq += mem.w[j] * q[j] * q[j]
    best, kind = np.inf, 0
    for i in range(M):
        cross = 0.0
        for j in range(6):
            cross += mem.w[j] * q[j] * mem.X[i, j]
        di = max(wqq - 2.0 * cross + mem.xwx[i], 0.0)
        if scaled:
            di *= scale_factor(q_at(t, has_cells, q, mem.X, i, qp), qp)
        d[i] = di
        if di < best:
            best, kind = di, mem.kinds[i]
    n = min(mem.n_neighbours, M)
    # The n nearest of the type, in order of distance (ties: lower index first).
    for j in range(n):
        idx[j], weight[j] = -1, np.inf
    for i in range(M):
        if mem.kinds[i] != kind:
            continue
        di = d[i]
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
