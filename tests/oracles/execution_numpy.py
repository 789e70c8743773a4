"""The primitive agent in numpy, vectorised across lanes: the test oracle of ``learn.maze.agent``
(execution rules, selection through the memory's numpy query, the default policy, the wall
hold, online contact), with the loops that played it on pymunk lanes (``play_agent``,
``practise``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from learn.maze.agent import ALONG_COS
from learn.maze.contact import DEFAULT_THRESHOLDS, ROLL_ACC_CM_S2, ContactThresholds, WallGeometry
from learn.maze.execution import PRIMITIVES, WALL_KINDS, ExecutionParams, Policy, relative_state
from learn.maze.memory import Neighbours, PrimitiveMemory
from learn.maze.practice import PracticeParams, PrimitiveReward
from oracles.memory_numpy import NumpyMemory
from oracles.practice_numpy import PracticeLearner, QLwpr, QTables, corner_contact
from sim.maze.game import MazeGames

_INDEX = {name: k for k, name in enumerate(PRIMITIVES)}


class SelectionObserver:
    """What learning from practice needs to see of the agent (:mod:`learn.maze.practice`)."""

    def selected(self, lanes: np.ndarray, states: np.ndarray, neighbours: Neighbours,
                 timed_out: np.ndarray) -> None:
        """New primitives were chosen for *lanes* at *states* from *neighbours*; ``timed_out``
        says whether each lane's previous primitive was ended by the 4 s rule."""
        raise NotImplementedError


def held_walls(walls: WallGeometry, pos: np.ndarray, dirs: np.ndarray, reach: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per marble position (k, 2) and primitive direction (k, 2): whether a wall to roll
    along is within *reach* of the centre (of those, the one most parallel to the direction)
    and the unit vector toward it (k, 2)."""
    d, pts = walls.wall_surfaces(pos)
    d = d[:, :len(walls.capsules)]  # the kernel's walls: the capsules
    vec = pts[:, :len(walls.capsules)] - pos[:, None, :]
    n = vec / np.maximum(np.linalg.norm(vec, axis=-1, keepdims=True), 1e-12)
    u = dirs / np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-12)
    c = np.abs(np.einsum("kwj,kj->kw", n, u))
    c = np.where((d < reach) & (c < ALONG_COS), c, np.inf)
    best = np.argmin(c, axis=1)
    found = np.isfinite(c[np.arange(len(pos)), best])
    return found, n[np.arange(len(pos)), best]


@dataclass
class LaneState:
    """What each lane is executing."""

    kind: np.ndarray  # (L,) index into PRIMITIVES, -1 = none
    subgoal: np.ndarray  # (L, 6)
    start_pos: np.ndarray  # (L, 2)
    elapsed_s: np.ndarray  # (L,)
    contact: np.ndarray  # (L,) wall contact when the primitive started (inferred)
    contact_known: np.ndarray  # (L,) False until contact could be inferred (needs a prior state)

    @classmethod
    def empty(cls, n: int) -> LaneState:
        return cls(np.full(n, -1), np.zeros((n, 6)), np.zeros((n, 2)), np.zeros(n),
                   np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))


class PrimitiveAgent:
    """Plays with primitives: selection + subgoal from memory, per-type policies, termination.

    ``policies`` maps primitive names to :class:`Policy`; ``start_range`` the largest
    start-to-subgoal distance (cm) observed per primitive; ``contact_fn(prev, now, lanes)``
    infers wall contact from observed states (the learner never sees pymunk's).
    """

    def __init__(self, memory: PrimitiveMemory, policies: dict[str, Policy],
                 start_range: dict[str, float], n_lanes: int, dt: float,
                 contact_fn: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
                 params: ExecutionParams | None = None,
                 walls: WallGeometry | None = None,
                 press_tilt: dict[str, float] | None = None,
                 observer: SelectionObserver | None = None):
        # the numpy query (a memory that is already one keeps its scale hook)
        self.memory = memory if isinstance(memory, NumpyMemory) else NumpyMemory.of(memory)
        self.policies, self.dt = policies, dt
        self.observer = observer
        self.walls = walls  # the walls the wall primitives hold the marble to
        self.press = np.array([(press_tilt or {}).get(k, 0.0) for k in PRIMITIVES])
        self.p = params or ExecutionParams()
        self.range = np.array([start_range.get(k, 0.0) for k in PRIMITIVES])
        self.contact_fn = contact_fn
        self.lanes = LaneState.empty(n_lanes)
        self.prev: np.ndarray | None = None
        self.timed_out = np.zeros(n_lanes, dtype=bool)  # last primitive ended by the 4 s rule
        self.slow_s = np.zeros(n_lanes)  # how long each marble has been slower than default

    def reset(self, lanes: np.ndarray) -> None:
        """Forget what the given lanes were doing (a new game, a teleport)."""
        self.lanes.kind[lanes] = -1
        self.slow_s[lanes] = 0.0
        if self.prev is not None:
            self.prev[lanes] = np.nan

    def start(self, lanes: np.ndarray, kind: str, subgoals: np.ndarray,
              states: np.ndarray) -> None:
        """Invoke primitive *kind* with given subgoals on lanes (bypassing selection)."""
        L = self.lanes
        L.kind[lanes] = _INDEX[kind]
        L.subgoal[lanes] = subgoals
        L.start_pos[lanes] = states[:, 0:2]
        L.elapsed_s[lanes] = 0.0
        L.contact[lanes] = False
        L.contact_known[lanes] = False  # learnt from the first inferred step

    def act(self, states: np.ndarray, select: bool = True) -> np.ndarray:
        """Tilt rates (L, 2) for the current observed states (L, 6).

        With ``select=False`` lanes whose primitive ended get no new one (zero rates), so a
        single primitive can be run and measured.
        """
        L, p = self.lanes, self.p
        contact = self._contact(states)
        self._terminate(states, contact)
        need = np.flatnonzero(L.kind < 0) if select else np.zeros(0, dtype=int)
        if len(need):
            names, theta, nb = self.memory.subgoal(states[need])
            if self.observer is not None:
                self.observer.selected(need, states[need], nb, self.timed_out[need])
            self.timed_out[need] = False
            L.kind[need] = [_INDEX[n] for n in names]
            L.subgoal[need] = theta
            L.start_pos[need] = states[need, 0:2]
            L.elapsed_s[need] = 0.0
            L.contact[need] = contact[need]
            L.contact_known[need] = self._known(need)
        rates = np.zeros((len(states), 2))
        rel = relative_state(states, L.subgoal)
        dist = np.linalg.norm(rel[:, 0:2], axis=1)
        # Start check on invocation: too far from the subgoal for this type -> zero tilt rate.
        fresh = (L.elapsed_s == 0.0) & (L.kind >= 0)
        failed = fresh & (dist > p.start_range_scale * self.range[L.kind])
        slow = np.linalg.norm(states[:, 2:4], axis=1) < p.default_speed_cm_s
        self.slow_s = np.where(slow, self.slow_s + self.dt, 0.0)
        stuck = (self.slow_s > p.stuck_s) if p.stuck_s > 0 else np.zeros(len(slow), bool)
        for k, name in enumerate(PRIMITIVES):
            lanes = np.flatnonzero((L.kind == k) & ~failed)
            if not len(lanes) or name not in self.policies:
                continue
            act, activation = self.policies[name].predict_with_activation(rel[lanes])
            use = (activation > p.min_activation) & ~stuck[lanes]
            rates[lanes[use]] = act[use]
            off = lanes[~use]
            rates[off] = self._default(states[off], L.subgoal[off], slow[off])
        if self.p.wall_hold and self.walls is not None:
            self._hold_wall(states, rates, ~failed)
        L.kind[failed] = -1  # choose again next step
        L.elapsed_s += self.dt
        self.prev = states.copy()
        return rates

    def _hold_wall(self, states: np.ndarray, rates: np.ndarray, ok: np.ndarray) -> None:
        """On wall primitives near their wall (:func:`held_walls`): keep the learned along-wall
        rate, replace the rate into the wall by one that restores the press tilt observed in the
        training data."""
        wall = np.flatnonzero(np.isin(self.lanes.kind, [_INDEX[k] for k in WALL_KINDS]) & ok)
        found, n = held_walls(self.walls, states[wall, 0:2],
                              self.lanes.subgoal[wall, 0:2] - self.lanes.start_pos[wall],
                              self.walls.spec.marble_radius_cm + self.p.hold_reach_cm)
        lanes, n = wall[found], n[found]
        if not len(lanes):
            return
        tilt = states[lanes, 4:6]
        along = rates[lanes] - (rates[lanes] * n).sum(1, keepdims=True) * n
        press = self.press[self.lanes.kind[lanes]]
        into = (press - (tilt * n).sum(1)) / self.p.hold_lag_s
        rates[lanes] = along + into[:, None] * n

    def _known(self, lanes: np.ndarray) -> np.ndarray:
        """Whether contact can be inferred for lanes (a previous state exists)."""
        if self.prev is None:
            return np.zeros(len(lanes), dtype=bool)
        return ~np.isnan(self.prev[lanes, 0])

    def _contact(self, states: np.ndarray, lanes: np.ndarray | None = None) -> np.ndarray:
        """Inferred contact for the given lanes (all by default) from their previous state."""
        lanes = np.arange(len(self.lanes.kind)) if lanes is None else np.asarray(lanes)
        out = np.zeros(len(lanes), dtype=bool)
        if self.prev is None:
            return out
        known = ~np.isnan(self.prev[lanes, 0])
        out[known] = self.contact_fn(self.prev[lanes[known]], states[known], lanes[known])
        return out

    def _default(self, states: np.ndarray, subgoals: np.ndarray, slow: np.ndarray
                 ) -> np.ndarray:
        """Paper's default policy: tilt slightly toward the subgoal when slower than 1 cm/s
        (``slow``), otherwise leave the tilt unchanged."""
        to_goal = subgoals[:, 0:2] - states[:, 0:2]
        unit = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), 1e-9)
        return np.where(slow[:, None], self.p.default_rate_rad_s * unit, 0.0)

    def _terminate(self, states: np.ndarray, contact: np.ndarray) -> None:
        """End primitives by the paper's rules; ended lanes get kind -1 (select again)."""
        L, p = self.lanes, self.p
        running = L.kind >= 0
        if not running.any():
            return
        pos, vel, goal = states[:, 0:2], states[:, 2:4], L.subgoal[:, 0:2]
        near = p.arrive_fraction * p.marble_radius_cm
        arrived = np.linalg.norm(pos - goal, axis=1) < near
        next_gap = np.linalg.norm(pos + vel * self.dt - goal, axis=1)
        reach_next = next_gap < near
        lo = np.minimum(L.start_pos, goal) - p.bbox_margin_cm
        hi = np.maximum(L.start_pos, goal) + p.bbox_margin_cm
        outside = np.any((pos < lo) | (pos > hi), axis=1)
        contact_change = L.contact_known & (contact != L.contact)
        learn = ~L.contact_known & self._known(np.arange(len(L.kind)))
        L.contact[learn], L.contact_known[learn] = contact[learn], True
        timeout = L.elapsed_s >= p.max_duration_s
        end = running & (arrived | reach_next | outside | contact_change | timeout)
        L.kind[end] = -1
        self.timed_out[end] = timeout[end]


class OnlineContact:
    """:func:`infer_contact` one step at a time for many lanes (for an agent acting online).

    Same evidence and hysteresis as :func:`analyse_contact`, with the per-wall contact state
    kept per lane between calls.
    """

    def __init__(self, geometry: WallGeometry, n_lanes: int, dt: float,
                 params: ContactThresholds = DEFAULT_THRESHOLDS):
        self.geometry, self.dt, self.p = geometry, dt, params
        self.state = np.zeros((n_lanes, len(geometry.capsules) + len(geometry.rects)), bool)

    def reset(self, lanes: np.ndarray) -> None:
        self.state[lanes] = False

    def __call__(self, prev: np.ndarray, now: np.ndarray, lanes: np.ndarray) -> np.ndarray:
        """Contact (k,) during the step from prev (k, 6) to now (k, 6) for the given lanes."""
        p, g = self.p, self.geometry
        r = g.spec.marble_radius_cm
        d0, _ = g.wall_surfaces(prev[:, 0:2])
        d1, pts = g.wall_surfaces(now[:, 0:2])
        near = np.minimum(d0, d1) - r < p.near_tol_cm
        vec = pts - now[:, None, 0:2]
        normal = vec / np.maximum(np.linalg.norm(vec, axis=-1, keepdims=True), 1e-12)
        acc = (now[:, 2:4] - prev[:, 2:4]) / self.dt
        tilt = now[:, 4:6]
        model = ROLL_ACC_CM_S2 * (np.sin(tilt) - p.mu_rr * np.cos(tilt) * np.sign(prev[:, 2:4]))
        res_n = np.einsum("nk,nwk->nw", acc - model, normal)
        v_n = np.einsum("nk,nwk->nw", now[:, 2:4], normal)
        jump = np.linalg.norm(now[:, 0:2] - prev[:, 0:2] - now[:, 2:4] * self.dt,
                              axis=1) > p.jump_cm
        evidence = near & (res_n < -p.res_tol_cm_s2) & ~jump[:, None]
        keep = near & (v_n > -p.sep_speed_cm_s) & ~jump[:, None]
        self.state[lanes] = evidence | (self.state[lanes] & keep)
        return self.state[lanes].any(axis=1)


# --- the loops that played the numpy agent on pymunk lanes (experiments/, before the kernels)
def make_agent(cfg, skills, board, n_lanes: int, dt: float, observer=None,
               memory: NumpyMemory | None = None) -> PrimitiveAgent:
    """An agent playing n_lanes games with the learned skills (several agents may share them);
    *memory*: the skills' memory as the learner reshapes it (``make_learner``)."""
    return PrimitiveAgent(memory or skills.memory, skills.policies, skills.start_range, n_lanes, dt,
                          OnlineContact(board, n_lanes, dt), cfg.execution,
                          walls=board,
                          press_tilt=skills.press_tilt, observer=observer)


def play_agent(agent: PrimitiveAgent, games: MazeGames, n_games: int,
               start_offsets: np.ndarray, path_every: int = 0
               ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Each lane plays one test game to the goal from the start moved by its offset (cm);
    returns (test_game, time_s, falls, finished) and, if path_every > 0, the marble path
    sampled every path_every steps with the falls (for the Fig 6 picture). A deterministic
    agent needs the offsets to make its test games differ."""
    path: list[np.ndarray] = []
    games.reset()
    games.physics.set_lanes(np.arange(games.n), games.board.start + start_offsets)
    agent.reset(np.arange(games.n))
    done = np.zeros(games.n, dtype=bool)
    times, falls = np.zeros(games.n), np.zeros(games.n, dtype=int)
    finished = np.zeros(games.n, dtype=int)
    while not done.all():
        state = games.state()
        rates = agent.act(state)
        res = games.step(np.where(done[:, None], 0.0, rates))
        if path_every:
            sample = np.round(games.t_s / games.dt) % path_every == 0
            live = np.flatnonzero(~done & (sample | res.fell))
            path.append(np.column_stack([live, games.t_s[live], state[live, 0:2],
                                         res.fell[live]]))
        moved = np.flatnonzero(res.fell | res.stalled)
        if len(moved):
            agent.reset(moved)
        ended = res.done & ~done
        times[ended], falls[ended] = games.game_time_s[ended], games.falls[ended]
        finished[ended & ~res.timed_out] = 1
        done |= res.done
    paths = np.concatenate(path) if path else np.zeros((0, 5))
    return (pd.DataFrame({"test_game": np.arange(n_games), "time_s": times, "falls": falls,
                          "finished": finished}),
            pd.DataFrame({"test_game": paths[:, 0].astype(int), "t_s": paths[:, 1],
                          "x_cm": paths[:, 2], "y_cm": paths[:, 3],
                          "fell": paths[:, 4].astype(int)}))


def make_learner(skills, representation: str, settings, reward: PrimitiveReward, seed: int
                 ) -> tuple[PracticeLearner, NumpyMemory]:
    """A practice learner and the skills' memory its Q values reshape (for selection and
    subgoals alike)."""
    X = skills.memory.X_
    q = QTables(X, settings.q) if representation == "table" else QLwpr(X, settings.q, seed)
    return PracticeLearner(q, reward, settings.lanes), \
        NumpyMemory.of(skills.memory).set_scale(q.scale)


def practise(agent: PrimitiveAgent, learner: PracticeLearner, games: MazeGames,
             n_games: int, q: PracticeParams, offsets: np.ndarray) -> pd.DataFrame:
    """Play n_games practice games, games.n at a time, every lane learning into one learner;
    a lane whose game ends starts the next one; game g starts at the board's start moved by
    offsets[g]. Returns (game, time_s, falls) per game."""
    L, board = games.n, games.board
    lanes = np.arange(L)
    games.reset()
    first = lanes[lanes < n_games]
    games.physics.set_lanes(first, board.start + offsets[first])
    agent.reset(lanes)
    learner.new_game(lanes)
    lane_game = np.where(lanes < n_games, lanes, -1)
    active = lane_game >= 0
    learner.enabled[:] = active
    started = int(active.sum())
    rows = []
    while active.any():
        rates = agent.act(games.state())
        res = games.step(np.where(active[:, None], rates, 0.0))
        learner.step(np.where(active, res.progress_cm, 0.0), games.dt)
        trouble = np.flatnonzero(active & (res.fell | res.stalled))
        if len(trouble):
            learner.terminal(trouble, hole=res.fell[trouble], no_progress=res.stalled[trouble])
            agent.reset(trouble)
        goal = np.flatnonzero(active & res.done & ~res.timed_out)
        learner.terminal(goal, goal=True)
        ids = corner_contact(board, games.state(), q, board.spec.marble_radius_cm)
        learner.corner(np.where(active & ~res.done, ids, -1))
        ended = np.flatnonzero(active & res.done)
        for k in ended:
            rows.append((int(lane_game[k]), float(games.game_time_s[k]), int(games.falls[k])))
        if len(ended):
            learner.pending[ended] = False  # a timed-out game's last primitive is dropped
            nxt = np.flatnonzero(np.arange(len(ended)) < n_games - started)
            again, idle = ended[nxt], ended[len(nxt):]
            lane_game[again] = started + np.arange(len(again))
            started += len(again)
            games.reset(again)
            games.physics.set_lanes(again, board.start + offsets[lane_game[again]])
            agent.reset(again)
            learner.new_game(again)
            active[idle] = False
            learner.enabled[idle] = False
    df = pd.DataFrame(rows, columns=["game", "time_s", "falls"]).sort_values("game")
    df["game"] += 1  # game 1 is the first practice game
    return df.reset_index(drop=True)
