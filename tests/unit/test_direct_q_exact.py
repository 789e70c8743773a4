"""DIRECT's learner against known answers: the real kernels (``learn.maze.direct_q``: the softmax
choice ``act``, ``learn_step`` with the paper's reward, the terminal rule and the Q update, and
the sparse table with its growth) learn small discrete problems whose optimal Q is computed
exactly here, by policy iteration on the same transitions; and their choices follow the softmax
formula p(a) ~ exp((Q(a) - Q_init) / t), written out here again.

The problems: a chain (3 actions: back, stay, forward; the goal at the end), and a grid with the
9 joint actions (each coordinate -1, 0, +1 cm), a hole whose cells put the marble down further
on with the fall's -1000. States are cells of the learner's own grid (1 cm cells; the marble at
rest, the board level), so the kernels key them exactly as in a game.

Mutants of ``learn.maze.direct_q`` tried once (not committed), each failing these tests:
- the update bootstrapping from the mean of the next state's row instead of its max, or
  without the ``- Q`` term (the learned values leave Q* by 10^4-10^5); a discount of 1 or
  0.99 in the update instead of ``lr.discount`` (by 0.17-0.19 and 1.6-1.7); the terminal
  rule ignoring ``fall`` either way (by 28, the put-down cell's value);
- the softmax dividing by 2 t, or taking exp(-(Q - Q_init) / t) (the choice frequencies' chi^2
  p-value below 1e-50; the sign flip also leaves the grid's values off Q*).
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from scipy.stats import chisquare

from learn.maze import direct_q as jit
from learn.maze.direct_q import DirectQParams, Learner, act, learn_step, state_row
from learn.maze.q_values import QTable, new_table, table_find

GAMMA = 0.999  # the paper's discount, written out (not read from the params under test)
Q_INIT = -500.0


class Problem:
    """A deterministic problem on cells of a (width x height) cm board: per cell and action the
    next cell (the put-down cell after a fall), the progress in cm along the path, and whether
    the step falls or reaches the goal."""

    def __init__(self, width: int, height: int, n_actions: int):
        self.width, self.height = width, height
        n = width * height
        self.nxt = np.zeros((n, n_actions), dtype=np.int64)
        self.progress = np.zeros((n, n_actions))
        self.fell = np.zeros((n, n_actions), dtype=np.bool_)
        self.done = np.zeros((n, n_actions), dtype=np.bool_)
        self.states = np.array([[x + 0.5, y + 0.5, 0.0, 0.0, 0.0, 0.0]
                                for x in range(width) for y in range(height)])
        self.playable = np.ones(n, dtype=np.bool_)  # cells the marble can be in and act from

    def cell(self, x: int, y: int) -> int:
        return x * self.height + y


def chain(length: int = 8) -> Problem:
    """Cells 0..length-1 in a row, the goal at cell length - 1 (reaching it ends the game);
    actions: back, stay, forward (a wall before cell 0)."""
    p = Problem(length, 1, 3)
    for x in range(length - 1):
        for a, dx in enumerate((-1, 0, 1)):
            x2 = min(max(x + dx, 0), length - 1)
            p.nxt[x, a], p.progress[x, a], p.done[x, a] = x2, x2 - x, x2 == length - 1
    p.playable[length - 1] = False
    return p


def holed_grid() -> Problem:
    """6 x 4 cm, the goal at (5, 3), distance along the path = Manhattan distance to it; the
    9 joint actions move each coordinate by -1, 0 or +1 cm (walls at the edges); a hole over
    (2, 1) and (2, 2): stepping into it puts the marble down at (3, 1), further on."""
    p = Problem(6, 4, 9)
    goal, hole, put_down = (5, 3), {(2, 1), (2, 2)}, (3, 1)
    dist = {(x, y): abs(goal[0] - x) + abs(goal[1] - y) for x in range(6) for y in range(4)}
    for (x, y), d in dist.items():
        c = p.cell(x, y)
        if (x, y) == goal or (x, y) in hole:
            p.playable[c] = False
            continue
        for a in range(9):
            x2, y2 = min(max(x + a // 3 - 1, 0), 5), min(max(y + a % 3 - 1, 0), 3)
            fell = (x2, y2) in hole
            if fell:
                x2, y2 = put_down
            p.nxt[c, a], p.fell[c, a] = p.cell(x2, y2), fell
            p.progress[c, a] = d - dist[x2, y2]
            p.done[c, a] = (x2, y2) == goal
    return p


def optimal_q(p: Problem, fall_terminal: bool = True, gamma: float = GAMMA) -> np.ndarray:
    """Q* by policy iteration (exact linear solves): the paper's reward (10 x cm along the path
    - 1 per step, -1000 for a fall, 0 at the goal), no future after the goal, nor after a fall
    when falls are terminal."""
    r = np.where(p.fell, -1000.0, np.where(p.done, 0.0, 10.0 * p.progress - 1.0))
    go_on = ~p.done & ~(p.fell & fall_terminal) & p.playable[:, None]
    n = len(r)
    policy = np.zeros(n, dtype=np.int64)
    for _ in range(100):
        a = policy
        m = np.eye(n)
        rows = np.flatnonzero(go_on[np.arange(n), a])
        m[rows, p.nxt[rows, a[rows]]] -= gamma
        v = np.linalg.solve(m, np.where(p.playable, r[np.arange(n), a], 0.0))
        q = r + gamma * go_on * v[p.nxt]
        better = q.argmax(axis=1)
        stable = q[np.arange(n), better] <= q[np.arange(n), policy] + 1e-12
        if stable.all():
            return q
        policy = np.where(stable, policy, better)
    raise AssertionError("policy iteration did not converge")


@njit(cache=True)
def _learn(t: QTable, lr: Learner, states: np.ndarray, nxt: np.ndarray, progress: np.ndarray,
           fell: np.ndarray, done: np.ndarray, starts: np.ndarray, stream: np.uint64,
           n_games: int, max_steps: int, fall_terminal: bool) -> QTable:
    """Games from the given start cells (one per game), each action chosen by ``act`` and
    learned from by ``learn_step``, as ``experiments.maze.direct_q_compiled`` plays a game
    around the marble's physics; a game ends at the goal or after max_steps."""
    cum = np.empty(nxt.shape[1])
    draws = 0
    for game in range(n_games):
        c = starts[game]
        t, row = state_row(t, states[c], lr)
        for _ in range(max_steps):
            a = act(t, row, stream, draws, lr, cum)
            draws += 1
            t, row = learn_step(t, lr, row, a, states[nxt[c, a]], progress[c, a], fell[c, a],
                                False, done[c, a], False, False, fall_terminal)
            if done[c, a]:
                break
            c = nxt[c, a]
    return t


def learned_q(p: Problem, temperature: float, n_games: int, fall_terminal: bool = True,
              seed: int = 7) -> np.ndarray:
    """Q of every cell after n_games games of the kernels at the given temperature, each from a
    random playable cell (so that every cell is learned); NaN for cells never visited."""
    lr = jit.learner((float(p.width), float(p.height)), DirectQParams(temperature=temperature),
                     1 / 60)
    t = new_table(Q_INIT, capacity=4, n_values=p.nxt.shape[1])  # tiny: the table must grow
    starts = np.random.default_rng(seed).choice(np.flatnonzero(p.playable), n_games)
    t = _learn(t, lr, p.states, p.nxt, p.progress, p.fell, p.done, starts, np.uint64(seed),
               n_games, 200, fall_terminal)
    q = np.full(p.nxt.shape, np.nan)
    for c, s in enumerate(p.states):
        row = table_find(t, jit.state_key(s, lr))
        if row >= 0:
            q[c] = t.values[row]
    return q


@njit(cache=True)
def _choices(t: QTable, row: int, lr: Learner, stream: np.uint64, n: int) -> np.ndarray:
    """n actions drawn by ``act`` in the state of *row*."""
    cum = np.empty(t.values.shape[1])
    out = np.empty(n, dtype=np.int64)
    for k in range(n):
        out[k] = act(t, row, stream, k, lr, cum)
    return out


TOL = 1e-6  # deterministic problems: Q-learning with a constant step converges exactly


def _assert_learned(q: np.ndarray, want: np.ndarray, p: Problem) -> None:
    err = np.abs(q[p.playable] - want[p.playable])
    assert err.max() < TOL, f"max |Q - Q*| = {err.max():.3g}"


def test_chain_learns_the_optimal_q() -> None:
    """Every action of every cell reaches Q* when the choices explore enough (t = 100); at the
    paper's t = 10 the values of the actions it keeps choosing do (the greedy policy and its
    values are Q*'s), while the back moves, once below, are never tried again."""
    p = chain()
    want = optimal_q(p)
    _assert_learned(learned_q(p, 100.0, 2000), want, p)
    q10 = learned_q(p, 10.0, 2000)
    ok = p.playable
    assert np.abs(q10[ok].max(1) - want[ok].max(1)).max() < TOL
    assert (q10[ok].argmax(1) == want[ok].argmax(1)).all()
    # The tolerance separates the paper's discount from its neighbours.
    for gamma in (0.9999, 0.99):
        assert np.abs(optimal_q(p, gamma=gamma) - want)[ok].max() > 100 * TOL


@pytest.mark.parametrize("fall", ["terminal", "bootstrap"])
def test_grid_with_a_hole_learns_the_optimal_q(fall: str) -> None:
    """The grid's hole puts the marble down further on with -1000. With ``fall: terminal`` the
    fall ends the bootstrap, so a fall's Q* is -1000 exactly; with ``bootstrap`` it is -1000
    plus the discounted value of the put-down cell. Either way the learner's table (grown from
    4 slots) reaches Q* for every action of every cell."""
    p = holed_grid()
    fall_terminal = fall == "terminal"
    want = optimal_q(p, fall_terminal)
    q = learned_q(p, 1000.0, 2000, fall_terminal)
    _assert_learned(q, want, p)
    put_down = want[p.cell(3, 1)].max()
    assert np.allclose(q[p.fell], -1000.0 + (0.0 if fall_terminal else GAMMA * put_down))
    # The tolerance tells the two fall rules apart, and the discount from its neighbours.
    assert np.abs(optimal_q(p, not fall_terminal) - want)[p.playable].max() > 100 * TOL
    for gamma in (0.9999, 0.99):
        gq = optimal_q(p, fall_terminal, gamma=gamma)
        assert np.abs(gq - want)[p.playable].max() > 100 * TOL


def _chi2_p(draws: np.ndarray, probs: np.ndarray) -> float:
    """Chi^2 goodness of fit of the drawn actions to probs; actions expected fewer than 5
    times are pooled (and, when the pool is expected fewer than 5 times, must stay rare)."""
    n = len(draws)
    counts = np.bincount(draws, minlength=len(probs))
    big = probs * n >= 5
    obs, exp = list(counts[big]), list(probs[big] * n)
    rest_obs, rest_exp = counts[~big].sum(), probs[~big].sum() * n
    if rest_exp >= 5:
        obs.append(rest_obs)
        exp.append(rest_exp)
    else:
        assert rest_obs <= 10
    return float(chisquare(obs, np.array(exp) * sum(obs) / sum(exp)).pvalue)


def test_choices_follow_the_softmax() -> None:
    """From the learned grid's rows, ``act`` draws each action with p(a) = exp((Q(a) - Q_init)
    / t) / sum_b exp((Q(b) - Q_init) / t) (chi^2, 20,000 draws per cell and temperature), at
    the paper's t = 10 and at t = 2. The rows' values differ by 1-2 between moves (10 x cm of
    progress is worth the same by any route, so only the steps' -1 and the discount tell moves
    apart) and by ~1000 for the hole's: at t = 10 the moves are near uniform, at t = 2 not."""
    p = holed_grid()
    lr = jit.learner((6.0, 4.0), DirectQParams(temperature=1000.0), 1 / 60)
    starts = np.random.default_rng(7).choice(np.flatnonzero(p.playable), 2000)
    t = _learn(new_table(Q_INIT, 4, 9), lr, p.states, p.nxt, p.progress, p.fell, p.done,
               starts, np.uint64(7), 2000, 200, True)
    assert DirectQParams().temperature == 10.0 and DirectQParams().q_init == Q_INIT
    for temperature in (10.0, 2.0):
        draw_lr = jit.learner((6.0, 4.0), DirectQParams(temperature=temperature), 1 / 60)
        for x, y in ((0, 1), (1, 1), (3, 2), (4, 2)):
            row = table_find(t, jit.state_key(p.states[p.cell(x, y)], lr))
            z = (t.values[row] - Q_INIT) / temperature
            probs = np.exp(z - z.max()) / np.exp(z - z.max()).sum()
            draws = _choices(t, row, draw_lr, np.uint64(1000 + x * 10 + y), 20_000)
            assert _chi2_p(draws, probs) > 1e-3, (temperature, x, y)
            if temperature == 2.0:  # the formula's shape, not only its support, is tested
                assert probs.max() > 2 * probs[probs > 1e-6].min()
