"""Learning from practice by hand (scale factors, relative cells, Q update, reward terms, the
learner's chains) on the numpy oracle; ``tests/conformance/test_agent.py`` holds the kernels
to it."""

from __future__ import annotations

import numpy as np
import pytest

from learn.maze.practice import PracticeParams, PrimitiveReward
from oracles.memory_numpy import NumpyMemory
from oracles.practice_numpy import QTables, RelativeCells, scale_factor


def test_scale_factors_both_versions() -> None:
    p1, p2 = PracticeParams(version=1, C=100.0), PracticeParams(version=2, C=100.0, b=20_000)
    assert scale_factor(np.array([100.0, 25.0, 400.0]), p1) == pytest.approx([1, 4, 0.25])
    assert scale_factor(np.array([100.0, -19_900.0]), p2) == pytest.approx([1, np.e])
    assert np.isfinite(scale_factor(np.array([0.0, -5e4]), p2)).all()  # v2 allows Q <= 0


def test_paper_fig8_scale_factor_4_flips_qp1_not_qp2() -> None:
    """Paper Fig 8 (1-D): scaling P1's distance by 4 makes P2 nearest for QP1 only."""
    P = np.zeros((2, 6))
    P[:, 0] = [0.0, 3.0]  # P1, P2 on one axis; the other dims equal
    mem = NumpyMemory(weights=(1.0, 1.0, 1.0)).fit(P, np.array(["P1", "P2"]), P)
    QP1, QP2 = np.zeros((1, 6)), np.zeros((1, 6))
    QP1[0, 0], QP2[0, 0] = 1.2, 0.5
    assert mem.select(QP1)[0] == "P1" and mem.select(QP2)[0] == "P1"
    mem.set_scale(lambda Q, idx: np.where(idx == 0, 4.0, 1.0))
    assert mem.select(QP1)[0] == "P2"  # 4 x 1.2^2 > 1.8^2
    assert mem.select(QP2)[0] == "P1"  # 4 x 0.5^2 < 2.5^2


def test_relative_cells_at_edges() -> None:
    cells = RelativeCells(PracticeParams())
    rel = np.zeros((5, 6))
    rel[:, 0] = [-1.0, -0.4, -0.1, 0.0, 0.4]  # below, on edges (go up), centre, top edge
    c = cells.index(rel) // 5**5  # the x cell
    assert c.tolist() == [0, 1, 2, 2, 4]
    assert cells.index(np.full(6, 10.0)) == 5**6 - 1 and cells.index(np.full(6, -10.0)) == 0


def test_q_update_against_hand_computation_and_sparse_growth() -> None:
    X = np.array([[0.0] * 6, [5.0, 0, 0, 0, 0, 0]])
    qt = QTables(X, PracticeParams(C=1000.0))
    q = np.array([[0.05, 0, 0, 0, 0, 0]])
    idx = np.array([[0, 1]])
    w = np.array([[0.75, 0.25]])
    assert np.allclose(qt.values(q, idx), 1000.0) and qt.table.n_rows == 0
    qt.update(q, idx, w, reward=np.array([-200.0]), future=np.array([500.0]))
    target = -200 + 0.8 * 500
    want = [1000 + 0.75 * (target - 1000), 1000 + 0.25 * (target - 1000)]
    assert qt.values(q, idx)[0] == pytest.approx(want)
    assert qt.table.n_rows == 2  # cells created on first update only
    # A query in another relative cell of experience 0 still sees C.
    far = np.array([[0.5, 0, 0, 0, 0, 0]])
    assert qt.values(far, np.array([[0]]))[0, 0] == 1000.0
    # Kernel-weighted value for the next state; a hole's future is 0.
    assert qt.value(q, idx, w)[0] == pytest.approx(0.75 * want[0] + 0.25 * want[1])


def test_reward_terms() -> None:
    """The kernel's reward (``learn.maze.practice.reward``) against the paper's terms by hand."""
    from learn.maze.practice import reward, reward_terms

    def r_of(r: PrimitiveReward):
        return lambda progress, duration, *flags: reward(reward_terms(r), progress, duration,
                                                         *flags)

    r = r_of(PrimitiveReward())
    f, t = False, True
    assert r(12.0, 1.5, f, f, f, f, f) == pytest.approx(12 - 15)
    # moved back: no progress (the per-primitive term) on top of the 4 s timeout
    assert r(-3.0, 4.0, f, t, f, f, f) == pytest.approx(-3 - 40 - 50_000 - 20_000)
    assert r(0.0, 0.5, t, f, f, f, f) == pytest.approx(-5 - 50_000)
    assert r(0.0, 0.5, f, f, f, f, f) == pytest.approx(-5 - 50_000)  # flagged or not
    assert r(0.01, 0.5, f, f, f, f, f) == pytest.approx(0.01 - 5)
    assert r_of(PrimitiveReward(no_progress_cm=0.5))(0.4, 0.0, f, f, f, f, f) == -49_999.6
    assert r(2.0, 1.0, f, f, t, f, f) == pytest.approx(2 - 10 + 30_000)
    assert r(1.0, 1.0, f, f, f, t, f) == pytest.approx(1 - 10 - 50_000)
    assert r(4.0, 2.0, f, f, f, f, t) == pytest.approx(4 - 20 + 10_000)


class _Nb:
    """Stand-in for learn.maze.memory.Neighbours."""

    def __init__(self, index, weight):
        self.index, self.weight = np.asarray(index), np.asarray(weight, dtype=float)


def test_learner_chains_updates_through_the_next_selection() -> None:
    from oracles.practice_numpy import PracticeLearner

    p = PracticeParams(C=100.0, discount=0.5)
    X = np.zeros((3, 6))
    q = QTables(X, p)
    reward = PrimitiveReward()
    learner = PracticeLearner(q, reward, n_lanes=1)
    s0, s1 = np.zeros((1, 6)), np.zeros((1, 6))
    learner.selected(np.array([0]), s0, _Nb([[0, 1]], [[0.75, 0.25]]), np.array([False]))
    learner.step(np.array([3.0]), 0.5)  # 3 cm toward the goal in 0.5 s
    # Next selection at s1 from experience 2 (Q = C): the future value is 100.
    learner.selected(np.array([0]), s1, _Nb([[2, 0]], [[1.0, 0.0]]), np.array([True]))
    r = 3.0 - 10 * 0.5 - 20_000  # progress, duration, and the 4 s timeout
    target = r + 0.5 * 100.0
    got = q.values(s0, np.array([[0, 1]]))[0]
    assert got == pytest.approx([100 + 0.75 * (target - 100), 100 + 0.25 * (target - 100)])
    # A hole ends the chain: future value 0, reward -50,000, nothing pending afterwards.
    learner.step(np.array([-1.0]), 0.1)
    learner.terminal(np.array([0]), hole=True)
    assert not learner.pending[0]
    expect = 100 + 1.0 * ((-1.0 - 1.0 - 50_000 - 50_000) - 100)  # moved back: no progress too
    assert q.values(s1, np.array([[2]]))[0, 0] == pytest.approx(expect)
    assert learner.n_updates == 2


def test_learner_corner_reward_only_on_first_visit_and_idle_lanes_do_not_learn() -> None:
    from oracles.practice_numpy import PracticeLearner

    p = PracticeParams(C=1.0, discount=0.8)
    q = QTables(np.zeros((1, 6)), p)
    # the corner rule alone: these primitives move nowhere (their no-progress term costs 0)
    learner = PracticeLearner(q, PrimitiveReward(no_progress=0.0), n_lanes=2)
    learner.enabled[1] = False
    nb = _Nb([[0], [0]], [[1.0], [1.0]])
    state = np.zeros((2, 6))
    learner.selected(np.array([0, 1]), state, nb, np.array([False, False]))
    assert learner.pending.tolist() == [True, False]
    learner.corner(np.array([7, -1]))  # lane 0 arrives in corner 7
    assert q.values(state[:1], np.array([[0]]))[0, 0] == pytest.approx(30_000.0)
    learner.corner(np.array([7, -1]))  # still resting there: no new arrival
    learner.selected(np.array([0]), state[:1], _Nb([[0]], [[1.0]]), np.array([False]))
    learner.corner(np.array([-1, -1]))
    learner.corner(np.array([7, -1]))  # a later visit ends the chain without the bonus
    assert q.values(state[:1], np.array([[0]]))[0, 0] == pytest.approx(30_000.0 + (0 - 30_000))
    learner.new_game(np.array([0]))
    learner.selected(np.array([0]), state[:1], _Nb([[0]], [[1.0]]), np.array([False]))
    learner.corner(np.array([7, -1]))  # a new game: first visit again
    assert q.values(state[:1], np.array([[0]]))[0, 0] == pytest.approx(30_000.0)


def test_lwpr_q_starts_at_c_and_learns_toward_targets() -> None:
    from oracles.practice_numpy import QLwpr

    p = PracticeParams(C=10_000.0)
    q = QLwpr(np.zeros((2, 6)), p, seed=0)
    query = np.array([[0.05, 0.0, 0.5, 0.0, 0.0, 0.0]])
    assert q.values(query, np.array([[0, 1]]))[0] == pytest.approx([10_000.0, 10_000.0])
    for _ in range(30):
        q.update(query, np.array([[0, 1]]), np.array([[1.0, 0.0]]), np.array([-40_000.0]),
                 np.array([0.0]))
    v = q.values(query, np.array([[0, 1]]))[0]
    assert v[0] < 0 and v[1] == pytest.approx(10_000.0)  # weight 0: experience 1 untouched
    assert list(q.models) == [0]
    far = query + np.array([[50.0, 50.0, 0, 0, 0, 0]])  # no nearby data: back to C
    assert q.values(far, np.array([[0]]))[0, 0] == pytest.approx(10_000.0)


def test_version2_scale_factor_does_not_overflow() -> None:
    f = scale_factor(np.array([-1e9, 1e9]), PracticeParams(version=2))
    assert np.isfinite(f).all() and f[0] > 1e20 and f[1] < 1e-20


def test_corner_contact_needs_two_walls_and_rest() -> None:
    from oracles.practice_numpy import corner_contact
    from sim.maze.board import Board

    board = Board.load("configs/mazes/labyrinth.yaml")
    p = PracticeParams()
    r = board.spec.marble_radius_cm
    # The board's outer bottom-left corner: inner surfaces at x = 0 and y = 0 or the frame.
    _, foot = board.nearest_wall_point(np.array([[0.0 + r + 0.05, 10.0]]))
    x_wall = foot[0, 0]
    _, foot = board.nearest_wall_point(np.array([[14.0, r + 0.05]]))
    y_wall = foot[0, 1]
    corner = np.array([[x_wall + r + 0.05, y_wall + r + 0.05, 0, 0, 0, 0],
                       [x_wall + r + 0.05, y_wall + r + 0.05, 5.0, 0, 0, 0],  # moving
                       [x_wall + r + 0.05, 10.0, 0, 0, 0, 0]])  # one wall only
    ids = corner_contact(board, corner, p, r)
    assert ids[0] >= 0 and ids[1] == -1 and ids[2] == -1


def test_lwpr_q_support_boxes_skip_only_inactive_models() -> None:
    """Skipping models whose receptive fields cannot be active changes no value."""
    from oracles.practice_numpy import QLwpr

    rng = np.random.default_rng(3)
    p = PracticeParams(C=0.0 + 1.0)
    X = rng.normal(size=(6, 6)) * [3, 3, 5, 5, 0.02, 0.02]
    q = QLwpr(X, p, seed=1)
    for _ in range(400):  # fields predict once trusted: > 12 updates each
        e = rng.integers(0, 6, size=(1, 3))
        query = X[e[0, 0]] + rng.normal(size=(1, 6)) * [0.3, 0.3, 3, 3, 0.01, 0.01]
        q.update(query, e, rng.dirichlet(np.ones(3))[None], rng.normal(size=1) * 1e4,
                 np.zeros(1))
    queries = X[rng.integers(0, 6, 200)] + rng.normal(size=(200, 6)) * [1, 1, 8, 8, .03, .03]
    idx = np.broadcast_to(np.arange(6), (200, 6))
    brute = np.full((200, 6), p.C)
    for e, model in q.models.items():
        brute[:, e] = p.C + model.predict_unchecked(queries - X[e])[0]
    assert q.values(queries, idx) == pytest.approx(brute, abs=1e-9)
    assert (brute != p.C).any() and (brute == p.C).any()  # both cases occur


def test_q_update_of_one_cell_by_two_lanes_applies_both_in_order() -> None:
    qt = QTables(np.zeros((1, 6)), PracticeParams(C=100.0, discount=0.0))
    q, idx, w = np.zeros((2, 6)), np.zeros((2, 1), dtype=int), np.full((2, 1), 0.5)
    qt.update(q, idx, w, reward=np.array([0.0, 40.0]), future=np.zeros(2))
    first = 100 + 0.5 * (0 - 100)
    assert qt.values(q[:1], idx[:1])[0, 0] == pytest.approx(first + 0.5 * (40 - first))
