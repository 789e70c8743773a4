"""DIRECT's Q-learner for one trial as scalar numba code (the compiled engine of Fig 10).

The same learner as ``learn.direct_q`` (grid, softmax over Q - Q_init, counter-based uniforms,
one-step Q-learning), written per trial instead of vectorised across lanes, so that a whole
trial of 20,000 games runs inside one compiled loop (``experiments.maze.direct_q_compiled``).
``tests/conformance/test_compiled.py`` checks every function here against its numpy twin
(equal to the last bit, except that numba's exp and numpy's SIMD exp may differ by one ulp).

The sparse table is open addressing with linear probing over int64 state keys; ``QTable`` holds
its arrays; ``table_row`` returns -1 when a new key needs a larger table (``grown``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)

from .direct_q import DirectQParams, StateGrid, action_deltas

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_EMPTY = -1
KEY_LIMIT = 2**31  # state keys are stored as int32


class Learner(NamedTuple):
    """The learner's constants in arrays numba can take."""

    lo: np.ndarray  # (6,) lower grid edge per state dimension
    inv_cell: np.ndarray  # (6,)
    top: np.ndarray  # (6,) int64, last cell index
    stride: np.ndarray  # (6,) int64, mixed-radix strides
    rates: np.ndarray  # (9, 2) tilt rate of each action (rad/s)
    q_init: float
    temperature: float
    step_size: float
    discount: float


def learner(board_size_cm: tuple[float, float], p: DirectQParams, dt: float) -> Learner:
    """Pack ``DirectQParams`` (and the control period, for the action rates)."""
    g = StateGrid(board_size_cm, p)
    return Learner(g.lo.copy(), g._inv_cell.copy(), g._top.copy(), g.stride.copy(),
                   action_deltas(p) / dt, p.q_init, p.temperature, p.step_size, p.discount)


class QTable(NamedTuple):
    """One trial's sparse table: slots (capacity, 2) of key and row (capacity a power of two;
    key and row side by side in 32 bits each, so a probe touches one cache line and the slots
    stay small: the probes are cache misses once the table is large), values (rows, 9).
    Keys must be below 2^31 (``KEY_LIMIT``; the paper's grid has 52,684,800 states)."""

    slots: np.ndarray
    values: np.ndarray
    n_rows: np.ndarray  # (1,) int64, rows in use


def new_table(q_init: float, capacity: int = 1 << 16, n_values: int = 9) -> QTable:
    """An empty table with n_values values per row (DIRECT: one per action)."""
    return QTable(np.full((capacity, 2), _EMPTY, dtype=np.int32),
                  np.full((capacity // 2, n_values), q_init), np.zeros(1, dtype=np.int64))


@njit(cache=True, inline="always")
def state_key(s: np.ndarray, lr: Learner) -> int:
    """``StateGrid.index`` for one state (same operations, so the same cell at every edge)."""
    key = 0
    for j in range(6):
        c = int(np.floor((s[j] - lr.lo[j]) * lr.inv_cell[j] + 1e-9))
        c = min(max(c, 0), lr.top[j])
        key += c * lr.stride[j]
    return key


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
    values[: t.n_rows[0]] = t.values[: t.n_rows[0]]
    return QTable(slots, values, t.n_rows)


@njit(cache=True, inline="always")
def table_row(t: QTable, key: int) -> int:
    """The key's row, inserted (values at Q_init) if new; -1 if the key is new and inserting it
    would push the load over one half: then retry on ``grown(t)`` (as ``SparseQTable`` grows,
    only on a miss). Rows are numbered in insertion order."""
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
def uniform(stream: np.uint64, counter: int) -> float:
    """``learn.direct_q.splitmix_uniform`` for one (stream, counter)."""
    z = np.uint64(stream) + (np.uint64(counter) + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / (1 << 53))


@njit(cache=True, inline="always")
def softmax_action(values: np.ndarray, row: int, u: float, q_init: float, temperature: float,
                   cum: np.ndarray) -> int:
    """``learn.direct_q.softmax_choice`` for one row of Q values (cum: scratch, one per action;
    row and scratch are passed rather than sliced, as views cost reference counting)."""
    n = values.shape[1]
    zmax = -np.inf
    for a in range(n):
        zmax = max(zmax, (values[row, a] - q_init) / temperature)
    acc = 0.0
    for a in range(n):
        acc += np.exp((values[row, a] - q_init) / temperature - zmax)
        cum[a] = acc
    threshold = u * cum[n - 1]
    count = 0
    for a in range(n):
        if cum[a] < threshold:
            count += 1
    return min(count, n - 1)


@njit(cache=True, inline="always")
def q_update(values: np.ndarray, row: int, a: int, reward: float, next_row: int,
             terminal: bool, lr: Learner) -> None:
    """Q(s,a) += step * (r + discount * max_a' Q(s',a') - Q(s,a)); no bootstrap if terminal."""
    future = 0.0
    if not terminal:
        future = values[next_row, 0]
        for b in range(1, values.shape[1]):
            future = max(future, values[next_row, b])
    q = values[row, a]
    values[row, a] = q + lr.step_size * (reward + lr.discount * future - q)
