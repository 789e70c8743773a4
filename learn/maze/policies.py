"""Per-primitive action policies learned from observed instances (paper A, Sec. 2.3).

One regressor per primitive type maps the relative state (subgoal position subtracted) to the
teacher's tilt rates. The paper fits LWPR (:class:`learn.lwpr.LWPR`), whose activation tells
whether nearby training data exists; any scikit-learn regressor can stand in, with activation
taken from the distance to the nearest training input.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pydantic import Field, PositiveFloat, field_validator
from scipy.spatial import cKDTree

from common.params import Params
from learn.lwpr import LWPR
from learn.maze.execution import relative_state

N_IN, N_OUT = 6, 2  # the policy's relative state and its two tilt rates
# LWPR's own defaults, the one place they are written (its __init__).
_DEFAULT = {k: p.default for k, p in inspect.signature(LWPR.__init__).parameters.items()}


class LwprParams(Params):
    """The LWPR constants a policy config may set (:class:`learn.lwpr.LWPR`'s, its defaults
    where not given, read from its signature), checked when the config loads rather than
    when the first policy is fitted inside a worker. ``random_state`` is the
    experiment's to set."""

    # init_D: a scalar (x identity) or 6 x 6 SPD; init_alpha: a scalar or 6 x 6, positive.
    init_D: PositiveFloat | list[list[float]] = _DEFAULT["init_D"]
    init_alpha: PositiveFloat | list[list[float]] = _DEFAULT["init_alpha"]
    w_gen: float = Field(_DEFAULT["w_gen"], gt=0, lt=1)
    w_prune: float = Field(_DEFAULT["w_prune"], gt=0, le=1)
    penalty: float = Field(_DEFAULT["penalty"], ge=0)
    diag_only: bool = _DEFAULT["diag_only"]
    update_D: bool = _DEFAULT["update_D"]
    meta: bool = _DEFAULT["meta"]
    meta_rate: float = Field(_DEFAULT["meta_rate"], gt=0)
    init_lambda: float = Field(_DEFAULT["init_lambda"], gt=0, le=1)
    final_lambda: float = Field(_DEFAULT["final_lambda"], gt=0, le=1)
    tau_lambda: float = Field(_DEFAULT["tau_lambda"], ge=0, le=1)
    add_threshold: float = Field(_DEFAULT["add_threshold"], gt=0, le=1)
    init_S2: float = Field(_DEFAULT["init_S2"], gt=0)
    n_epochs: int = Field(_DEFAULT["n_epochs"], ge=1)
    shuffle: bool = _DEFAULT["shuffle"]
    # norm_in / norm_out: a scalar or one per input / output.
    norm_in: PositiveFloat | list[PositiveFloat] | None = _DEFAULT["norm_in"]
    norm_out: PositiveFloat | list[PositiveFloat] | None = _DEFAULT["norm_out"]

    @field_validator("init_D", "init_alpha")
    @classmethod
    def _matrix(cls, value: float | list[list[float]], info: Any) -> float | list[list[float]]:
        if isinstance(value, float):
            return value
        m = np.asarray(value, dtype=float)
        if m.shape != (N_IN, N_IN):
            raise ValueError(f"expected a positive number or a {N_IN} x {N_IN} matrix, "
                             f"got shape {m.shape}")
        if info.field_name == "init_D" and (not np.allclose(m, m.T)
                                            or np.linalg.eigvalsh(m).min() <= 0):
            raise ValueError("the matrix must be symmetric positive definite")
        if info.field_name == "init_alpha" and m.min() <= 0:
            raise ValueError("every rate must be positive")
        return value

    @field_validator("norm_in", "norm_out")
    @classmethod
    def _norm(cls, value: float | list[float] | None, info: Any) -> float | list[float] | None:
        size = N_IN if info.field_name == "norm_in" else N_OUT
        if isinstance(value, list) and len(value) != size:
            raise ValueError(f"expected one number or {size}, got {len(value)}")
        return value


def training_pairs(instances: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """(relative states (n, 6), actions (n, 2)) pooled over instances of one type.

    Each instance offers ``states`` (m, 6), ``actions`` (m, 2) and ``subgoal`` (6,).
    """
    xs, ys = [], []
    for inst in instances:
        s = np.asarray(inst.states, dtype=float)
        xs.append(relative_state(s, np.broadcast_to(inst.subgoal, s.shape)))
        ys.append(np.asarray(inst.actions, dtype=float))
    if not xs:
        return np.zeros((0, 6)), np.zeros((0, 2))
    return np.concatenate(xs), np.concatenate(ys)


class RegressorPolicy:
    """A fitted regressor as a :class:`learn.maze.execution.Policy`.

    Activation: the regressor's own (LWPR's, via ``predict_unchecked``) when it has one, else
    exp(-0.5 (d / length)^2) of the distance d to the nearest training input in per-dimension
    standardised units.
    """

    def __init__(self, regressor: Any, length: float = 1.0):
        self.regressor = regressor
        self.length = length

    def fit(self, X: np.ndarray, y: np.ndarray) -> RegressorPolicy:
        self.regressor.fit(X, y)
        self.scale_ = np.where(X.std(0) > 0, X.std(0), 1.0)
        self.tree_ = cKDTree(X / self.scale_)
        return self

    def predict_with_activation(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if hasattr(self.regressor, "predict_unchecked"):  # LWPR, without input checks
            y, activation, _ = self.regressor.predict_unchecked(np.asarray(X, dtype=float))
            activation = activation.max(axis=1) if activation.ndim > 1 else activation
        else:
            y = self.regressor.predict(X)
            d, _ = self.tree_.query(X / self.scale_)
            activation = np.exp(-0.5 * (d / self.length) ** 2)
        return np.asarray(y).reshape(len(X), -1), activation


def fit_policies(instances: Sequence[Any], make_regressor: Callable[[], Any],
                 min_samples: int = 10,
                 pairs: Callable[[str, Sequence[Any]], tuple[np.ndarray, np.ndarray]] | None = None
                 ) -> dict[str, RegressorPolicy]:
    """One fitted policy per primitive type that has at least ``min_samples`` samples;
    ``pairs(kind, instances)`` gives its training inputs and targets (default: the relative
    states and actions, :func:`training_pairs`)."""
    out = {}
    for kind in sorted({i.kind for i in instances}):
        same = [i for i in instances if i.kind == kind]
        X, y = pairs(kind, same) if pairs is not None else training_pairs(same)
        if len(X) >= min_samples:
            out[kind] = RegressorPolicy(make_regressor()).fit(X, y)
    return out


def start_ranges(instances: Sequence[Any]) -> dict[str, float]:
    """Per type, the largest start-to-subgoal distance (cm) observed: the invocation range."""
    out: dict[str, float] = {}
    for inst in instances:
        d = float(np.linalg.norm(np.asarray(inst.start_state)[:2] - np.asarray(inst.subgoal)[:2]))
        out[inst.kind] = max(out.get(inst.kind, 0.0), d)
    return out
