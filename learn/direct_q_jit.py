"""DIRECT's Q-learner for one trial, written once as numba kernels (paper A's Fig 10).

Both physics engines' trial loops call these: the compiled engine's fused numba loop
(``experiments.maze.direct_q_compiled``) and the pymunk engine's Python loop over lanes
(``experiments.maze.direct_q``). Per control step: ``act`` (softmax over Q - Q_init with a
counter-based uniform), the game step (the engine's), then ``learn_step`` (the paper's reward,
the terminal rule, the one-step Q update and the next state's row); ``replay`` runs the demo
updates before the first game. ``lanes_act`` / ``lanes_learn`` / ``lanes_rows`` apply them to
several trials' tables (a typed List, one per lane) in one call, because a call from Python
costs more than a lane's step. ``tests/oracles/direct_q_numpy.py`` is the brute-force numpy
reference the tests compare every kernel against.

The sparse table is open addressing with linear probing over int64 state keys; ``QTable`` holds
its arrays; ``table_row`` returns -1 when a new key needs a larger table (``grown``);
``visit`` does both.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numba.typed import List

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
from common.jit_copy import copy_rows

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
    return Learner(g.lo.copy(), g.inv_cell.copy(), g.top.copy(), g.stride.copy(),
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
    """The state's index on the ``StateGrid``. DIRECT's tilts are sums of 0.01 rad steps and
    sit exactly on cell edges; the tiny epsilon makes float noise in that sum fall on the same
    side every time."""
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
    copy_rows(values, t.values, t.n_rows[0])
    return QTable(slots, values, t.n_rows)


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
def uniform(stream: np.uint64, counter: int) -> float:
    """A uniform in [0, 1) from a trial's stream key and draw counter (splitmix64: stateless,
    so a trial's draws do not depend on which trials share its process)."""
    z = np.uint64(stream) + (np.uint64(counter) + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / (1 << 53))


@njit(cache=True, inline="always")
def softmax_action(values: np.ndarray, row: int, u: float, q_init: float, temperature: float,
                   cum: np.ndarray) -> int:
    """An action sampled with p(a) ~ exp((Q(a) - q_init) / temperature) from one row of Q values
    (cum: scratch, one per action; row and scratch are passed rather than sliced, as views cost
    reference counting)."""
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


@njit(cache=True, inline="always")
def visit(t: QTable, key: int, q_init: float) -> tuple[QTable, int]:
    """The key's table row, growing the table first when it must (rare)."""
    row = table_row(t, key)
    if row < 0:
        t = grown(t, q_init)
        row = table_row(t, key)
    return t, row


@njit(cache=True, inline="always")
def state_row(t: QTable, s: np.ndarray, lr: Learner) -> tuple[QTable, int]:
    """The row of state s (6,), created at Q_init when new."""
    return visit(t, state_key(s, lr), lr.q_init)


@njit(cache=True, inline="always")
def act(t: QTable, row: int, stream: np.uint64, draw: int, lr: Learner, cum: np.ndarray) -> int:
    """The softmax action in the state of *row*, from the trial's draw number *draw*."""
    return softmax_action(t.values, row, uniform(stream, draw), lr.q_init, lr.temperature, cum)


@njit(cache=True, inline="always")
def reward(progress_cm: float, fell: bool, done: bool, timed_out: bool) -> float:
    """The paper's reward of one step: 10 x cm along the path - 1, -1000 for a fall, 0 at the
    goal (a time-out is not the goal). A fall whose put-down lands in the goal is a fall: the
    rules end that game, but the marble fell (earning the goal's 0 made the holes near the goal
    the table's best moves)."""
    if fell:
        return -1000.0
    return 0.0 if done and not timed_out else 10.0 * progress_cm - 1.0


@njit(cache=True, inline="always")
def terminal(fell: bool, stalled: bool, done: bool, stall_terminal: bool,
             fall_terminal: bool) -> bool:
    """Whether the update must not bootstrap: at a game's end, after a fall with
    ``fall: terminal`` and after a stall with ``stall: terminal``. Otherwise a fall's or a
    stall's update bootstraps from the state the marble is put down in, further on."""
    return done or (fell and fall_terminal) or (stalled and stall_terminal)


@njit(cache=True, inline="always")
def learn_step(t: QTable, lr: Learner, row: int, a: int, state: np.ndarray, progress_cm: float,
               fell: bool, stalled: bool, done: bool, timed_out: bool, stall_terminal: bool,
               fall_terminal: bool) -> tuple[QTable, int]:
    """After action a in the state of *row*, the game step's outcome and the state it left:
    the Q update. Returns the table (grown if it had to) and the row of *state*."""
    t, nxt = state_row(t, state, lr)
    q_update(t.values, row, a, reward(progress_cm, fell, done, timed_out), nxt,
             terminal(fell, stalled, done, stall_terminal, fall_terminal), lr)
    return t, nxt


@njit(cache=True)
def replay(t: QTable, lr: Learner, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
           lengths: np.ndarray, passes: int) -> QTable:
    """Q updates along demo games as if played, ``passes`` times: states (k, L, 6), actions and
    rewards (k, L), lengths (k,) (``experiments.maze.direct_q_demos.padded_demos``); each
    game's last step ends it (terminal)."""
    for _ in range(passes):
        for k in range(lengths.shape[0]):
            m = lengths[k]
            for i in range(m):
                last = i == m - 1
                t, row = state_row(t, states[k, i], lr)
                t, nxt = state_row(t, states[k, i if last else i + 1], lr)
                q_update(t.values, row, actions[k, i], rewards[k, i], nxt, last, lr)
    return t


def lane_tables(tables: list[QTable]) -> List:
    """The tables as the typed List the ``lanes_*`` kernels take (built here, so the drivers
    need not import numba: a module importing numba is part of the compile cache's key)."""
    return List(tables)


@njit(cache=True)
def lanes_rows(tables: List, states: np.ndarray, lanes: np.ndarray, lr: Learner,
               rows: np.ndarray) -> None:
    """``state_row`` for each lane in *lanes*: tables[i] (grown in place in the list) and
    rows[i] from states[i]."""
    for i in lanes:
        tables[i], rows[i] = state_row(tables[i], states[i], lr)


@njit(cache=True)
def lanes_act(tables: List, rows: np.ndarray, streams: np.ndarray, draws: np.ndarray,
              lanes: np.ndarray, lr: Learner, a: np.ndarray) -> None:
    """``act`` for each lane in *lanes*, into a[i], counting its draw."""
    cum = np.empty(lr.rates.shape[0])
    for i in lanes:
        a[i] = act(tables[i], rows[i], streams[i], draws[i], lr, cum)
        draws[i] += 1


@njit(cache=True)
def lanes_learn(tables: List, lr: Learner, rows: np.ndarray, a: np.ndarray, states: np.ndarray,
                progress_cm: np.ndarray, fell: np.ndarray, stalled: np.ndarray,
                done: np.ndarray, timed_out: np.ndarray, lanes: np.ndarray,
                stall_terminal: bool, fall_terminal: bool) -> None:
    """``learn_step`` for each lane in *lanes* (one game step's outcome per lane); rows[i]
    becomes the row of states[i]."""
    for i in lanes:
        tables[i], rows[i] = learn_step(tables[i], lr, rows[i], a[i], states[i], progress_cm[i],
                                        fell[i], stalled[i], done[i], timed_out[i],
                                        stall_terminal, fall_terminal)
