"""The LAGR learner: PCA + heading bins + 1-NN against brute force, sklearn checks, LOO-CV."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.decomposition import PCA
from sklearn.utils.estimator_checks import check_estimator

from learn.lagr.example_nn import ExampleController, ExampleNN, heading_bins, loo_curve


def data(n: int = 400, rays: int = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ranges = np.clip(rng.gamma(2.0, 1.5, (n, rays)), 0, 5)
    heading = rng.uniform(-np.pi, np.pi, n)
    y = np.column_stack([ranges[:, :5].mean(axis=1) / 5, np.sin(heading)])
    return np.column_stack([ranges, heading]), y


def brute_force(X: np.ndarray, y: np.ndarray, Q: np.ndarray, n_components: int,
                n_bins: int) -> np.ndarray:
    """The paper's rule spelled out: project, then the nearest example with the same bin."""
    pca = PCA(n_components=n_components, svd_solver="full").fit(X[:, :-1])
    z, zq = pca.transform(X[:, :-1]), pca.transform(Q[:, :-1])
    width = 2 * np.pi / n_bins
    bx = np.floor(np.mod(X[:, -1] + width / 2, 2 * np.pi) / width).astype(int)
    bq = np.floor(np.mod(Q[:, -1] + width / 2, 2 * np.pi) / width).astype(int)
    out = []
    for q, b in zip(zq, bq, strict=True):
        idx = np.flatnonzero(bx == b)
        out.append(y[idx[np.argmin(((z[idx] - q) ** 2).sum(axis=1))]])
    return np.array(out)


@pytest.mark.parametrize("n_components,n_bins", [(6, 8), (3, 4), (10, 8)])
def test_matches_brute_force_search(n_components: int, n_bins: int) -> None:
    X, y = data()
    Q, _ = data(200, seed=1)
    model = ExampleNN(n_components=n_components, n_bins=n_bins).fit(X, y)
    expected = brute_force(X, y, Q, n_components, n_bins)
    assert np.allclose(model.predict(Q), expected)
    one = np.array([model.predict_one(q[:-1], q[-1]) for q in Q])
    assert np.allclose(one, expected)


def test_spacing_is_each_examples_distance_to_its_nearest_other_in_its_bin() -> None:
    """``spacing`` against brute force: the PCA-space distance to the nearest other example
    with the same heading bin (inf for one alone in its bin)."""
    X, y = data(200)
    X[0, -1] = np.pi  # alone in bin 4 (the others are moved out of it)
    X[1:, -1] = np.where(np.abs(X[1:, -1]) > 3 * np.pi / 4, 0.0, X[1:, -1])
    model = ExampleNN(n_components=4, n_bins=8).fit(X, y)
    z = PCA(n_components=4, svd_solver="full").fit_transform(X[:, :-1])
    bins = heading_bins(X[:, -1], 8)
    expected = np.full(len(X), np.inf)
    for i in range(len(X)):
        same = np.flatnonzero((bins == bins[i]) & (np.arange(len(X)) != i))
        if len(same):
            expected[i] = np.sqrt(((z[same] - z[i]) ** 2).sum(axis=1)).min()
    got = model.spacing()
    assert np.isinf(got[0]) and np.isinf(expected[0])
    assert np.allclose(got[1:], expected[1:])


def test_heading_bins_centre_bin_zero_straight_ahead() -> None:
    deg = np.radians([0, 22, 23, -22, -23, 180, -180, 90])
    assert heading_bins(deg, 8).tolist() == [0, 0, 1, 0, 7, 4, 4, 2]


def test_empty_bin_falls_back_to_the_nearest_filled_bin() -> None:
    X, y = data()
    X[:, -1] = np.where(np.abs(X[:, -1]) < np.pi / 2, 0.0, np.pi)  # only bins 0 and 4
    model = ExampleNN().fit(X, y)
    q = X[:1].copy()
    q[0, -1] = np.radians(45)  # bin 1 is empty: nearest filled bin is 0
    q0 = q.copy()
    q0[0, -1] = 0.0
    assert np.allclose(model.predict(q), model.predict(q0))


def test_k_neighbours_average_and_speed_feature() -> None:
    X, y = data()
    k3 = ExampleNN(n_neighbors=3).fit(X, y)
    dist, ind = k3.kneighbors(X[:5])
    assert np.allclose(k3.predict(X[:5]), y[ind].mean(axis=1))
    assert np.all(np.diff(dist, axis=1) >= 0)
    speed = np.linspace(0, 1, len(X))
    Xs = np.column_stack([X[:, :-1], speed, X[:, -1]])
    with_speed = ExampleNN(use_speed=True, speed_scale=100.0).fit(Xs, y)
    # With a huge weight on speed the nearest example has (nearly) the query's speed.
    _, idx = with_speed.kneighbors(Xs[:20])
    assert np.allclose(speed[idx[:, 0]], speed[:20], atol=0.05)


def test_hysteresis_prefers_the_previous_command() -> None:
    X, y = data()
    model = ExampleNN().fit(X, y)
    plain = ExampleController(model)
    q = X[3]
    assert np.allclose(plain.act(q[:-1], q[-1]), model.predict_one(q[:-1], q[-1]))
    sticky = ExampleController(model, hysteresis=1e6, candidates=5)
    sticky.act(q[:-1], q[-1])
    _, idx = model.query_one(q[:-1], q[-1], k=5)
    sticky.previous = y[idx[4]]
    assert np.allclose(sticky.act(q[:-1], q[-1]), y[idx[4]])


def test_sklearn_estimator_checks() -> None:
    """All of scikit-learn's estimator checks pass (the array-API check skips itself unless
    SCIPY_ARRAY_API is set); no exceptions are needed."""
    results = check_estimator(ExampleNN(n_components=2), on_fail=None)
    failures = {r["check_name"]: str(r["exception"])[:200] for r in results
                if r["status"] == "failed"}
    assert not failures, failures
    assert sum(r["status"] == "passed" for r in results) >= 40


def test_loo_curve_prefers_informative_components() -> None:
    rng = np.random.default_rng(0)
    n, rays = 600, 40
    # Ranges driven by 3 latent factors; commands depend on the first two.
    latent = rng.normal(size=(n, 3))
    basis = rng.normal(size=(3, rays))
    ranges = 3 + latent @ basis + 0.05 * rng.normal(size=(n, rays))
    heading = np.zeros(n)
    cmds = np.column_stack([latent[:, 0], latent[:, 1]])
    rows = loo_curve(ranges, heading, cmds, [1, 2, 3, 8])
    nmse = {r["n_components"]: r["nmse"] for r in rows}
    assert nmse[3] < nmse[1]
    assert nmse[2] < nmse[1]
    assert all(r["n_examples"] == n for r in rows)
