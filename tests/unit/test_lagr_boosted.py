"""The boosted-commands yardstick (learn/boosted.py)."""

from __future__ import annotations

import numpy as np
from sklearn.utils.estimator_checks import check_estimator

from learn.boosted import BoostedCommands


def test_sklearn_estimator_checks() -> None:
    """All of scikit-learn's estimator checks pass, none excepted."""
    results = check_estimator(BoostedCommands(max_iter=20), on_fail=None)
    failures = {r["check_name"]: str(r["exception"])[:200] for r in results
                if r["status"] == "failed"}
    assert not failures, failures
    assert sum(r["status"] == "passed" for r in results) >= 40


def test_it_learns_commands_from_ranges_and_heading_and_answers_one_query_alike() -> None:
    """A turn rate set by the left-right range difference and the goal heading is learned
    (held-out error well under the variance, unlike predicting the mean), and the control
    loop's fast path gives predict's answers."""
    rng = np.random.default_rng(0)
    n, rays = 800, 20
    ranges = rng.uniform(0.5, 5.0, size=(n, rays))
    heading = rng.uniform(-np.pi, np.pi, n)
    w = 0.3 * (ranges[:, :10].mean(axis=1) - ranges[:, 10:].mean(axis=1)) + 0.5 * np.sin(heading)
    v = 0.2 * ranges[:, 8:12].min(axis=1)
    X, y = np.column_stack([ranges, heading]), np.column_stack([v, w])
    model = BoostedCommands().fit(X[:600], y[:600])
    err = ((model.predict(X[600:]) - y[600:]) ** 2).mean(axis=0) / y[600:].var(axis=0)
    assert np.all(err < 0.3), err
    # The control loop's flat-array walk against scikit-learn's own predict (the reference).
    one = np.array([model.predict_one(q[:-1], q[-1]) for q in X[600:]])
    assert np.allclose(one, model.predict(X[600:]), rtol=0, atol=1e-9)
