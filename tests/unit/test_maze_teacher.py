"""sim.maze.teacher: the scripted human-like player on the default and easy boards."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from learn.maze.segmentation import ACTION_COLS, STATE_COLS
from sim.maze.board import Board
from sim.maze.game import MazeGames
from sim.maze.teacher import TeacherParams, play_game

BOARDS = Path(__file__).resolve().parents[2] / "configs" / "mazes"
SEEDS = range(10)
# play_game's per-step columns
T, X, Y, VX, VY, BX, BY, DBX, DBY, CONTACT = range(10)


@pytest.fixture(scope="module")
def board() -> Board:
    return Board.load(BOARDS / "labyrinth.yaml")


@pytest.fixture(scope="module")
def games(board: Board) -> MazeGames:
    return MazeGames(board, 1)


@pytest.fixture(scope="module")
def played(board: Board, games: MazeGames) -> dict[int, dict]:
    return {s: play_game(board, TeacherParams(), np.random.default_rng(s), games=games)
            for s in SEEDS}


def runs(flag: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index ranges where *flag* is True."""
    edges = np.diff(np.concatenate([[0], flag.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def test_deterministic_for_a_seed(board: Board, games: MazeGames, played: dict) -> None:
    again = play_game(board, TeacherParams(), np.random.default_rng(0), games=games)
    assert again["steps"].tobytes() == played[0]["steps"].tobytes()
    assert again["time_s"] == played[0]["time_s"] and again["falls"] == played[0]["falls"]
    fresh = play_game(board, TeacherParams(), np.random.default_rng(0))  # own MazeGames
    assert fresh["steps"].tobytes() == played[0]["steps"].tobytes()
    other = played[1]
    assert other["steps"].shape != played[0]["steps"].shape or \
        not np.array_equal(other["steps"], played[0]["steps"])


def test_steps_table(played: dict, games: MazeGames) -> None:
    steps = played[0]["steps"]
    assert steps.shape[1] == 10
    assert np.allclose(np.diff(steps[:, T]), games.dt)
    assert steps[0, T] == 0.0
    assert np.linalg.norm(steps[0, X:Y + 1] - games.board.start) <= TeacherParams().start_noise_cm
    assert set(np.unique(steps[:, CONTACT])) <= {0.0, 1.0}
    assert np.all(np.abs(steps[:, BX:BY + 1]) <= 0.14 + 1e-12)
    assert np.all(np.abs(steps[:, DBX:DBY + 1]) <= 2.0 + 1e-9)


def test_teacher_meets_the_papers_database_rule(played: dict) -> None:
    """At least 9 of 10 seeds: no falls, finished, 20-26 s (the paper's human games)."""
    good = [s for s, g in played.items()
            if g["finished"] and g["falls"] == 0 and 20.0 <= g["time_s"] <= 26.0]
    summary = {s: (round(g["time_s"], 2), g["falls"], g["stalls"], g["finished"])
               for s, g in played.items()}
    assert len(good) >= 9, summary
    assert all(g["finished"] for g in played.values()), summary


def test_all_five_behaviours_occur(played: dict, games: MazeGames) -> None:
    """Roll along a wall, roll into a corner and wait, leave the corner, roll off a wall's end,
    guide through open space: read off the ground-truth contact column and the speed."""
    dt = games.dt
    long_steps = int(round(0.5 / dt))
    for seed in (0, 1):
        steps = played[seed]["steps"]
        contact = steps[:, CONTACT] > 0.5
        speed = np.hypot(steps[:, VX], steps[:, VY])
        c_runs, f_runs = runs(contact), runs(~contact)
        assert any(b - a >= long_steps for a, b in c_runs), seed  # long contact stretch
        assert any(b - a >= long_steps for a, b in f_runs), seed  # long free stretch
        # wall: >= 0.5 s in contact while rolling
        assert any((speed[a:b] > 1.5).sum() >= long_steps for a, b in c_runs), seed
        # corner: in contact and (nearly) still for at least the settle time, then leaves it
        still = contact & (speed < 1.0)
        settle = int(round(TeacherParams().settle_s / dt))
        corner = [(a, b) for a, b in runs(still) if b - a >= settle]
        assert corner, seed
        assert any(speed[b:b + 60].max() > 2.0 for _, b in corner), seed  # leave the corner
        # roll off a wall: a contact stretch ends while the marble is moving
        assert any(b - a >= 10 and speed[b - 1] > 2.0 for a, b in c_runs[:-1]), seed
        # guide: a free stretch rolling at pace
        assert any((speed[a:b] > 2.0).sum() >= long_steps for a, b in f_runs), seed
    share = np.mean([g["steps"][:, CONTACT].mean() for g in played.values()])
    assert 0.05 < share < 0.6


def test_games_start_apart_and_follow_their_own_lines(played: dict, board: Board) -> None:
    """A human never starts two games from the same spot or rolls the same line twice."""
    starts = np.array([g["steps"][0, X:Y + 1] for g in played.values()])
    assert len(np.unique(starts.round(6), axis=0)) == len(starts)
    assert np.linalg.norm(starts - board.start, axis=1).max() > 0.1
    # the same moment of two games: apart by more than the start offsets alone would explain
    at = min(len(g["steps"]) for g in played.values()) // 2
    mid = np.array([g["steps"][at, X:Y + 1] for g in played.values()])
    assert np.linalg.norm(mid - mid.mean(0), axis=1).mean() > 0.3


def test_the_feedback_law_shows_in_the_games(board: Board, games: MazeGames,
                                             played: dict) -> None:
    """The teacher's rates are learnable from the paper's policy input: with the hand erring
    on the executed motion (and the eye correcting it), a linear fit predicts held-out games'
    Guide rates (R^2 above 0.08; the journal records 0.03 for the earlier stiff servo that
    erred on its target)."""
    from experiments.maze.learnability import linear_r2, policy_data
    from learn.maze.segmentation import segment_frame

    def guide_r2(results: list[dict]) -> float:
        frames = []
        for k, g in enumerate(results):
            f = pd.DataFrame(g["steps"][:, X:DBY + 1], columns=[*STATE_COLS, *ACTION_COLS])
            frames.append(f.assign(game=k))
        games = segment_frame(pd.concat(frames), board)
        X_, y, groups = policy_data([i for g in games.values() for i in g])["guide"]
        return linear_r2(X_, y, groups)

    motion = guide_r2(list(played.values()))
    assert motion > 0.08, motion


def test_teacher_finishes_easy_board() -> None:
    easy = Board.load(BOARDS / "easy.yaml")
    assert easy.spec.teacher_route is None  # route from the path line
    out = play_game(easy, TeacherParams(), np.random.default_rng(0))
    assert out["finished"] and out["falls"] == 0, (out["time_s"], out["falls"], out["stalls"])
    assert out["time_s"] < 60


def test_intermittent_hand_decides_moves_once_and_holds(board: Board, games: MazeGames) -> None:
    """``control: intermittent``: decisions 0.2-0.35 s apart, each one submovement, the tilt
    held between (without tremor or gain error the hand's rate is exactly 0 in a hold); the
    games still reach the goal in about the database's time, falling now and then."""
    still = TeacherParams(control="intermittent", brake_cm_s2=8.0, tremor_rad_s=(0.0, 0.0),
                          hand_gain_error=0.0)
    out = play_game(board, still, np.random.default_rng(4), games=games)
    moving = np.abs(out["intended"]).max(1) > 0
    assert 0.3 < 1 - moving.mean() < 0.8, moving.mean()  # held a good part of the time
    starts = np.flatnonzero(np.diff(moving.astype(int)) == 1) + 1
    gaps = np.diff(starts) * games.dt
    assert np.median(gaps) > 0.15 and gaps.min() >= 0.1, gaps  # one move per decision
    p = TeacherParams(control="intermittent", brake_cm_s2=8.0)
    played = [play_game(board, p, np.random.default_rng(200 + s), games=games) for s in range(6)]
    assert all(o["finished"] for o in played)
    assert np.mean([o["falls"] for o in played]) <= 1.0
    assert np.median([o["time_s"] for o in played]) < 35.0, [o["time_s"] for o in played]


def test_the_continuous_hand_is_unchanged_by_the_intermittent_option(
        board: Board, games: MazeGames, played: dict) -> None:
    """The default teacher draws nothing for the intermittent hand: its games stay as they were
    (the databases do not move)."""
    again = play_game(board, TeacherParams(control="continuous", decision_s=(0.3, 0.5)),
                      np.random.default_rng(0), games=games)
    assert again["steps"].tobytes() == played[0]["steps"].tobytes()
