"""DIRECT trials on the compiled engine: one trial's whole run (demo replay, then every game)
inside one numba loop. ``maze direct-q`` uses this when ``physics.engine`` is ``compiled``.

The loop is ``direct_q.q_step`` / ``play_trials`` / ``replay_demos`` written for one trial
(on the same physics they play the same games, up to last-bit differences of the progress
field's interpolation and of exp that could, rarely, flip one action draw):
softmax action, game step (``sim.maze.compiled.game_step``: the pymunk scene's physics and the
game rules), the paper's reward, the Q update. A trial depends only on its own seed, so it gives
the same games in any block, process or executor.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numba import njit

from experiments.maze.direct_q_demos import padded_demos
from learn.direct_q import DirectQParams
from learn.direct_q_jit import (
    Learner,
    QTable,
    grown,
    learner,
    new_table,
    q_update,
    softmax_action,
    state_key,
    table_row,
    uniform,
)
from sim.maze.compiled import (
    G_FALLS,
    G_PENALTY,
    G_T,
    GameArrays,
    game_arrays,
    game_step,
    new_game,
)
from sim.maze.game import MazeGames


@njit(inline="always")
def _row(t: QTable, key: int, q_init: float) -> tuple[QTable, int]:
    """The key's table row, growing the table first when it must (rare)."""
    row = table_row(t, key)
    if row < 0:
        t = grown(t, q_init)
        row = table_row(t, key)
    return t, row


@njit(cache=True)  # the cache is keyed by all the project's source (common.jit_cache)
def _replay(t: QTable, lr: Learner, states: np.ndarray, actions: np.ndarray,
            rewards: np.ndarray, lengths: np.ndarray, passes: int) -> QTable:
    """Q updates along the demo games as if played, ``passes`` times (see ``replay_demos``)."""
    for _ in range(passes):
        for k in range(lengths.shape[0]):
            m = lengths[k]
            for i in range(m):
                last = i == m - 1
                t, row = _row(t, state_key(states[k, i], lr), lr.q_init)
                t, nxt = _row(t, state_key(states[k, i if last else i + 1], lr), lr.q_init)
                q_update(t.values, row, actions[k, i], rewards[k, i], nxt, last, lr)
    return t


@njit(cache=True)  # (see _replay)
def _play(t: QTable, lr: Learner, ga: GameArrays, stream: np.uint64, n_games: int,
          stall_terminal: bool) -> tuple[QTable, np.ndarray, np.ndarray, int]:
    """Play and learn n_games games; per game: time (s, with penalties) and falls; and the
    number of control steps played."""
    times = np.empty(n_games)
    falls = np.empty(n_games, dtype=np.int64)
    n_w = ga.walls.shape[0]
    state, g = np.zeros(6), np.zeros(7)
    vbias, jacc = np.zeros(2), np.zeros((n_w, 2))
    age = np.full(n_w, 1 << 30, dtype=np.int64)
    work, iwork = np.empty((n_w, 6)), np.empty(n_w, dtype=np.int64)
    cum = np.empty(lr.rates.shape[0])
    draws = 0
    new_game(state, g, ga)
    t, row = _row(t, state_key(state, lr), lr.q_init)
    for game in range(n_games):
        while True:
            a = softmax_action(t.values, row, uniform(stream, draws), lr.q_init, lr.temperature,
                               cum)
            draws += 1
            progress, fell, stalled, done, timed_out = game_step(
                state, lr.rates[a, 0], lr.rates[a, 1], g, vbias, jacc, age, work, iwork, ga)
            reward = -1000.0 if fell else 10.0 * progress - 1.0
            if done and not timed_out:
                reward = 0.0
            # A fall teleports the marble: no bootstrapping across the move (stalls: config).
            t, nxt = _row(t, state_key(state, lr), lr.q_init)
            q_update(t.values, row, a, reward, nxt, done or fell or (stalled and stall_terminal),
                     lr)
            row = nxt
            if done:
                break
        times[game] = g[G_T] + g[G_PENALTY]
        falls[game] = int(g[G_FALLS])
        new_game(state, g, ga)
        t, row = _row(t, state_key(state, lr), lr.q_init)
    return t, times, falls, draws


def play_trial(games: MazeGames, p: DirectQParams, stream: np.uint64, n_games: int,
               demos: list[pd.DataFrame] | None, passes: int, stall_terminal: bool = False
               ) -> tuple[np.ndarray, np.ndarray, int, int, int]:
    """One trial: (time_s per game, falls per game, visited states, table bytes, steps).

    *games* (one lane) only supplies the board, its progress field, the rules and physics.
    """
    lr = learner(tuple(games.board.spec.size_cm), p, games.dt)
    t = new_table(p.q_init)
    if demos:
        t = _replay(t, lr, *padded_demos(games, p, demos), passes)
    t, times, falls, steps = _play(t, lr, game_arrays(games), np.uint64(stream), n_games,
                            stall_terminal)
    nbytes = t.slots.nbytes + t.values.nbytes
    return times, falls, int(t.n_rows[0]), nbytes, steps
