"""DIRECT's Q-learner for one trial as scalar numba code (the compiled engine of Fig 10).

The same learner as ``learn.direct_q`` (grid, softmax over Q - Q_init, counter-based uniforms,
one-step Q-learning), written per trial instead of vectorised across lanes, so that a whole
trial of 20,000 games runs inside one compiled loop (``experiments.maze.direct_q_compiled``).
``tests/test_direct_q_jit`` checks every function here against its numpy twin.

The sparse table is open addressing with linear probing over int64 state keys; ``QTable`` holds
its arrays and ``table_row`` returns a (possibly grown) table and the key's row.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .direct_q import DirectQParams, StateGrid, action_deltas

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_EMPTY = -1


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
    """One trial's sparse table: slot keys and rows (capacity, power of two), values (rows, 9)."""

    slot_key: np.ndarray
    slot_row: np.ndarray
    values: np.ndarray
    n_rows: np.ndarray  # (1,) int64, rows in use


def new_table(q_init: float, capacity: int = 1 << 16) -> QTable:
    """An empty table."""
    return QTable(np.full(capacity, _EMPTY, dtype=np.int64), np.full(capacity, -1, np.int64),
                  np.full((capacity // 2, 9), q_init), np.zeros(1, dtype=np.int64))


@njit(cache=True)
def state_key(s: np.ndarray, lr: Learner) -> int:
    """``StateGrid.index`` for one state (same operations, so the same cell at every edge)."""
    key = 0
    for j in range(6):
        c = int(np.floor((s[j] - lr.lo[j]) * lr.inv_cell[j] + 1e-9))
        c = min(max(c, 0), lr.top[j])
        key += c * lr.stride[j]
    return key


@njit(cache=True)
def _home(key: int, capacity: int) -> int:
    bits = np.uint64(64 - int(np.log2(capacity)))
    return np.int64((np.uint64(key) * _GOLDEN) >> bits)


@njit(cache=True)
def _grow(t: QTable, q_init: float) -> QTable:
    cap = t.slot_key.shape[0] * 2
    keys = np.full(cap, _EMPTY, dtype=np.int64)
    rows = np.full(cap, -1, dtype=np.int64)
    mask = cap - 1
    for s in range(t.slot_key.shape[0]):
        k = t.slot_key[s]
        if k != _EMPTY:
            h = _home(k, cap)
            while keys[h] != _EMPTY:
                h = (h + 1) & mask
            keys[h], rows[h] = k, t.slot_row[s]
    values = np.full((cap // 2, t.values.shape[1]), q_init)
    values[: t.n_rows[0]] = t.values[: t.n_rows[0]]
    return QTable(keys, rows, values, t.n_rows)


@njit(cache=True)
def table_row(t: QTable, key: int, q_init: float) -> tuple[QTable, int]:
    """The key's row, inserted at Q_init if new; the table may be replaced by a grown one."""
    cap = t.slot_key.shape[0]
    mask = cap - 1
    h = _home(key, cap)
    while True:
        k = t.slot_key[h]
        if k == key:
            return t, t.slot_row[h]
        if k == _EMPTY:
            break
        h = (h + 1) & mask
    if 2 * (t.n_rows[0] + 1) > cap:  # keep the load under one half
        t = _grow(t, q_init)
        mask = t.slot_key.shape[0] - 1
        h = _home(key, t.slot_key.shape[0])
        while t.slot_key[h] != _EMPTY:
            h = (h + 1) & mask
    row = t.n_rows[0]
    t.slot_key[h], t.slot_row[h] = key, row
    t.n_rows[0] = row + 1
    return t, row


@njit(cache=True)
def uniform(stream: np.uint64, counter: int) -> float:
    """``learn.direct_q.splitmix_uniform`` for one (stream, counter)."""
    z = stream + (np.uint64(counter) + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / (1 << 53))


@njit(cache=True)
def softmax_action(q: np.ndarray, u: float, q_init: float, temperature: float) -> int:
    """``learn.direct_q.softmax_choice`` for one row of Q values."""
    n = q.shape[0]
    zmax = -np.inf
    for a in range(n):
        zmax = max(zmax, (q[a] - q_init) / temperature)
    cum = np.empty(n)
    acc = 0.0
    for a in range(n):
        acc += np.exp((q[a] - q_init) / temperature - zmax)
        cum[a] = acc
    threshold = u * cum[n - 1]
    count = 0
    for a in range(n):
        if cum[a] < threshold:
            count += 1
    return min(count, n - 1)


@njit(cache=True)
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
