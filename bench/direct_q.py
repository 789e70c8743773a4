"""`make bench`, DIRECT section: cost per control step against the bare pymunk step, table
memory, and the paper-scale projection of Fig 10.

Three measurements of the same scene (the labyrinth, 4 physics substeps per 60 Hz step):
the bare pymunk step (``space.step`` only, 30 marbles on tiles), DIRECT on the compiled engine
(one trial in one numba loop: physics, rules, learner), and DIRECT on pymunk lanes (30 trials in
lockstep, the same learner kernels called per lane from Python). The projection multiplies the
compiled cost by the control steps the paper's 2 x 30 x 20,000 games take if every game is as
long as the measured ones.
"""

from __future__ import annotations

import os
import time

import numpy as np

from experiments.maze.config import DirectQConfig
from experiments.maze.direct_q import play_trials
from experiments.maze.direct_q_compiled import play_trial
from experiments.paths import resolve_path
from sim.maze.board import Board
from sim.maze.game import MazeGames
from sim.maze.physics import MarbleLanes, PhysicsParams


def bare_pymunk(board: Board, n: int = 30, steps: int = 600) -> float:
    """Seconds per lane-step of pymunk's own stepping (no Python per lane), marbles tilted
    about at random so they roll and hit walls as DIRECT's do."""
    lanes = MarbleLanes(board, n, PhysicsParams())
    rng = np.random.default_rng(0)
    for _ in range(60):
        lanes.step(rng.uniform(-2, 2, (n, 2)))
    p = lanes.params
    t0 = time.perf_counter()
    for _ in range(steps):
        for _ in range(p.substeps):
            lanes.space.step(p.dt / p.substeps)
    return (time.perf_counter() - t0) / (steps * n)


def pymunk_lanes(cfg: DirectQConfig, n: int = 30, game_s: float = 25.0) -> float:
    """Seconds per lane-step of DIRECT on pymunk lanes (the ``physics.engine: pymunk`` path):
    one game of at most *game_s* per lane. Every lane steps until the last game ends (the
    longest lane draws an action at every step), so lane-steps are n x its draws."""
    cfg = cfg.model_copy(update={"physics": cfg.physics.model_copy(update={"engine": "pymunk"}),
                                 "rules": cfg.rules.model_copy(update={"max_game_s": game_s}),
                                 "n_games": 1, "variants": ["direct"]})
    play_trials(cfg, "direct", [0])  # load the kernels outside the timing
    t0 = time.perf_counter()
    steps = play_trials(cfg, "direct", list(range(n))).memory.steps.max()
    return (time.perf_counter() - t0) / (n * steps)


def compiled_trial(cfg: DirectQConfig, board: Board, n_games: int) -> tuple[float, float, int]:
    """(seconds per control step, control steps per game, table bytes) of one compiled trial."""
    games = MazeGames(board, 1, cfg.physics, cfg.rules)
    rules = cfg.stall == "terminal", cfg.fall == "terminal"
    play_trial(games, cfg.learner, np.uint64(1), 1, None, 0, *rules)  # compile outside timing
    t0 = time.perf_counter()
    r = play_trial(games, cfg.learner, np.uint64(2), n_games, None, 0, *rules)
    return (time.perf_counter() - t0) / r.steps, r.steps / n_games, r.nbytes


def main() -> None:
    cores = os.cpu_count() or 1
    cfg = DirectQConfig()
    board = Board.load(resolve_path(cfg.board))
    print("DIRECT Q-learning (the paper: 2 variants x 30 trials x 20,000 games)")
    bare = bare_pymunk(board)
    print(f"  bare pymunk step of the scene:   {bare * 1e6:6.2f} us per lane-step")
    per, steps_game, nbytes = compiled_trial(cfg, board, 1000)
    print(f"  DIRECT, compiled engine:         {per * 1e6:6.2f} us per step "
          f"({1 / per:,.0f} steps/s, {per / bare:.2f}x the bare pymunk step; goal <= 3x)")
    lanes = pymunk_lanes(cfg)
    print(f"  DIRECT, 30 pymunk lanes:         {lanes * 1e6:6.2f} us per lane-step "
          f"({lanes / bare:.1f}x the bare pymunk step)")
    print(f"  table after 1,000 games: {nbytes / 1e6:.0f} MB per trial; "
          f"{steps_game:,.0f} control steps per game (the rest of a game's time is penalties)")
    total = 2 * 30 * 20_000 * steps_game
    print(f"  paper scale at that game length: {total:.2e} steps -> "
          f"{total * per / cores / 60:,.0f} min on {cores} cores (goal: 60 min); "
          f"bare pymunk alone would take {total * bare / cores / 60:,.0f} min")


if __name__ == "__main__":
    main()
