"""diagnostics guide-probe: the hand-written Guide law, and LWPR learning it (its start is
in tests/e2e/test_observe.py, beside the maze tests that share its teacher database)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # diagnostics/ is not an installed package: run from the repo
    sys.path.insert(0, str(REPO))

from diagnostics.guide_probe import GuideLaw, tilt_gain  # noqa: E402
from experiments.maze.config import PolicyConfig  # noqa: E402
from experiments.maze.lfo import make_regressor  # noqa: E402


def test_the_law_steers_toward_the_subgoal() -> None:
    law = GuideLaw()
    right_of_goal = np.array([[2.0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # at rest, level board
    assert law.actions(right_of_goal)[0, 0] < 0 and law.actions(right_of_goal)[0, 1] == 0
    tilted = np.array([[0.0, 0.0, 0.0, 0.0, 0.05, -0.05]])  # on the subgoal: level the board
    rate = law.actions(tilted)[0]
    assert rate[0] < 0 < rate[1]


def test_the_policies_lwpr_learns_a_law_its_input_determines() -> None:
    """What the relabelled probe relies on: the policy LWPR fits such a law far better than
    it fits the teacher's rates (held-out R^2 ~0.3)."""
    rng = np.random.default_rng(0)
    n = 4000
    X = np.column_stack([rng.normal(0, 1.5, (n, 2)), rng.normal(0, 3.0, (n, 2)),
                         rng.normal(0, 0.01, (n, 2))])
    y = GuideLaw().actions(X)
    model = make_regressor(PolicyConfig(), np.random.default_rng(1))
    model.fit(X[:3000], y[:3000])
    pred = model.predict(X[3000:])
    r2 = 1 - ((pred - y[3000:]) ** 2).sum() / ((y[3000:] - y[3000:].mean(0)) ** 2).sum()
    assert r2 > 0.8, r2


def test_tilt_gain_is_the_laws_servo_and_zero_for_a_policy_ignoring_the_tilt() -> None:
    X = np.zeros((5, 6))
    X[:, 0] = np.linspace(-0.5, 0.5, 5)  # near the subgoal, at rest: unsaturated
    assert abs(tilt_gain(GuideLaw(lag=0.1), X) + 10.0) < 0.5

    class Flat:
        def predict_with_activation(self, X):
            return np.tile([0.1, -0.1], (len(X), 1)), np.ones(len(X))

    assert tilt_gain(Flat(), X) == 0.0
