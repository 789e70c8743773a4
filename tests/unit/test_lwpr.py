"""Tests for learn.lwpr: sklearn conformance, the paper's 'cross' benchmark, and behaviour."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.utils.estimator_checks import parametrize_with_checks

from learn.lwpr import LWPR
from oracles.lwpr_numpy import NumpyLWPR


def cross(X: np.ndarray) -> np.ndarray:
    """The 2-D 'cross' test function of Vijayakumar et al. (2005)."""
    x1, x2 = X[:, 0], X[:, 1]
    return np.maximum.reduce(
        [np.exp(-10 * x1**2), np.exp(-50 * x2**2), 1.25 * np.exp(-5 * (x1**2 + x2**2))]
    )


def _sine_data(n: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, 1))
    return X, np.sin(3 * X[:, 0]) + rng.normal(0, 0.02, n)


# Every check applies and passes. LWPR declares the `poor_score` tag: the generic
# regressor check asks for R^2 > 0.5 on a 10-D, 200-sample data set in one pass, which a
# local learner with RF widths tuned for inputs of order 1 cannot be expected to reach.
@parametrize_with_checks([LWPR(), LWPR(diag_only=False, meta=True)])
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def _cross_nmse(seed: int) -> tuple[float, int]:
    """The paper's cross protocol (1000 noisy samples shown 20 times), nMSE on a 41 x 41 grid."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (1000, 2))
    y = cross(X) + rng.uniform(-0.05, 0.05, 1000)
    model = LWPR(init_D=50.0, init_alpha=250.0, w_gen=0.2, n_epochs=20, random_state=seed)
    model.fit(X, y)
    g = np.linspace(-1, 1, 41)
    grid = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    truth = cross(grid)
    return float(np.mean((model.predict(grid) - truth) ** 2) / np.var(truth)), \
        model.n_receptive_fields_


def test_cross_accuracy():
    """The reference C library on this protocol: median nMSE 0.025 (0.023-0.027 over 5
    seeds) with 50-54 RFs (the reference figures in bench/lwpr.py)."""
    res = [_cross_nmse(seed) for seed in range(5)]
    print("cross:", res)
    assert np.median([e for e, _ in res]) <= 0.027
    assert all(40 <= k <= 70 for _, k in res)


def _hetero(x: np.ndarray) -> np.ndarray:
    """The reference library's 1-D test function (its test_lwpr_1D), x in [0, 10]."""
    return 5 + 10 * np.sin(7.8 * np.log1p(x)) / (1 + 0.1 * x**2)


def _hetero_nmse(seed: int) -> tuple[float, int]:
    """20 epochs of 500 fresh samples with noise N(0, (0.1 x)^2); nMSE against the noise-free
    function on a 500-point grid."""
    rng = np.random.default_rng(seed)
    model = LWPR(init_D=20.0, init_alpha=40.0, penalty=1e-4)
    for _ in range(20):
        X = rng.uniform(0, 10, (500, 1))
        model.partial_fit(X, _hetero(X[:, 0]) + 0.1 * X[:, 0] * rng.normal(size=500))
    grid = np.linspace(0, 10, 500)[:, None]
    truth = _hetero(grid[:, 0])
    return float(np.mean((model.predict(grid) - truth) ** 2) / np.var(truth)), \
        model.n_receptive_fields_


def test_heteroscedastic_1d_matches_reference():
    """The reference C library: median nMSE 0.0075 (0.005-0.023 over 5 seeds) with 20-23
    RFs (the reference figures in bench/lwpr.py). Over 20 seeds ours now gives median 0.009,
    80th percentile 0.012, 18-23 RFs; before the update followed the reference's (error sums
    only from 10% of the memory length on, only widening steps limited, ...) it gave 0.014,
    0.047 (seeds up to 0.08) with 17-20 RFs. 20 seeds: a median of 5 varies too much between
    streams."""
    res = [_hetero_nmse(seed) for seed in range(20)]
    err = np.array([e for e, _ in res])
    print("heteroscedastic:", np.round(np.sort(err), 4), [k for _, k in res])
    assert np.median(err) <= 0.012
    assert np.percentile(err, 80) <= 0.02  # the reference's 5 seeds reach up to 0.023
    assert 19 <= np.median([k for _, k in res]) <= 25


def test_sine_activation_and_accuracy():
    X, y = _sine_data()
    model = LWPR(init_D=50.0, n_epochs=5, random_state=0).fit(X, y)
    xs = np.linspace(-0.9, 0.9, 50)[:, None]
    pred, w_near, conf = model.predict_with_info(xs)
    assert np.max(np.abs(pred - np.sin(3 * xs[:, 0]))) < 0.1
    assert np.all(w_near > 0.1)
    assert np.all(np.isfinite(conf)) and np.all(conf > 0)
    _, w_far, conf_far = model.predict_with_info(np.array([[5.0], [-8.0]]))
    assert np.all(w_far < 1e-6)
    assert np.all(np.isinf(conf_far))
    # The tuple form of predict agrees with predict_with_info.
    p2, w2 = model.predict(xs, return_activation=True)
    np.testing.assert_array_equal(p2, pred)
    np.testing.assert_array_equal(w2, w_near)
    assert model.n_receptive_fields_ == len(model.receptive_fields_[0])


def test_get_set_params_round_trip():
    model = LWPR(init_D=np.eye(2) * 3.0, w_gen=0.3, meta=True, n_epochs=4)
    params = model.get_params()
    other = LWPR().set_params(**params)
    assert other.get_params()["w_gen"] == 0.3
    np.testing.assert_array_equal(other.get_params()["init_D"], np.eye(2) * 3.0)
    assert set(params) >= {
        "init_D", "init_alpha", "w_gen", "w_prune", "penalty", "diag_only", "update_D",
        "meta", "meta_rate", "init_lambda", "final_lambda", "tau_lambda", "add_threshold",
    }
    defaults = LWPR().get_params()
    assert defaults["init_D"] == 25.0 and defaults["init_alpha"] == 50.0
    assert defaults["final_lambda"] == 0.99999 and defaults["meta"] is False
    clone(model)


def test_partial_fit_matches_fit_without_shuffle():
    X, y = _sine_data(300)
    whole = LWPR(shuffle=False).fit(X, y)
    parts = LWPR()
    for lo in range(0, 300, 70):
        parts.partial_fit(X[lo:lo + 70], y[lo:lo + 70])
    xs = np.linspace(-1, 1, 30)[:, None]
    np.testing.assert_array_equal(whole.predict(xs), parts.predict(xs))
    assert whole.n_receptive_fields_ == parts.n_receptive_fields_
    # n_epochs passes of fit equal the same shuffled passes through partial_fit.
    fit3 = LWPR(n_epochs=3, random_state=7).fit(X, y)
    inc = LWPR()
    rng = np.random.RandomState(7)
    for _ in range(3):
        order = rng.permutation(len(X))
        inc.partial_fit(X[order], y[order])
    np.testing.assert_array_equal(fit3.predict(xs), inc.predict(xs))


def test_multi_output_shapes_and_independence():
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (200, 2))
    Y = np.column_stack([np.sin(2 * X[:, 0]), X[:, 1] ** 2, X.sum(1)])
    model = LWPR(random_state=0, n_epochs=2).fit(X, Y)
    pred, w, conf = model.predict_with_info(X[:5])
    assert pred.shape == w.shape == conf.shape == (5, 3)
    assert model.predict(X[:5]).shape == (5, 3)
    assert model.n_receptive_fields_.shape == (3,)
    # One independent model per output: output 1 alone gives the same predictions.
    single = LWPR(random_state=0, n_epochs=2).fit(X, Y[:, 1])
    np.testing.assert_allclose(single.predict(X[:5]), pred[:, 1], rtol=0, atol=1e-12)
    assert single.predict(X[:5]).shape == (5,)
    # y of shape (n, 1) keeps its 2-D shape, like other sklearn regressors.
    assert LWPR().fit(X, Y[:, :1]).predict(X[:5]).shape == (5, 1)


def test_scalar_and_matrix_init_equivalent():
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (300, 2))
    y = np.sin(2 * X[:, 0]) * X[:, 1]
    for diag_only in (True, False):
        a = LWPR(init_D=30.0, init_alpha=100.0, diag_only=diag_only, random_state=0).fit(X, y)
        b = LWPR(init_D=30.0 * np.eye(2), init_alpha=100.0 * np.ones((2, 2)),
                 diag_only=diag_only, random_state=0).fit(X, y)
        np.testing.assert_allclose(a.predict(X), b.predict(X), rtol=0, atol=1e-12)


def test_determinism_with_random_state():
    X, y = _sine_data(200)
    xs = np.linspace(-1, 1, 20)[:, None]
    p1 = LWPR(n_epochs=3, random_state=3).fit(X, y).predict(xs)
    p2 = LWPR(n_epochs=3, random_state=3).fit(X, y).predict(xs)
    p3 = LWPR(n_epochs=3, random_state=4).fit(X, y).predict(xs)
    np.testing.assert_array_equal(p1, p2)
    assert not np.array_equal(p1, p3)


def test_metric_learning_and_options():
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (500, 2))
    y = cross(X)
    fixed = LWPR(update_D=False, random_state=0).fit(X, y)
    for rf in fixed.receptive_fields_[0]:
        np.testing.assert_allclose(rf["D"], 25.0 * np.eye(2))
    full = LWPR(diag_only=False, random_state=0, n_epochs=3).fit(X, y)
    d_off = [rf["D"][0, 1] for rf in full.receptive_fields_[0]]
    assert np.any(np.abs(d_off) > 1e-6)  # full metrics learn off-diagonal terms
    diag = LWPR(random_state=0, n_epochs=3).fit(X, y)
    assert all(rf["D"][0, 1] == 0.0 for rf in diag.receptive_fields_[0])
    # The penalty on sum D_ij^2 keeps the metrics smaller.
    loose = LWPR(random_state=0, penalty=1e-8).fit(X, y)
    tight = LWPR(random_state=0, penalty=1e-2).fit(X, y)

    def mean_d(m: LWPR) -> float:
        return float(np.mean([np.trace(rf["D"]) for rf in m.receptive_fields_[0]]))

    assert mean_d(tight) < mean_d(loose)
    # Meta learning adapts the per-element learning rates.
    meta = LWPR(meta=True, random_state=0).fit(X, y)
    alpha = meta.models_[0].field("alpha")[:, [0, 1], [0, 1]]
    assert np.any(np.abs(alpha - 50.0) > 1e-3)


def test_pruning_and_normalisation():
    X, y = _sine_data(300)
    # Pruning removes overlapping RFs, so there are fewer of them than without pruning.
    many = LWPR(init_D=400.0, w_gen=0.5, random_state=0, n_epochs=2).fit(X, y)
    pruned = LWPR(init_D=400.0, w_gen=0.5, w_prune=0.6, random_state=0, n_epochs=2).fit(X, y)
    assert pruned.n_receptive_fields_ < many.n_receptive_fields_
    # Scaling inputs by 10 and setting norm_in=10 gives the same model.
    a = LWPR(random_state=0).fit(X, y).predict(X[:20])
    b = LWPR(random_state=0, norm_in=10.0, norm_out=2.0).fit(10 * X, 2 * y).predict(10 * X[:20])
    np.testing.assert_allclose(a, b / 2.0, rtol=1e-9, atol=1e-9)


def test_invalid_params_raise_in_fit():
    X, y = _sine_data(20)
    with pytest.raises(ValueError):
        LWPR(init_D=np.eye(3)).fit(X, y)
    with pytest.raises(ValueError):
        LWPR(init_D=-1.0).fit(X, y)
    with pytest.raises(ValueError):
        LWPR(norm_in=0.0).fit(X, y)
    with pytest.raises(ValueError):
        LWPR(init_S2=0.0).fit(X, y)


def test_init_s2_keeps_slopes_of_clustered_inputs_bounded():
    # Practice's case: one field updated again and again at nearly the same input while its
    # target moves. Without a ridge the regression slope follows the noise over the tiny
    # spread; a field's width away it predicts far outside every target seen.
    rng = np.random.default_rng(0)
    X = 0.3 + rng.normal(scale=1e-3, size=(300, 2))
    y = rng.uniform(-1.0, 1.0, size=300)
    kw = {"init_D": 1.0, "update_D": False, "n_epochs": 1, "shuffle": False}
    far = np.array([[1.3, 1.3], [-0.7, 0.3]])
    wild = LWPR(**kw).fit(X, y).predict(far)
    tame = LWPR(**kw, init_S2=1.0).fit(X, y).predict(far)
    assert np.abs(wild).max() > 5.0  # targets lie in [-1, 1]
    assert np.abs(tame).max() < 1.0


def test_pickle_round_trip():
    X, y = _sine_data(100)
    model = LWPR(random_state=0).fit(X, y)
    again = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(model.predict(X), again.predict(X))
    again.partial_fit(X, y)  # the unpickled model keeps learning


def test_projections_are_added_when_they_help():
    rng = np.random.RandomState(0)
    X = rng.uniform(-1, 1, size=(1000, 4)) * [1, 0.3, 0.1, 0.05]
    y = X @ [1, 10, 30, 60]
    # A fixed metric keeps the one wide RF: with two projections the metric gradient
    # (correctly) narrows the RFs on this function instead, which splits the data.
    kw = dict(init_D=1.0, n_epochs=2, random_state=0, update_D=False)
    never = LWPR(add_threshold=0.0, **kw).fit(X, y)
    grows = LWPR(add_threshold=0.9, **kw).fit(X, y)
    assert [rf["n_reg"] for rf in never.receptive_fields_[0]] == [2]
    assert grows.receptive_fields_[0][0]["n_reg"] > 2
    err = [np.mean((m.predict(X) - y) ** 2) for m in (never, grows)]
    assert err[1] < 0.5 * err[0]
    # 1-D inputs use a single projection.
    Xs, ys = _sine_data(50)
    assert {rf["n_reg"] for rf in LWPR().fit(Xs, ys).receptive_fields_[0]} == {1}


def test_predict_unchecked_equals_predict_with_info() -> None:
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (300, 2))
    y = np.stack([np.sin(3 * X[:, 0]), X[:, 1] ** 2], axis=1)
    model = LWPR(init_D=5.0, random_state=0).fit(X, y)
    Q = rng.uniform(-1.2, 1.2, (50, 2))
    for a, b in zip(model.predict_with_info(Q), model.predict_unchecked(Q), strict=True):
        np.testing.assert_array_equal(a, b)


def _assert_same_models(got: LWPR, want: LWPR, Q: np.ndarray) -> None:
    """The kernels' fit equals the oracle's: the same fields (every parameter, relative to
    its column's scale) and the same predictions, activations and bounds."""
    assert np.array_equal(np.atleast_1d(got.n_receptive_fields_),
                          np.atleast_1d(want.n_receptive_fields_))
    for mg, mw in zip(got.models_, want.models_, strict=True):
        scale = np.abs(mw.state).max(axis=0) + 1.0
        np.testing.assert_allclose(mg.state / scale, mw.state / scale, rtol=0, atol=1e-9)
    for g, w in zip(got.predict_with_info(Q), want.predict_with_info(Q), strict=True):
        assert (np.isfinite(g) == np.isfinite(w)).all()
        fin = np.isfinite(w)
        np.testing.assert_allclose(g[fin], w[fin], rtol=1e-9, atol=1e-12)


def _fit_both(kw: dict, X: np.ndarray, y: np.ndarray) -> tuple[LWPR, LWPR]:
    """The kernels' and the oracle's fit with the same settings: fit, then partial_fit."""
    half = len(X) // 2
    return tuple(cls(**kw, random_state=3).fit(X[:half], y[:half])
                 .partial_fit(X[half:], y[half:]) for cls in (LWPR, NumpyLWPR))


# Every option the estimator offers, on a small 3-D, two-output problem.
OPTIONS = [
    {"diag_only": diag, "meta": meta, "w_prune": prune}
    for diag in (True, False) for meta in (False, True) for prune in (1.0, 0.5)
] + [{"diag_only": True, "update_D": False}, {"diag_only": False, "update_D": False}]


@pytest.mark.parametrize("opts", OPTIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
def test_kernels_learn_and_predict_as_the_numpy_oracle(opts: dict) -> None:
    rng = np.random.default_rng(4)
    X = rng.normal(size=(500, 3))
    y = np.stack([np.sin(2 * X[:, 0]) + X[:, 1] * X[:, 2], np.cos(X[:, 1])], 1)
    kw = {"init_D": 1.0, "w_gen": 0.2, "n_epochs": 2, **opts}
    got, want = _fit_both(kw, X, y)
    _assert_same_models(got, want, np.concatenate([rng.normal(size=(200, 3)),
                                                   rng.normal(size=(5, 3)) + 20.0]))
    # The option did something, so the comparison covers it.
    m = got.models_[0]
    alpha = m.field("alpha")[:, [0, 1, 2], [0, 1, 2]]
    if opts.get("update_D", True):
        assert np.any(np.abs(m.field("M")[:, [0, 1, 2], [0, 1, 2]] - 1.0) > 1e-3)
    assert np.any(np.abs(alpha - 50.0) > 1e-3) == opts.get("meta", False)
    assert np.any(m.field("M")[:, 0, 1] != 0.0) == (not opts["diag_only"]
                                                     and opts.get("update_D", True))
    if opts.get("w_prune", 1.0) < 1.0:
        unpruned = LWPR(**{**kw, "w_prune": 1.0}, random_state=3).fit(X[:250], y[:250])
        unpruned.partial_fit(X[250:], y[250:])
        assert (got.n_receptive_fields_ < unpruned.n_receptive_fields_).all()


@pytest.mark.parametrize("kw", [
    {"init_D": 0.5, "w_gen": 0.2, "norm_in": [2, 2, 5, 5, 0.5, 0.5]},  # metric learned
    {"init_D": 1.0, "w_gen": 0.2, "update_D": False, "init_S2": 1.0},  # as practice's Q
])
def test_kernels_equal_the_oracle_on_the_projects_6d_settings(kw) -> None:
    rng = np.random.default_rng(4)
    X = rng.normal(size=(600, 6))
    y = np.stack([np.sin(2 * X[:, 0]) + X[:, 1] * X[:, 2], np.cos(X[:, 3])], 1)
    got, want = _fit_both(kw, X, y)
    assert want.n_receptive_fields_.min() > 10  # enough fields to exercise additions
    _assert_same_models(got, want, rng.normal(size=(300, 6)))


@pytest.mark.parametrize("diag_only", [True, False])
def test_kernels_add_projections_as_the_oracle(diag_only: bool) -> None:
    rng = np.random.RandomState(0)
    X = rng.uniform(-1, 1, size=(1000, 4)) * [1, 0.3, 0.1, 0.05]
    y = X @ [1, 10, 30, 60]
    # A fixed metric keeps one wide field (see test_projections_are_added_when_they_help).
    kw = {"init_D": 1.0, "add_threshold": 0.9, "diag_only": diag_only, "n_epochs": 2,
          "update_D": False}
    got, want = _fit_both(kw, X, y)
    assert want.models_[0].field("n_reg").max() > 2  # projections were added
    _assert_same_models(got, want, X[:100])
