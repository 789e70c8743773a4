"""How learnable the teacher's games are: is its feedback law visible in the data?

A learner of paper A maps the policy input (the state with the subgoal position subtracted,
``learn.maze.execution.relative_state``) to the teacher's tilt rates, one regressor per primitive.
If the teacher's rates are not a function of that input (a stiff servo that holds the tilt
at a target moving in time, noise on the target rather than on the motion), no regressor can
learn them. This module measures it on a database of games:

- per primitive, the held-out R^2 of the rates from the policy input, with whole games held out
  (5-fold grouped cross-validation), for a linear fit and for scikit-learn's
  HistGradientBoostingRegressor (a strong off-the-shelf learner: the ceiling of what the data
  hold);
- the linear fit's gains d(rate)/d(tilt) and d(rate)/d(velocity) on all primitives pooled,
  to set beside the teacher's own law.

``python -m experiments.maze.learnability results/maze-demos`` prints both tables.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.ensemble import HistGradientBoostingRegressor
from sklearn.linear_model import LinearRegression
from sklearn.model_selection import GroupKFold
from threadpoolctl import threadpool_limits

from learn.maze.policies import training_pairs
from learn.maze.segmentation import Instance, segment_frame
from sim.maze.board import Board

# A primitive's policy training data: (kind, instances) -> (inputs (n, 6), targets (n, 2)).
Pairs = Callable[[str, list], tuple[np.ndarray, np.ndarray]]


def policy_data(instances: list[Instance], pairs: Pairs | None = None
                ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per primitive: (policy inputs (n, 6), rates (n, 2), game of each row): the policies'
    own training pairs (``pairs(kind, instances)``, default ``learn.maze.policies.training_pairs``)
    and the games to hold out by."""
    out = {}
    for kind in sorted({i.kind for i in instances}):
        of_kind = [i for i in instances if i.kind == kind]
        X, y = pairs(kind, of_kind) if pairs is not None else training_pairs(of_kind)
        out[kind] = (X, y, np.concatenate([np.full(len(i.states), i.game) for i in of_kind]))
    return out


def _held_out_r2(model, X: np.ndarray, y: np.ndarray, groups: np.ndarray) -> float:
    """R^2 of both rates together (pooled residuals over the two outputs), games held out."""
    folds = min(5, len(np.unique(groups)))
    if folds < 2 or len(X) < 50:  # too little to say anything (and k-NN needs k rows)
        return float("nan")
    pred = np.zeros_like(y)
    for train, test in GroupKFold(folds).split(X, y, groups):
        for j in range(y.shape[1]):
            pred[test, j] = model.fit(X[train], y[train, j]).predict(X[test])
    ss_res = ((y - pred) ** 2).sum()
    ss_tot = ((y - y.mean(0)) ** 2).sum()
    return float(1 - ss_res / ss_tot) if ss_tot > 0 else float("nan")


def linear_r2(X: np.ndarray, y: np.ndarray, groups: np.ndarray) -> float:
    """Held-out R^2 of a linear fit, whole games held out."""
    return _held_out_r2(LinearRegression(), X, y, groups)


def learnability(instances: list[Instance], seed: int = 0,
                 max_rows: int = 8000, pairs: Pairs | None = None,
                 **others: Callable[[], object]) -> pd.DataFrame:
    """Per primitive: rows, games, held-out R^2 (linear, gradient boosting, and
    ``r2_<name>`` for each regressor factory in *others*, e.g. the policies' LWPR), on at most
    *max_rows* rows of each primitive (a seeded sample: the boosting is the slow part), of
    the training pairs *pairs* gives (see ``policy_data``)."""
    rows = []
    rng = np.random.default_rng(seed)
    with threadpool_limits(1):  # OpenMP's spinning threads crawl on shared cores
        for kind, (X, y, g) in policy_data(instances, pairs).items():
            rows.append(_fits(kind, X, y, g, rng, seed, max_rows, others))
    return pd.DataFrame(rows)


def _fits(kind: str, X: np.ndarray, y: np.ndarray, g: np.ndarray, rng: np.random.Generator,
          seed: int, max_rows: int, others: dict) -> dict:
    """One primitive's row of ``learnability``."""
    if len(X) > max_rows:
        keep = np.sort(rng.choice(len(X), max_rows, replace=False))
        X, y, g = X[keep], y[keep], g[keep]
    hgb = HistGradientBoostingRegressor(max_iter=200, random_state=seed)
    row = {"primitive": kind, "rows_used": len(X), "games": len(np.unique(g)),
           "r2_linear": _held_out_r2(LinearRegression(), X, y, g),
           "r2_boosting": _held_out_r2(hgb, X, y, g)}
    for name, make in others.items():
        row[f"r2_{name}"] = _held_out_r2(make(), X, y, g)
    return row


def linear_gains(instances: list[Instance]) -> pd.DataFrame:
    """A linear fit of each rate on the policy input, all primitives pooled: the recovered
    gains (1/s for the tilt, rad/cm for the velocity), own axis and cross axis."""
    data = policy_data(instances)
    X = np.concatenate([v[0] for v in data.values()])
    y = np.concatenate([v[1] for v in data.values()])
    rows = []
    for j, axis in enumerate("xy"):
        coef = LinearRegression().fit(X, y[:, j]).coef_
        rows.append({"rate": f"db{axis}", "d_rate_d_tilt_per_s": coef[4 + j],
                     "d_rate_d_velocity_rad_per_cm": coef[2 + j],
                     "d_rate_d_position_rad_per_cm_s": coef[j]})
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    folder = Path(argv[0] if argv else "results/maze-demos")
    board_file = argv[1] if len(argv) > 1 else "configs/mazes/labyrinth.yaml"
    games = pd.read_csv(folder / "games.csv")
    instances = [i for g in segment_frame(games, Board.load(board_file)).values() for i in g]
    print(learnability(instances).to_string(index=False, float_format="%.3f"))
    print(linear_gains(instances).to_string(index=False, float_format="%.4f"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
