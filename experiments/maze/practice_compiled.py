"""Practice and test games of the primitive agent on the compiled engine: a whole run of games
(every lane, every control step, the agent, the practice learner with Q tables, the physics and
the game rules) inside one numba loop. ``maze practice`` uses it when ``physics.engine`` is
``compiled`` and Q is a table (or nothing is learned: test games).

The loop is ``experiments.maze.practice.practise`` (and ``observe.play_agent``) with
``learn.execution.PrimitiveAgent.act`` and ``learn.practice.PracticeLearner`` written per lane:
the same phases in the same order each step (contact, termination, selection for every lane
that needs it, then the learner's updates, actions, the game step, terminal events, corners,
game ends), so both play the same games up to last-bit differences of sums taken in another
order, which chaotic play amplifies over a game (``tests/conformance/test_practice_compiled.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd
from numba import njit

from learn.agent_jit import (
    ContactParams,
    Memory,
    QModels,
    QParams,
    corner_id,
    lwpr_q_update,
    new_q_models,
    online_contact,
    q_update,
    q_value,
    subgoal,
    wall_normal,
)
from learn.direct_q_jit import QTable, new_table
from learn.execution import PRIMITIVES, WALL_KINDS, ExecutionParams
from learn.lwpr_jit import Packed, pack, predict
from learn.practice import PracticeParams, PrimitiveReward
from sim.maze.compiled import (
    G_FALLS,
    G_PENALTY,
    G_T,
    GameArrays,
    game_arrays,
    game_step_call,
    new_game,
)
from sim.maze.game import MazeGames

# Execution constants vector (see ``agent_arrays``).
E_MAX_S, E_NEAR, E_MARGIN, E_RANGE, E_SLOW, E_RATE, E_STUCK, E_MIN_ACT, E_HOLD, E_LAG = range(10)
WALL_KIND = np.array([k in WALL_KINDS for k in PRIMITIVES])


class AgentArrays(NamedTuple):
    """A fitted ``PrimitiveAgent`` (memory, LWPR policies, ranges, press tilts) in arrays."""

    mem: Memory
    pol: Packed
    first: np.ndarray  # (5,) per primitive, its policy's first model in pol (-1: no policy)
    start_range: np.ndarray  # (5,) cm
    press: np.ndarray  # (5,) rad
    wall_kind: np.ndarray  # (5,) bool
    caps: np.ndarray  # (W, 5) capsule walls
    ex: np.ndarray  # execution constants, E_*
    contact: ContactParams
    corner: np.ndarray  # resting corner arrival: speed cm/s, gap cm, normals' dot


def agent_arrays(skills, board, execution: ExecutionParams, q: PracticeParams,
                 dt: float) -> AgentArrays:
    """Pack learning-from-observation skills (``observe.LearnedSkills``, LWPR policies)."""
    from learn.segmentation import DEFAULT_PARAMS as sp

    m = skills.memory
    X = np.ascontiguousarray(m.X_, dtype=float)
    w = np.ascontiguousarray(m.distance_.w_, dtype=float)
    kind_index = {k: i for i, k in enumerate(PRIMITIVES)}
    mem = Memory(X, w, ((X * w) * X).sum(1), np.array([kind_index[k] for k in m.kinds_]),
                 np.ascontiguousarray(m.subgoals_, dtype=float), int(m.n_neighbours),
                 float(m.kernel_width))
    for name, pol in skills.policies.items():
        if not hasattr(pol.regressor, "models_"):
            raise ValueError(f"policy {name}: the compiled engine needs LWPR policies "
                             "(policy.regressor: lwpr)")
    pol, first = pack([skills.policies[k].regressor if k in skills.policies else None
                       for k in PRIMITIVES], 6)
    e = execution
    radius = float(board.spec.marble_radius_cm)
    ex = np.array([e.max_duration_s, e.arrive_fraction * e.marble_radius_cm, e.bbox_margin_cm,
                   e.start_range_scale, e.default_speed_cm_s, e.default_rate_rad_s, e.stuck_s,
                   e.min_activation, float(e.wall_hold), e.hold_lag_s])
    return AgentArrays(
        mem, pol, first, np.array([skills.start_range.get(k, 0.0) for k in PRIMITIVES]),
        np.array([skills.press_tilt.get(k, 0.0) for k in PRIMITIVES]), WALL_KIND.copy(),
        np.ascontiguousarray(board.capsules, dtype=float), ex,
        ContactParams(sp.near_tol_cm, sp.res_tol_cm_s2, sp.mu_rr, sp.sep_speed_cm_s,
                      sp.jump_cm, radius, dt),
        np.array([q.corner_speed_cm_s, q.corner_gap_cm, 0.5]))


def q_params(q: PracticeParams) -> QParams:
    """The Q tables' constants."""
    edges = np.array([q.position_edges_cm] * 2 + [q.velocity_edges_cm_s] * 2
                     + [q.angle_edges_rad] * 2, dtype=float)
    return QParams(q.version, q.C, q.b, q.discount, edges)


def reward_vector(r: PrimitiveReward) -> np.ndarray:
    """The reward terms in ``_reward``'s order, then the no-progress threshold (NaN: none)."""
    cut = np.nan if r.no_progress_cm is None else r.no_progress_cm
    return np.array([r.per_cm, r.per_second, r.no_progress, r.timeout, r.corner, r.hole, r.goal,
                     cut])


@njit(inline="always")
def _reward(rw: np.ndarray, progress: float, duration: float, no_progress: bool,
            timeout: bool, corner_first: bool, hole: bool, goal: bool) -> float:
    if not np.isnan(rw[7]) and progress <= rw[7]:  # PrimitiveReward.no_progress_cm
        no_progress = True
    return (rw[0] * progress + rw[1] * duration + rw[2] * no_progress + rw[3] * timeout
            + rw[4] * corner_first + rw[5] * hole + rw[6] * goal)


@njit(inline="always")
def _learn_q(lwpr: bool, t: QTable, has_cells: np.ndarray, q_max: np.ndarray, qm: QModels,
             q: np.ndarray,
             X: np.ndarray, idx: np.ndarray, wt: np.ndarray, reward: float, future: float,
             qp: QParams, v: np.ndarray, x: np.ndarray, z: np.ndarray) -> QTable:
    """One update of the experiences a primitive's subgoal came from (tables or models)."""
    if lwpr:
        lwpr_q_update(qm, q, X, idx, wt, reward, future, qp, v, x, z)
        return t
    return q_update(t, has_cells, q_max, q, X, idx, wt, reward, future, qp)


@njit(cache=True)  # the cache is keyed by all the project's source (common.jit_cache)
def _run(ga: GameArrays, ag: AgentArrays, qp: QParams, t: QTable, has_cells: np.ndarray,
         q_max: np.ndarray, qm: QModels, lwpr: bool, rw: np.ndarray, learn: bool,
         scaled: bool, n_lanes: int, offsets: np.ndarray, path_every: int, trace: np.ndarray):
    """Play len(offsets) games, n_lanes at a time (a lane whose game ends starts the next);
    with *learn*, every lane updates the one Q: the table, or with *lwpr* the models ``qm``
    (both are read when *scaled*). Returns the table, per game time s
    (with penalties), falls and finished, the number of updates and, with path_every > 0, the
    sampled path rows (game, t_s, x, y, fell). ``trace`` (K, L, 3) receives each lane's rates and
    primitive over the first K steps (for tests; K may be 0)."""
    n_games = offsets.shape[0]
    L, M, N = n_lanes, ag.mem.X.shape[0], ag.mem.n_neighbours
    X = ag.mem.X
    n_w = ga.walls.shape[0]
    W = ag.caps.shape[0]
    ex, dt = ag.ex, ag.contact.dt
    # --- per lane: the game (physics, rules) ---
    state, g = np.zeros((L, 6)), np.zeros((L, 7))
    vbias, jacc = np.zeros((L, 2)), np.zeros((L, n_w, 2))
    age = np.full((L, n_w), 1 << 30, dtype=np.int64)
    work, iwork = np.empty((n_w, 6)), np.empty(n_w, dtype=np.int64)
    lane_game = np.full(L, -1, dtype=np.int64)
    # --- per lane: the agent ---
    kind = np.full(L, -1, dtype=np.int64)
    goal_s = np.zeros((L, 6))  # the subgoal
    start_pos = np.zeros((L, 2))
    elapsed = np.zeros(L)
    c_start = np.zeros(L, dtype=np.bool_)  # contact when the primitive started
    c_known = np.zeros(L, dtype=np.bool_)
    prev = np.zeros((L, 6))
    known = np.zeros(L, dtype=np.bool_)  # prev is a real previous state (not after a reset)
    walls = np.zeros((L, W), dtype=np.bool_)  # online contact's per-wall state
    timed_out = np.zeros(L, dtype=np.bool_)
    slow_s = np.zeros(L)
    contact = np.zeros(L, dtype=np.bool_)
    # --- per lane: the learner ---
    pending = np.zeros(L, dtype=np.bool_)
    query = np.zeros((L, 6))
    idx, wt = np.zeros((L, N), dtype=np.int64), np.zeros((L, N))
    progress_cm, duration_s = np.zeros(L), np.zeros(L)
    corners = np.full((L, W * W), -1, dtype=np.int64)  # corners visited this game
    n_corners = np.zeros(L, dtype=np.int64)
    in_corner = np.full(L, -1, dtype=np.int64)
    # --- scratch ---
    d = np.empty((3, M))
    new_idx, new_wt = np.zeros((L, N), dtype=np.int64), np.zeros((L, N))
    theta = np.zeros((L, 6))
    need = np.zeros(L, dtype=np.bool_)
    future = np.zeros(L)
    rates = np.zeros((L, 2))
    z, x = np.zeros(6), np.zeros(6)
    qx, qz, qv = np.zeros(6), np.zeros(6), np.zeros(N)
    near, nrm = np.zeros(W, dtype=np.int64), np.zeros((W, 2))
    res_p, res_f = np.zeros(L), np.zeros(L, dtype=np.bool_)
    res_s, res_d = np.zeros(L, dtype=np.bool_), np.zeros(L, dtype=np.bool_)
    res_to = np.zeros(L, dtype=np.bool_)
    # --- outputs ---
    times, falls = np.zeros(n_games), np.zeros(n_games, dtype=np.int64)
    finished = np.zeros(n_games, dtype=np.bool_)
    cap = 1
    if path_every > 0:
        cap = n_games * (int(ga.rules[4] / dt) // path_every + int(ga.rules[4] / ga.rules[1]) + 4)
    path = np.zeros((cap, 5))
    n_path, n_updates, started, step = 0, 0, 0, 0

    for i in range(min(L, n_games)):
        new_game(state[i], g[i], ga)
        state[i, 0] += offsets[i, 0]
        state[i, 1] += offsets[i, 1]
        lane_game[i] = i
        started += 1
    while True:
        live = 0
        for i in range(L):
            live += lane_game[i] >= 0
        if live == 0:
            break
        # --- agent: contact, then the termination rules ---
        for i in range(L):
            if lane_game[i] < 0:
                continue
            contact[i] = online_contact(ag.caps, prev[i], state[i], walls[i], ag.contact) \
                if known[i] else False
            if kind[i] >= 0:
                px, py, vx, vy = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
                gx, gy = goal_s[i, 0], goal_s[i, 1]
                arrived = np.sqrt((px - gx) ** 2 + (py - gy) ** 2) < ex[E_NEAR]
                nx, ny = px + vx * dt - gx, py + vy * dt - gy
                reach_next = np.sqrt(nx * nx + ny * ny) < ex[E_NEAR]
                outside = (px < min(start_pos[i, 0], gx) - ex[E_MARGIN]
                           or px > max(start_pos[i, 0], gx) + ex[E_MARGIN]
                           or py < min(start_pos[i, 1], gy) - ex[E_MARGIN]
                           or py > max(start_pos[i, 1], gy) + ex[E_MARGIN])
                change = c_known[i] and contact[i] != c_start[i]
                timeout = elapsed[i] >= ex[E_MAX_S]
                if arrived or reach_next or outside or change or timeout:
                    kind[i] = -1
                    timed_out[i] = timeout
            if not c_known[i] and known[i]:
                c_start[i], c_known[i] = contact[i], True
        # --- selection for every lane that needs a primitive (Q as before this step) ---
        for i in range(L):
            need[i] = lane_game[i] >= 0 and kind[i] < 0
            if need[i]:
                kind[i] = subgoal(ag.mem, scaled, lwpr, t, has_cells, q_max, qm, qp, state[i],
                                  d, new_idx[i], new_wt[i], theta[i], qx, qz)
        # --- the learner: finish the lanes' previous primitives, remember the new ones ---
        if learn:
            for i in range(L):
                if need[i] and pending[i]:
                    future[i] = q_value(lwpr, t, has_cells, qm, state[i], ag.mem.X,
                                        new_idx[i], new_wt[i], qp, qx, qz)
            for i in range(L):
                if not need[i]:
                    continue
                if pending[i]:
                    r = _reward(rw, progress_cm[i], duration_s[i], False, timed_out[i], False,
                                False, False)
                    t = _learn_q(lwpr, t, has_cells, q_max, qm, query[i], X, idx[i], wt[i], r,
                                 future[i], qp, qv, qx, qz)
                    n_updates += 1
                pending[i] = True
                query[i] = state[i]
                idx[i], wt[i] = new_idx[i], new_wt[i]
                progress_cm[i], duration_s[i] = 0.0, 0.0
        for i in range(L):
            if need[i]:
                timed_out[i] = False
                goal_s[i] = theta[i]
                start_pos[i, 0], start_pos[i, 1] = state[i, 0], state[i, 1]
                elapsed[i] = 0.0
                c_start[i], c_known[i] = contact[i], known[i]
        # --- actions ---
        for i in range(L):
            rates[i, 0], rates[i, 1] = 0.0, 0.0
            if lane_game[i] < 0:
                continue
            k = kind[i]
            rx, ry = state[i, 0] - goal_s[i, 0], state[i, 1] - goal_s[i, 1]
            failed = elapsed[i] == 0.0 and (np.sqrt(rx * rx + ry * ry)
                                            > ex[E_RANGE] * ag.start_range[k])
            speed = np.sqrt(state[i, 2] ** 2 + state[i, 3] ** 2)
            slow = speed < ex[E_SLOW]
            slow_s[i] = slow_s[i] + dt if slow else 0.0
            stuck = ex[E_STUCK] > 0 and slow_s[i] > ex[E_STUCK]
            m = ag.first[k]
            if not failed and m >= 0:
                x[0], x[1] = rx, ry
                for j in range(2, 6):
                    x[j] = state[i, j]
                ax, wa = predict(ag.pol, m, x, z)
                ay, wb = predict(ag.pol, m + 1, x, z)
                if max(wa, wb) > ex[E_MIN_ACT] and not stuck:
                    rates[i, 0], rates[i, 1] = ax, ay
                elif slow:  # the default policy: tilt slightly toward the subgoal
                    tx, ty = -rx, -ry
                    inv = 1.0 / max(np.sqrt(tx * tx + ty * ty), 1e-9)
                    rates[i, 0], rates[i, 1] = ex[E_RATE] * tx * inv, ex[E_RATE] * ty * inv
            if ex[E_HOLD] > 0 and ag.wall_kind[k] and contact[i] and not failed:
                nx, ny = wall_normal(ag.caps, state[i, 0], state[i, 1])
                # Keep the learned rate along the wall; restore the press tilt into it.
                normal_rate = rates[i, 0] * nx + rates[i, 1] * ny
                into = (ag.press[k] - (state[i, 4] * nx + state[i, 5] * ny)) / ex[E_LAG]
                rates[i, 0] += (into - normal_rate) * nx
                rates[i, 1] += (into - normal_rate) * ny
            if failed:
                kind[i] = -1
            elapsed[i] += dt
            prev[i] = state[i]
            known[i] = True
        if step < trace.shape[0]:
            for i in range(L):
                trace[step, i, 0], trace[step, i, 1] = rates[i, 0], rates[i, 1]
                trace[step, i, 2] = kind[i]
        step += 1
        # --- the game step ---
        for i in range(L):
            if lane_game[i] < 0:
                continue
            x0, y0 = state[i, 0], state[i, 1]
            res_p[i], res_f[i], res_s[i], res_d[i], res_to[i] = game_step_call(
                state[i], rates[i, 0], rates[i, 1], g[i], vbias[i], jacc[i], age[i], work,
                iwork, ga)
            progress_cm[i] += res_p[i]
            duration_s[i] += dt
            if path_every > 0:
                steps = int(np.round(g[i, G_T] / dt))
                if steps % path_every == 0 or res_f[i]:
                    path[n_path, 0], path[n_path, 1] = lane_game[i], g[i, G_T]
                    path[n_path, 2], path[n_path, 3] = x0, y0
                    path[n_path, 4] = res_f[i]
                    n_path += 1
        # --- terminal events: a hole or no progress, then the goal, then corners ---
        for i in range(L):
            if lane_game[i] >= 0 and (res_f[i] or res_s[i]):
                if learn and pending[i]:
                    r = _reward(rw, progress_cm[i], duration_s[i], res_s[i], False, False,
                                res_f[i], False)
                    t = _learn_q(lwpr, t, has_cells, q_max, qm, query[i], X, idx[i], wt[i], r,
                                 0.0, qp, qv, qx, qz)
                    n_updates += 1
                pending[i] = False
                kind[i], slow_s[i], known[i] = -1, 0.0, False
        for i in range(L):
            if lane_game[i] >= 0 and res_d[i] and not res_to[i]:
                if learn and pending[i]:
                    r = _reward(rw, progress_cm[i], duration_s[i], False, False, False, False,
                                True)
                    t = _learn_q(lwpr, t, has_cells, q_max, qm, query[i], X, idx[i], wt[i], r,
                                 0.0, qp, qv, qx, qz)
                    n_updates += 1
                pending[i] = False
        for i in range(L):
            cid = -1
            if lane_game[i] >= 0 and not res_d[i] and learn:
                cid = corner_id(ag.caps, state[i], ag.contact.marble_radius_cm, ag.corner[0],
                                ag.corner[1], ag.corner[2], near, nrm)
            if cid >= 0 and cid != in_corner[i]:
                first = True
                for j in range(n_corners[i]):
                    first = first and corners[i, j] != cid
                if first:
                    corners[i, n_corners[i]] = cid
                    n_corners[i] += 1
                if pending[i]:
                    r = _reward(rw, progress_cm[i], duration_s[i], False, False, first,
                                False, False)
                    t = _learn_q(lwpr, t, has_cells, q_max, qm, query[i], X, idx[i], wt[i], r,
                                 0.0, qp, qv, qx, qz)
                    n_updates += 1
                pending[i] = False
            in_corner[i] = cid
        # --- game ends: record, start the next game or go idle ---
        for i in range(L):
            if lane_game[i] < 0 or not res_d[i]:
                continue
            k = lane_game[i]
            times[k] = g[i, G_T] + g[i, G_PENALTY]
            falls[k] = int(g[i, G_FALLS])
            finished[k] = not res_to[i]
            pending[i] = False  # a timed-out game's last primitive is dropped
            if started < n_games:
                lane_game[i] = started
                new_game(state[i], g[i], ga)
                state[i, 0] += offsets[started, 0]
                state[i, 1] += offsets[started, 1]
                started += 1
                kind[i], slow_s[i], known[i] = -1, 0.0, False
                n_corners[i], in_corner[i] = 0, -1
            else:
                lane_game[i] = -1
    return t, times, falls, finished, n_updates, path[:n_path]


@dataclass
class QState:
    """What practice learned: Q as tables (``table``, ``has_cells`` per experience) or as
    LWPR models per experience (``models``)."""

    q: PracticeParams
    table: QTable
    has_cells: np.ndarray
    q_max: np.ndarray  # per experience, the largest Q its table cells ever held
    models: QModels | None = None

    @classmethod
    def new(cls, representation: str, n_experiences: int, q: PracticeParams) -> QState:
        """Nothing learned yet (Q = C everywhere)."""
        models = new_q_models(n_experiences, q.lwpr, q.lwpr_input_scale) \
            if representation == "lwpr" else None
        return cls(q, new_table(q.C, 1 << 12, n_values=1),
                   np.zeros(n_experiences, dtype=np.bool_),
                   np.full(n_experiences, q.C), models)

    @property
    def size(self) -> int:
        """Table cells, or LWPR models."""
        if self.models is not None:
            return int((self.models.n_rf > 0).sum())
        return int(self.table.n_rows[0])


def run_games(games: MazeGames, agent: AgentArrays, offsets: np.ndarray, *,
              learned: QState | None = None, reward: PrimitiveReward | None = None,
              learn: bool = False, n_lanes: int = 1, path_every: int = 0,
              trace: np.ndarray | None = None):
    """Play len(offsets) games from the board's start moved by each offset, n_lanes at a time.

    With *learn*, practice: every lane updates *learned* (tables or models, in place) with
    *reward*. With ``learn=False`` and *learned*, the games use what it learned (test games
    after practice); without it, observation alone. Returns (times s, falls, finished,
    updates, path rows); ``trace`` (K, n_lanes, 3), if given, receives the first K steps'
    rates and primitives.
    """
    q = learned.q if learned is not None else PracticeParams()
    state = learned if learned is not None else QState.new("table", len(agent.mem.X), q)
    lwpr = state.models is not None
    models = state.models if lwpr else QState.new("lwpr", 0, q).models
    table, times, falls, finished, updates, path = _run(
        game_arrays(games), agent, q_params(q), state.table, state.has_cells, state.q_max,
        models, lwpr,
        reward_vector(reward or PrimitiveReward()), learn, learned is not None, n_lanes,
        np.ascontiguousarray(offsets, dtype=float), path_every,
        np.zeros((0, n_lanes, 3)) if trace is None else trace)
    state.table = table
    return times, falls, finished, updates, path


def practise_compiled(games: MazeGames, skills, cfg, representation: str,
                      reward: PrimitiveReward, offsets: np.ndarray, lanes: int
                      ) -> tuple[pd.DataFrame, QState]:
    """``practice.practise`` on the compiled engine: len(offsets) practice games, *lanes* at a
    time sharing one Q (``representation``: table or lwpr). Returns (game, time_s, falls) per
    game and what was learned."""
    q = cfg.practice.q
    ag = agent_arrays(skills, games.board, cfg.execution, q, games.dt)
    state = QState.new(representation, len(ag.mem.X), q)
    times, falls, _, _, _ = run_games(games, ag, offsets, learned=state, reward=reward,
                                      learn=True, n_lanes=lanes)
    log = pd.DataFrame({"game": np.arange(1, len(times) + 1), "time_s": times,
                        "falls": falls.astype(int)})
    return log, state


def play_compiled(games: MazeGames, skills, cfg, offsets: np.ndarray, path_every: int,
                  learned: QState | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``observe.play_agent`` on the compiled engine: one test game per lane (learning off),
    with what practice *learned* if given. Returns the games and the sampled path."""
    q = learned.q if learned is not None else PracticeParams()
    ag = agent_arrays(skills, games.board, cfg.execution, q, games.dt)
    times, falls, finished, _, path = run_games(games, ag, offsets, learned=learned,
                                                n_lanes=len(offsets), path_every=path_every)
    return (pd.DataFrame({"test_game": np.arange(len(offsets)), "time_s": times,
                          "falls": falls.astype(int), "finished": finished.astype(int)}),
            pd.DataFrame({"test_game": path[:, 0].astype(int), "t_s": path[:, 1],
                          "x_cm": path[:, 2], "y_cm": path[:, 3],
                          "fell": path[:, 4].astype(int)}))
