"""The boosted-commands yardstick (learn/lagr/boosted.py)."""

from __future__ import annotations

import numpy as np
from sklearn.utils.estimator_checks import check_estimator

from learn.lagr.boosted import BoostedCommands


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


def test_a_boost_learner_config_fits_boosting_and_drives_within_the_robots_limits() -> None:
    """``learner.kind: boost``: build_learner fits BoostedCommands on the model arrays and
    make_controller drives it, its commands clipped to the robot's limits (a trained model
    asking for more than the robot can do is held at the limit)."""
    from experiments.lagr.model import build_learner
    from experiments.lagr.train import make_controller
    from experiments.lagr.train_config import LearnerConfig
    from sim.lagr.robot import RobotParams

    rng = np.random.default_rng(1)
    n, rays = 300, 12
    arrays = {"ranges_m": rng.uniform(0.5, 5.0, (n, rays)),
              "goal_heading_rad": rng.uniform(-np.pi, np.pi, n),
              "speed_m_s": rng.uniform(0, 1, n)}
    arrays["v_m_s"] = 3.0 * arrays["ranges_m"][:, 0]  # up to 15 m/s: beyond the robot
    arrays["w_rad_s"] = np.sin(arrays["goal_heading_rad"])
    learner = LearnerConfig(kind="boost")
    model = build_learner(arrays, learner.model_dump())
    assert isinstance(model, BoostedCommands)
    robot = RobotParams()
    ctl = make_controller(model, learner, robot)
    q = arrays["ranges_m"][5].copy()
    q[0] = 5.0
    raw = model.predict_one(q, 0.3)
    assert raw[0] > robot.max_v_m_s  # what the model asks for
    assert np.allclose(ctl.act(q, 0.3), [robot.max_v_m_s, raw[1]])
