"""learn.maze.memory: scaled weighted distance, nearest-type selection, kernel-regression subgoals
(the kernel behind ``PrimitiveMemory``, and the numpy oracle by hand and against it)."""

from __future__ import annotations

import numpy as np
import pytest

from learn.maze.memory import PrimitiveMemory, WeightedDistance
from oracles.memory_numpy import NumpyMemory, kernel, pairwise


def brute(Q: np.ndarray, X: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray
          ) -> np.ndarray:
    s = 2.0 / (hi - lo)
    return (((Q[:, None, :] - X[None]) * s) ** 2 * w).sum(-1)


def test_distance_scales_each_dimension_to_unit_range_and_weights() -> None:
    rng = np.random.default_rng(0)
    X = rng.uniform([0, 0, -30, -30, -0.1, -0.1], [28, 23, 30, 30, 0.1, 0.1], (50, 6))
    Q = rng.uniform(-1, 30, (7, 6))
    w = np.array([100, 100, 10, 10, 1, 1.0])
    dist = WeightedDistance(tuple(w)).fit(X)
    assert np.allclose(pairwise(dist, Q, X), brute(Q, X, w, X.min(0), X.max(0)))
    # The two ends of a dimension's range are 2 apart after scaling: d = w * 4.
    a, b = X[X[:, 0].argmin()].copy(), X[X[:, 0].argmin()].copy()
    b[0] = X[:, 0].max()
    assert pairwise(dist, a, b[None])[0, 0] == pytest.approx(100 * 4)


def test_position_weight_dominates_selection() -> None:
    # Two instances: one near in position but far in velocity, one the other way round.
    X = np.array([[1.0, 1, 20, 0, 0, 0], [5.0, 1, 0, 0, 0, 0], [0, 0, -20, -20, -0.1, -0.1],
                  [10, 10, 20, 20, 0.1, 0.1]])
    kinds = np.array(["guide", "corner", "gap", "gap"])
    mem = PrimitiveMemory().fit(X, kinds, X)
    q = np.array([[1.2, 1, 0, 0, 0, 0]])
    assert mem.select(q)[0] == "guide"  # 0.2 cm away in position beats 20 cm/s in velocity
    mem_v = PrimitiveMemory(weights=(1.0, 1000.0, 1.0)).fit(X, kinds, X)
    assert mem_v.select(q)[0] == "corner"


def test_subgoal_kernel_regression_by_hand() -> None:
    X = np.array([[0.0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0], [3, 0, 0, 0, 0, 0],
                  [10, 2, 1, 1, 0.1, 0.1]])
    goals = np.array([[1.0] * 6, [2.0] * 6, [4.0] * 6, [9.0] * 6])
    kinds = np.array(["a", "a", "a", "b"])
    mem = PrimitiveMemory(n_neighbours=2, kernel_width=50.0).fit(X, kinds, goals)
    q = np.array([[0.5, 0, 0, 0, 0, 0]])
    kind, theta, nb = mem.subgoal(q)
    assert kind[0] == "a"
    # Position x scaled by 2/10: both a-neighbours at dx = 0.5 -> d = 100 * (0.1)^2 = 1.
    # (y and the others of the query equal the instances' values.)
    d = np.array([1.0, 1.0])
    k = kernel(d, 50.0)
    assert np.allclose(np.sort(nb.distance[0]), d)
    want = (k[0] * 1.0 + k[1] * 2.0) / k.sum()
    assert np.allclose(theta[0], want)
    assert set(nb.index[0]) == {0, 1} and nb.weight[0].sum() == pytest.approx(1.0)


def test_scale_hook_reshapes_selection_and_subgoals() -> None:
    X = np.array([[0.0, 0, 0, 0, 0, 0], [2, 0, 0, 0, 0, 0], [10, 1, 1, 1, 1, 1.0]])
    kinds = np.array(["a", "b", "b"])
    mem = NumpyMemory().fit(X, kinds, X)
    q = np.array([[0.9, 0, 0, 0, 0, 0]])
    assert mem.select(q)[0] == "a"
    # Scale factor 4 on experience 0 (the paper's Fig 8 mechanism) makes "b" the nearest.
    mem.set_scale(lambda Q, idx: np.where(idx == 0, 4.0, 1.0))
    assert mem.select(q)[0] == "b"
    mem.set_scale(None)
    assert mem.select(q)[0] == "a"


def test_vectorised_over_queries() -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(200, 6))
    kinds = rng.choice(["a", "b", "c"], 200)
    mem = PrimitiveMemory().fit(X, kinds, X * 2)
    Q = rng.normal(size=(30, 6))
    k_all, th_all, _ = mem.subgoal(Q)
    for i in (0, 7, 29):
        k1, th1, _ = mem.subgoal(Q[i:i + 1])
        assert k1[0] == k_all[i] and np.allclose(th1[0], th_all[i])


def test_kernel_query_matches_the_numpy_oracle() -> None:
    rng = np.random.default_rng(2)
    X = rng.normal(size=(300, 6)) * [5, 5, 10, 10, 0.05, 0.05]
    kinds = rng.choice(["a", "b", "c"], 300)
    mem = PrimitiveMemory(n_neighbours=4, kernel_width=2.0).fit(X, kinds, X * 2 + 1)
    Q = X[rng.integers(300, size=50)] + rng.normal(size=(50, 6)) * [1, 1, 2, 2, 0.01, 0.01]
    k, th, nb = mem.subgoal(Q)
    k0, th0, nb0 = NumpyMemory.of(mem).subgoal(Q)
    assert (k == k0).all() and (nb.index == nb0.index).all()
    np.testing.assert_allclose(nb.weight, nb0.weight, rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(nb.distance, nb0.distance, rtol=1e-9)
    np.testing.assert_allclose(th, th0, rtol=1e-9, atol=1e-12)
