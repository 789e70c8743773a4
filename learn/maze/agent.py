"""The primitive agent and its practice learner, one control step at a time, for lanes of games.

This is the one implementation of paper A's execution rules (Sec. 2.3) and of learning from
practice (Sec. 3); the whole-run compiled loop (``experiments.maze.play``) and the loop that
steps pymunk call the same phases, in this order, every control step:

1. :func:`begin_step`: infer wall contact, end primitives by the paper's rules, select a
   primitive and subgoal for every lane that needs one (nearest neighbour + kernel regression
   over the memory, distances reshaped by Q), and, when learning, finish each lane's previous
   primitive (reward, Q update with the value of the new selection).
2. The policies' actions for the lanes' relative states: :func:`lwpr_actions` for LWPR
   policies, or any :class:`learn.maze.execution.Policy` from Python.
3. :func:`finish_step`: the invocation range check, the default policy, the wall hold; the
   tilt rates to apply.
4. The physics and the game rules step the lanes (not here: ``learn`` never sees the world).
5. :func:`after_step`: what the step's events mean to the learner (a hole or no progress,
   the goal, a corner reached).
6. :func:`end_game`: a lane whose game ended forgets what it was doing.

What the agent sees is the observed state (marble position and velocity, board angles) and the
walls' geometry; contact is inferred from two observed states
(:func:`learn.maze.contact.online_contact`), never read from the simulator. The memory's query
is :mod:`learn.maze.memory`'s, practice's reward, update and corner arrival
:mod:`learn.maze.practice`'s, and Q :mod:`learn.maze.q_values`'.

Everything the phases read and write is a named tuple built by keyword: the fitted agent
(:class:`AgentArrays`, packed from learned skills by :func:`agent_arrays`; its execution
constants ``learn.maze.execution.Execution``), the learner (``learn.maze.practice.Learner``),
each lane's state
(:class:`Lanes`) and what a step of the games did (:class:`GameEvents`).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)
from common.jit_copy import copy_row
from learn.lwpr_jit import Packed, pack, predict

from .contact import (
    ContactParams,
    WallGeometry,
    contact_params,
    online_contact,
    wall_normal,
    wall_surface,
)
from .execution import PRIMITIVES, WALL_KINDS, Execution, ExecutionParams
from .memory import Memory, subgoal
from .practice import (
    CornerArrival,
    Learner,
    PracticeParams,
    corner_arrival,
    corner_id,
    reward,
    update,
)
from .q_values import QScratch, QTable, new_scratch, q_value


class AgentArrays(NamedTuple):
    """A fitted agent (memory, LWPR policies, ranges, press tilts) in arrays."""

    mem: Memory
    pol: Packed  # the LWPR policies (empty when the policies are other regressors)
    first: np.ndarray  # (5,) per primitive, its policy's first model in pol (-1: none packed)
    has_policy: np.ndarray  # (5,) bool, the primitive has a learned policy
    start_range: np.ndarray  # (5,) cm
    press: np.ndarray  # (5,) rad
    wall_kind: np.ndarray  # (5,) bool
    frame: np.ndarray  # (5,) bool, the policy sees the state in the wall frame (wall_frame)
    caps: np.ndarray  # (W, 5) capsule walls
    ex: Execution
    contact: ContactParams
    corner: CornerArrival
    # (5,) per primitive outside the wall frame: 0, its policy gives tilt rates; > 0, it gives
    # the tilt to hold, from its input without the board's tilt, and a servo of this time
    # constant (s) reaches it
    servo: np.ndarray = np.zeros(5)
    # (5,) bool, outside the wall frame: the policy sees the velocity relative to the subgoal's
    rel_vel: np.ndarray = np.zeros(5, dtype=np.bool_)


class Lanes(NamedTuple):
    """Each lane's agent and learner state between steps, and scratch."""

    # --- the agent ---
    kind: np.ndarray  # (L,) int64 primitive being executed, -1: none
    goal: np.ndarray  # (L, 6) its subgoal
    start_pos: np.ndarray  # (L, 2) where it started
    elapsed: np.ndarray  # (L,) s since it started
    c_start: np.ndarray  # (L,) bool, contact when it started
    c_known: np.ndarray  # (L,) bool, c_start could be inferred
    prev: np.ndarray  # (L, 6) the previous observed state
    known: np.ndarray  # (L,) bool, prev is a real previous state (not across a reset)
    walls: np.ndarray  # (L, W) bool, online contact's per-wall state
    timed_out: np.ndarray  # (L,) bool, the last primitive ended by the 4 s rule
    slow_s: np.ndarray  # (L,) how long the marble has been slower than the default speed
    contact: np.ndarray  # (L,) bool, inferred contact this step
    # --- the learner ---
    pending: np.ndarray  # (L,) bool, a primitive awaits its reward
    query: np.ndarray  # (L, 6) the state it was selected at
    idx: np.ndarray  # (L, N) int64, the experiences its subgoal came from
    wt: np.ndarray  # (L, N) their kernel weights
    progress_cm: np.ndarray  # (L,) along the path since it started
    duration_s: np.ndarray  # (L,)
    corners: np.ndarray  # (L, W * W) int64, corners visited this game
    n_corners: np.ndarray  # (L,) int64
    in_corner: np.ndarray  # (L,) int64, the corner the marble rests in, -1: none
    n_updates: np.ndarray  # (1,) int64, Q updates made
    # --- scratch ---
    need: np.ndarray  # (L,) bool
    new_idx: np.ndarray  # (L, N) int64
    new_wt: np.ndarray  # (L, N)
    theta: np.ndarray  # (L, 6)
    future: np.ndarray  # (L,)
    sc: QScratch  # the memory's query and the Q lookups'
    x: np.ndarray  # (6,) a policy's input
    z: np.ndarray  # (6,)
    near: np.ndarray  # (W,) int64
    nrm: np.ndarray  # (W, 2)


class GameEvents(NamedTuple):
    """What a step of the games did to each lane, as the learner hears it (``after_step``):
    (L,) arrays."""

    progress_cm: np.ndarray  # along the path toward the goal
    fell: np.ndarray  # bool, into a hole (the marble was moved)
    stalled: np.ndarray  # bool, no progress for long (the marble was moved)
    done: np.ndarray  # bool, the game ended
    timed_out: np.ndarray  # bool, at the time cap


def new_lanes(n_lanes: int, ag: AgentArrays) -> Lanes:
    """Lanes doing nothing yet."""
    L, M, N, W = n_lanes, ag.mem.X.shape[0], ag.mem.n_neighbours, ag.caps.shape[0]
    b, i8 = np.bool_, np.int64
    return Lanes(
        kind=np.full(L, -1, dtype=i8), goal=np.zeros((L, 6)), start_pos=np.zeros((L, 2)),
        elapsed=np.zeros(L), c_start=np.zeros(L, dtype=b), c_known=np.zeros(L, dtype=b),
        prev=np.zeros((L, 6)), known=np.zeros(L, dtype=b), walls=np.zeros((L, W), dtype=b),
        timed_out=np.zeros(L, dtype=b), slow_s=np.zeros(L), contact=np.zeros(L, dtype=b),
        pending=np.zeros(L, dtype=b), query=np.zeros((L, 6)), idx=np.zeros((L, N), dtype=i8),
        wt=np.zeros((L, N)), progress_cm=np.zeros(L), duration_s=np.zeros(L),
        corners=np.full((L, W * W), -1, dtype=i8), n_corners=np.zeros(L, dtype=i8),
        in_corner=np.full(L, -1, dtype=i8), n_updates=np.zeros(1, i8),
        need=np.zeros(L, dtype=b), new_idx=np.zeros((L, N), dtype=i8), new_wt=np.zeros((L, N)),
        theta=np.zeros((L, 6)), future=np.zeros(L), sc=new_scratch(M, N), x=np.zeros(6),
        z=np.zeros(6), near=np.zeros(W, dtype=i8), nrm=np.zeros((W, 2)))


# --- packing fitted skills --------------------------------------------------------------------
class FittedSkills(Protocol):
    """What learning from observation hands the agent (``experiments.maze.lfo.LearnedSkills``)."""

    memory: Any  # learn.maze.memory.PrimitiveMemory, fitted
    policies: dict  # primitive name -> policy (learn.maze.execution.Policy)
    start_range: dict  # primitive name -> cm
    press_tilt: dict  # primitive name -> rad
    wall_frame: tuple  # primitive names whose policies see the wall frame


def is_lwpr(policy: Any) -> bool:
    """Whether a policy is a fitted LWPR (its predictions then run in the compiled kernel)."""
    return hasattr(getattr(policy, "regressor", None), "models_")


def agent_arrays(skills: FittedSkills, walls: WallGeometry, execution: ExecutionParams,
                 q: PracticeParams, dt: float) -> AgentArrays:
    """Pack learned skills for the kernels, on the walls' geometry, with control period dt and
    practice's constants *q* (its corner arrival). LWPR policies are packed for
    :func:`lwpr_actions`; others stay in Python (``has_policy`` only). Contact is inferred
    with the offline inference's thresholds (``learn.maze.contact``)."""
    pol, first = pack([skills.policies[k].regressor
                       if k in skills.policies and is_lwpr(skills.policies[k]) else None
                       for k in PRIMITIVES], 6)
    return AgentArrays(
        mem=skills.memory.packed(PRIMITIVES), pol=pol, first=first,
        has_policy=np.array([k in skills.policies for k in PRIMITIVES]),
        start_range=np.array([skills.start_range.get(k, 0.0) for k in PRIMITIVES]),
        press=np.array([skills.press_tilt.get(k, 0.0) for k in PRIMITIVES]),
        wall_kind=np.array([k in WALL_KINDS for k in PRIMITIVES]),
        frame=np.array([k in skills.wall_frame for k in PRIMITIVES]),
        caps=np.ascontiguousarray(walls.capsules, dtype=float), ex=execution.kernel(),
        contact=contact_params(walls.spec.marble_radius_cm, dt),
        corner=corner_arrival(q),
        # a policy that gives the tilt to hold says so by its servo_lag_s
        servo=np.array([getattr(skills.policies.get(k), "servo_lag_s", 0.0)
                        for k in PRIMITIVES]),
        rel_vel=np.array([bool(getattr(skills.policies.get(k), "relative_velocity", False))
                          for k in PRIMITIVES]))


# --- the control step -------------------------------------------------------------------------
@njit(inline="always")
def _learn(t: QTable, lr: Learner, X: np.ndarray, la: Lanes, i: int, r: float, future: float
           ) -> QTable:
    """Lane i's pending primitive ended with reward r: practice's update (paper eqs. 5-6) of the
    experiences its subgoal came from."""
    la.n_updates[0] += 1
    return update(t, lr, X, la.query[i], la.idx[i], la.wt[i], r, future, la.sc)


@njit(cache=True)
def begin_step(ag: AgentArrays, lr: Learner, t: QTable, la: Lanes, state: np.ndarray,
               live: np.ndarray, select: bool) -> QTable:
    """Contact, the termination rules, then (with *select*) a primitive and subgoal for every
    live lane that has none, Q as it was before this step; with ``lr.learn`` each such lane's
    previous primitive gets its reward and update. Returns the (possibly grown) table."""
    L = la.kind.shape[0]
    ex = ag.ex
    dt = ag.contact.dt
    for i in range(L):
        if not live[i]:
            continue
        la.contact[i] = online_contact(ag.caps, la.prev[i], state[i], la.walls[i],
                                       ag.contact) if la.known[i] else False
        if la.kind[i] >= 0:
            px, py, vx, vy = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
            gx, gy = la.goal[i, 0], la.goal[i, 1]
            # Paper: within half a marble radius of the subgoal, or there by the next step.
            arrived = np.sqrt((px - gx) ** 2 + (py - gy) ** 2) < ex.arrive_cm
            nx, ny = px + vx * dt - gx, py + vy * dt - gy
            reach_next = np.sqrt(nx * nx + ny * ny) < ex.arrive_cm
            sx, sy = la.start_pos[i, 0], la.start_pos[i, 1]
            margin = ex.bbox_margin_cm
            outside = (px < min(sx, gx) - margin or px > max(sx, gx) + margin
                       or py < min(sy, gy) - margin or py > max(sy, gy) + margin)
            change = la.c_known[i] and la.contact[i] != la.c_start[i]
            timeout = la.elapsed[i] >= ex.max_duration_s
            if arrived or reach_next or outside or change or timeout:
                la.kind[i] = -1
                la.timed_out[i] = timeout
        if not la.c_known[i] and la.known[i]:
            la.c_start[i], la.c_known[i] = la.contact[i], True
    if not select:
        return t
    X = ag.mem.X
    for i in range(L):
        la.need[i] = live[i] and la.kind[i] < 0
        if la.need[i]:
            la.kind[i] = subgoal(ag.mem, t, lr.q, lr.scaled, state[i], la.new_idx[i],
                                 la.new_wt[i], la.theta[i], la.sc)
    if lr.learn:
        # Every lane's future value first, from Q before any of this step's updates.
        for i in range(L):
            if la.need[i] and la.pending[i]:
                la.future[i] = q_value(t, lr.q, state[i], X, la.new_idx[i], la.new_wt[i],
                                       la.sc)
        for i in range(L):
            if not la.need[i]:
                continue
            if la.pending[i]:
                r = reward(lr.rw, la.progress_cm[i], la.duration_s[i], False, la.timed_out[i],
                           False, False, False)
                t = _learn(t, lr, X, la, i, r, la.future[i])
            la.pending[i] = True
            copy_row(la.query, i, state[i])
            copy_row(la.idx, i, la.new_idx[i])
            copy_row(la.wt, i, la.new_wt[i])
            la.progress_cm[i], la.duration_s[i] = 0.0, 0.0
    for i in range(L):
        if la.need[i]:
            start(la, i, la.kind[i], la.theta[i], state[i])
            la.timed_out[i] = False
            la.c_start[i], la.c_known[i] = la.contact[i], la.known[i]
    return t


@njit(cache=True)
def start(la: Lanes, i: int, kind: int, goal: np.ndarray, state: np.ndarray) -> None:
    """Lane i starts primitive *kind* toward *goal* from *state* (contact learnt from the
    first inferred step)."""
    la.kind[i] = kind
    copy_row(la.goal, i, goal)
    la.start_pos[i, 0], la.start_pos[i, 1] = state[0], state[1]
    la.elapsed[i] = 0.0
    la.c_start[i], la.c_known[i] = False, False


@njit(cache=True, inline="always")
def wall_frame(caps: np.ndarray, state: np.ndarray, goal: np.ndarray, start: np.ndarray,
               x: np.ndarray) -> tuple[float, float]:
    """The paper's frame of a wall primitive ("only motion along a wall is represented"; "all
    corners and walls are dynamically the same", so data of every wall pool): the unit tangent
    (tx, ty) of the nearest wall, pointing from where the primitive started toward its subgoal,
    and into x (6,) the state relative to the subgoal along it: position, velocity, board
    angle at 0, 2, 4; the components across the wall (held by the press tilt) are 0."""
    nx, ny = wall_normal(caps, state[0], state[1])
    tx, ty = -ny, nx
    if tx * (goal[0] - start[0]) + ty * (goal[1] - start[1]) < 0.0:
        tx, ty = -tx, -ty
    x[0] = (state[0] - goal[0]) * tx + (state[1] - goal[1]) * ty
    x[2] = state[2] * tx + state[3] * ty
    x[4] = state[4] * tx + state[5] * ty
    x[1] = x[3] = x[5] = 0.0
    return tx, ty


@njit(cache=True, inline="always")
def policy_input(ag: AgentArrays, la: Lanes, i: int, state: np.ndarray, x: np.ndarray
                 ) -> tuple[float, float]:
    """Lane i's policy input x (6,): the state relative to its subgoal (the paper's input), or
    for a primitive in the wall frame that frame's; returns the frame's tangent ((0, 0): none)."""
    k = la.kind[i]
    if ag.frame[k]:
        return wall_frame(ag.caps, state, la.goal[i], la.start_pos[i], x)
    x[0], x[1] = state[0] - la.goal[i, 0], state[1] - la.goal[i, 1]
    for j in range(2, 6):
        x[j] = state[j]
    if ag.rel_vel[k]:
        x[2], x[3] = state[2] - la.goal[i, 2], state[3] - la.goal[i, 3]
    return 0.0, 0.0


@njit(cache=True, inline="always")
def policy_action(tx: float, ty: float, a0: float, a1: float) -> tuple[float, float]:
    """Tilt rates from a policy's two outputs: as they are, or in a wall frame (tangent tx,
    ty) the rate along the wall (the rate into it is the wall hold's)."""
    if tx == 0.0 and ty == 0.0:
        return a0, a1
    return a0 * tx, a0 * ty


@njit(cache=True)
def lwpr_actions(ag: AgentArrays, la: Lanes, state: np.ndarray, live: np.ndarray,
                 act: np.ndarray, activation: np.ndarray) -> None:
    """The LWPR policies' tilt rates act (L, 2) and activation (L,) at each live lane's policy
    input (:func:`policy_input`)."""
    x, z = la.x, la.z
    for i in range(la.kind.shape[0]):
        k = la.kind[i]
        if not live[i] or k < 0 or ag.first[k] < 0:
            continue
        m = ag.first[k]
        tx, ty = policy_input(ag, la, i, state[i], x)
        lag = ag.servo[k]
        b0, b1 = x[4], x[5]  # the board's tilt in the input's frame (a wall's: along it)
        if lag > 0.0:  # the tilt to hold, from position and velocity alone
            x[4] = x[5] = 0.0
        a0, wa = predict(ag.pol, m, x, z)
        a1, wb = predict(ag.pol, m + 1, x, z)
        if lag > 0.0:
            a0, a1 = (a0 - b0) / lag, (a1 - b1) / lag
        act[i, 0], act[i, 1] = policy_action(tx, ty, a0, a1)
        activation[i] = max(wa, wb)


@njit(cache=True)
def policy_inputs(ag: AgentArrays, la: Lanes, state: np.ndarray, live: np.ndarray,
                  X: np.ndarray, T: np.ndarray) -> None:
    """:func:`policy_input` of every live lane with a primitive into X (L, 6), the tangents
    into T (L, 2): for policies that predict from Python (``policy_actions`` after them)."""
    for i in range(la.kind.shape[0]):
        if live[i] and la.kind[i] >= 0:
            T[i, 0], T[i, 1] = policy_input(ag, la, i, state[i], X[i])


@njit(cache=True)
def policy_actions(T: np.ndarray, out: np.ndarray, act: np.ndarray) -> None:
    """:func:`policy_action` per row: the policies' outputs (L, 2) into tilt rates act."""
    for i in range(T.shape[0]):
        act[i, 0], act[i, 1] = policy_action(T[i, 0], T[i, 1], out[i, 0], out[i, 1])


@njit(cache=True)
def wall_frame_rows(caps: np.ndarray, states: np.ndarray, goals: np.ndarray,
                    starts: np.ndarray, X: np.ndarray, T: np.ndarray) -> None:
    """:func:`wall_frame` per row (training data: each instance's states with its subgoal
    and start): inputs into X (n, 6), tangents into T (n, 2)."""
    for i in range(states.shape[0]):
        T[i, 0], T[i, 1] = wall_frame(caps, states[i], goals[i], starts[i], X[i])


# A wall whose normal is further than this (cosine) from across the primitive's direction is
# ahead or behind (an end cap, the far side of a corner), not one to roll along (the teacher's).
ALONG_COS = 0.6


@njit(cache=True, inline="always")
def held_wall(caps: np.ndarray, x: float, y: float, dx: float, dy: float, reach: float
              ) -> tuple[bool, float, float]:
    """The wall a wall primitive holds the marble at (x, y) to: of the walls whose surface is
    within *reach* of its centre, the one most parallel to the primitive's direction (dx, dy),
    from where it started toward its subgoal (in a corner both walls are in reach). Returns
    (found, unit vector toward it)."""
    inv = 1.0 / max(np.sqrt(dx * dx + dy * dy), 1e-12)
    ux, uy = dx * inv, dy * inv
    found, best, bx, by = False, ALONG_COS, 0.0, 0.0
    for w in range(caps.shape[0]):
        d, fx, fy = wall_surface(caps, w, x, y)
        if d >= reach:
            continue
        vx, vy = fx - x, fy - y
        vinv = 1.0 / max(np.sqrt(vx * vx + vy * vy), 1e-12)
        vx, vy = vx * vinv, vy * vinv
        c = abs(vx * ux + vy * uy)
        if c < best:
            found, best, bx, by = True, c, vx, vy
    return found, bx, by


@njit(cache=True)
def finish_step(ag: AgentArrays, la: Lanes, state: np.ndarray, live: np.ndarray,
                act: np.ndarray, activation: np.ndarray, rates: np.ndarray) -> None:
    """The tilt rates (L, 2) of the live lanes from their policies' act and activation: zero
    when the invocation fails (too far from the subgoal for the type), the paper's default
    policy where the policy has no data nearby or the marble is stuck, and on wall primitives
    near their wall (:func:`held_wall`) the press tilt held against it."""
    ex, dt = ag.ex, ag.contact.dt
    for i in range(la.kind.shape[0]):
        rates[i, 0], rates[i, 1] = 0.0, 0.0
        if not live[i]:
            continue
        k = la.kind[i]
        rx, ry = state[i, 0] - la.goal[i, 0], state[i, 1] - la.goal[i, 1]
        failed = k >= 0 and la.elapsed[i] == 0.0 and (np.sqrt(rx * rx + ry * ry)
                                                      > ex.start_range_scale * ag.start_range[k])
        speed = np.sqrt(state[i, 2] ** 2 + state[i, 3] ** 2)
        slow = speed < ex.default_speed_cm_s
        la.slow_s[i] = la.slow_s[i] + dt if slow else 0.0
        stuck = ex.stuck_s > 0 and la.slow_s[i] > ex.stuck_s
        if k >= 0 and not failed and ag.has_policy[k]:
            if activation[i] > ex.min_activation and not stuck:
                rates[i, 0], rates[i, 1] = act[i, 0], act[i, 1]
            elif slow:  # the default policy: tilt slightly toward the subgoal
                tx, ty = -rx, -ry
                inv = 1.0 / max(np.sqrt(tx * tx + ty * ty), 1e-9)
                rate = ex.default_rate_rad_s
                rates[i, 0], rates[i, 1] = rate * tx * inv, rate * ty * inv
        held, nx, ny = False, 0.0, 0.0
        if k >= 0 and ex.wall_hold and ag.wall_kind[k] and not failed:
            held, nx, ny = held_wall(ag.caps, state[i, 0], state[i, 1],
                                     la.goal[i, 0] - la.start_pos[i, 0],
                                     la.goal[i, 1] - la.start_pos[i, 1],
                                     ag.contact.marble_radius_cm + ex.hold_reach_cm)
        if held:
            # Keep the learned rate along the wall; restore the press tilt into it.
            normal_rate = rates[i, 0] * nx + rates[i, 1] * ny
            into = (ag.press[k] - (state[i, 4] * nx + state[i, 5] * ny)) / ex.hold_lag_s
            rates[i, 0] += (into - normal_rate) * nx
            rates[i, 1] += (into - normal_rate) * ny
        if failed:
            la.kind[i] = -1  # choose again next step
        la.elapsed[i] += dt
        copy_row(la.prev, i, state[i])
        la.known[i] = True


@njit(cache=True)
def after_step(ag: AgentArrays, lr: Learner, t: QTable, la: Lanes, state: np.ndarray,
               live: np.ndarray, ev: GameEvents) -> QTable:
    """The step's events, for the live lanes: progress and time accrue to the running
    primitive; a hole or no progress (the marble was moved) ends it with its penalty and the
    agent starts afresh; the goal ends it with the goal's reward; a first stable arrival in a
    corner ends it with the corner's. Returns the (possibly grown) table."""
    L = la.kind.shape[0]
    X, dt = ag.mem.X, ag.contact.dt
    fell, stalled, done = ev.fell, ev.stalled, ev.done
    for i in range(L):
        if live[i]:
            la.progress_cm[i] += ev.progress_cm[i]
            la.duration_s[i] += dt
    for i in range(L):
        if live[i] and (fell[i] or stalled[i]):
            if lr.learn and la.pending[i]:
                r = reward(lr.rw, la.progress_cm[i], la.duration_s[i], stalled[i], False, False,
                           fell[i], False)
                t = _learn(t, lr, X, la, i, r, 0.0)
            la.pending[i] = False
            la.kind[i], la.slow_s[i], la.known[i] = -1, 0.0, False
    for i in range(L):
        if live[i] and done[i] and not ev.timed_out[i]:
            if lr.learn and la.pending[i]:
                r = reward(lr.rw, la.progress_cm[i], la.duration_s[i], False, False, False,
                           False, True)
                t = _learn(t, lr, X, la, i, r, 0.0)
            la.pending[i] = False
    if not lr.learn:
        return t
    for i in range(L):
        cid = -1
        if live[i] and not done[i]:
            cid = corner_id(ag.caps, state[i], ag.contact.marble_radius_cm, ag.corner, la.near,
                            la.nrm)
        if cid >= 0 and cid != la.in_corner[i]:
            first = True
            for j in range(la.n_corners[i]):
                first = first and la.corners[i, j] != cid
            if first:
                la.corners[i, la.n_corners[i]] = cid
                la.n_corners[i] += 1
            if la.pending[i]:
                r = reward(lr.rw, la.progress_cm[i], la.duration_s[i], False, False, first,
                           False, False)
                t = _learn(t, lr, X, la, i, r, 0.0)
            la.pending[i] = False
        la.in_corner[i] = cid
    return t


@njit(cache=True)
def end_game(la: Lanes, i: int) -> None:
    """Lane i's game ended: its last primitive is dropped (a timed-out game's too) and it
    starts the next game knowing nothing of this one."""
    la.pending[i] = False
    la.kind[i], la.slow_s[i], la.known[i] = -1, 0.0, False
    la.n_corners[i], la.in_corner[i] = 0, -1
