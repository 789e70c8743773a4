"""Learning from observation (paper A, Sec. 2): the library the maze protocols share.

From teacher games segmented into primitive instances it builds what the agent needs: the
memory for selection and subgoals (the instances and their shorter versions), one policy per
primitive type, the invocation ranges and the press tilts of the wall primitives; and it plays
test games with them. ``maze observe``, ``maze practice``, ``maze sweep``, the probes and the
bench use it; their protocols live in their own modules.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pandas as pd

from experiments.config import ConfigError
from experiments.maze.config import LfoConfig, PolicyConfig
from learn.maze.memory import PrimitiveMemory
from learn.maze.policies import fit_policies, start_ranges
from sim.maze.board import Board
from sim.maze.game import MazeGames


@lru_cache(maxsize=2)
def segmented_database(games_csv: str, board_file: str) -> tuple[pd.DataFrame, dict]:
    """The teacher games and their primitive instances per game (segmented once per process).

    The ``contact`` column is dropped before segmentation: the learner never sees it.
    """
    from learn.maze.segmentation import segment_frame

    games = pd.read_csv(games_csv).drop(columns=["contact"])
    return games, segment_frame(games, Board.load(board_file))


def make_regressor(cfg: PolicyConfig, rng: np.random.Generator):
    """A fresh, unfitted regressor for one primitive's policy (LWPR's data order seeded from
    the trial's generator, so trials are reproducible)."""
    if cfg.regressor == "lwpr":
        from learn.lwpr import LWPR

        return LWPR(**cfg.lwpr.model_dump(), random_state=int(rng.integers(2**31)))
    from sklearn.neighbors import KNeighborsRegressor

    return KNeighborsRegressor(n_neighbors=cfg.knn_neighbours, weights="distance")


@dataclass
class LearnedSkills:
    """What learning from observation produces: the memory and the per-type policies."""

    memory: PrimitiveMemory
    policies: dict
    start_range: dict[str, float]
    press_tilt: dict[str, float]
    wall_frame: tuple[str, ...] = ()  # primitives whose policies see the wall frame


def learn_from_observation(cfg: LfoConfig, instances: list, board: Board,
                           rng: np.random.Generator) -> LearnedSkills:
    """Memory (instances and their shorter versions) and policies from observed instances."""
    from learn.maze.segmentation import expand_instances

    all_inst = expand_instances(instances, cfg.learn.shorter_stride)
    memory = PrimitiveMemory(cfg.learn.weights.as_tuple(), cfg.learn.n_neighbours,
                             cfg.learn.kernel_width).fit(
        np.stack([i.start_state for i in all_inst]), np.array([i.kind for i in all_inst]),
        np.stack([i.subgoal for i in all_inst]))
    framed = framed_kinds(cfg.policy)
    policies = fit_policies(instances, lambda: make_regressor(cfg.policy, rng),
                            pairs=lambda kind, same: policy_pairs(kind, same, board, framed))
    return LearnedSkills(memory, policies, start_ranges(instances), press_tilts(instances, board),
                         framed)


def framed_kinds(cfg: PolicyConfig) -> tuple[str, ...]:
    """The primitives whose policies see the wall frame under this config."""
    from learn.maze.execution import WALL_KINDS

    return WALL_KINDS if cfg.wall_frame == "along" else ()


def policy_pairs(kind: str, instances: list, board: Board, framed: tuple[str, ...]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A primitive's policy training data: the relative states and actions, or for a framed
    wall primitive its states in the wall frame (``learn.maze.agent.wall_frame``, the agent's own
    kernel) and the tilt rate along the wall (the second output 0: the hold does the rest)."""
    from learn.maze.policies import training_pairs

    if kind not in framed:
        return training_pairs(instances)
    X, T = wall_frame_pairs(instances, board)
    actions = np.concatenate([np.asarray(i.actions, dtype=float) for i in instances]) \
        if instances else np.zeros((0, 2))
    y = np.zeros((len(X), 2))
    y[:, 0] = (actions * T).sum(1)
    return X, y


def wall_frame_pairs(instances: list, board: Board) -> tuple[np.ndarray, np.ndarray]:
    """The instances' states in the wall frame (``learn.maze.agent.wall_frame``, the agent's
    own kernel), each with its subgoal and start: inputs (n, 6) and the wall's tangents (n, 2)."""
    from learn.maze.agent import wall_frame_rows

    if not instances:
        return np.zeros((0, 6)), np.zeros((0, 2))
    states = np.concatenate([np.asarray(i.states, dtype=float) for i in instances])
    goals = np.concatenate([np.broadcast_to(np.asarray(i.subgoal, dtype=float),
                                            (len(i.states), 6)) for i in instances])
    starts = np.concatenate([np.broadcast_to(np.asarray(i.start_state, dtype=float),
                                             (len(i.states), 6)) for i in instances])
    X, T = np.zeros((len(states), 6)), np.zeros((len(states), 2))
    wall_frame_rows(np.ascontiguousarray(board.capsules, dtype=float), states,
                    np.ascontiguousarray(goals), np.ascontiguousarray(starts), X, T)
    return X, T


def start_offsets(rng: np.random.Generator, n: int, radius_cm: float) -> np.ndarray:
    """Uniform points in a disc: where games start relative to the board's start (a
    deterministic agent needs them for its games to differ)."""
    angle = rng.uniform(0, 2 * np.pi, n)
    radius = radius_cm * np.sqrt(rng.uniform(0, 1, n))
    return np.stack([np.cos(angle), np.sin(angle)], axis=1) * radius[:, None]


def play_test_games(cfg: LfoConfig, skills: LearnedSkills, board: Board,
                    rng: np.random.Generator, paths: bool, learned=None, trace=None
                    ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """cfg.n_test_games test games in lanes (no learning), starts jittered by start_noise_cm,
    using what practice *learned* (``learn.maze.practice.QState``) if given; with *paths*, the
    marble paths sampled at 10 Hz (for the Fig 6 picture); *trace*: ``play.run_games``'."""
    from experiments.maze.play import play

    games = MazeGames(board, cfg.n_test_games, cfg.physics, cfg.rules)
    offsets = start_offsets(rng, cfg.n_test_games, cfg.start_noise_cm)
    return play(games, skills, cfg, offsets, 6 if paths else 0, learned, trace)


def wall_normals(board: Board, pos: np.ndarray) -> np.ndarray:
    """Unit vectors (k, 2) from marble positions toward the nearest wall surface."""
    _, foot = board.nearest_wall_point(pos)
    v = foot - pos
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def press_tilts(instances: list, board: Board) -> dict[str, float]:
    """Per wall primitive, the median tilt toward the wall the teacher held (from data)."""
    from learn.maze.execution import WALL_KINDS

    out = {}
    for kind in WALL_KINDS:
        s = [i.states for i in instances if i.kind == kind]
        if s:
            s = np.concatenate(s)
            out[kind] = float(np.median((s[:, 4:6] * wall_normals(board, s[:, 0:2])).sum(1)))
    return out


def check_n_observed(config_file, cfg: LfoConfig, n_database: int) -> None:
    """A trial cannot observe more games than the teacher database holds."""
    if max(cfg.n_observed) > n_database:
        raise ConfigError(f"{config_file}: n_observed: {max(cfg.n_observed)} observed games, "
                          f"but the teacher database {cfg.demos_dir} has {n_database}")


def check_engine(config_file, cfg: LfoConfig) -> None:
    """The compiled engine runs LWPR policies only: anything else is a config error."""
    if cfg.physics.engine == "compiled" and cfg.policy.regressor != "lwpr":
        raise ConfigError(f"{config_file}: policy.regressor: {cfg.policy.regressor} needs "
                          "physics.engine: pymunk (the compiled engine runs LWPR policies)")
