"""DIRECT (paper A's direct state-to-action baseline, Fig 10): Q-learning on a grid over the maze
state, its constants, and its learner written once as numba kernels.

Sutton & Barto sec. 6.5 Q-learning on a grid over the 6-D maze state: marble position in 1 cm
cells, velocity in 10 cm/s cells over +-50 cm/s, board angles in 0.01 rad cells over +-0.14 rad
(52,684,800 states, 9 actions: each board angle changes by -0.01, 0 or +0.01 rad per step).
Softmax action choice p(a) ~ exp((Q(a) - Q_init) / t), counter-based uniforms, one sparse table
(``learn.maze.q_values.QTable``) per trial.

Both physics engines' trial loops call the kernels: the compiled engine's fused numba loop
(``experiments.maze.direct_q_compiled``) and the pymunk engine's Python loop over lanes
(``experiments.maze.direct_q``). Per control step: ``act`` (softmax over Q - Q_init with a
counter-based uniform), the game step (the engine's), then ``learn_step`` (the paper's reward,
the terminal rule, the one-step Q update and the next state's row); ``replay`` runs the demo
updates before the first game. ``lanes_act`` / ``lanes_learn`` / ``lanes_rows`` apply them to
several trials' tables (a typed List, one per lane) in one call, because a call from Python
costs more than a lane's step. ``tests/oracles/direct_q_numpy.py`` is the brute-force numpy
reference the tests compare every kernel against.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numba.typed import List
from pydantic import Field

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
from common.params import Params

from .q_values import QTable, visit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # splitmix64's constants
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


# --- the constants, the grid, the demos' actions -----------------------------------------------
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
    (:func:`state_key` maps a state to its index)."""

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


# --- the learner, compiled --------------------------------------------------------------------
class Learner(NamedTuple):
    """The learner's constants in arrays numba can take."""

    lo: np.ndarray  # (6,) lower grid edge per state dimension
    inv_cell: np.ndarray  # (6,)
    top: np.ndarray  # (6,) int64, last cell index
    stride: np.ndarray  # (6,) int64, mixed-radix strides
    rates: np.ndarray  # (9, 2) tilt rate of each action (rad/s)
    q_init: float
    temperature: float
    step_size: float
    discount: float


def learner(board_size_cm: tuple[float, float], p: DirectQParams, dt: float) -> Learner:
    """Pack ``DirectQParams`` (and the control period, for the action rates)."""
    g = StateGrid(board_size_cm, p)
    return Learner(lo=g.lo.copy(), inv_cell=g.inv_cell.copy(), top=g.top.copy(),
                   stride=g.stride.copy(), rates=action_deltas(p) / dt, q_init=p.q_init,
                   temperature=p.temperature, step_size=p.step_size, discount=p.discount)


@njit(cache=True, inline="always")
def state_key(s: np.ndarray, lr: Learner) -> int:
    """The state's index on the ``StateGrid``. DIRECT's tilts are sums of 0.01 rad steps and
    sit exactly on cell edges; the tiny epsilon makes float noise in that sum fall on the same
    side every time."""
    key = 0
    for j in range(6):
        c = int(np.floor((s[j] - lr.lo[j]) * lr.inv_cell[j] + 1e-9))
        c = min(max(c, 0), lr.top[j])
        key += c * lr.stride[j]
    return key


@njit(cache=True, inline="always")
def uniform(stream: np.uint64, counter: int) -> float:
    """A uniform in [0, 1) from a trial's stream key and draw counter (splitmix64: stateless,
    so a trial's draws do not depend on which trials share its process)."""
    z = np.uint64(stream) + (np.uint64(counter) + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / (1 << 53))


@njit(cache=True, inline="always")
def softmax_action(values: np.ndarray, row: int, u: float, q_init: float, temperature: float,
                   cum: np.ndarray) -> int:
    """An action sampled with p(a) ~ exp((Q(a) - q_init) / temperature) from one row of Q values
    (cum: scratch, one per action; row and scratch are passed rather than sliced, as views cost
    reference counting)."""
    n = values.shape[1]
    zmax = -np.inf
    for a in range(n):
        zmax = max(zmax, (values[row, a] - q_init) / temperature)
    acc = 0.0
    for a in range(n):
        acc += np.exp((values[row, a] - q_init) / temperature - zmax)
        cum[a] = acc
    threshold = u * cum[n - 1]
    count = 0
    for a in range(n):
        if cum[a] < threshold:
            count += 1
    return min(count, n - 1)


@njit(cache=True, inline="always")
def q_update(values: np.ndarray, row: int, a: int, reward: float, next_row: int,
             terminal: bool, lr: Learner) -> None:
    """Q(s,a) += step * (r + discount * max_a' Q(s',a') - Q(s,a)); no bootstrap if terminal."""
    future = 0.0
    if not terminal:
        future = values[next_row, 0]
        for b in range(1, values.shape[1]):
            future = max(future, values[next_row, b])
    q = values[row, a]
    values[row, a] = q + lr.step_size * (reward + lr.discount * future - q)


@njit(cache=True, inline="always")
def state_row(t: QTable, s: np.ndarray, lr: Learner) -> tuple[QTable, int]:
    """The row of state s (6,), created at Q_init when new."""
    return visit(t, state_key(s, lr), lr.q_init)


@njit(cache=True, inline="always")
def act(t: QTable, row: int, stream: np.uint64, draw: int, lr: Learner, cum: np.ndarray) -> int:
    """The softmax action in the state of *row*, from the trial's draw number *draw*."""
    return softmax_action(t.values, row, uniform(stream, draw), lr.q_init, lr.temperature, cum)


@njit(cache=True, inline="always")
def reward(progress_cm: float, fell: bool, done: bool, timed_out: bool) -> float:
    """The paper's reward of one step: 10 x cm along the path - 1, -1000 for a fall, 0 at the
    goal (a time-out is not the goal). A fall whose put-down lands in the goal is a fall: the
    rules end that game, but the marble fell (earning the goal's 0 made the holes near the goal
    the table's best moves)."""
    if fell:
        return -1000.0
    return 0.0 if done and not timed_out else 10.0 * progress_cm - 1.0


@njit(cache=True, inline="always")
def terminal(fell: bool, stalled: bool, done: bool, stall_terminal: bool,
             fall_terminal: bool) -> bool:
    """Whether the update must not bootstrap: at a game's end, after a fall with
    ``fall: terminal`` and after a stall with ``stall: terminal``. Otherwise a fall's or a
    stall's update bootstraps from the state the marble is put down in, further on."""
    return done or (fell and fall_terminal) or (stalled and stall_terminal)


@njit(cache=True, inline="always")
def learn_step(t: QTable, lr: Learner, row: int, a: int, state: np.ndarray, progress_cm: float,
               fell: bool, stalled: bool, done: bool, timed_out: bool, stall_terminal: bool,
               fall_terminal: bool) -> tuple[QTable, int]:
    """After action a in the state of *row*, the game step's outcome and the state it left:
    the Q update. Returns the table (grown if it had to) and the row of *state*."""
    t, nxt = state_row(t, state, lr)
    q_update(t.values, row, a, reward(progress_cm, fell, done, timed_out), nxt,
             terminal(fell, stalled, done, stall_terminal, fall_terminal), lr)
    return t, nxt


@njit(cache=True)
def replay(t: QTable, lr: Learner, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
           lengths: np.ndarray, passes: int) -> QTable:
    """Q updates along demo games as if played, ``passes`` times: states (k, L, 6), actions and
    rewards (k, L), lengths (k,) (``experiments.maze.direct_q_demos.padded_demos``); each
    game's last step ends it (terminal)."""
    for _ in range(passes):
        for k in range(lengths.shape[0]):
            m = lengths[k]
            for i in range(m):
                last = i == m - 1
                t, row = state_row(t, states[k, i], lr)
                t, nxt = state_row(t, states[k, i if last else i + 1], lr)
                q_update(t.values, row, actions[k, i], rewards[k, i], nxt, last, lr)
    return t


def lane_tables(tables: list[QTable]) -> List:
    """The tables as the typed List the ``lanes_*`` kernels take (built here, so the drivers
    need not import numba: a module importing numba is part of the compile cache's key)."""
    return List(tables)


@njit(cache=True)
def lanes_rows(tables: List, states: np.ndarray, lanes: np.ndarray, lr: Learner,
               rows: np.ndarray) -> None:
    """``state_row`` for each lane in *lanes*: tables[i] (grown in place in the list) and
    rows[i] from states[i]."""
    for i in lanes:
        tables[i], rows[i] = state_row(tables[i], states[i], lr)


@njit(cache=True)
def lanes_act(tables: List, rows: np.ndarray, streams: np.ndarray, draws: np.ndarray,
              lanes: np.ndarray, lr: Learner, a: np.ndarray) -> None:
    """``act`` for each lane in *lanes*, into a[i], counting its draw."""
    cum = np.empty(lr.rates.shape[0])
    for i in lanes:
        a[i] = act(tables[i], rows[i], streams[i], draws[i], lr, cum)
        draws[i] += 1


@njit(cache=True)
def lanes_learn(tables: List, lr: Learner, rows: np.ndarray, a: np.ndarray, states: np.ndarray,
                progress_cm: np.ndarray, fell: np.ndarray, stalled: np.ndarray,
                done: np.ndarray, timed_out: np.ndarray, lanes: np.ndarray,
                stall_terminal: bool, fall_terminal: bool) -> None:
    """``learn_step`` for each lane in *lanes* (one game step's outcome per lane); rows[i]
    becomes the row of states[i]."""
    for i in lanes:
        tables[i], rows[i] = learn_step(tables[i], lr, rows[i], a[i], states[i], progress_cm[i],
                                        fell[i], stalled[i], done[i], timed_out[i],
                                        stall_terminal, fall_terminal)
