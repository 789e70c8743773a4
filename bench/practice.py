"""`make bench`, practice section: simulated game-seconds per CPU-second while practising with
Q tables and with LWPR-encoded Q (compiled engine, the paper-scale config), the cost of each
kind of unit, and the projected paper-scale wall time of Figs 7 and 9 on this machine.

One trial (5 observed games) practises 300 games, as a paper-scale unit does; its test games
and the learning from observation are timed too. The projection counts the units of the
paper's protocol (Fig 7: 5 n x 30 trials x (observe, tables, LWPR), plus 2 x 30 learning-curve
units of 300 games with tables; Fig 9: 15 weight values x 30 trials x the same 3 methods) at
these unit costs, spread over this machine's cores. The unit cost varies with how the games
go (5 observed games here; fewer give longer games), so the projection is a guide.

``python -m bench.practice --set learn.weights.position=1`` measures another regime (any
config key, as ``maze practice --set``), e.g. a Fig 9 point.
"""

from __future__ import annotations

import os
import time

import click
import numpy as np

from experiments.config import ConfigError, load_config
from experiments.maze.config import PracticeConfig
from experiments.maze.lfo import play_test_games
from experiments.maze.practice import observed_skills, practice_trial
from experiments.paths import resolve_path
from sim.maze.board import Board


@click.command()
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a config value (repeatable).")
def main(overrides: tuple[str, ...]) -> None:
    """Practice speed: game-seconds per CPU-second, unit costs, paper-scale projection."""
    cores = os.cpu_count() or 1
    try:
        cfg, _ = load_config(resolve_path("configs/maze/practice.yaml"), PracticeConfig,
                             scale="paper", overrides=list(overrides))
    except ConfigError as exc:  # one line, exit 2, as the CLI does
        click.echo(f"error: {exc}", err=True)
        raise SystemExit(2) from None
    board = Board.load(resolve_path(cfg.board))
    n_games = cfg.practice.n_games
    extra = "; " + ", ".join(overrides) if overrides else ""
    print(f"Learning from practice (compiled engine; one trial, 5 observed games, {n_games} "
          f"games, {cfg.practice.lanes} in lanes{extra})")
    t0 = time.process_time()
    observed_skills(cfg, 5, 0, board)  # the teacher database is segmented once per process
    first = time.process_time() - t0
    t0 = time.process_time()
    skills, _ = observed_skills(cfg, 5, 1, board)
    lfo = time.process_time() - t0
    print(f"  learning from observation: {lfo:.2f} CPU-s per unit (and {first:.1f} s once per "
          "process: segmenting the teacher games, compiling)")
    rng = np.random.default_rng(0)
    play_test_games(cfg, skills, board, rng, paths=False)  # compile
    t0 = time.process_time()
    play_test_games(cfg, skills, board, rng, paths=False)
    test = time.process_time() - t0
    unit = {"observe": lfo + test}
    practice_trial(cfg, skills, board, "table", cfg.practice.reward, 2, rng)  # compile
    for rep in ("table", "lwpr"):
        t0 = time.process_time()
        log, learned = practice_trial(cfg, skills, board, rep, cfg.practice.reward, n_games,
                                      np.random.default_rng(1))
        cpu = time.process_time() - t0
        unit[rep] = lfo + cpu + test
        what = "LWPR models" if rep == "lwpr" else "table cells"
        print(f"  Q as {rep:5s}: {log.time_s.sum() / cpu:7.0f} game-s per CPU-s, mean game "
              f"{log.time_s.mean():5.1f} s, {cpu:5.1f} CPU-s per {n_games} games, "
              f"{learned.size} {what}")
    print(f"  test games ({cfg.n_test_games}): {test:.2f} CPU-s per unit")
    fig7 = 5 * 30 * (unit["observe"] + unit["table"] + unit["lwpr"]) + 2 * 30 * unit["table"]
    fig9 = 15 * 30 * (unit["observe"] + unit["table"] + unit["lwpr"])
    for name, cpu in (("Fig 7 (+ curves)", fig7), ("Fig 9", fig9), ("Figs 7 + 9", fig7 + fig9)):
        print(f"  {name} at paper scale: {cpu / 3600:5.2f} CPU-h, {cpu / cores / 60:5.0f} min "
              f"on {cores} cores (goal: Figs 7 + 9 within 60 min)")
    share, total = 15 * 30 + 5 * 30, fig7 + fig9
    print(f"  where it goes: LWPR-encoded Q {share * (unit['lwpr'] - lfo - test) / total:.0%}, "
          f"Q tables {(share + 60) * (unit['table'] - lfo - test) / total:.0%}")


if __name__ == "__main__":
    main()
