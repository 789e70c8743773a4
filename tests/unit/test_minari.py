"""maze export-minari and lagr export-minari: databases round-trip through Minari."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from cli.lagr import main as lagr_main
from cli.maze import main as maze_main
from experiments.maze.data import GAME_COLUMNS, write_database
from experiments.maze.minari_export import game_episode
from sim.maze.board import Board
from sim.maze.env import DEFAULT_BOARD, MarbleMazeEnv
from sim.maze.game import MazeGames, RuleParams
from sim.maze.lanes import make_lanes
from sim.maze.physics import PhysicsParams
from sim.maze.teacher import TeacherParams, play_game

minari = pytest.importorskip("minari")
COMPILED = PhysicsParams(engine="compiled")


@pytest.fixture(scope="module")
def database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two teacher games on the compiled engine, in maze demos' format."""
    board = Board.load(DEFAULT_BOARD)
    games = MazeGames(board, 1, COMPILED)
    rows, summary = [], []
    for g in range(2):
        out = play_game(board, TeacherParams(), np.random.default_rng(10 + g), games=games)
        assert out["finished"]
        df = pd.DataFrame(out["steps"], columns=GAME_COLUMNS[1:])
        df.insert(0, "game", g)
        df["contact"] = df["contact"].astype(int)
        rows.append(df)
        summary.append({"game": g, "time_s": out["time_s"], "falls": out["falls"],
                        "attempts": 1})
    folder = tmp_path_factory.mktemp("db")
    write_database(folder, pd.concat(rows, ignore_index=True), pd.DataFrame(summary),
                   board="configs/mazes/labyrinth.yaml", physics=COMPILED, rules=RuleParams())
    return folder


def test_teacher_database_round_trip(database: Path, tmp_path: Path,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "minari"
    args = ["export-minari", "--demos", str(database), "--root", str(root)]
    res = CliRunner().invoke(maze_main, args)
    assert res.exit_code == 0, res.output
    assert "lfo-lab/maze-labyrinth/teacher-v0" in res.output
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    ds = minari.load_dataset("lfo-lab/maze-labyrinth/teacher-v0")
    games = pd.read_csv(database / "games.csv")
    assert ds.total_episodes == 2 and ds.total_steps == len(games)
    board = Board.load(DEFAULT_BOARD)
    for ep, (_, g) in zip(ds.iterate_episodes(), games.groupby("game"), strict=True):
        states = g[["x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "bx_rad", "by_rad"]].to_numpy()
        assert np.array_equal(ep.observations[:-1], states.astype(np.float32))
        assert np.array_equal(ep.actions, g[["dbx_rad_s", "dby_rad_s"]].to_numpy(np.float32))
        assert ep.terminations[-1] and not ep.terminations[:-1].any()
        assert not ep.truncations.any()
        assert board.in_goal(ep.observations[-1:, :2])[0]  # the re-simulated last step
        assert ep.infos["is_success"][-1] and ep.infos["contact"][1:-1].sum() == g.contact[
            :-1].sum()
        # The rewards are the env's: replaying the applied rates from the same start on the
        # same engine gives them (until the replay's last-bit tilt rounding adds up).
        env = MarbleMazeEnv(engine="compiled")
        env.reset()
        env.games.place(np.zeros(1, dtype=np.int64), states[:1])
        rates = g[["dbx_rad_s", "dby_rad_s"]].to_numpy()  # float64, as recorded
        replay = np.array([env.step(a)[1] for a in rates[:300]])
        assert np.abs(replay - ep.rewards[:300]).max() < 1e-6
        # No fall: the return is 10 x the path from start to goal - 1 per step.
        d = env.games.field(ep.observations[[0, -1], :2].astype(float))
        assert ep.rewards.sum() == pytest.approx(10 * (d[0] - d[1]) - len(ep.rewards), abs=0.01)
    env = ds.recover_environment()
    assert env.unwrapped.engine == "compiled" and env.unwrapped.board.spec.name == "labyrinth"
    again = CliRunner().invoke(maze_main, args)
    assert again.exit_code == 2 and "already exists" in again.output
    assert len(again.output.strip().splitlines()) == 1
    assert CliRunner().invoke(maze_main, [*args, "--force"]).exit_code == 0


def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path) -> None:
    root = tmp_path / "minari"
    res = CliRunner().invoke(maze_main, ["export-minari", "--demos", str(tmp_path / "none"),
                                         "--root", str(root)])
    assert res.exit_code == 2 and res.output.startswith("error: ")
    assert len(res.output.strip().splitlines()) == 1 and not root.exists()
    res = CliRunner().invoke(lagr_main, ["export-minari", "--models", str(tmp_path),
                                         "--root", str(root)])
    assert res.exit_code == 2 and "no model_" in res.output and not root.exists()


def test_put_down_steps_are_replayed() -> None:
    """A step after which the rules put the marble down: a fall (-1000) or, without the
    summary's fall, a stall; the replay decides where the summary cannot."""
    board = Board.load(DEFAULT_BOARD)
    lanes = make_lanes(board, 1, COMPILED, RuleParams())
    hole = board.holes[0]
    steps = np.array([[hole[0] - 1.0, hole[1], 30.0, 0, 0, 0],  # rolls into the hole
                      [12.0, 20.0, 0, 0, 0, 0],  # put down: at rest, level
                      [12.0, 20.0, 0.5, 0, 0.001, 0]])
    rates = np.zeros((3, 2))
    for falls in (1, 0):
        ep = game_episode(steps, rates, np.zeros(3), falls, lanes, 10.0)
        assert ep["infos"]["fell"][1] == bool(falls) and ep["infos"]["stalled"][1] != bool(falls)
        assert (ep["rewards"][0] == -1000.0) == bool(falls)
        assert ep["infos"]["game_time_s"][1] == pytest.approx(lanes.dt + 10.0)
    ep = game_episode(steps, rates, np.zeros(3), 5, lanes, 10.0)  # not one per put-down
    assert ep["infos"]["fell"][1] and ep["rewards"][0] == -1000.0  # the replay fell too
    assert not ep["terminations"][-1] and ep["truncations"][-1]  # the record stops short


def test_lagr_demonstrations_round_trip(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from experiments.config import load_config
    from experiments.lagr.train import save_behaviour_model
    from experiments.lagr.train_config import TrainConfig
    from experiments.paths import resolve_path

    cfg_file = resolve_path("configs/lagr/train.yaml")
    cfg, resolved = load_config(cfg_file, TrainConfig, scale="smoke")
    rays = cfg.behaviours.slalom.sim.rays
    rng = np.random.default_rng(0)
    n = 40
    # Two sessions; the second has a gap (two takeovers) and ends with a lone instance.
    session = np.r_[np.zeros(15, int), np.ones(25, int)]
    t_s = np.r_[np.arange(15) / 3, np.arange(12) / 3, 30 + np.arange(12) / 3, 60.0]
    arrays = {"ranges_m": rng.uniform(0.5, rays.max_range_m, (n, rays.n_rays)),
              "goal_heading_rad": rng.uniform(-3, 3, n), "v_m_s": rng.uniform(-0.2, 1.2, n),
              "w_rad_s": rng.uniform(-1, 1, n), "speed_m_s": rng.uniform(0, 1.2, n),
              "session": session, "ray_angles_rad": rays.angles()}
    save_behaviour_model(tmp_path / "model_slalom.npz", arrays, cfg, resolved, "slalom")
    (tmp_path / "slalom").mkdir()
    pd.DataFrame({"session": session, "t_s": t_s, "v_m_s": arrays["v_m_s"],
                  "w_rad_s": arrays["w_rad_s"]}).to_csv(tmp_path / "slalom" / "instances.csv",
                                                        index=False)
    root = tmp_path / "minari"
    res = CliRunner().invoke(lagr_main, ["export-minari", "--models", str(tmp_path),
                                         "--root", str(root)])
    assert res.exit_code == 0, res.output
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    ds = minari.load_dataset("lfo-lab/lagr-slalom/trainer-v0")
    eps = list(ds.iterate_episodes())
    assert [len(e.observations) for e in eps] == [15, 12, 12]  # the lone instance left out
    assert ds.total_steps == 14 + 11 + 11
    rows = [np.arange(15), np.arange(15, 27), np.arange(27, 39)]
    for ep, r in zip(eps, rows, strict=True):
        obs = np.column_stack([arrays["ranges_m"][r], arrays["goal_heading_rad"][r]])
        assert np.array_equal(ep.observations, obs.astype(np.float32))
        assert np.array_equal(ep.actions, np.column_stack(
            [arrays["v_m_s"][r[:-1]], arrays["w_rad_s"][r[:-1]]]).astype(np.float32))
        assert np.array_equal(ep.infos["v_m_s"], arrays["v_m_s"][r])  # the last one too
        assert np.array_equal(ep.infos["t_s"], t_s[r]) and ep.truncations[-1]
        assert not ep.rewards.any() and not ep.terminations.any()
    env = ds.recover_environment()
    assert env.observation_space.shape == (rays.n_rays + 1,)
    assert eps[0].observations[0] in env.observation_space
    assert env.unwrapped.behaviour == "slalom"
