"""DIRECT (paper A's direct state-to-action baseline): its constants, grid and demo actions.

Sutton & Barto sec. 6.5 Q-learning on a grid over the 6-D maze state: marble position in 1 cm
cells, velocity in 10 cm/s cells over +-50 cm/s, board angles in 0.01 rad cells over +-0.14 rad
(52,684,800 states, 9 actions: each board angle changes by -0.01, 0 or +0.01 rad per step).
Softmax action choice p(a) ~ exp((Q(a) - Q_init) / t), counter-based uniforms, one sparse table
per trial. The learner itself is written once, as numba kernels in ``learn.direct_q_jit``, which
both physics engines' loops call; its numpy reference is ``tests/oracles/direct_q_numpy.py``.

``SparseQTable`` (a vectorised sparse table) is no longer DIRECT's: ``learn.practice`` uses it.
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
    """Discretisation of (mx, my, vx, vy, bx, by) into one integer per state: the constants
    (``direct_q_jit.state_key`` maps a state to its index)."""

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
        self.inv_cell = 1.0 / self.cell
        self.top = self.n - 1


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
    """Q values for visited keys only: open addressing with linear probing.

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
