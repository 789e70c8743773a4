"""experiments.maze.variants: the servo Guide, its rows, the teacher as DAgger's labeller and
DART's perturbed player, and the trace DAgger reads, on both engines."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from experiments.maze.config import LfoConfig
from experiments.maze.lfo import learn_from_observation
from experiments.maze.play import (
    TRACE_GOAL,
    TRACE_GOAL_V,
    TRACE_STATE,
    SteppedAgent,
    run_games,
    run_stepped,
)
from experiments.maze.variants import (
    ServoPolicy,
    servo_guide,
    servo_pairs,
    servo_wall_pairs,
    with_guide,
    with_servo_primitives,
)
from experiments.paths import resolve_path
from learn.maze.agent import (
    agent_arrays,
    lwpr_actions,
    new_lanes,
    policy_actions,
    policy_inputs,
)
from learn.maze.execution import PRIMITIVES
from learn.maze.practice import PracticeParams
from learn.maze.segmentation import segment_game
from sim.maze.board import Board
from sim.maze.game import MazeGames, RuleParams
from sim.maze.physics import PhysicsParams
from sim.maze.teacher import Teacher, TeacherParams, play_game

BOARD = Board.load(resolve_path("configs/mazes/labyrinth.yaml"))
COMPILED = PhysicsParams(engine="compiled")
GUIDE = PRIMITIVES.index("guide")


class Constant:
    """A stand-in policy: the same output everywhere; it records the inputs it was asked."""

    def __init__(self, out):
        self.out, self.seen = np.asarray(out, dtype=float), []

    def predict_with_activation(self, X):
        self.seen.append(np.array(X))
        return np.tile(self.out, (len(X), 1)), np.ones(len(X))


def test_the_servo_turns_the_tilt_to_hold_into_the_rate_without_seeing_the_tilt() -> None:
    inner = Constant([0.02, -0.01])
    policy = ServoPolicy(inner, lag_s=0.1)
    X = np.array([[1.0, 2.0, 3.0, 4.0, 0.05, 0.0], [0.0, 0.0, 0.0, 0.0, 0.02, -0.03]])
    rates, activation = policy.predict_with_activation(X)
    np.testing.assert_allclose(rates, [[-0.3, -0.1], [0.0, 0.2]])
    assert (inner.seen[0][:, 4:6] == 0).all() and (inner.seen[0][:, :4] == X[:, :4]).all()
    assert (activation == 1).all()


def test_servo_rows_are_the_tilt_held_later_in_the_same_game() -> None:
    states = {7: np.column_stack([np.zeros((10, 4)), np.arange(10.0), -np.arange(10.0)])}
    inst = SimpleNamespace(kind="guide", game=7, start=2, states=states[7][2:6],
                           actions=np.zeros((4, 2)), subgoal=np.zeros(6))
    X, y = servo_pairs([inst], states, ahead=3)
    assert (X[:, 4:6] == 0).all() and len(X) == 4
    np.testing.assert_array_equal(y[:, 0], [5.0, 6.0, 7.0, 8.0])
    X, y = servo_pairs([inst], states, ahead=6)  # past the game's end: its last row
    np.testing.assert_array_equal(y[:, 0], [8.0, 9.0, 9.0, 9.0])
    # the velocity relative to the subgoal's: the subgoal's velocity subtracted
    states[7][:, 2:4] = [[1.0, 2.0]]
    inst.subgoal = np.array([0, 0, 0.5, -1.0, 0, 0])
    X, _ = servo_pairs([inst], states, ahead=3)
    np.testing.assert_array_equal(X[:, 2:4], [[1.0, 2.0]] * 4)
    X, _ = servo_pairs([inst], states, ahead=3, relative_velocity=True)
    np.testing.assert_array_equal(X[:, 2:4], [[0.5, 3.0]] * 4)


def test_the_teachers_label_is_its_servo_toward_the_tilt_it_wants() -> None:
    """DAgger's label (Teacher.intended): the wanted tilt depends on the marble only, so a
    board tilted further by d gets a rate lower by d / lag (the hand's servo), within the hand's
    speed."""
    games = MazeGames(BOARD, 1)
    state = games.state()[0].copy()
    state[2:4] = [3.0, -1.0]
    rates = []
    for tilt in (0.0, 0.004):
        teacher = Teacher(games, TeacherParams(), np.random.default_rng(3), start=state)
        s = state.copy()
        s[4:6] = tilt
        rates.append(teacher.intended(s))
    np.testing.assert_allclose(rates[1] - rates[0], -0.004 / teacher.lag, rtol=1e-9)
    assert np.abs(rates).max() <= teacher.rate
    # the tilt it wants (servo_dagger's label) is the one its servo drives toward
    teacher = Teacher(games, TeacherParams(), np.random.default_rng(3), start=state)
    want = teacher.wanted(state)
    at_want = state.copy()
    at_want[4:6] = want
    np.testing.assert_allclose(teacher.intended(at_want), 0.0, atol=1e-12)


def test_darts_noise_is_unknown_to_the_teacher_and_of_the_given_covariance() -> None:
    games = MazeGames(BOARD, 1)
    plain = play_game(BOARD, TeacherParams(), np.random.default_rng(5), games=games)
    zero = play_game(BOARD, TeacherParams(), np.random.default_rng(5), games=games,
                     perturb=(np.zeros((2, 2)), np.random.default_rng(9)))
    assert zero["steps"].tobytes() == plain["steps"].tobytes()  # no noise, the same game
    np.testing.assert_allclose(plain["intended"], plain["steps"][:, 7:9], rtol=0, atol=1e-12)
    cov = np.diag([0.05 ** 2, 0.1 ** 2])
    noisy = play_game(BOARD, TeacherParams(), np.random.default_rng(5), games=games,
                      perturb=(cov, np.random.default_rng(9)))
    noise = noisy["steps"][:, 7:9] - noisy["intended"]  # the physics clips none of these
    assert len(noise) > 1000 and not np.array_equal(noisy["steps"], plain["steps"])
    np.testing.assert_allclose(noise.std(0), [0.05, 0.1], rtol=0.1)
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.1


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_wall_servo_rows_are_the_tilt_held_later_along_the_wall_toward_the_subgoal(
        direction: float) -> None:
    """Along the labyrinth's top wall (surface y = 23.5), rolling toward +x or -x: the row's
    input is the wall frame's without the tilt, its label the tilt held later along the tangent
    that points to the subgoal, the second output 0."""
    n = 8
    x = 17.0 + direction * np.arange(n)
    game = np.column_stack([x, np.full(n, 22.9), np.full(n, direction), np.zeros(n),
                            0.01 * np.arange(n), 0.02 * np.ones(n)])
    inst = SimpleNamespace(kind="roll_off_wall", game=3, start=1, states=game[1:5],
                           actions=np.zeros((4, 2)), subgoal=game[7].copy(),
                           start_state=game[1].copy())
    X, y = servo_wall_pairs([inst], {3: game}, ahead=2, board=BOARD)
    assert X.shape == (4, 6) and (X[:, 4:6] == 0).all() and (X[:, [1, 3]] == 0).all()
    np.testing.assert_allclose(X[:, 0], -6 + np.arange(4))  # along the wall, to the subgoal
    np.testing.assert_allclose(X[:, 2], 1.0)  # the speed toward it
    np.testing.assert_allclose(y[:, 0], direction * 0.01 * np.arange(3, 7))
    assert (y[:, 1] == 0).all()


@pytest.fixture(scope="module")
def skills():
    """LfO on two teacher games played on the compiled engine (LWPR policies)."""
    games = MazeGames(BOARD, 1, COMPILED)
    steps = [play_game(BOARD, TeacherParams(), np.random.default_rng(s), games=games)["steps"]
             for s in (1, 2)]
    instances = [i for g, st in enumerate(steps)
                 for i in segment_game(st[:, 1:7], 1 / 60, BOARD, actions=st[:, 7:9], game=g)]
    return learn_from_observation(LfoConfig(), instances, BOARD, np.random.default_rng(0)), \
        instances, {g: st[:, 1:7] for g, st in enumerate(steps)}


def _stepped_trace(agent: SteppedAgent, offsets: np.ndarray, steps: int) -> np.ndarray:
    trace = np.zeros((steps, 2, 13))
    run_stepped(MazeGames(BOARD, 2, COMPILED, RuleParams(max_game_s=steps / 60)), agent,
                offsets, 0, trace)
    return trace


SERVO_OTHERS = ["roll_to_corner", "corner", "roll_off_wall"]


@pytest.mark.parametrize(("relative_velocity", "others"), [(False, []), (True, SERVO_OTHERS)])
def test_the_servo_policies_and_the_trace_are_the_same_in_the_kernel_and_from_python(
        skills, monkeypatch, relative_velocity: bool, others: list) -> None:
    """A servo Guide fitted with LWPR runs in the compiled kernel (AgentArrays.servo) as its
    Python ServoPolicy does, with its velocity relative to the subgoal's or not; so do the
    servo variants' other primitives (``variant.servo.primitives``: a wall primitive's gives
    the tilt along its wall, in its wall frame); the (K, L, 13) trace DAgger reads holds the
    state acted on and the subgoal on both loops."""
    sk, instances, states = skills
    import experiments.maze.variants as variants

    monkeypatch.setattr(variants, "game_states", lambda *_: states)
    servo = SimpleNamespace(lag_s=0.15, relative_velocity=relative_velocity, primitives=others)
    cfg = SimpleNamespace(variant=SimpleNamespace(servo=servo),
                          demos_dir="", board="", physics=COMPILED, policy=LfoConfig().policy)
    policy, info = servo_guide(cfg, instances, np.random.default_rng(1))
    assert isinstance(policy, ServoPolicy) and info["rows"] > 100
    sk = with_guide(with_servo_primitives(cfg, sk, instances, BOARD, np.random.default_rng(2)),
                    policy)
    ag = agent_arrays(sk, BOARD, LfoConfig().execution, PracticeParams(), 1 / 60)
    servos = [GUIDE] + [PRIMITIVES.index(k) for k in others]
    assert ag.first[GUIDE] >= 0 and (ag.servo[servos] == 0.15).all()
    assert ag.servo.sum() == pytest.approx(0.15 * len(servos))
    framed = [PRIMITIVES.index(k) for k in sk.wall_frame]
    # the wall frame's velocity is along the wall: never relative to the subgoal's
    assert list(np.flatnonzero(ag.rel_vel)) == (sorted(k for k in servos if k not in framed)
                                                if relative_velocity else [])
    offsets, steps = np.array([[0.1, -0.2], [-0.3, 0.1]]), 900
    kernel = np.zeros((steps, 2, 13))
    run_games(MazeGames(BOARD, 2, COMPILED, RuleParams(max_game_s=steps / 60)), ag, offsets,
              n_lanes=2, trace=kernel)
    python = SteppedAgent(ag, 2)
    python.policies = sk.policies  # the same policies, predicted from Python
    stepped = _stepped_trace(python, offsets, steps)
    same = np.isclose(kernel, stepped, rtol=0, atol=1e-9).all(axis=2)
    agree = np.where(same.all(0), steps, (~same).argmax(0))
    servo_steps = [np.isin(kernel[: agree[i], i, 2], servos).sum() for i in range(2)]
    guide_steps = [(kernel[: agree[i], i, 2] == GUIDE).sum() for i in range(2)]
    assert min(agree) >= 200 and min(guide_steps) >= 50, (agree, guide_steps)
    assert min(servo_steps) - min(guide_steps) >= (30 if others else 0), servo_steps
    # the trace's state is the one acted on: the next step's follows it by the physics
    i = 0
    moved = np.linalg.norm(np.diff(kernel[:agree[i], i, TRACE_STATE][:, 0:2], axis=0), axis=1)
    assert np.median(moved) < 0.2 and moved.max() > 0  # cm per 60 Hz step; it rolls
    live = kernel[:agree[i], i, 2] >= 0
    assert np.abs(kernel[:agree[i], i, TRACE_GOAL][live]).max() > 1  # subgoals on the board
    assert np.abs(kernel[:agree[i], i, TRACE_GOAL_V][live]).max() > 0.1  # and their velocity


def test_a_wall_servo_takes_the_tilt_along_its_wall_in_the_kernel(skills, monkeypatch) -> None:
    """The kernel's servo of a framed wall primitive drives the tilt along the wall (not the
    board's x tilt) toward its policy's: on the teacher's Roll Off Wall and Roll To Corner
    states, walls across and along the board alike, the compiled actions are the Python
    ServoPolicy's on the same wall-frame inputs."""
    sk, instances, states = skills
    import experiments.maze.variants as variants

    monkeypatch.setattr(variants, "game_states", lambda *_: states)
    servo = SimpleNamespace(lag_s=0.1, relative_velocity=True, primitives=list(sk.wall_frame))
    cfg = SimpleNamespace(variant=SimpleNamespace(servo=servo), demos_dir="", board="",
                          physics=COMPILED, policy=LfoConfig().policy)
    walled = with_servo_primitives(cfg, sk, instances, BOARD, np.random.default_rng(2))
    ag = agent_arrays(walled, BOARD, LfoConfig().execution, PracticeParams(), 1 / 60)
    rows = [(PRIMITIVES.index(i.kind), st, i.subgoal, i.start_state[:2]) for i in instances
            if i.kind in sk.wall_frame for st in i.states]
    L = len(rows)
    la = new_lanes(L, ag)
    state = np.zeros((L, 6))
    for j, (kind, st, goal, start) in enumerate(rows):
        la.kind[j], la.goal[j], la.start_pos[j], state[j] = kind, goal, start, st
    live = np.ones(L, dtype=np.bool_)
    act, activation = np.zeros((L, 2)), np.zeros(L)
    lwpr_actions(ag, la, state, live, act, activation)
    X, T = np.zeros((L, 6)), np.zeros((L, 2))
    policy_inputs(ag, la, state, live, X, T)
    expected = np.zeros((L, 2))
    for kind in set(r[0] for r in rows):
        mine = la.kind == kind
        out = walled.policies[PRIMITIVES[kind]].predict_with_activation(X[mine])[0]
        rates = np.zeros((int(mine.sum()), 2))
        policy_actions(np.ascontiguousarray(T[mine]), out, rates)
        expected[mine] = rates
    assert L > 100 and (np.abs(T[:, 1]) > 0.9).sum() > 20 and (np.abs(T[:, 0]) > 0.9).sum() > 20
    np.testing.assert_allclose(act, expected, rtol=0, atol=1e-9)


def test_summary_intervals_are_over_trials_and_the_hardware_claim_reads_them() -> None:
    import pandas as pd

    from experiments.maze.observe_report import fall_free_claim
    from experiments.maze.variants_report import summary

    rows = [{"n_games": 3, "variant": v, "trial": t, "test_game": g, "time_s": 20.0 + t,
             "falls": int(v == "paper" or (t == 0 and g == 0))}
            for v in ("servo", "paper") for t in range(4) for g in range(5)]
    s = summary(pd.DataFrame(rows), ["n_games", "variant"])
    assert list(s.variant) == ["paper", "servo"] and (s.trials == 4).all()
    servo = s[s.variant == "servo"].iloc[0]
    assert servo.test_games == 20 and servo.fall_free == 0.95
    assert servo.fall_free_lo < 0.95 <= servo.fall_free_hi <= 1.0  # trial 0: 80%, others 100%
    assert servo.time_s == 21.5 and servo.time_s_lo < 21.5 < servo.time_s_hi
    # the hardware's 5 of 10 (90% interval 22-78%): as many or more agrees, none disagrees
    assert fall_free_claim(s, "servo", "servo").verdict == "agrees"
    assert fall_free_claim(s, "paper", "paper").verdict == "disagrees"
    assert fall_free_claim(s, "dagger", "dagger").verdict == "n/a"  # not run
