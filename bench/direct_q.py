"""`make bench`, DIRECT section: cost per control step against the bare pymunk step, table
memory, and the paper-scale projection of Fig 10.

Measurements of the same scene (the labyrinth, 4 physics substeps per 60 Hz step): the bare
pymunk step (``space.step`` only, 30 marbles on tiles), DIRECT on the compiled engine (one trial
in one numba loop: physics, rules, learner), the same loop's physics and rules alone (uniform
random actions, no table: what the learner adds is the difference), and DIRECT on pymunk lanes
(30 trials in lockstep, the same learner kernels called per lane from Python). All costs are
CPU time (the machine is shared). The projection multiplies the compiled cost by the control
steps the paper's 2 x 30 x 20,000 games take if every game is as long as the measured ones.
"""

from __future__ import annotations

import os
import time

import numpy as np
from numba import njit

from common.jit_borrow import borrowed_all
from experiments.maze.config import DirectQConfig
from experiments.maze.direct_q import play_trials
from experiments.maze.direct_q_compiled import marble_step, play_trial
from experiments.paths import resolve_path
from learn.maze.direct_q import Learner, learner, uniform
from sim.maze.board import Board
from sim.maze.compiled import Contacts, GameArrays, game_arrays, new_contacts, new_game, new_record
from sim.maze.game import MazeGames
from sim.maze.kernels import GameRecord
from sim.maze.physics import MarbleLanes, PhysicsParams


def bare_pymunk(board: Board, n: int = 30, steps: int = 600) -> float:
    """Seconds per lane-step of pymunk's own stepping (no Python per lane), marbles tilted
    about at random so they roll and hit walls as DIRECT's do."""
    lanes = MarbleLanes(board, n, PhysicsParams())
    rng = np.random.default_rng(0)
    for _ in range(60):
        lanes.step(rng.uniform(-2, 2, (n, 2)))
    p = lanes.params
    t0 = time.process_time()
    for _ in range(steps):
        for _ in range(p.substeps):
            lanes.space.step(p.dt / p.substeps)
    return (time.process_time() - t0) / (steps * n)


def pymunk_lanes(cfg: DirectQConfig, n: int = 30, game_s: float = 25.0) -> float:
    """Seconds per lane-step of DIRECT on pymunk lanes (the ``physics.engine: pymunk`` path):
    one game of at most *game_s* per lane. Every lane steps until the last game ends (the
    longest lane draws an action at every step), so lane-steps are n x its draws."""
    cfg = cfg.model_copy(update={"physics": cfg.physics.model_copy(update={"engine": "pymunk"}),
                                 "rules": cfg.rules.model_copy(update={"max_game_s": game_s}),
                                 "n_games": 1, "variants": ["direct"]})
    play_trials(cfg, "direct", [0])  # load the kernels outside the timing
    t0 = time.process_time()
    steps = play_trials(cfg, "direct", list(range(n))).memory.steps.max()
    return (time.process_time() - t0) / (n * steps)


def compiled_trial(cfg: DirectQConfig, board: Board, n_games: int) -> tuple[float, float, int]:
    """(CPU seconds per control step, control steps per game, table bytes) of one compiled
    trial."""
    games = MazeGames(board, 1, cfg.physics, cfg.rules)
    rules = cfg.stall == "terminal", cfg.fall == "terminal"
    play_trial(games, cfg.learner, np.uint64(1), 1, None, 0, *rules)  # compile outside timing
    t0 = time.process_time()
    r = play_trial(games, cfg.learner, np.uint64(2), n_games, None, 0, *rules)
    return (time.process_time() - t0) / r.steps, r.steps / n_games, r.nbytes


@njit(cache=True)
def _physics_only(lr: Learner, ga: GameArrays, cs: Contacts, rec: GameRecord, state: np.ndarray,
                  n_steps: int, stream: np.uint64) -> int:
    """n_steps of the compiled loop's marble step with uniform random actions, on borrowed
    views as DIRECT's loop steps; games played."""
    lr, ga, cs, rec, state = borrowed_all((lr, ga, cs, rec, state))
    rates = lr.rates
    new_game(state, rec, 0, ga.rules)
    n_games = 0
    for k in range(n_steps):
        a = min(int(uniform(stream, k) * rates.shape[0]), rates.shape[0] - 1)
        if marble_step(state, rates[a, 0], rates[a, 1], rec, cs, ga)[3]:
            n_games += 1
            new_game(state, rec, 0, ga.rules)
    return n_games


def physics_only(cfg: DirectQConfig, board: Board, n_steps: int = 2_000_000) -> float:
    """CPU seconds per control step of the compiled loop's physics and rules alone."""
    games = MazeGames(board, 1, cfg.physics, cfg.rules)
    lr = learner(tuple(board.spec.size_cm), cfg.learner, games.dt)
    ga = game_arrays(games)

    def run(n: int, stream: int) -> None:
        _physics_only(lr, ga, new_contacts(1, ga.physics.walls.shape[0]), new_record(1),
                      np.zeros(6), n, np.uint64(stream))

    run(10, 1)
    t0 = time.process_time()
    run(n_steps, 2)
    return (time.process_time() - t0) / n_steps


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
    phys = physics_only(cfg, board)
    print(f"    of which physics and rules:    {phys * 1e6:6.2f} us (the learner: "
          f"{(per - phys) * 1e6:.2f} us)")
    lanes = pymunk_lanes(cfg)
    print(f"  DIRECT, 30 pymunk lanes:         {lanes * 1e6:6.2f} us per lane-step "
          f"({lanes / bare:.1f}x the bare pymunk step)")
    print(f"  table after 1,000 games: {nbytes / 1e6:.0f} MB per trial; "
          f"{steps_game:,.0f} control steps per game (the rest of a game's time is penalties)")
    total = 2 * 30 * 20_000 * steps_game
    print(f"  paper scale at that game length: {total:.2e} steps -> "
          f"{total * per / cores / 60:,.0f} min on {cores} cores (goal: 30 min); "
          f"bare pymunk alone would take {total * bare / cores / 60:,.0f} min")


if __name__ == "__main__":
    main()
