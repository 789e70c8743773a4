"""Statistics every paper's reports share."""

from __future__ import annotations

import numpy as np
from scipy import stats


def bootstrap_ci(x: np.ndarray, confidence: float = 0.9, n_resamples: int = 2000,
                 seed: int = 0) -> tuple[float, float, float]:
    """Mean of *x* and its percentile-bootstrap confidence interval (NaN bounds below 2 values)."""
    x = np.asarray(x, float)
    if len(x) == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(x.mean())
    if len(x) < 2 or np.all(x == x[0]):
        return (mean, float("nan"), float("nan")) if len(x) < 2 else (mean, mean, mean)
    res = stats.bootstrap((x,), np.mean, confidence_level=confidence, n_resamples=n_resamples,
                          method="percentile", random_state=np.random.default_rng(seed))
    return mean, float(res.confidence_interval.low), float(res.confidence_interval.high)
