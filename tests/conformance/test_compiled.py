"""The compiled engine against its references: physics against pymunk, game rules against
MazeGames, DIRECT's kernels against the numpy oracle, a fused trial against the lanes (the
kernels' Python loop and the oracle's lockstep lanes), and DIRECT on pymunk against DIRECT on the
compiled engine."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from experiments.maze.config import DirectQConfig
from experiments.maze.direct_q import play_trials, play_trials_compiled
from experiments.paths import resolve_path
from learn.maze import direct_q as jit
from learn.maze import q_values
from learn.maze.direct_q import DirectQParams, StateGrid
from oracles import direct_q_numpy as oracle
from oracles.direct_q_numpy import DirectQ, SparseQTable, softmax_choice, splitmix_uniform
from sim.maze import compiled
from sim.maze.board import Board
from sim.maze.compiled import CompiledMarbleLanes
from sim.maze.game import MazeGames, RuleParams
from sim.maze.physics import MarbleLanes, PhysicsParams

BOARD = Board.load(resolve_path("configs/mazes/labyrinth.yaml"))
COMPILED = PhysicsParams(engine="compiled")


def _random_rates(rng: np.random.Generator, n: int, steps: int, hold: int = 30) -> np.ndarray:
    """Piecewise-constant tilt rates (steps, n, 2) that pin marbles against walls often."""
    return np.repeat(rng.uniform(-2, 2, (steps // hold + 1, n, 2)), hold, axis=0)[:steps]


def test_free_rolling_matches_pymunk_to_rounding() -> None:
    a, b = MarbleLanes(BOARD, 4), CompiledMarbleLanes(BOARD, 4)
    rates = np.array([[0.3, 0.0], [0.0, -0.3], [-0.2, 0.1], [0.0, 0.0]])
    for _ in range(12):  # 0.2 s: nobody reaches a wall
        ra, ca, _ = a.step(rates)
        rb, cb, _ = b.step(rates)
        assert not ca.any() and not cb.any()
        np.testing.assert_array_equal(ra, rb)
    np.testing.assert_allclose(b.pos, a.pos, atol=1e-9)
    np.testing.assert_allclose(b.vel, a.vel, atol=1e-9)


def test_bounce_and_wall_roll_match_pymunk() -> None:
    """Thrown at walls (restitution, friction, resting contact, a corner): same as pymunk."""
    a, b = MarbleLanes(BOARD, 3), CompiledMarbleLanes(BOARD, 3)
    for m in (a, b):
        m.set_lanes(np.arange(3), np.array([[2.0, 20.0], [2.0, 20.0], [25.0, 4.0]]),
                    vel=np.array([[-30.0, 0.0], [-30.0, 8.0], [20.0, -25.0]]))
    rates = np.array([[-1.0, 0.0], [-0.5, 0.5], [1.0, -1.0]])
    bounced = np.zeros(3, dtype=bool)
    for _ in range(90):
        _, ca, _ = a.step(rates)
        _, cb, _ = b.step(rates)
        np.testing.assert_array_equal(ca, cb)
        bounced |= ca
    assert bounced.all()
    np.testing.assert_allclose(b.pos, a.pos, atol=1e-6)
    np.testing.assert_allclose(b.vel, a.vel, atol=1e-5)


def test_wall_contacts_follow_pymunk() -> None:
    """Chaotic wall play over 5 s: the median lane stays within 0.2 mm of pymunk (chaos grows
    rounding differences), contacts agree."""
    n, steps = 12, 300
    a, b = MarbleLanes(BOARD, n), CompiledMarbleLanes(BOARD, n)
    agree, touches = [], 0
    for r in _random_rates(np.random.default_rng(3), n, steps):
        _, ca, ha = a.step(r)
        _, cb, hb = b.step(r)
        agree.append(ca == cb)
        touches += ca.sum()
    err = np.abs(a.pos - b.pos).max(1)
    assert touches > 0.5 * n * steps  # the marbles spent most of the time on walls
    assert np.mean(agree) > 0.98
    assert np.median(err) < 0.02


def test_rect_walls_are_refused() -> None:
    class WithRects:
        rects = np.array([[1.0, 1.0, 2.0, 2.0]])
        source = "board.yaml"

    with pytest.raises(ValueError, match="board.yaml: rects"):
        compiled.constants(WithRects(), COMPILED)  # type: ignore[arg-type]


def test_game_step_matches_maze_games() -> None:
    """The compiled rules give MazeGames' falls, stalls, goal and times on the same physics."""
    n, steps = 6, 1800
    # Short stall and game caps, so stalls, time-outs and new games all happen.
    ref = MazeGames(BOARD, n, COMPILED, RuleParams(no_progress_s=5.0, max_game_s=12.0))
    ga = compiled.game_arrays(ref)
    state, rec = np.zeros((n, 6)), compiled.new_record(n)
    cs = compiled.new_contacts(n, len(ga.physics.walls))
    for i in range(n):
        compiled.new_game(state[i], rec, i, ga.rules)
    events, ends = 0, 0
    rng = np.random.default_rng(5)
    for r in _random_rates(rng, n, steps, hold=20) * 0.5:
        res = ref.step(r)
        for i in range(n):
            prog, fell, stalled, done, timed_out = compiled.game_step(
                state[i], r[i, 0], r[i, 1], rec, cs, i, ga)
            assert (fell, stalled, done, timed_out) == (res.fell[i], res.stalled[i],
                                                         res.done[i], res.timed_out[i])
            assert prog == pytest.approx(res.progress_cm[i], abs=1e-9)
            events += fell + stalled
        np.testing.assert_allclose(state[:, :2], ref.physics.pos, atol=1e-9)
        np.testing.assert_allclose(rec.t_s + rec.penalty_s, ref.game_time_s, atol=1e-9)
        ended = np.flatnonzero(res.done)
        ends += len(ended)
        ref.reset(ended)
        for i in ended:
            compiled.new_game(state[i], rec, i, ga.rules)
    assert events > 0 and ends > 0  # the rules were exercised


def test_game_step_reaches_the_goal_like_maze_games() -> None:
    """Put down just short of the goal and tilted toward it: both end the game there."""
    ref = MazeGames(BOARD, 1, COMPILED)
    ga = compiled.game_arrays(ref)
    goal = BOARD.goal_center
    start = goal + np.array([0.0, 1.5 + BOARD.spec.goal.radius])
    ref.physics.set_lanes(np.array([0]), start)
    ref.d[:] = ref.field(start[None])
    state, rec = np.zeros(6), compiled.new_record(1)
    compiled.new_game(state, rec, 0, ga.rules)
    state[0:2] = start
    rec.d[0] = rec.best_d[0] = ref.d[0]
    cs = compiled.new_contacts(1, len(ga.physics.walls))
    rate = np.array([[0.0, -0.6]])  # tilt toward -y, where the goal is
    for _ in range(120):
        res = ref.step(rate)
        out = compiled.game_step(state, 0.0, -0.6, rec, cs, 0, ga)
        assert out[3] == res.done[0] and out[4] == res.timed_out[0]
        if res.done[0]:
            break
    assert res.done[0] and not res.timed_out[0]


def test_scalar_learner_matches_numpy() -> None:
    p = DirectQParams()
    grid = StateGrid((28.0, 23.5), p)
    lr = jit.learner((28.0, 23.5), p, 1 / 60)
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(-1, 29, 500), rng.uniform(-1, 25, 500),
                              rng.uniform(-60, 60, (500, 2)), rng.uniform(-0.15, 0.15, (500, 2))])
    states[:50, 4:] = np.round(states[:50, 4:], 2)  # tilts on cell edges, as DIRECT's are
    assert [jit.state_key(s, lr) for s in states] == list(oracle.index(grid, states))
    streams = rng.integers(0, 2**63, 20).astype(np.uint64)
    counters = rng.integers(0, 10**6, 20)
    assert [jit.uniform(s, int(c)) for s, c in zip(streams, counters, strict=True)] == \
        list(splitmix_uniform(streams, counters))
    q = rng.normal(-500, 30, (200, 9))
    u = rng.uniform(size=200)
    cum = np.empty(9)
    assert [jit.softmax_action(q, k, u[k], -500.0, 10.0, cum) for k in range(200)] == \
        list(softmax_choice(q, u, -500.0, 10.0))


def test_scalar_table_and_update_match_numpy() -> None:
    p = DirectQParams()
    lr = jit.learner((28.0, 23.5), p, 1 / 60)
    rng = np.random.default_rng(1)
    keys = rng.integers(0, 52_684_800, 40_000)  # repeats and growth past the first capacity
    t = q_values.new_table(p.q_init, capacity=1 << 10)
    ref = SparseQTable(9, p.q_init, capacity=1 << 10)
    rows = []
    for k in keys:
        r = q_values.table_row(t, int(k))
        if r < 0:
            t = q_values.grown(t, p.q_init)
            r = q_values.table_row(t, int(k))
        rows.append(r)
    ref_rows = [int(ref.rows(np.array([k]))[0]) for k in keys]
    assert rows == ref_rows and t.n_rows[0] == len(np.unique(keys))
    assert t.slots.shape[0] == ref.capacity  # grown at the same inserts
    q = DirectQ((28.0, 23.5), 1, np.zeros(1, dtype=np.uint64), p)
    for _ in range(3):
        r0, r1 = rng.integers(0, 50, 2)
        a, rew, term = int(rng.integers(9)), float(rng.normal(0, 50)), bool(rng.random() < .3)
        q.table.rows(np.arange(50))  # rows 0..49 exist in the reference
        q.learn(np.array([r0]), np.array([a]), np.array([rew]), np.array([r1]), np.array([term]))
        jit.q_update(t.values, int(r0), a, rew, int(r1), term, lr)
    np.testing.assert_array_equal(t.values[:50], q.table.values[:50])


def _demo_db(tmp_path) -> str:
    """A tiny demo database: two scripted (not teacher) games in the demos' games.csv form."""
    rows = []
    for game in range(2):
        n = 40 + 10 * game
        t = np.arange(n)
        rows.append(pd.DataFrame({
            "game": game, "x_cm": 1.0 + 0.05 * t, "y_cm": 21.0 - 0.01 * t, "vx_cm_s": 3.0,
            "vy_cm_s": -0.6, "bx_rad": 0.01 * np.minimum(t, 5), "by_rad": 0.0,
            "dbx_rad_s": np.where(t < 5, 0.6, 0.0), "dby_rad_s": 0.0}))
    folder = tmp_path / "demos"
    folder.mkdir()
    pd.concat(rows).to_csv(folder / "games.csv", index=False)
    return str(folder)


@pytest.mark.parametrize(("variant", "stall", "fall"),
                         [("direct", "bootstrap", "terminal"), ("direct", "terminal", "terminal"),
                          ("direct", "bootstrap", "bootstrap"),
                          ("direct_demo", "bootstrap", "terminal")])
def test_fused_trial_equals_lockstep_lanes(tmp_path, variant: str, stall: str, fall: str) -> None:
    """On the same (compiled) physics, a trial in one compiled loop, the kernels' Python loop
    over lanes and the numpy oracle's lockstep lanes play the same games (to the last bit here),
    whichever block a trial runs in, and visit the same states."""
    cfg = DirectQConfig(n_trials=3, n_games=2, demo_games=2, demo_passes=2, stall=stall,
                        fall=fall, demos_dir=_demo_db(tmp_path),
                        rules={"max_game_s": 60.0, "no_progress_s": 5.0})
    ref, q = oracle.play_trials(cfg, variant, [0, 1, 2])
    lanes = play_trials(cfg, variant, [0, 1, 2])
    fused = play_trials_compiled(cfg, variant, [1, 2])
    pd.testing.assert_frame_equal(lanes.games, ref, check_exact=True)
    pd.testing.assert_frame_equal(fused.games, ref[ref.trial > 0].reset_index(drop=True),
                                  check_exact=True)
    assert lanes.memory.visited_states.tolist() == q.visited().tolist()
    assert fused.memory.visited_states.tolist() == q.visited()[1:].tolist()
    assert fused.memory.steps.tolist() == lanes.memory.steps[1:].tolist()
    assert ref.falls.sum() > 0  # the fall rule was exercised


PYMUNK = PhysicsParams(engine="pymunk")


def test_direct_on_pymunk_takes_the_compiled_engines_actions() -> None:
    """The same learner on both engines: one trial's actions agree step for step until the two
    physics' last-bit differences grow (chaos) and change a state's cell (seen after 1,700 to
    7,000 steps, when at all). Then mostly still: the uniform draws are the same."""
    cfg = DirectQConfig(n_trials=3, n_games=3, variants=["direct"], rules={"max_game_s": 60.0})
    n = 3000
    fused = play_trials_compiled(cfg, "direct", [0, 1, 2], n_trace=n)
    lanes = play_trials(cfg.model_copy(update={"physics": PYMUNK}), "direct", [0, 1, 2],
                        n_trace=n)
    assert (fused.actions >= 0).all()  # every trial played n steps: the trace is full
    np.testing.assert_array_equal(lanes.actions[:, :1000], fused.actions[:, :1000])
    assert np.mean(lanes.actions == fused.actions) > 0.95
    assert len(np.unique(fused.actions)) == 9  # the softmax explored: the comparison says much


def test_direct_on_pymunk_plays_like_the_compiled_engine() -> None:
    """Statistically: time to goal and falls per game over short trials agree within 3 standard
    errors, and the tables grow alike (chaos makes some games differ bit for bit)."""
    cfg = DirectQConfig(n_trials=8, n_games=3, variants=["direct"],
                        rules={"max_game_s": 120.0, "no_progress_s": 10.0})
    trials = list(range(8))
    fused = play_trials_compiled(cfg, "direct", trials)
    lanes = play_trials(cfg.model_copy(update={"physics": PYMUNK}), "direct", trials)
    for col in ("time_s", "falls"):
        a, b = fused.games[col].to_numpy(float), lanes.games[col].to_numpy(float)
        se = np.hypot(a.std(ddof=1), b.std(ddof=1)) / np.sqrt(len(a))
        assert abs(a.mean() - b.mean()) < 3 * se, col
    va, vb = fused.memory.visited_states, lanes.memory.visited_states
    assert abs(va.mean() - vb.mean()) < 0.1 * va.mean()
