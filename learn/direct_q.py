"""Direct state-to-action tabular Q-learning (paper A's DIRECT baseline), vectorised across trials.

Sutton & Barto sec. 6.5 Q-learning on a grid over the 6-D maze state: marble position in 1 cm
cells, velocity in 10 cm/s cells over +-50 cm/s, board angles in 0.01 rad cells over +-0.14 rad
(52,684,800 states, 9 actions: each board angle changes by -0.01, 0 or +0.01 rad per step).
Softmax action choice p(a) ~ exp((Q(a) - Q_init) / t). The table is sparse: only visited states
hold values, in one open-addressing hash table shared by all trials of a process (keys are
(trial slot, state)), so many independent trials learn in lockstep with numpy, no Python loop
over trials.

Randomness: each trial has its own 64-bit stream key and step counter; uniforms come from a
counter-based hash (splitmix64), so a trial's draws do not depend on which other trials share
its process or in which order they run.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from common.params import Params

_EMPTY = np.int64(-1)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


class DirectQParams(Params):
    """The paper's constants for the DIRECT learner (paper A's direct mapping baseline)."""

    position_cell_cm: float = Field(1.0, gt=0)
    velocity_cell_cm_s: float = Field(10.0, gt=0)
    velocity_max_cm_s: float = Field(50.0, gt=0)
    angle_cell_rad: float = Field(0.01, gt=0)
    angle_max_rad: float = Field(0.14, gt=0)
    angle_step_rad: float = Field(0.01, gt=0)  # change of each board angle per action
    step_size: float = Field(0.2, gt=0, le=1)
    discount: float = Field(0.999, ge=0, le=1)
    q_init: float = -500.0
    temperature: float = Field(10.0, gt=0)


class StateGrid:
    """Discretisation of (mx, my, vx, vy, bx, by) into one integer per state."""

    def __init__(self, board_size_cm: tuple[float, float], p: DirectQParams):
        w, h = board_size_cm
        self.lo = np.array([0.0, 0.0, -p.velocity_max_cm_s, -p.velocity_max_cm_s,
                            -p.angle_max_rad, -p.angle_max_rad])
        self.cell = np.array([p.position_cell_cm, p.position_cell_cm, p.velocity_cell_cm_s,
                              p.velocity_cell_cm_s, p.angle_cell_rad, p.angle_cell_rad])
        self.n = np.array([np.ceil(w / p.position_cell_cm), np.ceil(h / p.position_cell_cm),
                           round(2 * p.velocity_max_cm_s / p.velocity_cell_cm_s),
                           round(2 * p.velocity_max_cm_s / p.velocity_cell_cm_s),
                           round(2 * p.angle_max_rad / p.angle_cell_rad),
                           round(2 * p.angle_max_rad / p.angle_cell_rad)], dtype=np.int64)
        self.n_states = int(np.prod(self.n))
        # Mixed-radix strides: index = sum_j cell_j * stride_j.
        self.stride = np.concatenate([np.cumprod(self.n[::-1])[::-1][1:], [1]]).astype(np.int64)
        self._inv_cell = 1.0 / self.cell
        self._top = self.n - 1

    def cells(self, states: np.ndarray) -> np.ndarray:
        """Per-dimension cell indices (n, 6), clipped into the grid.

        DIRECT's tilts are sums of 0.01 rad steps and sit exactly on cell edges; the tiny
        epsilon makes float noise in that sum fall on the same side every time.
        """
        c = np.floor((states - self.lo) * self._inv_cell + 1e-9).astype(np.int64)
        return np.minimum(np.maximum(c, 0), self._top)

    def index(self, states: np.ndarray) -> np.ndarray:
        """One int64 state index per row of states (n, 6)."""
        return self.cells(states) @ self.stride


def action_deltas(p: DirectQParams) -> np.ndarray:
    """(9, 2) board-angle changes per step of the 9 joint actions (row = 3 * ix + iy)."""
    steps = np.array([-1.0, 0.0, 1.0]) * p.angle_step_rad
    return np.stack(np.meshgrid(steps, steps, indexing="ij"), -1).reshape(9, 2)


def replay_actions(tilts_rad: np.ndarray, p: DirectQParams) -> np.ndarray:
    """The 9-action sequence that follows an observed tilt path (n + 1, 2), one action per step
    (teacher demos). A teacher turns the board by far less than one step per 60 Hz step, so
    mapping each step's change to the nearest action on its own rounds 96-98% of them to "no
    change" and a replay would teach "never tilt". Instead, per axis the board the actions would
    have turned is kept, and a step of
    ``angle_step_rad`` is taken whenever the observed tilt has moved a whole step away from it,
    so the replayed board stays within one step of the teacher's."""
    held = tilts_rad[0].astype(float).copy()
    k = np.ones((len(tilts_rad) - 1, 2), dtype=np.int64)  # 1: no change
    for i, tilt in enumerate(tilts_rad[1:]):
        for j in range(2):
            if tilt[j] - held[j] >= p.angle_step_rad:
                k[i, j], held[j] = 2, held[j] + p.angle_step_rad
            elif held[j] - tilt[j] >= p.angle_step_rad:
                k[i, j], held[j] = 0, held[j] - p.angle_step_rad
    return 3 * k[:, 0] + k[:, 1]


class SparseQTable:
    """Q values for visited (trial, state) keys only: open addressing with linear probing.

    ``rows(keys)`` returns each key's row in ``values`` (n_rows, n_actions), creating rows at
    Q_init for keys never seen. Vectorised: probing proceeds for all pending keys at once.
    """

    def __init__(self, n_actions: int, q_init: float, capacity: int = 1 << 16):
        self.n_actions, self.q_init = n_actions, q_init
        self._alloc(capacity)
        self.values = np.full((capacity // 2, n_actions), q_init, dtype=np.float64)
        self.n_rows = 0

    def _alloc(self, capacity: int) -> None:
        self.capacity = capacity
        self.bits = np.uint64(64 - int(np.log2(capacity)))
        self.slot_key = np.full(capacity, _EMPTY, dtype=np.int64)
        self.slot_row = np.full(capacity, -1, dtype=np.int64)

    def _home(self, keys: np.ndarray) -> np.ndarray:
        return ((keys.astype(np.uint64) * _GOLDEN) >> self.bits).astype(np.int64)

    def _find(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row of each key (-1 where absent) and the slot where probing stopped."""
        slots = self._home(keys)
        rows = np.full(len(keys), -1, dtype=np.int64)
        todo = np.arange(len(keys))
        mask = self.capacity - 1
        while len(todo):
            k = self.slot_key[slots[todo]]
            hit = k == keys[todo]
            rows[todo[hit]] = self.slot_row[slots[todo[hit]]]
            go_on = ~hit & (k != _EMPTY)
            todo = todo[go_on]
            slots[todo] = (slots[todo] + 1) & mask
        return rows, slots

    def rows(self, keys: np.ndarray) -> np.ndarray:
        """Rows of *keys* (int64, >= 0), inserting the missing ones."""
        rows, slots = self._find(keys)
        missing = rows < 0
        if missing.any():
            new_keys, inverse = np.unique(keys[missing], return_inverse=True)
            if 2 * (self.n_rows + len(new_keys)) > self.capacity:
                self._grow(self.n_rows + len(new_keys))
                return self.rows(keys)
            new_rows = self.n_rows + np.arange(len(new_keys))
            first = np.unique(inverse, return_index=True)[1]  # one probe start per new key
            self._claim(new_keys, new_rows, slots[missing][first])
            self.n_rows += len(new_keys)
            rows[missing] = new_rows[inverse]
        return rows

    def _claim(self, keys: np.ndarray, rows: np.ndarray, slots: np.ndarray) -> None:
        """Insert distinct new keys, starting to probe at *slots* (empty when found)."""
        mask = self.capacity - 1
        todo = np.arange(len(keys))
        while len(todo):
            s = slots[todo]
            free = self.slot_key[s] == _EMPTY
            cand, s_free = todo[free], s[free]
            self.slot_key[s_free] = keys[cand]  # among keys racing for one slot, one wins
            won = self.slot_key[s_free] == keys[cand]
            self.slot_row[s_free[won]] = rows[cand[won]]
            lost = np.concatenate([todo[~free], cand[~won]])
            slots[lost] = (slots[lost] + 1) & mask
            todo = lost

    def _grow(self, need_rows: int) -> None:
        capacity = self.capacity
        while 2 * need_rows > capacity:
            capacity *= 2
        used = self.slot_key != _EMPTY
        keys, rows = self.slot_key[used], self.slot_row[used]
        self._alloc(capacity)
        self._claim(keys, rows, self._home(keys))
        grown = np.full((capacity // 2, self.n_actions), self.q_init, dtype=np.float64)
        grown[: self.n_rows] = self.values[: self.n_rows]
        self.values = grown

    def keys_per_prefix(self, n_states: int, n_prefix: int) -> np.ndarray:
        """Visited states per trial slot (key // n_states)."""
        used = self.slot_key[self.slot_key != _EMPTY]
        return np.bincount(used // n_states, minlength=n_prefix)

    @property
    def nbytes(self) -> int:
        """Memory held by the table (slots plus allocated value rows)."""
        return self.slot_key.nbytes + self.slot_row.nbytes + self.values.nbytes


def splitmix_uniform(stream: np.ndarray, counter: np.ndarray) -> np.ndarray:
    """Uniforms in [0, 1) from per-trial stream keys and counters (counter-based, stateless)."""
    with np.errstate(over="ignore"):
        z = stream + (counter.astype(np.uint64) + np.uint64(1)) * _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def softmax_choice(q: np.ndarray, u: np.ndarray, q_init: float, temperature: float
                   ) -> np.ndarray:
    """Sample one action per row of q (n, A) with p ~ exp((q - q_init) / t), using uniforms u."""
    z = (q - q_init) / temperature
    p = np.exp(z - z.max(axis=1, keepdims=True))
    cum = np.cumsum(p, axis=1)
    return np.minimum((cum < (u * cum[:, -1])[:, None]).sum(axis=1), q.shape[1] - 1)


def softmax_probabilities(q: np.ndarray, q_init: float, temperature: float) -> np.ndarray:
    """The action probabilities softmax_choice samples from (for tests and analysis)."""
    z = (q - q_init) / temperature
    p = np.exp(z - z.max(axis=1, keepdims=True))
    return p / p.sum(axis=1, keepdims=True)


class DirectQ:
    """Q-learning for many independent trials at once (one trial per lane).

    Each trial t owns keys ``t * n_states + state``. ``act`` samples actions for the current
    states; ``learn`` applies the one-step update for the transitions just taken.
    """

    def __init__(self, board_size_cm: tuple[float, float], n_trials: int, streams: np.ndarray,
                 params: DirectQParams | None = None):
        self.p = p = params or DirectQParams()
        self.grid = StateGrid(board_size_cm, p)
        self.table = SparseQTable(9, p.q_init)
        self.deltas = action_deltas(p)
        self.n_trials = n_trials
        self.key_base = np.arange(n_trials, dtype=np.int64) * self.grid.n_states
        self.streams = np.asarray(streams, dtype=np.uint64)
        self.draws = np.zeros(n_trials, dtype=np.int64)

    def rows(self, states: np.ndarray, lanes: np.ndarray | None = None) -> np.ndarray:
        """Table rows of each lane's current state (created at Q_init when new)."""
        base = self.key_base if lanes is None else self.key_base[lanes]
        return self.table.rows(base + self.grid.index(states))

    def act(self, rows: np.ndarray) -> np.ndarray:
        """Softmax actions (n,) for lanes whose states have table rows *rows*."""
        u = splitmix_uniform(self.streams, self.draws)
        self.draws += 1
        return softmax_choice(self.table.values[rows], u, self.p.q_init, self.p.temperature)

    def learn(self, rows: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
              next_rows: np.ndarray, terminal: np.ndarray) -> None:
        """Q(s,a) += step * (r + discount * max_a' Q(s',a') - Q(s,a)); no bootstrap if terminal."""
        v = self.table.values
        future = np.where(terminal, 0.0, v[next_rows].max(axis=1))
        q = v[rows, actions]
        v[rows, actions] = q + self.p.step_size * (rewards + self.p.discount * future - q)
