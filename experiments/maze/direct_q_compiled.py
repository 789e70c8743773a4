"""DIRECT trials on the compiled engine: one trial's whole run (every game after its demo
replay) inside one numba loop. ``maze direct-q`` uses this when ``physics.engine`` is
``compiled``.

Per control step the loop calls the learner's kernels (``learn.maze.direct_q``: ``act``, then
``learn_step``) around the compiled physics and game rules (``sim.maze.compiled.game_step``,
inlined):
the same kernels the pymunk engine's loop (``experiments.maze.direct_q.play_trials``) calls, so
the engine chooses the physics only. A trial depends only on its own seed, so it gives the
same games in any block, process or executor.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd
from numba import njit

from common.jit_borrow import borrowed_all
from experiments.maze.direct_q_demos import start_table
from learn.maze.direct_q import DirectQParams, Learner, act, learn_step, learner, state_row
from learn.maze.q_values import QTable
from sim.maze.compiled import (
    Contacts,
    GameArrays,
    game_arrays,
    lane_hole,
    lane_step,
    new_contacts,
    new_game,
    new_record,
)
from sim.maze.game import MazeGames
from sim.maze.kernels import GameRecord, rules_step

# The marble's step inlined into the loop (the same source as sim.maze.compiled.game_step:
# lane_step, the hole test, the rules): called, passing the board's and the contacts' arrays
# cost ~0.3 us of DIRECT's 1.3 us per step (bench.direct_q); the games are the same to the bit.
_lane_step = njit(inline="always")(lane_step.py_func)


@njit(inline="always")
def marble_step(state: np.ndarray, rate_x: float, rate_y: float, rec: GameRecord, cs: Contacts,
                ga: GameArrays) -> tuple[float, bool, bool, bool, bool]:
    """``sim.maze.compiled.game_step`` of lane 0, inlined into the caller."""
    x0, y0 = state[0], state[1]
    _lane_step(state, rate_x, rate_y, cs, 0, ga.physics)
    return rules_step(state, lane_hole(x0, y0, state, ga.physics), rec, 0, ga.rules)


@njit(cache=True)
def _games(t: QTable, lr: Learner, ga: GameArrays, cs: Contacts, rec: GameRecord,
           state: np.ndarray, cum: np.ndarray, stream: np.uint64, stall_terminal: bool,
           fall_terminal: bool, trace: np.ndarray, times: np.ndarray, falls: np.ndarray
           ) -> tuple[QTable, int]:
    """``_play``'s loop over len(times) games, on borrowed views of every array it is given
    (``common.jit_borrow.borrowed_all``; the arguments live for the whole call). The table grows
    rarely: ``learn_step`` then returns new, owned slots and values, kept in ``owner`` while
    the loop steps on their views; every table keeps the first one's row count (``grown``)."""
    # numba's reference counts of these arrays were ~40% of DIRECT's step: step on views
    lr, ga, cs, rec, state, cum = borrowed_all((lr, ga, cs, rec, state, cum))
    n_rows, owner = t.n_rows, t
    t = borrowed_all(owner)
    capacity = t.slots.shape[0]
    draws = 0
    new_game(state, rec, 0, ga.rules)
    t, row = state_row(t, state, lr)
    for game in range(times.shape[0]):
        while True:
            if t.slots.shape[0] != capacity:  # grown: keep the new table, step on views
                owner, capacity = t, t.slots.shape[0]
                t = borrowed_all(owner)
            a = act(t, row, stream, draws, lr, cum)
            if draws < trace.shape[0]:
                trace[draws] = a
            draws += 1
            progress, fell, stalled, done, timed_out = marble_step(
                state, lr.rates[a, 0], lr.rates[a, 1], rec, cs, ga)
            t, row = learn_step(t, lr, row, a, state, progress, fell, stalled, done, timed_out,
                                stall_terminal, fall_terminal)
            if done:
                break
        times[game] = rec.t_s[0] + rec.penalty_s[0]
        falls[game] = rec.falls[0]
        new_game(state, rec, 0, ga.rules)
        t, row = state_row(t, state, lr)
    if t.slots.shape[0] != capacity:
        owner = t
    return QTable(slots=owner.slots, values=owner.values, n_rows=n_rows), draws


@njit(cache=True)  # the cache is keyed by all the project's source (common.jit_cache)
def _play(t: QTable, lr: Learner, ga: GameArrays, stream: np.uint64, n_games: int,
          stall_terminal: bool, fall_terminal: bool, trace: np.ndarray
          ) -> tuple[QTable, np.ndarray, np.ndarray, int]:
    """Play and learn n_games games; per game: time (s, with penalties) and falls; and the
    number of control steps played. The first len(trace) actions are written to trace."""
    times = np.empty(n_games)
    falls = np.empty(n_games, dtype=np.int64)
    cs = new_contacts(1, ga.physics.walls.shape[0])
    # one lane (lane 0); the arrays live here while _games steps on views of them
    t, draws = _games(t, lr, ga, cs, new_record(1), np.zeros(6), np.empty(lr.rates.shape[0]),
                      stream, stall_terminal, fall_terminal, trace, times, falls)
    return t, times, falls, draws


class Trial(NamedTuple):
    """One trial's run: per game time (s, with penalties) and falls; its table's size."""

    times: np.ndarray
    falls: np.ndarray
    visited: int  # states in the table
    nbytes: int  # table memory
    steps: int  # control steps played
    actions: np.ndarray  # the first n_trace actions


def play_trial(games: MazeGames, p: DirectQParams, stream: np.uint64, n_games: int,
               demos: list[pd.DataFrame] | None, passes: int, stall_terminal: bool = False,
               fall_terminal: bool = True, n_trace: int = 0) -> Trial:
    """One trial. *games* (one lane) only supplies the board, its progress field, the rules and
    physics."""
    lr = learner(tuple(games.board.spec.size_cm), p, games.dt)
    t = start_table(games, p, lr, demos, passes)
    trace = np.full(n_trace, -1, dtype=np.int64)
    t, times, falls, steps = _play(t, lr, game_arrays(games), np.uint64(stream), n_games,
                                   stall_terminal, fall_terminal, trace)
    return Trial(times, falls, int(t.n_rows[0]), t.slots.nbytes + t.values.nbytes, steps,
                 trace)
