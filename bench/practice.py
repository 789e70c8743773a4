"""`make bench`, practice section: simulated game-seconds per CPU-second while practising with
Q tables and with LWPR-encoded Q, and the projected paper-scale wall time of Figs 7 and 9.

One trial (5 observed games, LfO skills built once) practises for a fixed number of control
steps in its lanes; the projection multiplies by the paper's protocol (Fig 7: 5 n x 30 trials
x 2 practice methods x 300 games; Fig 9: 15 weight values x 30 trials x 2 methods x 300 games)
at the mean game time measured here, spread over this machine's cores.
"""

from __future__ import annotations

import os
import time

import numpy as np

from experiments.config import load_config
from experiments.maze.observe import make_agent, start_offsets
from experiments.maze.practice import (
    PracticeConfig,
    make_learner,
    observed_skills,
    practise,
)
from experiments.paths import resolve_path
from sim.maze.board import Board
from sim.maze.game import MazeGames


def measure(representation: str, n_games: int) -> tuple[float, float, int]:
    """(game-seconds per CPU-second, mean game time s, Q models or cells) for one trial."""
    cfg, _ = load_config(resolve_path("configs/maze/practice.yaml"), PracticeConfig,
                         scale="paper")
    board = Board.load(resolve_path(cfg.board))
    skills, _ = observed_skills(cfg, 5, 0, board)
    s = cfg.practice
    learner = make_learner(skills, representation, s, s.reward, 0)
    games = MazeGames(board, s.lanes, cfg.physics, cfg.rules)
    agent = make_agent(cfg, skills, board, s.lanes, games.dt, observer=learner)
    t0 = time.process_time()
    log = practise(agent, learner, games, n_games, s.q,
                   start_offsets(np.random.default_rng(0), n_games, cfg.start_noise_cm))
    cpu = time.process_time() - t0
    size = len(learner.q.models) if representation == "lwpr" else learner.q.table.n_rows
    return float(log.time_s.sum()) / cpu, float(log.time_s.mean()), size


def main() -> None:
    cores = os.cpu_count() or 1
    print("Learning from practice (one trial, 5 observed games, 10 games in lanes)")
    rates = {}
    for rep in ("table", "lwpr"):
        rate, mean_s, size = measure(rep, 10)
        rates[rep] = (rate, mean_s)
        what = "LWPR models" if rep == "lwpr" else "table cells"
        print(f"  Q as {rep:5s}: {rate:6.1f} game-s per CPU-s, mean game {mean_s:5.1f} s, "
              f"{size} {what} after 10 games")
    for fig, values in (("Fig 7", 5), ("Fig 9", 15)):
        cpu = sum(values * 30 * 300 * mean_s / rate for rate, mean_s in rates.values())
        print(f"  {fig} at paper scale ({values} x 30 trials x 300 games x 2 methods) at these "
              f"game times: {cpu / cores / 3600:,.1f} h on {cores} cores (goal: Figs 7 + 9 "
              "within 1 h)")


if __name__ == "__main__":
    main()
