"""learn.maze.policies: training pairs on relative states, activation, invocation ranges."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.neighbors import KNeighborsRegressor

from learn.maze.policies import RegressorPolicy, fit_policies, start_ranges, training_pairs


@dataclass
class Inst:
    kind: str
    states: np.ndarray
    actions: np.ndarray
    subgoal: np.ndarray
    start_state: np.ndarray


def inst(kind: str, x0: float, n: int = 20) -> Inst:
    s = np.zeros((n, 6))
    s[:, 0] = x0 + np.arange(n) * 0.1
    s[:, 2] = 6.0
    g = s[-1].copy()
    return Inst(kind, s, np.tile([0.2, -0.1], (n, 1)), g, s[0])


def test_training_pairs_are_relative_to_the_subgoal() -> None:
    X, y = training_pairs([inst("guide", 1.0), inst("guide", 5.0)])
    assert X.shape == (40, 6) and y.shape == (40, 2)
    assert np.isclose(X[19, 0], 0.0) and np.isclose(X[0, 0], -1.9) and np.isclose(X[20, 0], -1.9)
    assert np.allclose(X[:, 2], 6.0)  # velocities stay absolute


def test_activation_high_on_data_low_far_away() -> None:
    X, y = training_pairs([inst("guide", 1.0)])
    pol = RegressorPolicy(KNeighborsRegressor(3)).fit(X, y)
    act, a = pol.predict_with_activation(np.stack([X[5], X[5] + [50, 50, 90, 90, 1, 1]]))
    assert np.allclose(act[0], [0.2, -0.1]) and a[0] > 0.9 and a[1] < 1e-6


def test_fit_policies_per_kind_and_ranges() -> None:
    insts = [inst("guide", 1.0), inst("corner", 3.0, n=5), inst("guide", 2.0, n=30)]
    pols = fit_policies(insts, lambda: KNeighborsRegressor(2), min_samples=10)
    assert set(pols) == {"guide"}  # corner has too few samples for a policy
    r = start_ranges(insts)
    assert np.isclose(r["guide"], 2.9) and np.isclose(r["corner"], 0.4)
