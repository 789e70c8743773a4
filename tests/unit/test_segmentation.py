"""learn.maze.segmentation: wall contact inference from observed states and primitive
segmentation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from learn.maze.contact import ROLL_ACC_CM_S2, infer_contact
from learn.maze.segmentation import (
    KINDS,
    STATE_COLS,
    expand_instances,
    score_contact,
    segment_database,
    segment_game,
    steps_to_frame,
)
from sim.maze.board import Board, BoardSpec
from sim.maze.physics import MarbleLanes
from sim.maze.teacher import TeacherParams, play_game

BOARDS = Path(__file__).resolve().parents[2] / "configs" / "mazes"
DT = 1 / 60


@pytest.fixture(scope="module")
def labyrinth() -> Board:
    return Board.load(BOARDS / "labyrinth.yaml")


@pytest.fixture(scope="module")
def teacher_frame(labyrinth: Board) -> pd.DataFrame:
    frames = [steps_to_frame(play_game(labyrinth, TeacherParams(),
                                       np.random.default_rng(s))["steps"], game=s)
              for s in range(3)]
    return pd.concat(frames, ignore_index=True)


# --- hand-built states ---------------------------------------------------------------------------
def _free_roll(p0, v0, tilt, n):
    """Exact free rolling (symplectic Euler like the simulator) at a constant tilt."""
    a = ROLL_ACC_CM_S2 * np.sin(np.asarray(tilt, float))
    out = np.zeros((n, 6))
    p, v = np.asarray(p0, float), np.asarray(v0, float)
    for k in range(n):
        out[k] = [*p, *v, *tilt]
        v = v + a * DT
        p = p + v * DT
    return out


def test_free_rolling_far_from_walls_is_no_contact(labyrinth):
    s = _free_roll([14.0, 13.0], [3.0, 0.0], [0.02, -0.01], 30)
    assert not infer_contact(s, DT, labyrinth).any()


def test_held_against_wall_and_impact_are_contact():
    board = Board(BoardSpec(name="box", size_cm=(20.0, 15.0), start=(5.0, 5.0),
                            goal={"center": (18.0, 13.0), "radius": 1.0}))
    r = board.spec.marble_radius_cm
    # 1) approach the bottom wall at -5 cm/s, 2) impact stops the normal velocity, 3) the
    # marble rolls along the wall while the board is tilted into it (no acceleration into it).
    approach = _free_roll([5.0, r + 10 * 5.0 * DT], [2.0, -5.0], [0.0, 0.0], 10)
    n_roll = 20
    roll = np.zeros((n_roll, 6))
    roll[:, 0] = approach[-1, 0] + 2.0 * DT * np.arange(1, n_roll + 1)
    roll[:, 1] = r
    roll[:, 2] = 2.0
    roll[:, 5] = -0.03  # tilted toward the wall
    roll[0, 4:] = [0.0, 0.0]
    s = np.vstack([approach, roll])
    flags = infer_contact(s, DT, board)
    assert not flags[:8].any()  # still well away from the wall
    assert flags[9]  # the step that hits the wall (velocity into it stops)
    assert flags[10:-1].all()  # held: tilted into the wall, no acceleration into it
    # the same rolling with the board level shows no dynamic evidence: no contact
    level = s.copy()
    level[:, 4:] = 0.0
    level[:, 3] = 0.0
    level[:, 1] = r
    level[:, 0] = 5.0 + 2.0 * DT * np.arange(len(s))
    assert not infer_contact(level, DT, board).any()


# --- simulated synthetic game --------------------------------------------------------------------
def _simulate(board: Board, schedule: list[tuple[float, tuple[float, float]]]) -> np.ndarray:
    """Rows t, x, y, vx, vy, bx, by, dbx, dby, contact under a schedule of held tilts."""
    lanes = MarbleLanes(board, 1)
    rows = []
    t = 0.0
    for duration, target in schedule:
        for _ in range(int(round(duration / DT))):
            s = lanes.state()[0]
            rate = (np.asarray(target) - s[4:6]) / DT
            applied, contact, _ = lanes.step(rate[None])
            rows.append([t, *s, *applied[0], float(contact[0])])
            t += DT
    return np.asarray(rows)


@pytest.fixture(scope="module")
def synthetic():
    """Fall onto the bottom wall, roll right along it into the corner at a stub, wait with the
    board level, roll up the stub and off its end, then roll freely away."""
    board = Board(BoardSpec(name="synthetic", size_cm=(20.0, 15.0), walls=[(10.0, 0.0, 10.0, 6.0)],
                            start=(4.0, 5.0), goal={"center": (18.0, 13.0), "radius": 1.0}))
    steps = _simulate(board, [(1.0, (0.0, -0.03)), (2.0, (0.03, -0.02)), (0.6, (0.0, 0.0)),
                              (0.8, (0.01, 0.04)), (0.5, (0.02, -0.1))])
    return board, steps


def test_synthetic_contact_matches_simulator(synthetic):
    board, steps = synthetic
    pred = infer_contact(steps[:, 1:7], DT, board)
    truth = steps[:, 9] > 0
    tp = (pred & truth).sum()
    assert tp / pred.sum() >= 0.95
    assert tp / truth.sum() >= 0.95


def test_synthetic_instance_kinds(synthetic):
    board, steps = synthetic
    inst = segment_game(steps[:, 1:7], DT, board, actions=steps[:, 7:9], game=7)
    kinds = [i.kind for i in inst]
    assert kinds == ["guide", "roll_to_corner", "corner", "roll_off_wall", "guide"]
    rc = inst[1]
    # starts at the step that hits the bottom wall, ends on hitting the stub (face at x=9.75)
    assert rc.start_state[1] == pytest.approx(board.spec.marble_radius_cm, abs=0.25)
    assert rc.subgoal[0] == pytest.approx(9.75 - board.spec.marble_radius_cm, abs=0.3)
    assert inst[2].n_steps > 0.6 / DT  # waits in the corner, including the levelled board
    off = inst[kinds.index("roll_off_wall")]
    assert off.subgoal[1] > 6.0 - 0.5  # released at the stub's upper end
    assert abs(off.subgoal[0] - (9.75 - board.spec.marble_radius_cm)) < 0.5
    for i in inst:
        assert i.game == 7 and i.end > i.start
        np.testing.assert_array_equal(i.subgoal, steps[i.end, 1:7])
        np.testing.assert_array_equal(i.start_state, steps[i.start, 1:7])
        assert i.states.shape == (i.end - i.start + 1, 6)
        np.testing.assert_array_equal(i.actions, steps[i.start:i.end + 1, 7:9])
    ends = [(a.end, b.start) for a, b in zip(inst, inst[1:], strict=False)]
    assert all(e <= s for e, s in ends)  # in time order, never overlapping


# --- teacher games -------------------------------------------------------------------------------
def test_teacher_games_precision_recall_and_kinds(teacher_frame, labyrinth):
    r = score_contact(teacher_frame, labyrinth)
    assert r["precision"] >= 0.9
    assert r["recall"] >= 0.9
    assert all(r["counts"][k] >= 1 for k in KINDS), r["counts"]


def test_segmentation_never_reads_contact(teacher_frame, labyrinth):
    blind = teacher_frame.drop(columns=["contact"])
    db = segment_database(blind, labyrinth)
    scrambled = teacher_frame.assign(contact=1 - teacher_frame["contact"])
    pd.testing.assert_frame_equal(db, segment_database(scrambled, labyrinth))
    assert set(db["kind"]) <= set(KINDS)
    assert list(db.columns[:4]) == ["game", "kind", "start", "end"]
    for c in STATE_COLS:
        assert f"start_{c}" in db and f"subgoal_{c}" in db
    g0 = blind[blind.game == 0][list(STATE_COLS)].to_numpy()
    row = db[db.game == 0].iloc[0]
    np.testing.assert_allclose(row[[f"subgoal_{c}" for c in STATE_COLS]].to_numpy(float),
                               g0[int(row["end"])])


def test_expand_instances(synthetic):
    board, steps = synthetic
    inst = segment_game(steps[:, 1:7], DT, board, actions=steps[:, 7:9])
    stride = 5
    out = expand_instances(inst, stride)
    expected = sum(len(range(i.start, i.end, stride)) for i in inst)
    assert len(out) == expected
    shorter = expand_instances(inst, stride, include_original=False)
    assert len(shorter) == expected - len(inst)
    by_end = {(i.kind, i.end): i for i in inst}
    for e in out:
        orig = by_end[(e.kind, e.end)]
        assert (e.start - orig.start) % stride == 0 and orig.start <= e.start < e.end
        np.testing.assert_array_equal(e.subgoal, orig.subgoal)
        np.testing.assert_array_equal(e.start_state, steps[e.start, 1:7])
        assert len(e.states) == e.end - e.start + 1 == len(e.actions)
    with pytest.raises(ValueError):
        expand_instances(inst, 0)
