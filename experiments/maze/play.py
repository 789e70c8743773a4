"""Games of the primitive agent, with or without practice, on either physics.

One implementation of the agent and its learner (:mod:`learn.maze.agent`) and two ways to step the
world, chosen by ``physics.engine`` and nothing else:

- ``compiled``: the whole run of games (every lane, every control step, the agent, the learner,
  the compiled contact solver and the game rules) inside one numba loop, :func:`_run`;
- ``pymunk``: the same phases called from Python around pymunk's step, :func:`run_stepped`
  (the reference physics; also the loop for policies that are not LWPR, whose predictions
  come from Python).

Both run ``len(offsets)`` games, ``n_lanes`` at a time (a lane whose game ends starts the
next); game g starts at the board's start moved by ``offsets[g]``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numba import njit

from common.jit_borrow import borrowed_all
from learn.maze.agent import (
    AgentArrays,
    GameEvents,
    Lanes,
    after_step,
    agent_arrays,
    begin_step,
    end_game,
    finish_step,
    is_lwpr,
    lwpr_actions,
    new_lanes,
    policy_actions,
    policy_inputs,
    start,
)
from learn.maze.execution import PRIMITIVES
from learn.maze.practice import Learner, PracticeParams, PrimitiveReward, QState, learner_arrays
from learn.maze.q_values import QTable
from sim.maze.compiled import (
    GameArrays,
    game_arrays,
    game_step,
    new_contacts,
    new_game,
    new_record,
)
from sim.maze.game import MazeGames

# Columns of a (K, L, TRACE_WIDTH) trace beyond rates and primitive: the state acted on, the
# subgoal's position (TRACE_GOAL) and velocity (TRACE_GOAL_V); TRACE_SUBGOAL is both.
TRACE_STATE, TRACE_GOAL, TRACE_GOAL_V = slice(3, 9), slice(9, 11), slice(11, 13)
TRACE_SUBGOAL, TRACE_WIDTH = slice(9, 13), 13


def python_policies(policies: dict | None) -> dict | None:
    """The policies if some must predict from Python (not LWPR), else None (the kernel
    predicts them all)."""
    return policies if policies and not all(map(is_lwpr, policies.values())) else None


def observation_only(ag: AgentArrays) -> tuple[Learner, QTable]:
    """A learner that neither learns nor reshapes the memory (observation alone), and its
    (empty) table."""
    state = QState.new("table", len(ag.mem.X), PracticeParams())
    return learner_arrays(state, PrimitiveReward(), learn=False, scaled=False), state.table


@njit(cache=True)  # the cache is keyed by the compiled sources (common.jit_cache)
def _run(ga: GameArrays, ag: AgentArrays, lr: Learner, t: QTable, la: Lanes,
         offsets: np.ndarray, path_every: int, trace: np.ndarray):
    """The compiled engine: play len(offsets) games in la's lanes. Returns the table, per game
    time s (with penalties), falls and finished, and, with path_every > 0, the sampled path
    rows (game, t_s, x, y, fell). ``trace`` (K, L, 3) receives each lane's rates and primitive
    over the first K steps (for tests; K may be 0); (K, L, TRACE_WIDTH) also the state acted on
    and the subgoal's position and velocity (TRACE_STATE, TRACE_SUBGOAL)."""
    n_games = offsets.shape[0]
    L = la.kind.shape[0]
    state, rec = np.zeros((L, 6)), new_record(L)
    cs = new_contacts(L, ga.physics.walls.shape[0])
    lane_game = np.full(L, -1, dtype=np.int64)
    live = np.zeros(L, dtype=np.bool_)
    act, activation, rates = np.zeros((L, 2)), np.zeros(L), np.zeros((L, 2))
    ev = GameEvents(progress_cm=np.zeros(L), fell=np.zeros(L, dtype=np.bool_),
                    stalled=np.zeros(L, dtype=np.bool_), done=np.zeros(L, dtype=np.bool_),
                    timed_out=np.zeros(L, dtype=np.bool_))
    times, falls = np.zeros(n_games), np.zeros(n_games, dtype=np.int64)
    finished = np.zeros(n_games, dtype=np.bool_)
    cap = 1
    if path_every > 0:
        rules, dt = ga.rules.consts, ag.contact.dt
        cap = n_games * (int(rules.max_game_s / dt) // path_every
                         + int(rules.max_game_s / rules.penalty_s) + 4)
    path = np.zeros((cap, 5))
    # The arrays live here while _games steps on views of them.
    t, n_path = _games(ga, ag, lr, t, la, offsets, path_every, trace,
                       (state, rec, cs, lane_game, live, act, activation, rates, ev),
                       (times, falls, finished, path))
    return t, times, falls, finished, path[:n_path]


@njit(cache=True)
def _games(ga: GameArrays, ag: AgentArrays, lr: Learner, t: QTable, la: Lanes,
           offsets: np.ndarray, path_every: int, trace: np.ndarray, work: tuple,
           out: tuple) -> tuple[QTable, int]:
    """``_run``'s loop, on borrowed views of every array it is given (``common.jit_borrow``;
    the arguments live for the whole call): numba's atomic reference counts of the kernel
    state's arrays were a third of the step. *work*: the run's state and scratch, *out*: its
    per-game results and path rows. The table grows rarely: a phase then returns new, owned
    slots and values, kept in ``owner`` while the loop steps on their views; every table
    keeps the first one's row count (``grown``). Returns the table and the path rows
    written."""
    ga, ag, lr, la, offsets, trace, work, out = borrowed_all(
        (ga, ag, lr, la, offsets, trace, work, out))
    state, rec, cs, lane_game, live, act, activation, rates, ev = work
    times, falls, finished, path = out
    n_rows, owner = t.n_rows, t
    t = borrowed_all(owner)
    capacity = t.slots.shape[0]
    n_games = offsets.shape[0]
    L = la.kind.shape[0]
    dt = ag.contact.dt
    n_path, started, step = 0, 0, 0

    for i in range(min(L, n_games)):
        new_game(state[i], rec, i, ga.rules)
        state[i, 0] += offsets[i, 0]
        state[i, 1] += offsets[i, 1]
        lane_game[i] = i
        started += 1
    while True:
        for i in range(L):
            live[i] = lane_game[i] >= 0
        if not live.any():
            break
        # np.bool_: a literal True would compile a second begin_step beside the stepped path's.
        t = begin_step(ag, lr, t, la, state, live, np.bool_(True))
        if t.slots.shape[0] != capacity:  # grown: keep the new table, step on views
            owner, capacity = t, t.slots.shape[0]
            t = borrowed_all(owner)
        lwpr_actions(ag, la, state, live, act, activation)
        finish_step(ag, la, state, live, act, activation, rates)
        if step < trace.shape[0]:
            for i in range(L):
                trace[step, i, 0], trace[step, i, 1] = rates[i, 0], rates[i, 1]
                trace[step, i, 2] = la.kind[i]
                if trace.shape[2] > 3:  # also the state acted on and the subgoal
                    for j in range(6):
                        trace[step, i, 3 + j] = state[i, j]
                    for j in range(4):
                        trace[step, i, 9 + j] = la.goal[i, j]
        step += 1
        for i in range(L):
            if not live[i]:
                continue
            x0, y0 = state[i, 0], state[i, 1]
            (ev.progress_cm[i], ev.fell[i], ev.stalled[i], ev.done[i],
             ev.timed_out[i]) = game_step(
                state[i], rates[i, 0], rates[i, 1], rec, cs, i, ga)
            if path_every > 0:
                steps = int(np.round(rec.t_s[i] / dt))
                if steps % path_every == 0 or ev.fell[i]:
                    path[n_path, 0], path[n_path, 1] = lane_game[i], rec.t_s[i]
                    path[n_path, 2], path[n_path, 3] = x0, y0
                    path[n_path, 4] = ev.fell[i]
                    n_path += 1
        t = after_step(ag, lr, t, la, state, live, ev)
        if t.slots.shape[0] != capacity:
            owner, capacity = t, t.slots.shape[0]
            t = borrowed_all(owner)
        for i in range(L):
            if not live[i] or not ev.done[i]:
                continue
            k = lane_game[i]
            times[k] = rec.t_s[i] + rec.penalty_s[i]
            falls[k] = rec.falls[i]
            finished[k] = not ev.timed_out[i]
            end_game(la, i)
            if started < n_games:
                lane_game[i] = started
                new_game(state[i], rec, i, ga.rules)
                state[i, 0] += offsets[started, 0]
                state[i, 1] += offsets[started, 1]
                started += 1
            else:
                lane_game[i] = -1
    return QTable(slots=owner.slots, values=owner.values, n_rows=n_rows), n_path


def _python_actions(ag: AgentArrays, policies: dict, la: Lanes, state: np.ndarray,
                    live: np.ndarray, act: np.ndarray, activation: np.ndarray) -> None:
    """``lwpr_actions`` for policies of any kind (``learn.maze.execution.Policy``), from Python:
    the same inputs and actions (``learn.maze.agent.policy_inputs`` / ``policy_actions``)."""
    L = len(state)
    X, T, out = np.zeros((L, 6)), np.zeros((L, 2)), np.zeros((L, 2))
    policy_inputs(ag, la, state, live, X, T)
    for k, name in enumerate(PRIMITIVES):
        lanes = np.flatnonzero(live & (la.kind == k))
        if not len(lanes) or name not in policies:
            continue
        out[lanes], activation[lanes] = policies[name].predict_with_activation(X[lanes])
    policy_actions(T, out, act)


class SteppedAgent:
    """The agent (and learner) for a Python loop that steps the world itself: pymunk's games,
    or one primitive run alone (Fig 5). ``act(states)`` is one step's phases 1-3 of
    :mod:`learn.maze.agent`; ``events(...)`` phase 5; ``end_game(lanes)`` phase 6."""

    def __init__(self, ag: AgentArrays, n_lanes: int, policies: dict | None = None,
                 lr: Learner | None = None, table: QTable | None = None):
        self.ag = ag
        self.la = new_lanes(n_lanes, ag)
        # LWPR policies predict in the kernel; others (kNN, stand-ins) from Python.
        self.policies = python_policies(policies)
        if lr is None:
            lr, table = observation_only(ag)
        self.lr, self.table = lr, table
        self._act, self._activation = np.zeros((n_lanes, 2)), np.zeros(n_lanes)

    @property
    def kind(self) -> np.ndarray:
        """The primitive each lane executes (index into PRIMITIVES), -1: none."""
        return self.la.kind

    def start(self, lanes: np.ndarray, kind: str, goals: np.ndarray, states: np.ndarray
              ) -> None:
        """Invoke primitive *kind* toward *goals* on *lanes* (bypassing selection)."""
        k = PRIMITIVES.index(kind)
        for j, i in enumerate(lanes):
            start(self.la, int(i), k, np.ascontiguousarray(goals[j], dtype=float),
                  np.ascontiguousarray(states[j], dtype=float))

    def act(self, states: np.ndarray, live: np.ndarray, select: bool = True) -> np.ndarray:
        """Tilt rates (L, 2) for the live lanes' observed states (others get zero). With
        ``select=False`` a lane whose primitive ended gets no new one."""
        states = np.ascontiguousarray(states, dtype=float)
        live = np.ascontiguousarray(live, dtype=np.bool_)
        self.table = begin_step(self.ag, self.lr, self.table, self.la, states, live, select)
        act, activation = self._act, self._activation
        act[:], activation[:] = 0.0, 0.0
        if self.policies is None:
            lwpr_actions(self.ag, self.la, states, live, act, activation)
        else:
            _python_actions(self.ag, self.policies, self.la, states, live, act, activation)
        rates = np.zeros((len(states), 2))
        finish_step(self.ag, self.la, states, live, act, activation, rates)
        return rates

    def events(self, states: np.ndarray, live: np.ndarray, res) -> None:
        """The learner's view of one game step's result (``sim.maze.game.StepResult``)."""
        ev = GameEvents(progress_cm=np.ascontiguousarray(res.progress_cm, dtype=float),
                        fell=res.fell, stalled=res.stalled, done=res.done,
                        timed_out=res.timed_out)
        self.table = after_step(self.ag, self.lr, self.table, self.la,
                                np.ascontiguousarray(states, dtype=float),
                                np.ascontiguousarray(live, dtype=np.bool_), ev)

    def end_game(self, lanes: np.ndarray) -> None:
        """The lanes' games ended (or they restart): forget what they were doing."""
        for i in lanes:
            end_game(self.la, int(i))


def run_stepped(games: MazeGames, agent: SteppedAgent, offsets: np.ndarray, path_every: int,
                trace: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_run` with the world stepped from Python (pymunk): the same phases in the same
    order (and the same *trace*)."""
    n_games, L, board = len(offsets), games.n, games.board
    lanes = np.arange(L)
    games.reset()
    lane_game = np.where(lanes < n_games, lanes, -1)
    first = lanes[lanes < n_games]
    games.physics.set_lanes(first, board.start + offsets[first])
    started = len(first)
    times, falls = np.zeros(n_games), np.zeros(n_games, dtype=np.int64)
    finished = np.zeros(n_games, dtype=bool)
    path: list[np.ndarray] = []
    step = 0
    while (live := lane_game >= 0).any():
        state = games.state()
        rates = agent.act(state, live)
        if trace is not None and step < len(trace):
            trace[step, :, 0:2], trace[step, :, 2] = rates, agent.kind
            if trace.shape[2] > 3:
                trace[step, :, TRACE_STATE] = state
                trace[step, :, TRACE_SUBGOAL] = agent.la.goal[:, 0:4]
        step += 1
        res = games.step(rates)
        if path_every:
            sample = np.round(games.t_s / games.dt) % path_every == 0
            rows = np.flatnonzero(live & (sample | res.fell))
            path.append(np.column_stack([lane_game[rows], games.t_s[rows], state[rows, 0:2],
                                         res.fell[rows]]))
        agent.events(games.state(), live, res)
        ended = np.flatnonzero(live & res.done)
        if len(ended):
            k = lane_game[ended]
            times[k], falls[k] = games.game_time_s[ended], games.falls[ended]
            finished[k] = ~res.timed_out[ended]
            agent.end_game(ended)
            again = ended[: max(n_games - started, 0)]
            lane_game[ended] = -1
            lane_game[again] = started + np.arange(len(again))
            started += len(again)
            games.reset(again)
            games.physics.set_lanes(again, board.start + offsets[lane_game[again]])
    rows = np.concatenate(path) if path else np.zeros((0, 5))
    return times, falls, finished, rows


def run_games(games: MazeGames, ag: AgentArrays, offsets: np.ndarray, *,
              learned: QState | None = None, reward: PrimitiveReward | None = None,
              learn: bool = False, n_lanes: int = 1, path_every: int = 0,
              policies: dict | None = None, trace: np.ndarray | None = None):
    """Play len(offsets) games, n_lanes at a time, on the games' physics.

    With *learn*, practice: every lane updates *learned* (tables or models, in place) with
    *reward*. With ``learn=False`` and *learned*, the games use what it learned (test games
    after practice); without it, observation alone. *policies* (name -> Policy) are needed
    only when some are not LWPR (then only pymunk games can use them). Returns (times s,
    falls, finished, updates, path rows); ``trace`` (K, n_lanes, 3 or TRACE_WIDTH), if given,
    receives the first K steps' rates and primitives (and states and subgoals, see _run).
    """
    if trace is not None and trace.shape[2] not in (3, TRACE_WIDTH):  # the kernel writes blind
        raise ValueError(f"a trace has 3 or {TRACE_WIDTH} columns, not {trace.shape[2]}")
    state = learned if learned is not None else \
        QState.new("table", len(ag.mem.X), PracticeParams())
    lr = learner_arrays(state, reward or PrimitiveReward(), learn=learn,
                        scaled=learned is not None)
    offsets = np.ascontiguousarray(offsets, dtype=float)
    if games.physics.params.engine == "compiled" and python_policies(policies) is None:
        la = new_lanes(n_lanes, ag)
        table, times, falls, finished, path = _run(
            game_arrays(games), ag, lr, state.table, la, offsets, path_every,
            np.zeros((0, n_lanes, 3)) if trace is None else trace)
    else:
        if games.physics.params.engine == "compiled":
            raise ValueError("policies that are not LWPR run on physics.engine: pymunk")
        if games.n != n_lanes:
            raise ValueError(f"games have {games.n} lanes, n_lanes is {n_lanes}")
        agent = SteppedAgent(ag, n_lanes, policies, lr, state.table)
        times, falls, finished, path = run_stepped(games, agent, offsets, path_every, trace)
        table, la = agent.table, agent.la
    state.table = table
    return times, falls, finished, int(la.n_updates[0]), path


def practise(games: MazeGames, skills, cfg, representation: str, reward: PrimitiveReward,
             offsets: np.ndarray, lanes: int) -> tuple[pd.DataFrame, QState]:
    """Practice: len(offsets) games, *lanes* at a time sharing one Q (``representation``:
    table or lwpr). Returns (game, time_s, falls) per game and what was learned."""
    q = cfg.practice.q
    ag = agent_arrays(skills, games.board, cfg.execution, q, games.dt)
    state = QState.new(representation, len(ag.mem.X), q)
    times, falls, _, _, _ = run_games(games, ag, offsets, learned=state, reward=reward,
                                      learn=True, n_lanes=lanes, policies=skills.policies)
    log = pd.DataFrame({"game": np.arange(1, len(times) + 1), "time_s": times,
                        "falls": falls.astype(int)})
    return log, state


def play(games: MazeGames, skills, cfg, offsets: np.ndarray, path_every: int,
         learned: QState | None = None, trace: np.ndarray | None = None
         ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Test games: one per lane (learning off), with what practice *learned* if given.
    Returns the games and the sampled path; *trace* as :func:`run_games`'."""
    q = learned.q if learned is not None else PracticeParams()
    ag = agent_arrays(skills, games.board, cfg.execution, q, games.dt)
    times, falls, finished, _, path = run_games(games, ag, offsets, learned=learned,
                                                n_lanes=len(offsets), path_every=path_every,
                                                policies=skills.policies, trace=trace)
    return (pd.DataFrame({"test_game": np.arange(len(offsets)), "time_s": times,
                          "falls": falls.astype(int), "finished": finished.astype(int)}),
            pd.DataFrame({"test_game": path[:, 0].astype(int), "t_s": path[:, 1],
                          "x_cm": path[:, 2], "y_cm": path[:, 3],
                          "fell": path[:, 4].astype(int)}))
