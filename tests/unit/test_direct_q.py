"""learn.maze.direct_q and maze direct-q: discretisation, sparse table, update, softmax, reward,
lanes; the kernels against the numpy oracle (tests/oracles/direct_q_numpy.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from cli.maze import main
from experiments.maze.config import DirectQConfig
from experiments.maze.direct_q import play_trials
from learn.maze import direct_q as jit
from learn.maze import q_values
from learn.maze.direct_q import DirectQParams, StateGrid, action_deltas, replay_actions
from oracles.direct_q_numpy import (
    DirectQ,
    SparseQTable,
    cells,
    index,
    rewards,
    softmax_choice,
    softmax_probabilities,
    splitmix_uniform,
    terminals,
)
from sim.maze.game import StepResult

P = DirectQParams()


def test_grid_size_matches_paper() -> None:
    grid = StateGrid((28.0, 23.5), P)
    assert list(grid.n) == [28, 24, 10, 10, 28, 28]
    assert grid.n_states == 52_684_800
    assert grid.n_states * 9 == 474_163_200


def test_cells_at_edges_and_bounds() -> None:
    grid = StateGrid((28.0, 23.5), P)
    s = np.array([
        [0.0, 0.0, -50.0, -50.0, -0.14, -0.14],   # lower bounds -> cell 0
        [0.999, 1.0, -40.0, -40.001, -0.13, 0.0],  # just below / on edges
        [27.99, 23.49, 49.9, 50.0, 0.14, 0.14],   # upper bounds clip to the last cell
        [-3.0, 30.0, -80.0, 90.0, -0.2, 0.2],     # outside: clipped
    ])
    c = cells(grid, s)
    assert c[0].tolist() == [0, 0, 0, 0, 0, 0]
    assert c[1].tolist() == [0, 1, 1, 0, 1, 14]
    assert c[2].tolist() == [27, 23, 9, 9, 27, 27]
    assert c[3].tolist() == [0, 23, 0, 9, 0, 27]
    # Tilts built from 0.01 rad steps land in the same cell despite float noise.
    tilt = np.cumsum(np.full(7, 0.01))[-1]  # 0.07000000000000001-ish
    assert cells(grid, np.array([[1, 1, 0, 0, tilt, -tilt]]))[0, 4:].tolist() == [21, 7]
    # Index is a bijection on cells.
    assert index(grid, s[:1])[0] == 0
    assert index(grid, s[2:3])[0] == grid.n_states - 1
    # The kernel keys these edge cases as the oracle does.
    lr = jit.learner((28.0, 23.5), P, 1 / 60)
    edges = np.vstack([s, [[1, 1, 0, 0, tilt, -tilt]]])
    assert [jit.state_key(x, lr) for x in edges] == list(index(grid, edges))


def test_actions_and_demo_replay() -> None:
    """The replayed board follows the teacher's within one step, on a real teacher game: the
    old per-step rounding kept 96-98% of steps at "no change" and its board stayed level."""
    d = action_deltas(P)
    assert d.shape == (9, 2) and np.allclose(d[4], 0) and np.allclose(d[0], [-0.01, -0.01])
    path = np.array([[0.0, 0.0], [0.004, -0.006], [0.011, -0.012], [0.013, -0.004],
                     [0.001, 0.0]])
    a = replay_actions(path, P)
    assert np.allclose(d[a], [[0, 0], [0.01, -0.01], [0, 0], [0, 0.01]])  # held in a step
    from sim.maze.board import Board
    from sim.maze.teacher import TeacherParams, play_game

    board = Board.load(Path(__file__).resolve().parents[2] / "configs/mazes/labyrinth.yaml")
    tilts = play_game(board, TeacherParams(), np.random.default_rng(3))["steps"][:, 5:7]
    board_path = tilts[0] + np.concatenate([np.zeros((1, 2)),
                                            np.cumsum(d[replay_actions(tilts, P)], 0)])
    assert np.abs(board_path - tilts).max() < P.angle_step_rad + 1e-12
    assert np.abs(tilts).max() > 0.03  # the teacher did tilt: the test says something
    assert (replay_actions(tilts, P) != 4).mean() > 0.05


def test_sparse_table_inserts_once_and_grows() -> None:
    t = SparseQTable(9, -500.0, capacity=16)
    rng = np.random.default_rng(0)
    keys = rng.integers(0, 10**12, 5000)
    rows = t.rows(keys)
    assert t.n_rows == len(np.unique(keys))
    assert np.array_equal(t.rows(keys), rows)  # stable
    # Same key -> same row, different keys -> different rows.
    _, first = np.unique(keys, return_index=True)
    assert len(np.unique(rows[first])) == len(first)
    assert np.all(t.values[rows] == -500.0)
    dup = np.array([7, 7, 7, 8], dtype=np.int64)
    r = t.rows(dup)
    assert r[0] == r[1] == r[2] != r[3]


def test_q_update_against_hand_computation() -> None:
    q = DirectQ((28.0, 23.5), 1, np.array([1], dtype=np.uint64))
    lr = jit.learner((28.0, 23.5), P, 1 / 60)
    t = q_values.new_table(P.q_init)
    s = np.array([[5.0, 5.0, 0.0, 0.0, 0.0, 0.0]])
    s2 = np.array([[6.0, 5.0, 0.0, 0.0, 0.0, 0.0]])
    r1, r2 = q.rows(s), q.rows(s2)
    t, k1 = jit.state_row(t, s[0], lr)
    t, k2 = jit.state_row(t, s2[0], lr)
    q.table.values[r2[0]] = t.values[k2] = np.linspace(-510, -490, 9)  # max -490
    q.learn(r1, np.array([3]), np.array([4.0]), r2, np.array([False]))
    jit.q_update(t.values, k1, 3, 4.0, k2, False, lr)
    want = -500 + 0.2 * (4.0 + 0.999 * -490 - -500)
    assert q.table.values[r1[0], 3] == pytest.approx(want)
    assert t.values[k1, 3] == pytest.approx(want)
    q.learn(r1, np.array([5]), np.array([-1000.0]), r2, np.array([True]))  # terminal: no future
    jit.q_update(t.values, k1, 5, -1000.0, k2, True, lr)
    assert q.table.values[r1[0], 5] == pytest.approx(-500 + 0.2 * (-1000 + 500))
    assert t.values[k1, 5] == pytest.approx(-500 + 0.2 * (-1000 + 500))


def test_softmax_probabilities_and_sampling() -> None:
    qv = np.array([[-500.0, -490.0, -520.0]])
    p = softmax_probabilities(qv, -500.0, 10.0)
    e = np.exp(np.array([0.0, 1.0, -2.0]))
    assert np.allclose(p[0], e / e.sum())
    u = splitmix_uniform(np.full(20000, 12345, dtype=np.uint64), np.arange(20000))
    assert 0 <= u.min() and u.max() < 1 and abs(u.mean() - 0.5) < 0.01
    a = softmax_choice(np.repeat(qv, 20000, 0), u, -500.0, 10.0)
    freq = np.bincount(a, minlength=3) / len(a)
    assert np.allclose(freq, p[0], atol=0.01)
    # The kernels draw the same uniforms and, from them, the same actions.
    cum = np.empty(3)
    ka = [jit.softmax_action(qv, 0, jit.uniform(np.uint64(12345), k), -500.0, 10.0, cum)
          for k in range(20000)]
    assert np.array_equal(ka, a)


def test_reward_and_terminal_kernels_match_the_oracle() -> None:
    """Every combination of a step's outcome flags: the kernels' reward and terminal rule are the
    oracle's (-1000 on a fall, also one put down in the goal; 10 x progress - 1; 0 at the goal
    but not on a time-out)."""
    flags = np.array(np.meshgrid(*[[False, True]] * 4, indexing="ij")).reshape(4, -1)
    fell, stalled, done, timed_out = flags
    timed_out = timed_out & done  # a time-out ends the game
    n = flags.shape[1]
    progress = np.random.default_rng(0).normal(0, 0.3, n)
    res = StepResult(np.zeros((n, 2)), np.zeros(n, bool), progress, fell, stalled, done,
                     timed_out)
    for stall_terminal in (False, True):
        for fall_terminal in (False, True):
            want_r = rewards(res)
            want_t = terminals(res, stall_terminal, fall_terminal)
            for i in range(n):
                assert jit.reward(progress[i], fell[i], done[i], timed_out[i]) == want_r[i]
                assert jit.terminal(fell[i], stalled[i], done[i], stall_terminal,
                                    fall_terminal) == want_t[i]
            assert want_t.any() and not want_t.all()
            # a fall that is not done ends the bootstrap exactly when falls are terminal
            assert (want_t[fell & ~done & ~stalled] == fall_terminal).all()
    assert set(want_r) > {0.0, -1000.0} and (want_r[fell] == -1000.0).all()


def test_reward_per_step_in_play() -> None:
    """The learner's reward is 10 x cm along the path - 1, -1000 on a fall (env shares it)."""
    import gymnasium as gym

    import sim  # noqa: F401

    env = gym.make("MarbleMaze-v0").unwrapped
    env.reset(seed=0)
    d0 = float(env.games.field(env.games.state()[:, :2])[0])
    _, r, *_ = env.step(np.array([0.6, 0.0]))
    d1 = float(env.games.field(env.games.state()[:, :2])[0])
    assert r == pytest.approx(10 * (d0 - d1) - 1)


@pytest.mark.parametrize("engine", ["pymunk", "compiled"])
def test_lanes_equal_a_trial_run_alone(engine: str) -> None:
    cfg = DirectQConfig(n_trials=3, n_games=1, variants=["direct"],
                        rules={"max_game_s": 40.0}, physics={"engine": engine})
    together = play_trials(cfg, "direct", [0, 1, 2]).games
    alone = play_trials(cfg, "direct", [1]).games
    pd.testing.assert_frame_equal(together[together.trial == 1].reset_index(drop=True),
                                  alone.reset_index(drop=True))
    assert together.groupby("trial").time_s.first().nunique() > 1  # trials differ


def test_cli_smoke(tmp_path: Path) -> None:
    # Practice curves as `maze practice` writes them (games from 1), overlaid on the figure.
    pd.DataFrame({"method": "primitives", "trial": [0, 0, 1, 1], "game": [1, 2, 1, 2],
                  "time_s": [90.0, 80.0, 70.0, 60.0], "falls": 0}).to_csv(
        tmp_path / "curves.csv", index=False)
    args = ["direct-q", "--scale", "smoke", "--out", str(tmp_path / "dq"), "--workers", "1",
            "--set", "rules.max_game_s=30", "--set", "variants=[direct]",
            "--set", f"practice_curves={tmp_path / 'curves.csv'}"]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    df = pd.read_csv(tmp_path / "dq" / "fig10.csv")
    assert list(df.columns) == ["method", "trial", "game", "time_s", "falls"]
    assert len(df) == 4 and set(df.method) == {"direct"}
    for f in ("fig10.png", "report.md", "manifest.json", "memory.csv", "claims.csv"):
        assert (tmp_path / "dq" / f).exists()
    curves = pd.read_csv(tmp_path / "dq" / "fig10_curves.csv")
    prim = curves[curves.method == "primitives"].set_index("game")
    assert prim.mean_s[0] == pytest.approx(80.0)  # game 1 = DIRECT's game index 0
    assert "| primitives |" in (tmp_path / "dq" / "report.md").read_text()
    claims = pd.read_csv(tmp_path / "dq" / "claims.csv", keep_default_na=False)
    assert set(claims.verdict) <= {"agrees", "disagrees", "unclear", "n/a"}
    assert (claims.scale == "smoke").all() and "primitives learn much faster early" in set(
        claims.claim)


def _games(rng: np.random.Generator, method: str, trials: int, n: int, start: float,
           end: float) -> pd.DataFrame:
    """Synthetic games: time falling linearly from start to end, noise 5 s."""
    game = np.tile(np.arange(n), trials)
    mean = start + (end - start) * game / (n - 1)
    return pd.DataFrame({"method": method, "trial": np.repeat(np.arange(trials), n),
                         "game": game, "time_s": mean + rng.normal(0, 5, len(game)),
                         "falls": 0})


def test_fig10_claims_follow_the_data() -> None:
    """The verdicts come from the games: DIRECT that improves and catches up, demos that help,
    agree; DIRECT that gets slower and demos that do nothing disagree (30 trials as at paper
    scale)."""
    from experiments.maze.direct_q_report import fig10_claims

    rng = np.random.default_rng(0)
    cfg = DirectQConfig(n_trials=30, n_games=1200)
    prim = _games(rng, "primitives", 30, 300, 100.0, 60.0)
    good = pd.concat([_games(rng, "direct", 30, 1200, 180.0, 50.0),
                      _games(rng, "direct_demo", 30, 1200, 150.0, 50.0)])
    flat = pd.concat([_games(rng, "direct", 30, 1200, 180.0, 185.0),
                      _games(rng, "direct_demo", 30, 1200, 180.0, 185.0)])
    verdicts = {}
    for name, df in (("good", good), ("flat", flat)):
        verdicts[name] = {c.claim: c.verdict for c in fig10_claims(cfg, df, prim)}
    assert set(verdicts["good"].values()) == {"agrees"}
    assert verdicts["flat"] == {
        "primitives learn much faster early": "agrees",
        "`direct` improves with practice": "disagrees",
        "`direct_demo` improves with practice": "disagrees",
        "DIRECT catches up after more than 1,000 games": "disagrees",
        "human games help DIRECT start": "disagrees"}
    without = fig10_claims(cfg, flat, None)  # no primitive curves: those claims are not made
    assert {c.claim for c in without} == {"`direct` improves with practice",
                                          "`direct_demo` improves with practice",
                                          "human games help DIRECT start"}


def test_cli_rejects_unknown_variant(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["direct-q", "--scale", "smoke", "--out", str(tmp_path / "x"),
                                    "--set", "variants=[nope]"])
    assert res.exit_code == 2 and "variants" in res.output and not (tmp_path / "x").exists()


def test_cli_refuses_rect_walls_on_the_compiled_engine(tmp_path: Path) -> None:
    board = tmp_path / "board.yaml"
    board.write_text((Path(__file__).parents[2] / "configs/mazes/labyrinth.yaml").read_text()
                     + "rects:\n  - [20.0, 1.0, 21.0, 2.0]\n")
    res = CliRunner().invoke(main, ["direct-q", "--scale", "smoke", "--out", str(tmp_path / "x"),
                                    "--set", f"board={board}"])
    assert res.exit_code == 2 and "physics.engine" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "x").exists()


def test_cli_refuses_a_grid_too_fine_for_32_bit_keys(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["direct-q", "--scale", "smoke", "--out", str(tmp_path / "x"),
                                    "--set", "learner.position_cell_cm=0.01"])
    assert res.exit_code == 2 and "learner" in res.output and "2^31" in res.output
    assert not (tmp_path / "x").exists()
