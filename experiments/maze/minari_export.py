"""A teacher database as a Minari dataset (``maze export-minari``): one episode per game.

The database (``maze demos``: games.csv, checked against games.meta.json) records, per control
step, the state before the step, the tilt rates the board applied and the wall contact. An
episode holds what ``MarbleMaze-v0`` would have returned playing those rates: observations
(the states, float32, clipped to the env's bounds), actions (the applied rates, rad/s), rewards
and infos with the env's keys. What the database does not record is re-simulated, one step
each, on the database's engine from the recorded state before it (a fresh lane: no wall impulse
carried over): the step into the goal (its state after is the episode's last observation and
decides ``terminated``), and a step after which the rules put the marble down (recognised by
the next state at rest and level, exactly zero), which tells a fall (-1000) from a stall.
Every other reward is the env's, 10 x the path distance gained between the two recorded states
- 1, on the board's progress field. The dataset's environment is ``MarbleMaze-v0`` with the
database's board, physics and rules, so ``dataset.recover_environment()`` plays on them.

Minari is an optional extra (``experiments.minari_io`` writes the dataset).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.config import ConfigError
from experiments.maze.data import GAME_COLUMNS, META_FILE, check_database
from experiments.minari_io import (
    check_dataset_id,
    default_root,
    portable_path,
    require_minari,
    write_dataset,
)
from experiments.paths import resolve_path
from sim.maze.board import Board, BoardError
from sim.maze.game import RuleParams
from sim.maze.lanes import GameLanes, make_lanes, step_reward
from sim.maze.physics import PhysicsParams

STATE = ["x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "bx_rad", "by_rad"]
RATES = ["dbx_rad_s", "dby_rad_s"]


def database_setup(folder: Path) -> tuple[str, PhysicsParams, RuleParams]:
    """The database's board file and the physics and rules it was played with (its record,
    games.meta.json, which ``check_database`` has checked)."""
    meta = json.loads((folder / META_FILE).read_text(encoding="utf-8"))
    try:
        physics = PhysicsParams.model_validate(meta["physics"])
        rules = RuleParams.model_validate(meta["rules"])
    except (KeyError, ValueError) as exc:
        raise ConfigError(f"{folder / META_FILE}: physics or rules: "
                          f"{' '.join(str(exc).split())[:200]}") from None
    return str(meta["board"]), physics, rules


def game_episode(steps: np.ndarray, rates: np.ndarray, contact: np.ndarray, falls: int,
                 lanes: GameLanes, penalty_s: float) -> dict[str, Any]:
    """One game's episode (``EpisodeBuffer`` fields) from its recorded states (T, 6), applied
    rates (T, 2), contacts (T,) and its summary's falls; *lanes*: a one-lane ``GameLanes`` on
    the database's engine to re-simulate with."""
    n = len(steps)
    d = lanes.field(steps[:, 0:2])
    rewards = np.array([step_reward(float(p), False) for p in np.append(d[:-1] - d[1:], 0.0)])
    contact = contact.astype(bool).copy()
    put_down = np.append(np.all(steps[1:, 2:6] == 0.0, axis=1), False)  # at rest, level next
    fell = np.zeros(n, bool)
    reached = False  # the last step ended at the goal
    final = steps[-1]
    replayed = [*np.flatnonzero(put_down), n - 1]
    progress = {}
    for t in replayed:  # what the database cannot score: the step played again
        lanes.place(np.zeros(1, dtype=np.int64), steps[t:t + 1])
        lanes.actions[0] = rates[t]
        lanes.step()
        out = lanes.out
        progress[t], fell[t] = out.progress[0], out.fell[0] > 0
        if t == n - 1:
            reached, final = bool(out.terminated[0] > 0), lanes.state()[0]
            contact[t] = out.contact[0] > 0
            put_down[t] = fell[t] or out.stalled[0] > 0
    # The summary counts the game's falls: where they account for every put-down (or none),
    # they settle fall or stall, not the replay.
    if falls == int(put_down.sum()) or falls == 0:
        fell = put_down.copy() if falls else np.zeros(n, bool)
    for t in replayed:
        rewards[t] = step_reward(float(progress[t]), bool(fell[t]))
    stalled = put_down & ~fell
    terminated = np.zeros(n, bool)
    truncated = np.zeros(n, bool)
    terminated[-1] = reached
    truncated[-1] = not terminated[-1]  # the time cap, or a record that stops short
    bounds = lanes.bounds
    obs = np.minimum(np.maximum(np.vstack([steps, final]), bounds[0]), bounds[1])
    infos = {
        "game_time_s": np.r_[0.0, np.arange(1, n + 1) * lanes.dt + penalty_s * np.cumsum(
            put_down)],
        "falls": np.r_[0, np.cumsum(fell)].astype(np.int64),
        "contact": np.r_[False, contact], "fell": np.r_[False, fell],
        "stalled": np.r_[False, stalled], "is_success": np.r_[False, terminated]}
    return {"observations": obs.astype(np.float32), "actions": rates.astype(np.float32),
            "rewards": rewards, "terminations": terminated, "truncations": truncated,
            "infos": infos}


def teacher_episodes(games: pd.DataFrame, summary: pd.DataFrame, board: Board,
                     physics: PhysicsParams, rules: RuleParams) -> list[dict[str, Any]]:
    """Every game's episode, in game order."""
    lanes = make_lanes(board, 1, physics, rules)
    falls = summary.set_index("game")["falls"]
    episodes = []
    for game, g in games.sort_values(["game", "t_s"], kind="stable").groupby("game", sort=True):
        episodes.append(game_episode(g[STATE].to_numpy(float), g[RATES].to_numpy(float),
                                     g["contact"].to_numpy(), int(falls[game]), lanes,
                                     rules.penalty_s))
    return episodes


DEFAULT_ID = "lfo-lab/maze-{board}/teacher-v0"


def export_teacher(folder: Path, dataset_id: str = DEFAULT_ID, *, root: Path | None = None,
                   force: bool = False) -> tuple[str, Path, int, int]:
    """Export the teacher database in *folder* as *dataset_id* (``{board}``: the board's
    name); returns (dataset id, its folder, episodes, steps)."""
    require_minari()
    import gymnasium as gym

    import sim  # noqa: F401  (registers MarbleMaze-v0)

    games, summary = check_database(folder)
    board_file, physics, rules = database_setup(folder)
    try:
        board = Board.load(resolve_path(board_file))
    except BoardError as exc:
        raise ConfigError(f"{folder / META_FILE}: board: {exc}") from None
    dataset_id = dataset_id.replace("{board}", board.spec.name)
    root = root or default_root()
    check_dataset_id(dataset_id, root, force)
    episodes = teacher_episodes(games[GAME_COLUMNS], summary, board, physics, rules)
    spec = dataclasses.replace(gym.spec("MarbleMaze-v0"), kwargs={
        "board": portable_path(resolve_path(board_file)),
        "physics": physics.model_dump(mode="json"), "rules": rules.model_dump(mode="json")})
    steps = sum(len(ep["actions"]) for ep in episodes)
    path = write_dataset(
        dataset_id, episodes, spec, root, force,
        algorithm_name="lfo-lab simulated teacher (maze demos)",
        author="lfo-lab",
        description=(f"The simulated teacher's {len(episodes)} games on {board.spec.name} "
                     f"(lfo-lab maze demos), one episode per game: observations "
                     "[mx_cm, my_cm, vx_cm_s, vy_cm_s, bx_rad, by_rad], actions the applied "
                     "tilt rates (rad/s), MarbleMaze-v0's reward and infos; the last step of "
                     "each game, and any step after which the marble was put down, re-simulated "
                     "from the recorded state (sim.maze.lanes)."))
    return dataset_id, path, len(episodes), steps
