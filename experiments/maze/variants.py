"""Variants of the Guide's learning (beyond the paper), beside the paper's learner.

Learning from observation clones the Guide's tilt rates from the teacher's own games, and on
those states the board's tilt is nearly a function of the marble's position and velocity (the
teacher's closed loop keeps it on what it wants), so the fit cannot see what to do when the
tilt is wrong and the clone does not level a board it has tilted (docs/maze.md). Each variant
supplies that in a way the imitation-learning literature does, and changes only the Guide's
policy: the observed games, memory, subgoals, the other policies, the execution rules and the
test starts are the paper's learner's of the same trial (the servo variants' other servo
primitives excepted, below).

- ``dagger`` (Ross, Gordon and Bagnell 2011): the learner plays; the simulated teacher that
  recorded the database labels every state of its Guides with the rate it would command there
  (:meth:`sim.maze.teacher.Teacher.intended`); the Guide is fitted again on the teacher's
  Guide rows and every labelled row so far, for a few rounds.
- ``dart`` (Laskey et al. 2017): the teacher plays the trial's observed games again (the same
  game slots: its traits, start and route that game) with white noise added to its executed
  rates, which it does not know of and corrects as it sees the board move; the Guide learns
  the rates its hand gave (the intended rates). The noise's covariance is ``scale`` x that of
  the paper's Guide's errors on its training rows (DART's choice).
- ``servo``: the Guide gives the tilt the teacher went on to hold (its tilt ``lag_s`` later),
  from the position relative to the subgoal and the velocity (relative to the subgoal's with
  ``relative_velocity``) only, and a servo of time constant ``lag_s`` turns
  it into the rate (``learn.maze.agent.AgentArrays.servo``): the tilt leaves the regression's
  input and the feedback on it is built in. The policies of ``primitives`` are servo ones
  too (a wall primitive's: the tilt along the wall, in its wall frame), as their rate clones
  fail for the same reason.
- ``servo_dagger``: the servo Guide, then DAgger's rounds with the tilts the teacher wants at
  the learner's Guide states as labels (:meth:`sim.maze.teacher.Teacher.wanted`).

DAgger and DART need the simulated teacher: the one in the database's ``manifest.json``
(``maze demos``); a database without one (a person's) runs the servo variant only.
"""

from __future__ import annotations

import json
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd
from pydantic import ValidationError

from experiments.config import ConfigError
from experiments.maze.lfo import LearnedSkills, make_regressor, segmented_database, start_offsets
from experiments.paths import resolve_path
from learn.maze.execution import PRIMITIVES, relative_state
from learn.maze.policies import RegressorPolicy, training_pairs
from learn.maze.segmentation import STATE_COLS
from sim.maze.board import Board
from sim.maze.game import MazeGames

PAPER = "paper"  # the paper's learner's rows
NEEDS_TEACHER = ("dagger", "dart", "servo_dagger")
GUIDE = PRIMITIVES.index("guide")


# --- the simulated teacher of a database ------------------------------------------------------
def database_demos_config(demos_dir: str):
    """The ``maze demos`` config a database was played with (its manifest's), or None (a
    database without a simulated teacher, e.g. a person's)."""
    from experiments.maze.config import DemosConfig

    path = Path(resolve_path(demos_dir)) / "manifest.json"
    try:
        config = json.loads(path.read_text(encoding="utf-8")).get("config", {})
    except (OSError, ValueError):
        return None
    # A config this code does not accept (one with a teacher key since removed) raises: its
    # teacher may not be the one this code would play.
    return DemosConfig.model_validate(config) if "teacher" in config else None


def check_variants(config_file, cfg) -> None:
    """DAgger and DART need the simulated teacher that played the database: a config error
    (exit 2) naming ``variants`` when the database has none, or one this code cannot play."""
    need = [v for v in cfg.variants if v in NEEDS_TEACHER]
    if not need:
        return
    try:
        demos = database_demos_config(cfg.demos_dir)
    except ValidationError as exc:
        first = exc.errors()[0]
        key = ".".join(str(k) for k in first["loc"])
        raise ConfigError(f"{config_file}: variants: {', '.join(need)} need the simulated "
                          f"teacher that played the database, and the maze demos config in "
                          f"{cfg.demos_dir}/manifest.json is not one this code plays ({key}: "
                          f"{first['msg']}; made by an older maze demos?); remake the "
                          "database with maze demos, or run the servo variant only") from None
    if demos is None:
        raise ConfigError(f"{config_file}: variants: {', '.join(need)} need the simulated "
                          f"teacher that played the database, and {cfg.demos_dir} names none "
                          "(its manifest.json has no maze demos config); run the servo "
                          "variant only")


# --- the Guide's training rows ----------------------------------------------------------------
def guides(instances: list) -> list:
    return [i for i in instances if i.kind == "guide"]


MIN_ROWS = 10  # learn.maze.policies.fit_policies' least rows for a policy


def fit_guide(cfg, X: np.ndarray, y: np.ndarray, rng: np.random.Generator,
              policy_cfg=None) -> RegressorPolicy | None:
    """A Guide policy fitted on (X, y) with the paper's regressor (or *policy_cfg*'s); None
    with fewer than MIN_ROWS rows (as the paper's learner has no Guide then)."""
    if len(X) < MIN_ROWS:
        return None
    return RegressorPolicy(make_regressor(policy_cfg or cfg.policy, rng)).fit(X, y)


def with_guide(skills: LearnedSkills, policy) -> LearnedSkills:
    """The same skills with another Guide policy (None: no Guide policy, the default's)."""
    policies = {k: v for k, v in skills.policies.items() if k != "guide"}
    return replace(skills, policies=policies | ({"guide": policy} if policy else {}))


@lru_cache(maxsize=2)
def game_states(games_csv: str, board_file: str) -> dict[int, np.ndarray]:
    """Per game of the database, its states (steps, 6)."""
    games, _ = segmented_database(games_csv, board_file)
    return {int(g): d[list(STATE_COLS)].to_numpy() for g, d in games.groupby("game")}


# --- servo ------------------------------------------------------------------------------------
class ServoPolicy:
    """A policy that gives the tilt to hold, from its input without the board's tilt, and the
    servo that turns it into the rate (tilt wanted - tilt) / lag. ``regressor`` is the tilt's
    (so an LWPR one runs in the compiled kernel, ``learn.maze.agent.AgentArrays.servo``)."""

    def __init__(self, tilt: RegressorPolicy, lag_s: float, relative_velocity: bool = False):
        self.tilt, self.servo_lag_s = tilt, float(lag_s)
        # the input's velocity is relative to the subgoal's (the kernel's policy_input makes it)
        self.relative_velocity = bool(relative_velocity)
        self.regressor = getattr(tilt, "regressor", None)

    def predict_with_activation(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.asarray(X, dtype=float)
        blind = X.copy()
        blind[:, 4:6] = 0.0
        tilt, activation = self.tilt.predict_with_activation(blind)
        return (tilt - X[:, 4:6]) / self.servo_lag_s, activation


def held_later(instances: list, states: dict[int, np.ndarray], ahead: int) -> np.ndarray:
    """The tilt the teacher held *ahead* steps after each of the instances' rows, in the same
    game (its last row's at the game's end): (n, 2), the servo policies' label."""
    later = [states[i.game][np.minimum(np.arange(i.start, i.start + len(i.states)) + ahead,
                                       len(states[i.game]) - 1), 4:6] for i in instances]
    return np.concatenate(later) if later else np.zeros((0, 2))


def servo_pairs(instances: list, states: dict[int, np.ndarray], ahead: int,
                relative_velocity: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The servo Guide's rows: the relative state without the tilt, and the tilt the teacher
    held *ahead* steps later (:func:`held_later`)."""
    X = np.concatenate([relative_state(i.states, np.broadcast_to(i.subgoal, i.states.shape),
                                       relative_velocity) for i in instances]) \
        if instances else np.zeros((0, 6))
    X[:, 4:6] = 0.0
    return X, held_later(instances, states, ahead)


def servo_source(cfg) -> tuple[dict[int, np.ndarray], int]:
    """The observed database's states per game, and the servo's horizon in steps (its lag)."""
    states = game_states(str(resolve_path(cfg.demos_dir) / "games.csv"),
                         str(resolve_path(cfg.board)))
    return states, max(1, round(cfg.variant.servo.lag_s * cfg.physics.control_hz))


def servo_rows(cfg, instances: list) -> tuple[np.ndarray, np.ndarray]:
    """The servo Guide's rows of the observed games (:func:`servo_pairs`)."""
    states, ahead = servo_source(cfg)
    return servo_pairs(guides(instances), states, ahead, cfg.variant.servo.relative_velocity)


def fit_servo(cfg, X: np.ndarray, y: np.ndarray, rng: np.random.Generator,
              relative_velocity: bool | None = None) -> ServoPolicy | None:
    """A servo policy fitted on (X without the tilt, the tilts to hold); its velocity relative
    to the subgoal's as configured for the Guide (or *relative_velocity*)."""
    lag = cfg.variant.servo.lag_s
    # LWPR sees the tilt divided by the lag: the scale of the rates the paper's Guide learns
    policy_cfg = cfg.policy.model_copy(update={"lwpr": cfg.policy.lwpr.model_copy(
        update={"norm_out": lag})})
    tilt = fit_guide(cfg, X, y, rng, policy_cfg)
    if relative_velocity is None:
        relative_velocity = cfg.variant.servo.relative_velocity
    return ServoPolicy(tilt, lag, relative_velocity) if tilt else None


def servo_wall_pairs(instances: list, states: dict[int, np.ndarray], ahead: int,
                     board: Board) -> tuple[np.ndarray, np.ndarray]:
    """A framed wall primitive's servo rows: its input in the wall frame without the tilt,
    and the tilt along that wall the teacher held *ahead* steps later (the second output 0:
    the hold presses into the wall)."""
    from experiments.maze.lfo import wall_frame_pairs

    X, T = wall_frame_pairs(instances, board)
    X[:, 4:6] = 0.0
    y = np.zeros((len(X), 2))
    y[:, 0] = (held_later(instances, states, ahead) * T).sum(1)
    return X, y


def with_servo_primitives(cfg, skills: LearnedSkills, instances: list, board: Board,
                          rng: np.random.Generator) -> LearnedSkills:
    """The skills with the policies of ``variant.servo.primitives`` servo ones, fitted on the
    observed instances: a framed wall primitive's rows :func:`servo_wall_pairs`, another's
    :func:`servo_pairs` (none with too few rows, as the paper's learner)."""
    states, ahead = servo_source(cfg)
    servo = cfg.variant.servo
    policies = dict(skills.policies)
    for kind in (k for k in PRIMITIVES if k in servo.primitives):
        of_kind = [i for i in instances if i.kind == kind]
        framed = kind in skills.wall_frame
        X, y = servo_wall_pairs(of_kind, states, ahead, board) if framed else \
            servo_pairs(of_kind, states, ahead, servo.relative_velocity)
        policy = fit_servo(cfg, X, y, rng, relative_velocity=servo.relative_velocity
                           and not framed)
        if policy is None:
            policies.pop(kind, None)
        else:
            policies[kind] = policy
    return replace(skills, policies=policies)


def servo_guide(cfg, instances: list, rng: np.random.Generator
                ) -> tuple[ServoPolicy | None, dict]:
    X, y = servo_rows(cfg, instances)
    return fit_servo(cfg, X, y, rng), {"rows": len(X)}


# --- DAgger -----------------------------------------------------------------------------------
def labelled_games(cfg, skills: LearnedSkills, board: Board, teacher_params, n_games: int,
                   max_s: float, rng: np.random.Generator, tilts: bool = False
                   ) -> tuple[np.ndarray, np.ndarray, dict]:
    """The learner plays *n_games* games at once (at most *max_s* each; on the compiled
    engine when its policies are LWPR, the same physics to ~1e-6 cm and ~50x faster than
    stepping pymunk from Python, else on pymunk); then a simulated teacher per game goes
    through its states in order and labels every state of a Guide: (relative states (k, 6),
    the rates it would command there (k, 2; with *tilts* the tilts it wants there), the
    games' falls and time)."""
    from experiments.maze.play import (
        TRACE_STATE,
        TRACE_SUBGOAL,
        TRACE_WIDTH,
        python_policies,
        run_games,
    )
    from learn.maze.agent import agent_arrays
    from learn.maze.practice import PracticeParams
    from sim.maze.teacher import Teacher

    rules = cfg.rules.model_copy(update={"max_game_s": min(max_s, cfg.rules.max_game_s)})
    engine = "pymunk" if python_policies(skills.policies) else "compiled"
    games = MazeGames(board, n_games, cfg.physics.model_copy(update={"engine": engine}), rules)
    offsets = start_offsets(rng, n_games, cfg.start_noise_cm)
    ag = agent_arrays(skills, board, cfg.execution, PracticeParams(), games.dt)
    trace = np.zeros((int(rules.max_game_s / games.dt) + 2, n_games, TRACE_WIDTH))
    times, falls, _, _, _ = run_games(games, ag, offsets, n_lanes=n_games,
                                      policies=skills.policies, trace=trace)
    relative_velocity = getattr(skills.policies.get("guide"), "relative_velocity", False)
    X, y = [], []
    for k in range(n_games):
        teacher = Teacher(games, teacher_params, np.random.default_rng(rng.integers(2**63)),
                          start=board.start + offsets[k])
        kind = trace[:, k, 2]
        # a Guide's steps, in order: the teacher follows its route as the marble goes
        for step in np.flatnonzero(kind == GUIDE):
            state = trace[step, k, TRACE_STATE]
            X.append(relative_state(state[None], trace[step, k, TRACE_SUBGOAL][None],
                                    relative_velocity)[0])
            y.append(teacher.wanted(state) if tilts else teacher.intended(state))
    info = {"falls_per_game": float(falls.mean()), "time_s": float(times.mean())}
    return np.asarray(X).reshape(-1, 6), np.asarray(y).reshape(-1, 2), info


def dagger_guide(cfg, skills: LearnedSkills, instances: list, board: Board,
                 rng: np.random.Generator, servo: bool = False
                 ) -> tuple[RegressorPolicy | ServoPolicy | None, dict]:
    """DAgger's rounds from the paper's Guide (with *servo*, from the servo Guide, labelled
    with the tilts the teacher wants): each round's learner games labelled, the Guide fitted
    again on the teacher's rows and every label so far."""
    s = cfg.variant.dagger
    teacher = database_demos_config(cfg.demos_dir).teacher
    if servo:
        policy, _ = servo_guide(cfg, instances, rng)
        X, y = servo_rows(cfg, instances)
    else:
        policy = skills.policies.get("guide")
        X, y = training_pairs(guides(instances))
    Xs, ys, info = [X], [y], {}
    for r in range(1, s.rounds + 1):
        Xr, yr, played = labelled_games(cfg, with_guide(skills, policy), board, teacher,
                                        s.games, s.max_game_s, rng, tilts=servo)
        if servo:
            Xr[:, 4:6] = 0.0
        Xs.append(Xr)
        ys.append(yr)
        policy = fit_servo(cfg, np.concatenate(Xs), np.concatenate(ys), rng) if servo else \
            fit_guide(cfg, np.concatenate(Xs), np.concatenate(ys), rng)
        info |= {f"round{r}_rows": len(Xr), f"round{r}_falls_per_game": played["falls_per_game"]}
    return policy, info | {"rows": sum(map(len, Xs))}


# --- DART -------------------------------------------------------------------------------------
def dart_covariance(cfg, instances: list, scale: float, rng: np.random.Generator,
                    folds: int = 5) -> np.ndarray:
    """DART's noise: *scale* x the covariance of the paper's Guide's errors on the teacher's
    Guide rows (2 x 2, (rad/s)^2), held out: *folds*-fold, whole Guide instances held out (a
    fit's errors on its own rows are near 0 for LWPR). Zero with too few instances."""
    inst = guides(instances)
    if len(inst) < 2:
        return np.zeros((2, 2))
    fold = rng.permutation(len(inst)) % min(folds, len(inst))
    errs = []
    for f in np.unique(fold):
        train = training_pairs([i for i, k in zip(inst, fold, strict=True) if k != f])
        test = training_pairs([i for i, k in zip(inst, fold, strict=True) if k == f])
        fit = fit_guide(cfg, *train, rng)
        if fit is not None and len(test[0]):
            errs.append(fit.predict_with_activation(test[0])[0] - test[1])
    if not errs:
        return np.zeros((2, 2))
    err = np.concatenate(errs)
    return scale * (err.T @ err) / len(err)


def dart_games(cfg, picks: np.ndarray, cov: np.ndarray, rng: np.random.Generator
               ) -> tuple[pd.DataFrame, dict]:
    """The picked database games played again by their teacher (the same slot's generator:
    its traits, start and route), with noise of covariance *cov* on the executed rates; the
    frame's actions are the rates its hand gave."""
    from experiments.engine import seed_sequence
    from sim.maze.progress import ProgressField
    from sim.maze.teacher import play_game

    demos = database_demos_config(cfg.demos_dir)
    summary = pd.read_csv(Path(resolve_path(cfg.demos_dir)) / "games_summary.csv")
    attempts = dict(zip(summary.game.astype(int), summary.attempts.astype(int), strict=True))
    board = Board.load(resolve_path(demos.board))
    field = ProgressField(board)
    frames, falls, times = [], [], []
    for g in picks:
        # a fresh scene per game, as maze demos plays each slot (a pymunk scene carries state
        # from the games it played; a slot's later attempts followed its earlier ones there)
        games = MazeGames(board, 1, demos.physics, demos.rules, field=field)
        slot = seed_sequence(demos.seed, ("game", int(g))).spawn(demos.max_attempts)
        noise = np.random.default_rng(rng.integers(2**63))
        out = play_game(games.board, demos.teacher, np.random.default_rng(
            slot[attempts[int(g)] - 1]), games=games, perturb=(cov, noise))
        steps = out["steps"]
        frame = pd.DataFrame(steps[:, 1:7], columns=list(STATE_COLS))
        frame["dbx_rad_s"], frame["dby_rad_s"] = out["intended"][:, 0], out["intended"][:, 1]
        frames.append(frame.assign(game=int(g)))
        falls.append(out["falls"])
        times.append(out["time_s"])
    return pd.concat(frames, ignore_index=True), {"games_falls_per_game": float(np.mean(falls)),
                                                  "games_time_s": float(np.mean(times))}


def dart_guide(cfg, skills: LearnedSkills, instances: list, picks: np.ndarray, board: Board,
               rng: np.random.Generator) -> tuple[RegressorPolicy | None, dict]:
    from learn.maze.segmentation import segment_frame

    cov = dart_covariance(cfg, instances, cfg.variant.dart.scale, rng)
    frame, info = dart_games(cfg, picks, cov, rng)
    noisy = [i for g in segment_frame(frame, board).values() for i in guides(g)]
    Xn, yn = training_pairs(noisy)
    return fit_guide(cfg, Xn, yn, rng), info | {
        "rows": len(Xn), "noise_x_rad_s": float(np.sqrt(cov[0, 0])),
        "noise_y_rad_s": float(np.sqrt(cov[1, 1]))}


# --- one variant's skills ---------------------------------------------------------------------
def variant_skills(name: str, cfg, skills: LearnedSkills, instances: list, picks: np.ndarray,
                   board: Board, rng: np.random.Generator) -> tuple[LearnedSkills, dict]:
    """The paper's learner's *skills* of a trial (observed *instances*, from games *picks*)
    with the Guide learned by variant *name*; and what the variant measured on the way."""
    if name in ("servo", "servo_dagger"):
        skills = with_servo_primitives(cfg, skills, instances, board, rng)
    if name == "servo":
        policy, info = servo_guide(cfg, instances, rng)
    elif name in ("dagger", "servo_dagger"):
        policy, info = dagger_guide(cfg, skills, instances, board, rng,
                                    servo=name == "servo_dagger")
    elif name == "dart":
        policy, info = dart_guide(cfg, skills, instances, picks, board, rng)
    else:
        raise ValueError(f"unknown variant {name!r}")
    return with_guide(skills, policy), info


def info_rows(info: dict, **keys) -> pd.DataFrame:
    """A variant's measurements as rows (keys..., measure, value)."""
    return pd.DataFrame([{**keys, "measure": k, "value": float(v)} for k, v in info.items()])


