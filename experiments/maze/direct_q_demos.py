"""DIRECT's demo games as padded arrays for replay, and a trial's starting table (its demos
replayed), shared by both engines' trial loops (:mod:`experiments.maze.direct_q` and
:mod:`experiments.maze.direct_q_compiled`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from learn.maze.direct_q import DirectQParams, Learner, replay, replay_actions
from learn.maze.q_values import QTable, new_table
from sim.maze.game import MazeGames


def padded_demos(games: MazeGames, p: DirectQParams, seqs: list[pd.DataFrame]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Demo games as zero-padded arrays for replay: states (n, L, 6), actions (n, L) (the
    9-action sequence whose board follows the teacher's tilt within one step,
    ``replay_actions``), rewards (n, L) (the DIRECT
    reward along the progress field, 0 at the goal) and lengths (n,)."""
    length = max(len(s) for s in seqs)
    states = np.zeros((len(seqs), length, 6))
    actions = np.zeros((len(seqs), length), dtype=np.int64)
    rewards = np.zeros((len(seqs), length))
    for t, s in enumerate(seqs):
        x = s.to_numpy()
        m = len(x)
        states[t, :m] = x[:, :6]
        # the tilt after each step: the next state's, and the last step's applied rate
        after = np.concatenate([x[1:, 4:6], x[-1:, 4:6] + x[-1:, 6:8] * games.dt])
        actions[t, :m] = replay_actions(np.concatenate([x[:1, 4:6], after]), p)
        d = games.field(x[:, :2])
        rewards[t, : m - 1] = 10.0 * (d[:-1] - d[1:]) - 1.0  # the last step reaches the goal: 0
    return states, actions, rewards, np.array([len(s) for s in seqs], dtype=np.int64)


def start_table(games: MazeGames, p: DirectQParams, lr: Learner,
                demos: list[pd.DataFrame] | None, passes: int) -> QTable:
    """A trial's table before its first game: empty, or with its demo games replayed."""
    t = new_table(p.q_init)
    if demos and passes > 0:
        t = replay(t, lr, *padded_demos(games, p, demos), passes)
    return t
