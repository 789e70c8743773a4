"""LWPR against the reference C library: accuracy on a battery of functions, then speed.

Accuracy: the functions, data and parameters for which the reference library's figures were
measured (the ``Case`` table below holds them: median nMSE over 5 seeds against the noise-free
function, its range, the number of receptive fields); "fresh": 20 epochs of new samples,
"fixed": one sample set shown 20 times in new random orders. Ours is printed beside them.

Speed: trains on the 2-D cross function (1000 noisy samples, 20 epochs, init_D = 50 I,
init_alpha = 250, w_gen = 0.2), then prints microseconds per update and per prediction next
to the reference's 3.2 us and 1.5 us, and the ratio. ``LWPR`` learns and predicts through the
numba kernels of ``learn.lwpr_jit``, what the experiments run (the numpy version of the same
steps is the tests' oracle, ``tests/oracles/lwpr_numpy.py``, and is not timed here).

Run from the project root: ``.venv/bin/python -m bench.lwpr``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from learn.lwpr import LWPR

# Reference C library on this protocol (us per call).
REF_UPDATE_US = 3.2
REF_PREDICT_US = 1.5


def cross(X: np.ndarray) -> np.ndarray:
    """The 2-D 'cross' test function of Vijayakumar et al. (2005)."""
    x1, x2 = X[:, 0], X[:, 1]
    return np.maximum.reduce(
        [np.exp(-10 * x1**2), np.exp(-50 * x2**2), 1.25 * np.exp(-5 * (x1**2 + x2**2))]
    )


def hetero(x: np.ndarray) -> np.ndarray:
    """The reference library's 1-D test function (its test_lwpr_1D), x in [0, 10]."""
    return 5 + 10 * np.sin(7.8 * np.log1p(x)) / (1 + 0.1 * x**2)


class Case(NamedTuple):
    """One function of the battery, as the reference was measured on it, and the reference's
    figures: (median, low, high, fewest RFs, most RFs) per protocol (None: not measured)."""

    name: str
    f: Callable[[np.ndarray], np.ndarray]  # noise-free function of X (n, d)
    lo: float
    hi: float
    d: int
    n: int
    noise: Callable[[np.ndarray, np.random.Generator], np.ndarray]
    grid: np.ndarray
    params: dict[str, Any]
    fresh: tuple[float, float, float, int, int] | None
    fixed: tuple[float, float, float, int, int] | None


def _grid_1d(lo: float, hi: float) -> np.ndarray:
    return np.linspace(lo, hi, 500)[:, None]


_G41 = np.linspace(-1, 1, 41)
_GRID2 = np.array(np.meshgrid(_G41, _G41)).reshape(2, -1).T
_CROSS = {"init_D": 50.0, "init_alpha": 250.0, "w_gen": 0.2}

BATTERY = (
    Case("sin(2x) + 0.5 cos(5x)", lambda X: np.sin(2 * X[:, 0]) + 0.5 * np.cos(5 * X[:, 0]),
         0, 5, 1, 500, lambda X, r: r.normal(0, 0.1, len(X)), _grid_1d(0, 5),
         {"init_D": 10.0, "init_alpha": 40.0, "penalty": 1e-4},
         (0.034, 0.022, 0.035, 7, 9), (0.030, 0.022, 0.045, 7, 8)),
    Case("tanh(8x)", lambda X: np.tanh(8 * X[:, 0]), -1, 1, 1, 500,
         lambda X, r: r.normal(0, 0.05, len(X)), _grid_1d(-1, 1),
         {"init_D": 50.0, "init_alpha": 100.0, "penalty": 1e-4},
         (0.030, 0.026, 0.033, 5, 6), (0.026, 0.022, 0.030, 5, 6)),
    Case("cross", cross, -1, 1, 2, 1000, lambda X, r: r.uniform(-0.05, 0.05, len(X)), _GRID2,
         _CROSS, (0.022, 0.022, 0.024, 53, 58), (0.025, 0.023, 0.027, 50, 54)),
    Case("cross + 3 irrelevant inputs", lambda X: cross(X[:, :2]), -1, 1, 5, 1000,
         lambda X, r: r.uniform(-0.05, 0.05, len(X)),
         np.hstack([_GRID2, np.zeros((len(_GRID2), 3))]), _CROSS,
         (0.080, 0.078, 0.087, 9000, 9000), None),
    Case("heteroscedastic 1-D", lambda X: hetero(X[:, 0]), 0, 10, 1, 500,
         lambda X, r: 0.1 * X[:, 0] * r.normal(size=len(X)), _grid_1d(0, 10),
         {"init_D": 20.0, "init_alpha": 40.0, "penalty": 1e-4},
         (0.0075, 0.005, 0.023, 20, 23), (0.014, 0.008, 0.026, 19, 22)),
    Case("heteroscedastic 1-D, update_D off", lambda X: hetero(X[:, 0]), 0, 10, 1, 500,
         lambda X, r: 0.1 * X[:, 0] * r.normal(size=len(X)), _grid_1d(0, 10),
         {"init_D": 20.0, "init_alpha": 40.0, "penalty": 1e-4, "update_D": False},
         None, None),
)


def battery_nmse(case: Case, seed: int, fresh: bool) -> tuple[float, int]:
    """nMSE on the case's grid against the noise-free function, and the number of RFs, after
    20 epochs (of new samples if ``fresh``, else of one sample set in new random orders)."""
    rng = np.random.default_rng(seed)
    model = LWPR(**case.params)
    X = y = None
    for epoch in range(20):
        if fresh or epoch == 0:
            X = rng.uniform(case.lo, case.hi, (case.n, case.d))
            y = case.f(X) + case.noise(X, rng)
        order = rng.permutation(case.n)
        model.partial_fit(X[order], y[order])
    truth = case.f(case.grid)
    return (float(np.mean((model.predict(case.grid) - truth) ** 2) / np.var(truth)),
            int(model.n_receptive_fields_))


def _ref_text(ref: tuple[float, float, float, int, int] | None) -> str:
    if ref is None:
        return "-"
    med, lo, hi, k0, k1 = ref
    rfs = f"~{k0:,}" if k0 == k1 else f"{k0}-{k1}"
    return f"{med:.4f} ({lo:.3f}-{hi:.3f}), {rfs} RFs"


def print_battery(seeds: int = 5) -> None:
    """Ours beside the reference's figures, per function and protocol."""
    print(f"LWPR accuracy, median nMSE over {seeds} seeds (range), receptive fields")
    print(f"{'function':<36s}{'data':<7s}{'ours':<38s}reference C library")
    for case in BATTERY:
        for fresh, ref in ((True, case.fresh), (False, case.fixed)):
            if ref is None and not (case.fresh is None and case.fixed is None):
                continue  # no reference figure for this protocol: not run
            res = [battery_nmse(case, seed, fresh) for seed in range(seeds)]
            err = [e for e, _ in res]
            k = [n for _, n in res]
            ours = (f"{np.median(err):.4f} ({min(err):.3f}-{max(err):.3f}), "
                    f"{min(k)}-{max(k)} RFs")
            print(f"{case.name:<36s}{'fresh' if fresh else 'fixed':<7s}{ours:<38s}"
                  f"{_ref_text(ref)}", flush=True)


def _best_us(fn, calls: int, repeats: int = 5) -> float:
    """Best-of-``repeats`` microseconds per call of ``fn`` (which makes ``calls`` calls)."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, (time.perf_counter() - t) / calls * 1e6)
    return best


def _row(name: str, us: float, ref: float) -> str:
    return f"{name:<46s} {us:10.1f} us   (reference {ref} us, ratio {us / ref:6.1f}x)"


def main() -> None:
    """The accuracy battery; then train on the cross protocol and time updates and
    predictions."""
    print_battery()
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (1000, 2))
    y = cross(X) + rng.uniform(-0.05, 0.05, 1000)
    LWPR(**_CROSS, random_state=0).fit(X[:50], y[:50])  # numba compiles (or loads) first
    model = LWPR(**_CROSS, n_epochs=20, random_state=0)
    t = time.perf_counter()
    model.fit(X, y)
    train_us = (time.perf_counter() - t) / (20 * len(X)) * 1e6

    grid = _GRID2
    truth = cross(grid)
    nmse = np.mean((model.predict(grid) - truth) ** 2) / np.var(truth)
    print(f"cross: nMSE {nmse:.4f} with {model.n_receptive_fields_} receptive fields "
          f"(reference 0.021-0.024 with 53-61)")

    # Core model (what the reference's lwpr_update / lwpr_predict do): no sklearn
    # input validation, inputs already normalised; one kernel call per sample.
    core = model.models_[0]
    xs, ys = X[:200], y[:200]

    def core_updates() -> None:
        for i in range(len(xs)):
            core.update(xs[i], ys[i])

    def core_predicts() -> None:
        for i in range(len(xs)):
            core.predict(xs[i:i + 1])

    def estimator_predicts() -> None:
        for i in range(len(xs)):
            model.predict(xs[i:i + 1])

    # Best of 5 batches: the minimum is the least disturbed by other processes.
    upd = _best_us(core_updates, len(xs))
    pred = _best_us(core_predicts, len(xs))
    est_pred = _best_us(estimator_predicts, len(xs))
    batch = _best_us(lambda: model.predict(grid), len(grid))
    print(_row("update (trained model, per sample)", upd, REF_UPDATE_US))
    print(_row("fit, averaged over all 20000 updates", train_us, REF_UPDATE_US))
    print(_row("predict, one point (core model)", pred, REF_PREDICT_US))
    print(_row("predict, one point (LWPR.predict)", est_pred, REF_PREDICT_US))
    print(_row("predict, 1681-point batch, per point", batch, REF_PREDICT_US))
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs while timing)")


if __name__ == "__main__":
    main()
