"""Brute-force numpy reference of DIRECT's learner (the vectorised learner the project had
before it was written once as kernels in ``learn.maze.direct_q``), with its lockstep driver.

Many independent trials learn at once as lanes: one ``SparseQTable`` shared by all trials of a
process, keyed by (trial slot, state), every step vectorised across lanes. The tests compare
each kernel, and whole trials, against it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.maze.config import DirectQConfig
from experiments.maze.direct_q import demo_picks, trial_streams
from experiments.maze.direct_q_demos import padded_demos
from experiments.paths import resolve_path
from learn.maze.direct_q import DirectQParams, StateGrid, action_deltas
from sim.maze.board import Board
from sim.maze.game import MazeGames, StepResult

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)



_EMPTY = np.int64(-1)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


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

def cells(grid: StateGrid, states: np.ndarray) -> np.ndarray:
    """Per-dimension cell indices (n, 6), clipped into the grid (the epsilon: tilts on edges)."""
    c = np.floor((states - grid.lo) * grid.inv_cell + 1e-9).astype(np.int64)
    return np.minimum(np.maximum(c, 0), grid.top)


def index(grid: StateGrid, states: np.ndarray) -> np.ndarray:
    """One int64 state index per row of states (n, 6)."""
    return cells(grid, states) @ grid.stride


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
    """The action probabilities softmax_choice samples from."""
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
        return self.table.rows(base + index(self.grid, states))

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

    def visited(self) -> np.ndarray:
        """Visited states per trial."""
        used = self.table.slot_key[self.table.slot_key >= 0]
        return np.bincount(used // self.grid.n_states, minlength=self.n_trials)


def replay_demos(q: DirectQ, games: MazeGames, demos: list[list[pd.DataFrame]],
                 passes: int) -> None:
    """Q updates along each trial's teacher games as if played, ``passes`` times; game k of
    every trial at once (so two updates of one trial never hit one entry at once)."""
    prepared = []
    for k in range(len(demos[0])):
        states, actions, rewards, lengths = padded_demos(
            games, q.p, [demos[t][k] for t in range(q.n_trials)])
        # valid[t, i]: step i is in trial t's game; the extra False column closes every game.
        valid = np.arange(states.shape[1] + 1)[None, :] < lengths[:, None]
        prepared.append((states, actions, rewards, valid))
    for _ in range(passes):
        for states, actions, rewards, valid in prepared:
            for i in range(states.shape[1]):
                lanes = np.flatnonzero(valid[:, i])
                if not len(lanes):
                    break
                last = ~valid[lanes, i + 1]
                rows = q.rows(states[lanes, i], lanes)
                nxt = q.rows(states[lanes, np.where(last, i, i + 1)], lanes)
                q.learn(rows, actions[lanes, i], rewards[lanes, i], nxt, last)


def rewards(res: StepResult) -> np.ndarray:
    """The paper's reward per lane: 10 x cm along the path - 1, -1000 for a fall, 0 at the goal."""
    reward = np.where(res.done & ~res.timed_out, 0.0, 10.0 * res.progress_cm - 1.0)
    return np.where(res.fell, -1000.0, reward)  # a fall put down in the goal is still a fall


def terminals(res: StepResult, stall_terminal: bool, fall_terminal: bool = True) -> np.ndarray:
    """Per lane: no bootstrap across a game's end, a fall's move or a stall's when they are
    ``terminal``."""
    return res.done | (res.fell & fall_terminal) | (res.stalled & stall_terminal)


def q_step(q: DirectQ, games: MazeGames, rows: np.ndarray, rates_of: np.ndarray,
           learning: np.ndarray, stall_terminal: bool = False, fall_terminal: bool = True
           ) -> tuple[np.ndarray, StepResult]:
    """One control step in every lane: softmax action, game step, the paper's reward (10 x cm
    along the path - 1, -1000 for a fall, 0 at the goal) and the Q update on the *learning*
    lanes. Returns the next states' rows and the step result (ended games not reset)."""
    a = q.act(rows)
    res = games.step(rates_of[a])
    reward, terminal = rewards(res), terminals(res, stall_terminal, fall_terminal)
    next_rows = rows.copy()  # rows for learning lanes only: a finished trial must not grow it
    next_rows[learning] = q.rows(games.state()[learning], learning)
    q.learn(rows[learning], a[learning], reward[learning], next_rows[learning],
            terminal[learning])
    return next_rows, res


def play_trials(cfg: DirectQConfig, variant: str, trials: list[int]
                ) -> tuple[pd.DataFrame, DirectQ]:
    """The trials in lockstep lanes until each has played cfg.n_games games: one row per game
    (method, trial, game, time_s, falls), and the learner."""
    board = Board.load(resolve_path(cfg.board))
    n = len(trials)
    games = MazeGames(board, n, cfg.physics, cfg.rules)
    streams, gens = trial_streams(cfg.seed, variant, trials)
    q = DirectQ(tuple(board.spec.size_cm), n, streams, cfg.learner)
    picks = demo_picks(cfg, variant, gens)
    if picks[0] is not None:
        replay_demos(q, games, picks, cfg.demo_passes)
    rates_of = q.deltas / games.dt
    played = np.zeros(n, dtype=np.int64)
    records: list[np.ndarray] = []
    rows = q.rows(games.state())
    active = np.ones(n, dtype=bool)
    while active.any():
        next_rows, res = q_step(q, games, rows, rates_of, np.flatnonzero(active),
                                cfg.stall == "terminal", cfg.fall == "terminal")
        ended = np.flatnonzero(res.done & active)
        if len(ended):
            records.append(np.stack([ended, played[ended], games.game_time_s[ended],
                                     games.falls[ended]], axis=1))
            played[ended] += 1
            active = played < cfg.n_games
            games.reset(ended)
            next_rows[ended] = q.rows(games.state()[ended], ended)
        rows = next_rows
    out = np.concatenate(records)
    df = pd.DataFrame({"method": variant, "trial": np.asarray(trials)[out[:, 0].astype(int)],
                       "game": out[:, 1].astype(int), "time_s": out[:, 2],
                       "falls": out[:, 3].astype(int)})
    return df.sort_values(["trial", "game"], kind="stable").reset_index(drop=True), q
