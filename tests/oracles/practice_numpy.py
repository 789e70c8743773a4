"""The practice learner in numpy, vectorised across lanes: the test oracle of the kernels in
``learn.maze.practice``, ``learn.maze.q_values`` and ``learn.maze.memory`` (Q tables, LWPR-encoded
Q, rewards, corner arrival)."""

from __future__ import annotations

import numpy as np

from learn.lwpr import ACTIVE_W, LWPR
from learn.maze.practice import PracticeParams, PrimitiveReward
from oracles.direct_q_numpy import SparseQTable

N_CELLS = 5


def reward_of(rw: PrimitiveReward, progress_cm: np.ndarray, duration_s: np.ndarray,
              no_progress: np.ndarray, timeout: np.ndarray, corner_first: np.ndarray,
              hole: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Reward per ended primitive (all arguments broadcast; flags are bool arrays)."""
    progress_cm = np.asarray(progress_cm)
    no_progress = np.asarray(no_progress) | (progress_cm <= rw.no_progress_cm)
    return (rw.per_cm * progress_cm + rw.per_second * np.asarray(duration_s)
            + rw.no_progress * no_progress + rw.timeout * timeout
            + rw.corner * corner_first + rw.hole * hole + rw.goal * goal)




def scale_factor(q: np.ndarray, p: PracticeParams) -> np.ndarray:
    """Distance multiplier for Q values: C / Q (version 1) or exp((C - Q) / b) (version 2)."""
    q = np.asarray(q, dtype=float)
    if p.version == 1:
        return p.C / q
    # Clipped so a very bad experience moves (e^50 times) away instead of overflowing to inf.
    return np.exp(np.clip((p.C - q) / p.b, -50.0, 50.0))


class RelativeCells:
    """The 5^6 cells of the query's state relative to an experience's start state."""

    def __init__(self, p: PracticeParams):
        self.edges = [np.asarray(e, dtype=float) for e in
                      (p.position_edges_cm,) * 2 + (p.velocity_edges_cm_s,) * 2
                      + (p.angle_edges_rad,) * 2]
        self.stride = N_CELLS ** np.arange(5, -1, -1)

    def index(self, rel: np.ndarray) -> np.ndarray:
        """Cell number in [0, 5^6) for relative states (..., 6); a value on an edge goes up."""
        rel = np.asarray(rel, dtype=float)
        cells = np.stack([np.searchsorted(e, rel[..., j], side="right")
                          for j, e in enumerate(self.edges)], axis=-1)
        return cells @ self.stride


class QTables:
    """Q(q, x_i) for every stored experience i, as sparse per-experience tables."""

    def __init__(self, experiences: np.ndarray, p: PracticeParams | None = None):
        self.p = p = p or PracticeParams()
        self.X = np.asarray(experiences, dtype=float)
        self.cells = RelativeCells(p)
        self.table = SparseQTable(1, p.C)

    def _keys(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        rel = Q[:, None, :] - self.X[idx] if Q.ndim == 2 and idx.ndim == 2 else Q - self.X[idx]
        return idx.astype(np.int64) * N_CELLS**6 + self.cells.index(rel)

    def values(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Q (k, n) of experiences idx (k, n) for queries Q (k, 6); C where never updated."""
        keys = self._keys(np.atleast_2d(Q), np.atleast_2d(idx))
        rows, _ = self.table._find(keys.ravel())
        vals = np.where(rows >= 0, self.table.values[np.maximum(rows, 0), 0], self.p.C)
        return vals.reshape(keys.shape)

    def scale(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """The memory's scale hook (see :meth:`learn.maze.memory.PrimitiveMemory.set_scale`)."""
        return scale_factor(self.values(Q, idx), self.p)

    def update(self, Q: np.ndarray, idx: np.ndarray, weight: np.ndarray, reward: np.ndarray,
               future: np.ndarray) -> None:
        """Eq. 5-6 for each query row: experiences idx (k, N) with normalised kernel weights
        (the learning rates), reward (k,) and next-state value future (k,) (0 for a hole)."""
        Q, idx, weight = np.atleast_2d(Q), np.atleast_2d(idx), np.atleast_2d(weight)
        keys = self._keys(Q, idx).ravel()
        rows = self.table.rows(keys)
        target = np.repeat(np.asarray(reward, float) + self.p.discount * np.asarray(future,
                                                                                   float),
                           idx.shape[1])
        w = weight.ravel()
        if len(np.unique(rows)) == len(rows):
            v = self.table.values[rows, 0]
            self.table.values[rows, 0] = v + w * (target - v)
            return
        # Two lanes updating one cell at once: one after the other, in row order (a vectorised
        # assignment would keep only the last of them).
        for row, wk, tk in zip(rows, w, target, strict=True):
            v = self.table.values[row, 0]
            self.table.values[row, 0] = v + wk * (tk - v)

    def value(self, Q: np.ndarray, idx: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """Kernel-weighted average Q over the experiences selected for each query (k,)."""
        return (np.atleast_2d(weight) * self.values(Q, idx)).sum(axis=1)


class QLwpr:
    """Q(q, x_i) as one LWPR model per stored experience over the relative state.

    Each model encodes Q - C (so a model, or a query, without nearby data gives Q = C) and is
    created at the experience's first update. Targets are the tables' update, eq. 5, applied
    to the model's current prediction.
    """

    def __init__(self, experiences: np.ndarray, p: PracticeParams | None = None,
                 seed: int = 0):
        self.p = p = p or PracticeParams()
        self.X = np.asarray(experiences, dtype=float)
        self.models: dict[int, LWPR] = {}
        self._make = lambda i: LWPR(**{**p.lwpr, "random_state": seed + i,
                                       "norm_in": np.asarray(p.lwpr_input_scale)})
        # Per model, the absolute-state box outside which none of its receptive fields is
        # active (LWPR then predicts 0, i.e. Q = C): queries skip models they lie outside of.
        self._ids = np.zeros(0, dtype=np.int64)
        self._lo = np.zeros((0, self.X.shape[1]))
        self._hi = np.zeros((0, self.X.shape[1]))

    @np.errstate(divide="ignore")
    def _refresh_box(self, e: int) -> None:
        """Recompute experience e's support box from its model's receptive fields."""
        model = self.models[e]
        norm = model.norm_in_
        lo, hi = [], []
        # w = exp(-0.5 dx^T D dx) > ACTIVE_W needs |dx_i| < r sqrt((D^-1)_ii).
        r2 = -2.0 * np.log(ACTIVE_W)
        for m in model.models_:
            if m.n_rf == 0:
                continue
            D = m.D
            if m.diag_only:
                inv_diag = 1.0 / np.diagonal(D, axis1=1, axis2=2)  # D_ii = 0: unbounded
            else:
                try:
                    inv_diag = np.diagonal(np.linalg.inv(D), axis1=1, axis2=2)
                except np.linalg.LinAlgError:
                    inv_diag = np.full(D.shape[:2], np.inf)
            half = np.sqrt(r2 * inv_diag)
            lo.append(((m.v.c - half) * norm).min(axis=0))
            hi.append(((m.v.c + half) * norm).max(axis=0))
        j = np.searchsorted(self._ids, e)
        if j == len(self._ids) or self._ids[j] != e:
            self._ids = np.insert(self._ids, j, e)
            self._lo = np.insert(self._lo, j, np.inf, axis=0)
            self._hi = np.insert(self._hi, j, -np.inf, axis=0)
        if lo:
            self._lo[j] = self.X[e] + np.min(lo, axis=0)
            self._hi[j] = self.X[e] + np.max(hi, axis=0)

    def values(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Q (k, n) of experiences idx (k, n) for queries Q (k, 6); C without nearby data."""
        Q, idx = np.atleast_2d(Q), np.atleast_2d(idx)
        out = np.full(idx.shape, self.p.C)
        if not len(self._ids):
            return out
        # (k, models): which models could be active at each query.
        inside = np.all((Q[:, None, :] >= self._lo[None]) & (Q[:, None, :] <= self._hi[None]),
                        axis=2)
        for j in np.flatnonzero(inside.any(axis=0)):
            e = int(self._ids[j])
            rows, cols = np.nonzero((idx == e) & inside[:, j:j + 1])
            if len(rows):
                y, _, _ = self.models[e].predict_unchecked(Q[rows] - self.X[e])
                out[rows, cols] = self.p.C + y
        return out

    def scale(self, Q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """The memory's scale hook (see :meth:`learn.maze.memory.PrimitiveMemory.set_scale`)."""
        return scale_factor(self.values(Q, idx), self.p)

    def update(self, Q: np.ndarray, idx: np.ndarray, weight: np.ndarray, reward: np.ndarray,
               future: np.ndarray) -> None:
        """As :meth:`QTables.update`: each model learns its updated value at the query (query
        rows one after the other, as the tables do)."""
        Q, idx, weight = np.atleast_2d(Q), np.atleast_2d(idx), np.atleast_2d(weight)
        target = np.broadcast_to(np.asarray(reward, float)
                                 + self.p.discount * np.asarray(future, float), len(Q))
        for r in range(len(Q)):
            v = self.values(Q[r:r + 1], idx[r:r + 1])[0]
            new = v + weight[r] * (target[r] - v)
            for c in np.flatnonzero(weight[r] > 0):
                e = int(idx[r, c])
                if e not in self.models:
                    self.models[e] = self._make(e)
                self.models[e].partial_fit((Q[r] - self.X[e])[None, :], [new[c] - self.p.C])
                self._refresh_box(e)

    def value(self, Q: np.ndarray, idx: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """Kernel-weighted average Q over the experiences selected for each query (k,)."""
        return (np.atleast_2d(weight) * self.values(Q, idx)).sum(axis=1)


def corner_contact(geometry, states: np.ndarray, p: PracticeParams,
                   marble_radius_cm: float) -> np.ndarray:
    """Per state: resting in a corner, i.e. slower than ``corner_speed_cm_s`` and within
    ``corner_gap_cm`` of two wall surfaces whose normals differ (dot below ``corner_dot``).
    Returns the corner's id (the two surfaces, as one int) or -1."""
    out = np.full(len(states), -1, dtype=np.int64)
    slow = np.flatnonzero(np.linalg.norm(states[:, 2:4], axis=1) < p.corner_speed_cm_s)
    if not len(slow):
        return out
    pos = states[slow, 0:2]
    dist, foot = geometry.wall_surfaces(pos)
    near = dist < marble_radius_cm + p.corner_gap_cm
    normal = pos[:, None, :] - foot
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    n_surf = dist.shape[1]
    for row in np.flatnonzero(near.sum(1) >= 2):
        walls = np.flatnonzero(near[row])
        dots = normal[row, walls] @ normal[row, walls].T
        a, b = np.unravel_index(np.argmin(dots), dots.shape)
        if dots[a, b] < p.corner_dot:
            lo, hi = sorted((walls[a], walls[b]))
            out[slow[row]] = lo * n_surf + hi
    return out


class PracticeLearner:
    """Learning from practice, vectorised across lanes (plugs into the agent as its
    :class:`learn.maze.execution.SelectionObserver`).

    Each lane's running primitive is remembered with the query and the experiences (and
    kernel weights) its subgoal came from. Its reward accumulates while it runs (progress
    along the path, duration); when the lane selects its next primitive the Q values of the
    experiences used are updated toward reward + discount x the next state's value. Terminal
    events (hole, no progress, goal, corner arrival) update with a future value of 0 and start
    a new chain. ``q`` is a :class:`QTables` or :class:`QLwpr`.
    """

    def __init__(self, q: QTables | QLwpr, reward: PrimitiveReward, n_lanes: int):
        self.q, self.reward = q, reward
        self.pending = np.zeros(n_lanes, dtype=bool)
        self.query = np.zeros((n_lanes, 6))
        self.idx: np.ndarray | None = None
        self.weight: np.ndarray | None = None
        self.progress_cm = np.zeros(n_lanes)
        self.duration_s = np.zeros(n_lanes)
        self.corners: list[set[int]] = [set() for _ in range(n_lanes)]
        self.in_corner = np.full(n_lanes, -1, dtype=np.int64)
        self.enabled = np.ones(n_lanes, dtype=bool)  # lanes that learn (idle lanes do not)
        self.n_updates = 0

    def new_game(self, lanes: np.ndarray) -> None:
        """Lanes start a new game: nothing pending, no corner visited."""
        for k in np.atleast_1d(lanes):
            self.corners[int(k)] = set()
        self.pending[lanes] = False
        self.in_corner[lanes] = -1

    def selected(self, lanes: np.ndarray, states: np.ndarray, neighbours,
                 timed_out: np.ndarray) -> None:
        """The agent chose new primitives: finish the lanes' previous ones, remember these."""
        on = self.enabled[lanes]
        lanes, states, timed_out = lanes[on], states[on], np.asarray(timed_out)[on]
        index, weight = neighbours.index[on], neighbours.weight[on]
        if self.idx is None:
            n = index.shape[1]
            self.idx = np.zeros((len(self.pending), n), dtype=np.int64)
            self.weight = np.zeros((len(self.pending), n))
        had = self.pending[lanes]
        if had.any():
            future = self.q.value(states[had], index[had], weight[had])
            self._update(lanes[had], future, timeout=timed_out[had])
        self.pending[lanes] = True
        self.query[lanes] = states
        self.idx[lanes] = index
        self.weight[lanes] = weight
        self.progress_cm[lanes] = 0.0
        self.duration_s[lanes] = 0.0

    def step(self, progress_cm: np.ndarray, dt: float) -> None:
        """One control step of every lane: accumulate the running primitives' reward terms."""
        self.progress_cm += progress_cm
        self.duration_s += dt

    def corner(self, corner_ids: np.ndarray) -> np.ndarray:
        """Per-lane corner ids this step (-1: not resting in a corner). Arrival in a corner
        ends the chain, with the corner reward on the game's first visit. Returns the lanes
        that arrived."""
        arrived = np.flatnonzero((corner_ids >= 0) & (corner_ids != self.in_corner))
        self.in_corner = corner_ids.copy()
        first = np.array([int(corner_ids[k]) not in self.corners[int(k)] for k in arrived],
                         dtype=bool)
        for k in arrived:
            self.corners[int(k)].add(int(corner_ids[k]))
        self.terminal(arrived, corner_first=first)
        return arrived

    def terminal(self, lanes: np.ndarray, *, hole: np.ndarray | bool = False,
                 no_progress: np.ndarray | bool = False, goal: np.ndarray | bool = False,
                 corner_first: np.ndarray | bool = False) -> None:
        """A terminal event ends the lanes' primitives (future value 0; a hole's Q is 0)."""
        lanes = np.atleast_1d(lanes)
        flags = [np.broadcast_to(np.asarray(f, dtype=bool), lanes.shape)
                 for f in (hole, no_progress, goal, corner_first)]
        keep = self.pending[lanes]
        if keep.any():
            self._update(lanes[keep], np.zeros(int(keep.sum())),
                         *(f[keep] for f in flags))
        self.pending[lanes] = False

    def _update(self, lanes: np.ndarray, future: np.ndarray, hole=False, no_progress=False,
                goal=False, corner_first=False, timeout=False) -> None:
        r = reward_of(self.reward, self.progress_cm[lanes], self.duration_s[lanes], no_progress,
                      timeout, corner_first, hole, goal)
        self.q.update(self.query[lanes], self.idx[lanes], self.weight[lanes], r, future)
        self.n_updates += len(lanes)
