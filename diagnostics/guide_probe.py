"""Is the learned Guide what makes learning from observation fall? (a diagnostic)

The variants of the Guide's learning (``experiments.maze.variants``: DAgger, DART, a tilt
policy with a servo) answer it for a user of ``maze observe`` and ``maze practice``; this
probe keeps the instruments that found the cause (docs/journal): three Guide policies, the rest
of learning from observation left as it is (the same observed games, memory, subgoals, other
policies and execution rules, the same test starts):

- ``learned``: LWPR fitted on the teacher's Guide instances (the paper's learner);
- ``law``: a hand-written feedback law that sees only the paper's policy input (the state with
  the subgoal position subtracted): a wanted velocity toward the subgoal, the tilt that
  accelerates toward it, a tilt servo;
- ``relabelled``: LWPR fitted on the same Guide states, with the law's actions as targets;
- ``boosting`` (with ``--boosting``): scikit-learn's gradient boosting fitted on the teacher's
  Guide instances, a stronger fit of the same data than LWPR's (``maze demos``' learnability),
  and ``boosting_relabelled``, the same fitted on the law's actions.

If ``law`` plays without falls and ``relabelled`` nearly so, the policy input, LWPR and the
execution rules can carry a Guide, and what ``learned`` lacks is in the teacher's actions;
if ``relabelled`` falls like ``learned``, LWPR cannot learn even a law the input determines;
if ``boosting`` falls like ``learned``, a better fit of the teacher's rates would not help.

    .venv/bin/python -m diagnostics guide-probe --demos DIR --trials 3 --games 5

prints falls and times per policy (pymunk engine, numpy agent) and each policy's tilt gain
(``tilt_gain``) on the teacher's Guide states.

``--practice N`` asks the same of practice (:func:`practice_probe`): with the learned and the
relabelled Guide (both LWPR, so the compiled engine plays them) and, with ``--with-law``, the law
(on pymunk), the test games before and after N practice games with Q tables, everything else as
``configs/maze/practice.yaml`` at paper scale. If practice with the law as Guide reaches the
teacher's level and practice with the learned Guide does not, what practice lacks is the Guide,
not the practice.
"""

from __future__ import annotations

import json

import click
import numpy as np
import pandas as pd
from sklearn.base import clone
from sklearn.ensemble import HistGradientBoostingRegressor
from sklearn.multioutput import MultiOutputRegressor

from diagnostics.config import set_option
from experiments.config import load_config
from experiments.maze.config import LfoConfig, PracticeConfig
from experiments.maze.lfo import (
    learn_from_observation,
    make_regressor,
    play_test_games,
    segmented_database,
)
from experiments.paths import resolve_path
from learn.maze.policies import RegressorPolicy, training_pairs
from sim.maze.board import Board
from sim.maze.physics import G_CM_S2, ROLLING


class GuideLaw:
    """A Guide feedback law on the relative state: wanted velocity k_p (subgoal - position),
    at most ``speed`` cm/s; the tilt that accelerates toward it with gain k_v; the tilt reached
    with time constant ``lag`` (rates clipped to +-2 rad/s, tilts to +-0.1 rad)."""

    def __init__(self, k_p: float = 3.0, speed: float = 5.0, k_v: float = 5.0,
                 lag: float = 0.1):
        self.k_p, self.speed, self.k_v, self.lag = k_p, speed, k_v, lag

    def actions(self, X: np.ndarray) -> np.ndarray:
        want = -self.k_p * X[:, 0:2]
        norm = np.linalg.norm(want, axis=1, keepdims=True)
        want *= np.minimum(1.0, self.speed / np.maximum(norm, 1e-9))
        acc = self.k_v * (want - X[:, 2:4])
        tilt = np.arcsin(np.clip(acc / (ROLLING * G_CM_S2), -np.sin(0.1), np.sin(0.1)))
        return np.clip((tilt - X[:, 4:6]) / self.lag, -2.0, 2.0)

    def predict_with_activation(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.actions(np.asarray(X, dtype=float)), np.ones(len(X))


def tilt_gain(policy, X: np.ndarray, step_rad: float = 0.005) -> float:
    """Median over *X* of d(rate)/d(tilt) on each axis's own tilt (1/s), averaged over the two
    axes: how hard the policy levels a board tilted away from what it wants (the law: -1/lag).
    A policy whose rates ignore the tilt lets the board drift."""
    gains = []
    for j in (0, 1):
        d = np.zeros(X.shape[1])
        d[4 + j] = step_rad
        up, _ = policy.predict_with_activation(X + d)
        down, _ = policy.predict_with_activation(X - d)
        gains.append(np.median((up[:, j] - down[:, j]) / (2 * step_rad)))
    return float(np.mean(gains))


def observe_trial(cfg: LfoConfig, per_game: dict, board: Board, n_observed: int,
                  rng: np.random.Generator, law: GuideLaw):
    """One trial's learning from observation on n_observed games drawn by *rng*: the skills,
    the Guide training pairs (X, y) and LWPR fitted to *law* on X (``relabelled``)."""
    picks = rng.choice(sorted(per_game), size=n_observed, replace=False)
    instances = [i for g in picks for i in per_game[int(g)]]
    skills = learn_from_observation(cfg, instances, board, rng)
    X, y = training_pairs([i for i in instances if i.kind == "guide"])
    relabelled = RegressorPolicy(make_regressor(cfg.policy, rng))
    relabelled.fit(X, law.actions(X))
    return skills, X, y, relabelled


def probe(demos_dir: str, n_observed: int, trials: int, games: int, seed: int = 0,
          law: GuideLaw | None = None, lwpr: dict | None = None, boosting: bool = False,
          per_game: dict | None = None, max_game_s: float = 600.0) -> pd.DataFrame:
    """Per (trial, policy): mean falls and time over the trial's test games (*lwpr*: LWPR
    settings over the config's defaults, for every learned policy; *per_game*: instances per
    game to learn from instead of the database's segmentation, e.g. oracle Guides)."""
    policy = {"lwpr": {**LfoConfig().policy.lwpr.model_dump(), **(lwpr or {})}}
    cfg = LfoConfig.model_validate({"demos_dir": demos_dir, "n_test_games": games,
                                    "rules": {"max_game_s": max_game_s}, "policy": policy})
    board_file = str(resolve_path(cfg.board))
    if per_game is None:
        _, per_game = segmented_database(str(resolve_path(demos_dir) / "games.csv"), board_file)
    board = Board.load(board_file)
    law = law or GuideLaw()
    rows = []
    for trial in range(trials):
        rng = np.random.default_rng([seed, trial])
        skills, X, y, relabelled = observe_trial(cfg, per_game, board, n_observed, rng, law)
        learned = skills.policies["guide"]
        policies = [("learned", learned), ("law", law), ("relabelled", relabelled)]
        if boosting:
            hgb = MultiOutputRegressor(HistGradientBoostingRegressor(max_iter=200,
                                                                     random_state=seed))
            policies.append(("boosting", RegressorPolicy(hgb).fit(X, y)))
            # the same learner on the law's labels: how much of a gap is the regressor's
            policies.append(("boosting_relabelled",
                             RegressorPolicy(clone(hgb)).fit(X, law.actions(X))))
        test_seed = rng.integers(2**31)
        for name, policy in policies:
            skills.policies["guide"] = policy
            df, _ = play_test_games(cfg, skills, board, np.random.default_rng(test_seed),
                                    paths=False)
            rows.append({"trial": trial, "policy": name, "tilt_gain_per_s": tilt_gain(policy, X),
                         "falls": df.falls.mean(),
                         "fall_free": (df.falls == 0).mean(), "time_s": df.time_s.mean()})
        skills.policies["guide"] = learned
    return pd.DataFrame(rows)


def practice_probe(demos_dir: str, n_observed: int, trials: int, games: int,
                   practice_games: int, seed: int = 0, law: GuideLaw | None = None,
                   with_law: bool = False, overrides: list[str] | None = None
                   ) -> pd.DataFrame:
    """Per (trial, Guide policy, stage): mean falls, fall-free share and time of the trial's
    test games after learning from observation (``lfo``) and after *practice_games* practice
    games with Q tables (``practice``). Guide policies: ``learned`` and ``relabelled`` (LWPR
    fitted to *law* on the teacher's Guide states) and, *with_law*, the law itself (a Python
    policy: pymunk engine, stepped agent, much slower); the rest of the skills the same.
    *overrides*: ``KEY=VALUE`` config settings, as ``maze practice --set``."""
    from experiments.maze.practice import practice_trial

    cfg, _ = load_config(resolve_path("configs/maze/practice.yaml"), PracticeConfig,
                         scale="paper", overrides=[f"demos_dir={demos_dir}",
                                                   f"n_test_games={games}",
                                                   *(overrides or [])])
    board = Board.load(resolve_path(cfg.board))
    _, per_game = segmented_database(str(resolve_path(demos_dir) / "games.csv"),
                                     str(resolve_path(cfg.board)))
    law = law or GuideLaw()
    rows = []
    for trial in range(trials):
        rng = np.random.default_rng([seed, trial])
        skills, _, _, relabelled = observe_trial(cfg, per_game, board, n_observed, rng, law)
        test_seed, practice_seed = rng.integers(2**31, size=2)
        guides = [("learned", skills.policies["guide"]), ("relabelled", relabelled)]
        for name, policy in guides + ([("law", law)] if with_law else []):
            skills.policies["guide"] = policy
            c = cfg if name != "law" else cfg.model_copy(
                update={"physics": cfg.physics.model_copy(update={"engine": "pymunk"})})
            _, learned = practice_trial(c, skills, board, "table", c.practice.reward,
                                        practice_games, np.random.default_rng(practice_seed))
            for stage, state in (("lfo", None), ("practice", learned)):
                df, _ = play_test_games(c, skills, board, np.random.default_rng(test_seed),
                                        paths=False, learned=state)
                rows.append({"trial": trial, "policy": name, "stage": stage,
                             "falls": df.falls.mean(), "fall_free": (df.falls == 0).mean(),
                             "time_s": df.time_s.mean()})
    return pd.DataFrame(rows)


def print_results(df: pd.DataFrame) -> None:
    """Per (trial, policy) rows, then the means per policy."""
    print(df.to_string(index=False, float_format="%.2f"))
    keys = [k for k in ("policy", "stage") if k in df]
    cols = [c for c in ("tilt_gain_per_s", "falls", "fall_free", "time_s") if c in df]
    print(df.groupby(keys)[cols].mean().round(2))


@click.command()
@click.option("--demos", default="results/maze-demos", show_default=True,
              help="The teacher database.")
@click.option("--n-observed", type=click.IntRange(min=1), default=3, show_default=True)
@click.option("--trials", type=click.IntRange(min=1), default=3, show_default=True)
@click.option("--games", type=click.IntRange(min=1), default=5, show_default=True)
@click.option("--speed", type=float, default=5.0, show_default=True,
              help="The law's top speed (cm/s).")
@click.option("--lwpr", default="{}", show_default=True,
              help="LWPR settings as JSON, e.g. '{\"norm_in\": [2, 2, 5, 5, 0.05, 0.05]}'.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--max-game-s", type=click.FloatRange(min=1.0), default=600.0, show_default=True,
              help="Test games stop at this game time (s).")
@click.option("--boosting", is_flag=True, help="Also gradient boosting as Guide.")
@click.option("--with-law", is_flag=True, help="With --practice: the law as Guide too (pymunk, "
              "slow).")
@set_option
@click.option("--practice", type=click.IntRange(min=0), default=0, metavar="N",
              help="Instead: test games before and after N practice games (Q tables), the "
              "learned and the relabelled Guide, compiled engine.")
def main(demos: str, n_observed: int, trials: int, games: int, speed: float, lwpr: str,
         seed: int, max_game_s: float, boosting: bool, with_law: bool,
         overrides: tuple[str, ...], practice: int) -> None:
    """Falls of learning from observation with the learned, a hand-written and a relabelled
    Guide (and, with --practice, after practice)."""
    if practice:
        print_results(practice_probe(demos, n_observed, trials, games, practice, seed=seed,
                                     law=GuideLaw(speed=speed), with_law=with_law,
                                     overrides=list(overrides)))
        return
    print_results(probe(demos, n_observed, trials, games, seed=seed, law=GuideLaw(speed=speed),
                        lwpr=json.loads(lwpr), boosting=boosting, max_game_s=max_game_s))
