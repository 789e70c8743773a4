"""The primitive agent's kernels (``learn.maze.agent`` and the modules it calls) against the numpy
oracles (``tests/oracles``): LWPR prediction, online contact, corners, wall normals, Q tables,
memory selection, and whole runs of test and practice games (the same rates and primitives, step by
step, on the same physics); and the Python-stepped loop against the compiled one."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.maze.config import LfoConfig, PracticeSettings
from experiments.maze.lfo import learn_from_observation, wall_normals
from experiments.maze.play import SteppedAgent, run_games, run_stepped
from experiments.paths import resolve_path
from learn.lwpr import LWPR
from learn.lwpr_jit import (
    local_model,
    local_prediction,
    pack,
    predict,
    write_local,
)
from learn.maze import contact, q_values
from learn.maze.agent import agent_arrays, held_wall
from learn.maze.execution import PRIMITIVES, ExecutionParams
from learn.maze.memory import subgoal
from learn.maze.practice import (
    PracticeParams,
    PrimitiveReward,
    QState,
    corner_id,
    learner_arrays,
    q_params,
)
from learn.maze.segmentation import segment_game
from oracles.execution_numpy import (
    OnlineContact,
    held_walls,
    make_agent,
    make_learner,
    play_agent,
    practise,
)
from oracles.lwpr_numpy import NumpyLWPR
from oracles.memory_numpy import NumpyMemory
from oracles.practice_numpy import QLwpr, QTables, corner_contact, reward_of
from sim.maze.board import Board
from sim.maze.game import MazeGames, RuleParams
from sim.maze.physics import PhysicsParams
from sim.maze.teacher import TeacherParams, play_game

BOARD = Board.load(resolve_path("configs/mazes/labyrinth.yaml"))
COMPILED = PhysicsParams(engine="compiled")


@pytest.fixture(scope="module")
def teacher_games() -> list[np.ndarray]:
    """Two teacher games on the compiled engine: rows t, state (6), applied rates, contact."""
    games = MazeGames(BOARD, 1, COMPILED)
    return [play_game(BOARD, TeacherParams(), np.random.default_rng(s), games=games)["steps"]
            for s in (1, 2)]


@pytest.fixture(scope="module")
def skills(teacher_games):
    """Learning from observation on the two games (LWPR policies, as at paper scale)."""
    instances = [i for g, st in enumerate(teacher_games)
                 for i in segment_game(st[:, 1:7], 1 / 60, BOARD, actions=st[:, 7:9], game=g)]
    return learn_from_observation(LfoConfig(), instances, BOARD, np.random.default_rng(0))


@pytest.mark.parametrize("diag", [True, False])
def test_lwpr_predict_matches_numpy(diag: bool) -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(600, 6))
    y = np.stack([np.sin(X[:, 0]) + X[:, 1] * X[:, 2], np.cos(X[:, 3])], 1)
    # the oracle's fit and prediction; the agent's compact kernel predicts from its fields
    est = NumpyLWPR(init_D=0.5, w_gen=0.2, diag_only=diag, norm_in=[2, 2, 5, 5, 0.5, 0.5],
                    norm_out=[1.0, 3.0]).fit(X, y)
    packed, first = pack([None, est, None], 6)
    assert first.tolist() == [-1, 0, -1]
    Q = np.concatenate([rng.normal(size=(100, 6)) * 2.0, rng.normal(size=(5, 6)) + 30.0])
    want_y, want_w, _ = est.predict_unchecked(Q)
    z = np.zeros(6)
    got = np.array([[predict(packed, j, q, z) for j in range(2)] for q in Q])
    np.testing.assert_allclose(got[..., 0], want_y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[..., 1], want_w, rtol=1e-12, atol=1e-15)
    assert (want_w[-5:] < 1e-3).all() and (want_y[-5:] == 0).all()  # far from all data


def test_compact_local_models_give_the_same_bits() -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(400, 6))
    est = LWPR(init_D=0.5, w_gen=0.2, diag_only=True).fit(X, X[:, 0] * X[:, 1] + X[:, 2])
    p, _ = pack([est], 6)
    assert p.rf[:, p.layout.n_reg].max() >= 2  # fields with more than one projection
    z1, z2 = np.zeros(6), np.zeros(6)
    rows = np.zeros((len(p.rf), 3 + p.local.shape[1]))  # the Q models' way: at an offset
    for k in range(len(p.rf)):
        xn = rng.normal(size=6)
        want = local_model(p.rf, k, p.layout, xn, z2)
        assert local_prediction(p.local, k, 0, xn, z1) == want
        write_local(p.rf, k, p.layout, 6, rows, 3)
        assert (rows[k, 3:] == p.local[k]).all()
        assert local_prediction(rows, k, 3, xn, z1) == want


def test_online_contact_matches_numpy(teacher_games) -> None:
    p = contact.ContactParams(near_tol_cm=0.05, res_tol_cm_s2=2.0, mu_rr=0.0012, sep_speed_cm_s=0.1,
                         jump_cm=0.5, marble_radius_cm=BOARD.spec.marble_radius_cm, dt=1 / 60)
    oc = OnlineContact(BOARD, 1, 1 / 60)
    walls = np.zeros(len(BOARD.capsules), dtype=np.bool_)
    states = teacher_games[0][:, 1:7]
    got, want = [], []
    for k in range(1, len(states)):
        want.append(bool(oc(states[k - 1:k], states[k:k + 1], np.array([0]))[0]))
        got.append(contact.online_contact(BOARD.capsules, states[k - 1], states[k], walls, p))
        assert (walls == oc.state[0]).all()
    assert got == want and 0.1 < np.mean(got) < 0.9  # contact both made and lost


def test_corners_and_wall_normals_match_numpy(teacher_games, skills) -> None:
    states = np.concatenate([g[:, 1:7] for g in teacher_games])
    slow = states.copy()
    slow[:, 2:4] *= 0.01  # many resting states, some of them in corners
    W = len(BOARD.capsules)
    near, nrm = np.zeros(W, dtype=np.int64), np.zeros((W, 2))
    corners = []
    for dot in (0.5, -0.3):  # the default; then walls more than 107 degrees apart (no right angle)
        q = PracticeParams(corner_dot=dot)
        want = corner_contact(BOARD, slow, q, BOARD.spec.marble_radius_cm)
        arrival = agent_arrays(skills, BOARD, LfoConfig().execution, q, 1 / 60).corner
        got = [corner_id(BOARD.capsules, s, BOARD.spec.marble_radius_cm, arrival, near, nrm)
               for s in slow]
        assert got == want.tolist()
        corners.append((want >= 0).sum())
    assert corners[0] > 10 and corners[1] < corners[0]
    assert (corner_contact(BOARD, states, PracticeParams(), 0.6) == -1).sum() > 0.5 * len(states)
    n = np.array([contact.wall_normal(BOARD.capsules, x, y) for x, y in states[::7, 0:2]])
    np.testing.assert_allclose(n, wall_normals(BOARD, states[::7, 0:2]), atol=1e-12)


def test_held_wall_matches_numpy(teacher_games) -> None:
    """The wall a wall primitive holds the marble to, kernel against the brute-force oracle,
    on teacher states with directions of every kind; and by hand in a corner."""
    pos = np.concatenate([g[:, 1:3] for g in teacher_games])[::5]
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(len(pos), 2))
    reach = BOARD.spec.marble_radius_cm + ExecutionParams().hold_reach_cm
    want_found, want_n = held_walls(BOARD, pos, dirs, reach)
    got = [held_wall(BOARD.capsules, p[0], p[1], d[0], d[1], reach)
           for p, d in zip(pos, dirs, strict=True)]
    assert [g[0] for g in got] == want_found.tolist()
    assert 0.05 < want_found.mean() < 0.95  # walls both held and not
    np.testing.assert_allclose(np.array([g[1:] for g in got])[want_found], want_n[want_found],
                               atol=1e-12)
    # a corner: a top wall (y = 10) and a wall on the right (x = 10), the marble touching both
    caps = np.array([[0.0, 10.25, 10.0, 10.25, 0.25], [10.25, 0.0, 10.25, 10.0, 0.25]])
    x = y = 10.0 - 0.6
    down, right = held_wall(caps, x, y, 0.0, -1.0, 0.9), held_wall(caps, x, y, 1.0, 0.05, 0.9)
    assert down[0] and np.allclose(down[1:], (1.0, 0.0))  # rolling down: the wall on the right
    assert right[0] and np.allclose(right[1:], (0.0, 1.0))  # rolling right: the top one
    assert not held_wall(caps, x, y, 1.0, 1.0, 0.9)[0]  # into the corner: neither is along
    assert not held_wall(caps, x - 1.0, y, 0.0, -1.0, 0.9)[0]  # out of reach of the right one


def test_q_tables_match_numpy() -> None:
    rng = np.random.default_rng(1)
    p = PracticeParams(C=1000.0)
    X = rng.normal(size=(30, 6)) * [1, 1, 3, 3, 0.01, 0.01]
    ref = QTables(X, p)
    t = q_values.new_table(p.C, capacity=8, n_values=1)  # will grow
    qv = q_values.QValues(lwpr=False, has_cells=np.zeros(len(X), dtype=np.bool_),
                          q_max=np.full(len(X), p.C), qm=q_values.no_q_models(), qp=q_params(p))
    has, q_max, qp, sc = qv.has_cells, qv.q_max, qv.qp, q_values.new_scratch(len(X), 4)
    for _ in range(300):
        e = rng.choice(len(X), 4, replace=False)
        q = X[e[0]] + rng.normal(size=6) * [0.3, 0.3, 2, 2, 0.01, 0.01]
        w = rng.dirichlet(np.ones(4))
        r, f = rng.normal() * 100, rng.normal() * 500
        assert q_values.q_value(t, qv, q, X, e, w, sc) == pytest.approx(
            ref.value(q[None], e[None], w[None])[0], rel=1e-12)
        ref.update(q[None], e[None], w[None], np.array([r]), np.array([f]))
        t = q_values.q_update(t, qv, q, X, e, w, r, f)
    assert t.n_rows[0] == ref.table.n_rows
    probe = X[3] + np.array([0.2, -0.05, 0.5, -3.0, 0.0, 0.004])
    assert q_values.relative_cell(probe, X, 3, qp.edges) == ref.cells.index(probe - X[3])
    keys = ref.table.slot_key[ref.table.slot_key >= 0]
    assert np.flatnonzero(has).tolist() == sorted({int(k) // 5**6 for k in keys})
    rows = ref.table.slot_row[ref.table.slot_key >= 0]
    assert (ref.table.values[rows, 0] <= q_max[keys // 5**6]).all()  # the pruning bound


def test_memory_subgoal_with_q_scale_matches_numpy(skills) -> None:
    rng = np.random.default_rng(2)
    mem = NumpyMemory.of(skills.memory)
    p = PracticeParams()
    qt = QTables(mem.X_, p)
    ag = agent_arrays(skills, BOARD, LfoConfig().execution, p, 1 / 60)
    t = q_values.new_table(p.C, n_values=1)
    qv = q_values.QValues(lwpr=False, has_cells=np.zeros(len(mem.X_), dtype=np.bool_),
                          q_max=np.full(len(mem.X_), p.C), qm=q_values.no_q_models(),
                          qp=q_params(p))
    Q = mem.X_[rng.integers(len(mem.X_), size=200)] + rng.normal(size=(200, 6)) * 0.05
    for q in Q[:100]:  # Q values far from C near half the queries' experiences
        e = rng.choice(len(mem.X_), 4, replace=False)
        w = np.full(4, 0.25)
        r = rng.choice([-50_000.0, 30_000.0])
        qt.update(q[None], e[None], w[None], np.array([r]), np.zeros(1))
        t = q_values.q_update(t, qv, q, mem.X_, e, w, r, 0.0)
    kinds, theta, nb = mem.set_scale(qt.scale).subgoal(Q)
    N = mem.n_neighbours
    idx, wt, th = np.zeros(N, np.int64), np.zeros(N), np.zeros(6)
    sc = q_values.new_scratch(len(mem.X_), N)
    names = np.array(sorted(set(mem.kinds_)))
    for k, q in enumerate(Q):
        kind = subgoal(ag.mem, t, qv, True, q, idx, wt, th, sc)
        assert PRIMITIVES[kind] == kinds[k]
        np.testing.assert_array_equal(idx, nb.index[k])
        np.testing.assert_allclose(wt, nb.weight[k], rtol=1e-9, atol=1e-300)
        np.testing.assert_allclose(th, theta[k], rtol=1e-9, atol=1e-12)
    assert len(names) >= 3


def _trace_numpy(agent, games: MazeGames, offsets: np.ndarray, steps: int,
                 learner=None, q: PracticeParams | None = None) -> np.ndarray:
    """The numpy agent's rates and primitives per step (as ``run_games``' trace)."""
    out = np.zeros((steps, games.n, 3))
    act = agent.act

    def recording(states, select=True):
        rates = act(states, select)
        if recording.k < steps:
            out[recording.k, :, :2], out[recording.k, :, 2] = rates, agent.lanes.kind
        recording.k += 1
        return rates

    recording.k = 0
    agent.act = recording
    if learner is None:
        play_agent(agent, games, games.n, offsets)
    else:
        practise(agent, learner, games, len(offsets), q, offsets)
    assert recording.k >= steps
    return out


RULES = RuleParams(max_game_s=15.0)


def _agreement(trace: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Per lane, the number of steps before the first step whose primitive or rates differ
    (rates by more than 1e-9 rad/s)."""
    bad = (trace[..., 2] != want[..., 2]) | (np.abs(trace[..., :2] - want[..., :2]).max(-1)
                                             > 1e-9)
    return np.where(bad.any(0), bad.argmax(0), len(trace))


def _parted_by_last_bits(trace: np.ndarray, want: np.ndarray, agree: np.ndarray) -> None:
    """Each lane that parts from the numpy agent does so from last-bit differences (the step
    before, rates within 1e-12 rad/s): a contact amplifies them, no rule differs."""
    for lane, a in enumerate(agree):
        if 0 < a < len(trace):
            assert np.abs(trace[a - 1, lane, :2] - want[a - 1, lane, :2]).max() < 1e-12, lane


def test_test_games_follow_the_numpy_agent(skills) -> None:
    """Observation alone: the same primitives and rates step by step, until last-bit
    differences (LWPR's sums and exp taken in another order) meet a wall contact, whose
    solver turns 1e-16 cm into 1e-7 cm; then the games are played to the end.

    Only a lower bound on the agreement holds everywhere: numpy picks its exp/log kernels by
    CPU (AVX-512 or AVX2 or none), so which last bits differ, and so the step where a lane
    parts, depends on the machine (an AMD EPYC with AVX2 parts the practice lanes at 108 and
    139 of 150 steps, an AVX-512 machine at 150). A wiring difference parts them at once."""
    cfg = LfoConfig()
    offsets = np.array([[0.1, -0.2], [-0.3, 0.1], [0.0, 0.25]])
    games = MazeGames(BOARD, 3, COMPILED, RULES)
    ag = agent_arrays(skills, BOARD, cfg.execution, PracticeParams(), games.dt)
    trace = np.zeros((200, 3, 3))
    times, falls, finished, updates, path = run_games(games, ag, offsets, n_lanes=3,
                                                      path_every=6, trace=trace)
    want = _trace_numpy(make_agent(cfg, skills, BOARD, 3, games.dt), games, offsets, 200)
    agree = _agreement(trace, want)
    assert agree.min() >= 60, agree
    _parted_by_last_bits(trace, want, agree)
    assert len(np.unique(want[:, agree.argmax(), 2])) >= 2  # primitives ended, were selected
    assert (times > 0).all() and updates == 0 and len(set(path[:, 0])) == 3
    assert ((times >= RULES.max_game_s) | finished).all()


@pytest.mark.parametrize("representation", ["table", "lwpr"])
def test_practice_follows_the_numpy_learner(skills, representation: str) -> None:
    """Practice: the same rates and primitives while the shared Q fills, for at least the
    first second of every lane (see the test above for why not longer on every CPU)."""
    cfg = LfoConfig()
    p = PracticeParams()
    offsets = np.array([[0.1, -0.2], [-0.3, 0.1], [0.0, 0.25], [0.2, 0.2]])
    games = MazeGames(BOARD, 2, COMPILED, RULES)
    ag = agent_arrays(skills, BOARD, cfg.execution, p, games.dt)
    reward = PrimitiveReward()
    state = QState.new(representation, len(skills.memory.X_), p)
    trace = np.zeros((150, 2, 3))
    times, _, _, updates, _ = run_games(games, ag, offsets, learned=state, reward=reward,
                                        learn=True, n_lanes=2, trace=trace)
    learner, memory = make_learner(skills, representation, PracticeSettings(lanes=2, q=p),
                                   reward, 0)
    want = _trace_numpy(make_agent(cfg, skills, BOARD, 2, games.dt, observer=learner,
                                   memory=memory), games, offsets, 150, learner, p)
    agree = _agreement(trace, want)
    assert agree.min() >= 60, agree  # not == 150: when they part depends on the CPU (above)
    assert updates > 20 and state.size > 10 and len(times) == 4


@pytest.mark.parametrize("cut", [0.0, 0.5, -1.0])
def test_reward_matches_numpy(cut: float) -> None:
    from learn.maze.practice import reward, reward_terms

    r = PrimitiveReward(no_progress_cm=cut)
    rw = reward_terms(r)
    rng = np.random.default_rng(3)
    for _ in range(200):
        progress, duration = rng.choice([-2.0, 0.0, 0.3, 0.5, 4.0]), rng.uniform(0, 4)
        flags = rng.random(5) < 0.3
        want = reward_of(r, progress, duration, *(np.array([f]) for f in flags))[0]
        assert reward(rw, progress, duration, *map(bool, flags)) == pytest.approx(want)


def test_lwpr_q_matches_numpy() -> None:
    rng = np.random.default_rng(5)
    p = PracticeParams(C=1000.0)
    X = rng.normal(size=(20, 6)) * [1, 1, 3, 3, 0.01, 0.01]
    ref, qp = QLwpr(X, p), q_params(p)
    qm = q_values.new_q_models(len(X), p.lwpr, p.lwpr_input_scale)
    qv = q_values.QValues(lwpr=True, has_cells=np.zeros(len(X), dtype=np.bool_),
                          q_max=np.full(len(X), p.C), qm=qm, qp=qp)
    sc = q_values.new_scratch(len(X), 4)
    x, z = sc.x, sc.z
    probes = []
    for _ in range(200):
        e = rng.choice(len(X), 4, replace=False)
        q = X[e[0]] + rng.normal(size=6) * [0.3, 0.3, 2, 2, 0.01, 0.01]
        w = rng.dirichlet(np.ones(4)) * (rng.random(4) > 0.2)  # some weights 0
        r, f = rng.normal() * 3000, rng.normal() * 3000
        ref.update(q[None], e[None], w[None], np.array([r]), np.array([f]))
        q_values.lwpr_q_update(qv, q, X, e, w, r, f, sc)
        probes.append((q, e))
    for q, e in probes:
        want = ref.values(q[None], e[None])[0]
        got = [q_values.lwpr_q_at(qm, q, X, i, p.C, x, z) for i in e]
        np.testing.assert_allclose(got, want, rtol=1e-9)
    assert {int(i) for i in np.flatnonzero(qm.n_rf)} == set(ref.models)
    assert all(qm.n_rf[i] == ref.models[i].n_receptive_fields_ for i in ref.models)
    j = np.searchsorted(ref._ids, list(ref.models))
    np.testing.assert_allclose(qm.lo[ref._ids[j]], ref._lo[j], rtol=1e-12)
    assert max(ref.models[i].n_receptive_fields_ for i in ref.models) > 1
    # y_max bounds every prediction (the selection's pruning relies on it), and not loosely.
    for q, e in probes:
        for i in e:
            assert q_values.lwpr_q_at(qm, q, X, i, p.C, x, z) - p.C <= qm.y_max[i]
    tight = np.array([max(q_values.lwpr_q_at(qm, q, X, i, p.C, x, z) for q, _ in probes) - p.C
                      for i in ref.models])
    bound = qm.y_max[list(ref.models)]
    pos = bound > 0  # a model that predicts only negative values has the bound 0 (y = 0 outside)
    assert np.median(tight[pos] / bound[pos]) > 0.1


def test_knn_policies_run_on_pymunk_only(teacher_games) -> None:
    """Policies that are not LWPR predict from Python: the stepped loop plays them, the
    compiled loop refuses them."""
    cfg = LfoConfig.model_validate({"policy": {"regressor": "knn"}})
    instances = segment_game(teacher_games[0][:, 1:7], 1 / 60, BOARD,
                             actions=teacher_games[0][:, 7:9])
    sk = learn_from_observation(cfg, instances, BOARD, np.random.default_rng(0))
    ag = agent_arrays(sk, BOARD, cfg.execution, PracticeParams(), 1 / 60)
    assert (ag.first == -1).all() and ag.has_policy.any()
    offsets = np.zeros((1, 2))
    with pytest.raises(ValueError, match="pymunk"):
        run_games(MazeGames(BOARD, 1, COMPILED, RULES), ag, offsets, policies=sk.policies)
    times, _, _, _, _ = run_games(MazeGames(BOARD, 1, PhysicsParams(), RULES), ag, offsets,
                                  policies=sk.policies)
    assert times[0] > 0


def _trace_stepped(agent: SteppedAgent, games: MazeGames, offsets: np.ndarray, steps: int
                   ) -> np.ndarray:
    """The stepped loop's rates and primitives per step (as ``run_games``' trace)."""
    out = np.zeros((steps, games.n, 3))
    act, k = agent.act, [0]

    def recording(states, live, select=True):
        rates = act(states, live, select)
        if k[0] < steps:
            out[k[0], :, :2], out[k[0], :, 2] = rates, agent.kind
        k[0] += 1
        return rates

    agent.act = recording
    run_stepped(games, agent, offsets, 0)
    assert k[0] >= steps
    return out


@pytest.mark.parametrize("learn", [False, True])
def test_stepped_loop_follows_the_compiled_loop(skills, learn: bool) -> None:
    """The loop that steps the world from Python (pymunk's) calls the same phases as the
    compiled loop: on the compiled physics both play the same steps until last bits of the
    progress field's interpolation (scipy's against the kernel's) tip a primitive's reward
    or a rule."""
    cfg = LfoConfig()
    p = PracticeParams()
    offsets = np.array([[0.1, -0.2], [-0.3, 0.1], [0.0, 0.25], [0.2, 0.2]])
    ag = agent_arrays(skills, BOARD, cfg.execution, p, 1 / 60)
    states = [QState.new("table", len(skills.memory.X_), p) for _ in range(2)]
    trace = np.zeros((150, 2, 3))
    times, _, _, updates, _ = run_games(MazeGames(BOARD, 2, COMPILED, RULES), ag, offsets,
                                        learned=states[0], learn=learn, n_lanes=2,
                                        trace=trace)
    lr = learner_arrays(states[1], PrimitiveReward(), learn=learn, scaled=True)
    agent = SteppedAgent(ag, 2, None, lr, states[1].table)
    want = _trace_stepped(agent, MazeGames(BOARD, 2, COMPILED, RULES), offsets, 150)
    agree = _agreement(trace, want)
    assert agree.min() >= 100, agree
    if learn:
        assert updates > 20 and abs(int(agent.la.n_updates[0]) - updates) <= 0.2 * updates


def test_python_policy_path_acts_as_the_kernel_path_in_wall_frames(teacher_games) -> None:
    """Policies predicting from Python (``SteppedAgent`` with stand-ins) get the inputs and give
    the actions of the compiled path (``learn.maze.agent.policy_inputs`` / ``policy_actions``): the
    same LWPR policies both ways, wall frames on, give the same steps."""
    cfg = LfoConfig.model_validate({"policy": {"wall_frame": "along"}})
    instances = [i for g, st in enumerate(teacher_games)
                 for i in segment_game(st[:, 1:7], 1 / 60, BOARD, actions=st[:, 7:9], game=g)]
    sk = learn_from_observation(cfg, instances, BOARD, np.random.default_rng(0))
    assert set(sk.wall_frame) & set(sk.policies)  # a framed wall primitive has a policy
    ag = agent_arrays(sk, BOARD, cfg.execution, PracticeParams(), 1 / 60)
    offsets = np.array([[0.1, -0.2], [-0.3, 0.1]])
    traces = []
    for python in (False, True):
        agent = SteppedAgent(ag, 2)
        if python:
            agent.policies = sk.policies  # LWPR, but predicted from Python
        traces.append(_trace_stepped(agent, MazeGames(BOARD, 2, COMPILED, RULES), offsets, 600))
    agree = _agreement(traces[0], traces[1])
    framed = np.isin(traces[0][..., 2], [PRIMITIVES.index(k) for k in sk.wall_frame])
    first = np.where(framed.any(0), framed.argmax(0), len(framed))
    assert (first < agree).any(), (first, agree)  # framed primitives ran while they agreed


def test_online_contact_kernel_is_the_offline_segmentation_rule(teacher_games) -> None:
    """Segmentation's contact (``learn.maze.contact.infer_contact``, vectorised over a game,
    for boards with rectangles too) and the agent's online kernel are one rule: on a capsule
    board the contact of step k -> k + 1 is the same."""
    from learn.maze.contact import infer_contact

    p = contact.contact_params(BOARD.spec.marble_radius_cm, 1 / 60)  # the agent's: segmentation's
    for steps in teacher_games:
        states = np.ascontiguousarray(steps[:, 1:7])
        offline = infer_contact(states, 1 / 60, BOARD)
        walls = np.zeros(len(BOARD.capsules), dtype=np.bool_)
        online = [contact.online_contact(BOARD.capsules, states[k], states[k + 1], walls, p)
                  for k in range(len(states) - 1)]
        assert (offline[:-1] == np.array(online)).all()
        assert 0.05 < np.mean(online) < 0.95
