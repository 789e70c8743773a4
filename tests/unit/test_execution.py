"""The execution rules (primitive invocation, default policy, the paper's termination rules),
by hand on the numpy oracle; ``tests/conformance/test_agent.py`` holds the kernels to it."""

from __future__ import annotations

import numpy as np

from learn.maze.execution import PRIMITIVES, ExecutionParams, relative_state
from learn.maze.memory import PrimitiveMemory
from oracles.execution_numpy import PrimitiveAgent

DT = 1 / 60


class ConstantPolicy:
    def __init__(self, action: tuple[float, float], activation: float = 1.0):
        self.action, self.activation = np.asarray(action), activation

    def predict_with_activation(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.tile(self.action, (len(X), 1)), np.full(len(X), self.activation)


def agent(policy_activation: float = 1.0, contact=None) -> PrimitiveAgent:
    # One guide instance starting at (5, 5) with its subgoal at (10, 5).
    starts = np.array([[5.0, 5, 0, 0, 0, 0], [20.0, 20, 0, 0, 0, 0]])
    goals = np.array([[10.0, 5, 0, 0, 0, 0], [25.0, 20, 0, 0, 0, 0]])
    mem = PrimitiveMemory().fit(starts, np.array(["guide", "corner"]), goals)
    pol = {"guide": ConstantPolicy((0.1, 0.0), policy_activation),
           "corner": ConstantPolicy((0.0, -0.1))}
    fn = contact or (lambda prev, now, lanes: np.zeros(len(now), dtype=bool))
    return PrimitiveAgent(mem, pol, {"guide": 5.0, "corner": 5.0}, 1, DT, fn, ExecutionParams())


def test_relative_state_subtracts_subgoal_position_only() -> None:
    s = np.array([[3.0, 4, 1, 2, 0.1, 0.2]])
    g = np.array([[1.0, 1, 9, 9, 9, 9]])
    assert np.allclose(relative_state(s, g), [[2, 3, 1, 2, 0.1, 0.2]])


def test_selects_nearest_type_and_uses_its_policy() -> None:
    a = agent()
    rates = a.act(np.array([[5.5, 5, 0, 0, 0, 0]]))
    assert PRIMITIVES[a.lanes.kind[0]] == "guide"
    assert np.allclose(a.lanes.subgoal[0, :2], [10, 5]) and np.allclose(rates, [[0.1, 0]])


def test_default_policy_without_activation() -> None:
    a = agent(policy_activation=0.0)
    slow = a.act(np.array([[5.5, 5, 0.2, 0, 0, 0]]))  # slower than 1 cm/s: tilt toward subgoal
    assert slow[0, 0] > 0 and abs(slow[0, 1]) < 1e-12
    fast = a.act(np.array([[5.6, 5, 3.0, 0, 0, 0]]))  # rolling: leave the tilt unchanged
    assert np.allclose(fast, 0)


def test_start_check_fails_far_from_subgoal() -> None:
    a = agent()
    # Guide chosen (nearest start) but 12 cm from its subgoal: beyond 1.5 x 5 cm.
    rates = a.act(np.array([[-2.0, 5, 0, 0, 0, 0]]))
    assert np.allclose(rates, 0) and a.lanes.kind[0] == -1


def run_until_end(a: PrimitiveAgent, states: list[np.ndarray]) -> int:
    """Index of the state at which the running primitive was ended (-1 if never)."""
    a.act(states[0][None])
    for i, s in enumerate(states[1:], 1):
        a._terminate(s[None], a._contact(s[None]))
        if a.lanes.kind[0] < 0:
            return i
        a.act(s[None])
    return -1


def test_terminates_on_arrival_next_step_bbox_and_timeout() -> None:
    base = np.array([5.5, 5, 0, 0, 0, 0])
    # Arrival: within half a marble radius (0.3 cm) of (10, 5).
    assert run_until_end(agent(), [base, base + [4.3, 0, 0, 0, 0, 0]]) == 1
    # Would reach it next step: 1 cm away moving at 60 cm/s toward it.
    assert run_until_end(agent(), [base, base + [3.5, 0, 60, 0, 0, 0]]) == 1
    # Leaves the box around start and subgoal (margin 1 cm).
    assert run_until_end(agent(), [base, base + [0, 2.5, 0, 0, 0, 0]]) == 1
    # 4 s without any of the above.
    still = [base + [0.01 * i, 0, 0, 0, 0, 0] for i in range(300)]
    end = run_until_end(agent(), still)
    assert abs(end * DT - 4.0) <= 2 * DT


def test_terminates_on_contact_change() -> None:
    touching = {"now": False}
    a = agent(contact=lambda prev, now, lanes: np.full(len(now), touching["now"]))
    base = np.array([5.5, 5, 1, 0, 0, 0])
    a.act(base[None])
    a.act((base + [0.02, 0, 0, 0, 0, 0])[None])
    assert a.lanes.kind[0] >= 0
    touching["now"] = True
    a._terminate((base + [0.04, 0, 0, 0, 0, 0])[None], a._contact((base + 0.04)[None]))
    assert a.lanes.kind[0] == -1
