"""Why DIRECT (``maze direct-q``, Fig 10) learns so slowly: its values, choices and falls, game by
game, measured inside the learner's own loop.

One trial plays and learns as ``experiments.maze.direct_q_compiled`` does (the same kernels,
the same compiled physics and rules, the same draws: its games are that trial's, tested), and
per game (time, falls, stalls, control steps) it also records, over the game's control steps:

- ``v_mean``: the value V(s) = max_a Q(s, a) of the states visited (Q_init -500; the value of
  -1 per step for ever is -1/(1 - 0.999) = -1000);
- ``spread_mean``: max_a Q - min_a Q within the visited rows, the scale the softmax divides by t;
- ``p_greedy``: the softmax's probability of the greedy action (1/9 = uniform), and
  ``greedy_frac``, how often the action taken was the greedy one;
- ``novel_frac``: the share of steps that entered a state never visited before;
- at each fall: V(s) of the state it fell from (``fall_v``), the fall's target (``fall_target``:
  -1000, plus 0.999 V(put-down) with ``fall: bootstrap``), V(put-down) (``putdown_v``), whether
  the falling action was the greedy one (``fall_greedy``), its softmax probability
  (``fall_p``), and whether the put-down ended the game in the goal (``fall_done``).

Every ``--eval-every`` games it also plays ``--eval-games`` games with the greedy policy of the
table as it stands (argmax, ties at random; learning off; states never visited: uniform), whose
time and falls say how often the greedy action leads into a hole.

    .venv/bin/python -m diagnostics direct-q-values --games 2000 --trials 3 --seed 100 \\
        --set fall=bootstrap --set learner.temperature=1 --out results/diag-direct-q

``--set`` takes the keys of ``configs/maze/direct_q.yaml`` (the compiled engine). Writes
``games.csv`` (one row per trial and game), ``greedy.csv`` (the greedy games) and prints the
measures over blocks of games. Seeds: the reported runs use seed 0; tune on others.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import click
import numpy as np
import pandas as pd
from numba import njit

from diagnostics.config import fail, load, set_option
from experiments.config import SCALES, ConfigError
from experiments.engine.atomic import write_csv_atomic
from experiments.maze.config import DirectQConfig
from experiments.maze.data import load_board
from experiments.maze.direct_q import demo_picks, trial_streams
from experiments.maze.direct_q_demos import start_table
from experiments.paths import resolve_path
from learn.maze.direct_q import (
    Learner,
    learn_step,
    learner,
    reward,
    softmax_action,
    state_key,
    state_row,
    terminal,
    uniform,
)
from learn.maze.q_values import QTable, table_find
from sim.maze.board import Board
from sim.maze.compiled import GameArrays, game_arrays, game_step, new_contacts, new_game, new_record
from sim.maze.game import MazeGames

CONFIG = "configs/maze/direct_q.yaml"
GAME_COLUMNS = ["time_s", "falls", "steps", "v_mean", "spread_mean", "p_greedy", "greedy_frac",
                "novel_frac", "fall_v", "fall_target", "putdown_v", "fall_greedy", "fall_p",
                "fall_done", "visited", "stalls"]
GREEDY_COLUMNS = ["after_games", "time_s", "falls", "steps"]


@njit(cache=True, inline="always")
def _row_stats(values: np.ndarray, row: int, q_init: float, temperature: float
               ) -> tuple[float, float, int, float]:
    """(max, max - min, argmax, softmax probability of the argmax) of one row."""
    n = values.shape[1]
    best, lo, arg = values[row, 0], values[row, 0], 0
    for a in range(1, n):
        if values[row, a] > best:
            best, arg = values[row, a], a
        lo = min(lo, values[row, a])
    total = 0.0
    for a in range(n):
        total += np.exp((values[row, a] - best) / temperature)
    return best, best - lo, arg, 1.0 / total


@njit(cache=True)
def _measured(t: QTable, lr: Learner, ga: GameArrays, stream: np.uint64, n_games: int,
              stall_terminal: bool, fall_terminal: bool, eval_every: int, eval_games: int,
              greedy_stream: np.uint64, out: np.ndarray, greedy: np.ndarray) -> QTable:
    """``direct_q_compiled._play``'s games with the measures written to out (n_games,
    len(GAME_COLUMNS)), and greedy games (learning off) after every eval_every games into
    greedy (rows: after_games, time, falls, steps)."""
    state, rec = np.zeros(6), new_record(1)
    cs = new_contacts(1, ga.physics.walls.shape[0])
    # The greedy games' own marble, so the learning games stay those of _play
    g_state, g_rec, g_cs = np.zeros(6), new_record(1), new_contacts(1, ga.physics.walls.shape[0])
    cum = np.empty(lr.rates.shape[0])
    draws, g_draws, g_row = 0, 0, 0
    for game in range(n_games):
        new_game(state, rec, 0, ga.rules)
        t, row = state_row(t, state, lr)
        acc = np.zeros(out.shape[1])
        steps, n_fall = 0, 0
        while True:
            n_before = t.n_rows[0]
            v, spread, arg, p_arg = _row_stats(t.values, row, lr.q_init, lr.temperature)
            u = uniform(stream, draws)
            a = softmax_action(t.values, row, u, lr.q_init, lr.temperature, cum)
            draws += 1
            p_a = np.exp((t.values[row, a] - v) / lr.temperature) * p_arg
            # called, not inlined as in direct_q_compiled: slower, but compiled once for all
            progress, fell, stalled, done, timed_out = game_step(
                state, lr.rates[a, 0], lr.rates[a, 1], rec, cs, 0, ga)
            t, nxt = learn_step(t, lr, row, a, state, progress, fell, stalled, done, timed_out,
                                stall_terminal, fall_terminal)
            steps += 1
            acc[3] += v
            acc[4] += spread
            acc[5] += p_arg
            acc[6] += a == arg
            acc[7] += t.n_rows[0] > n_before
            if fell:
                n_fall += 1
                vn = _row_stats(t.values, nxt, lr.q_init, lr.temperature)[0]
                future = 0.0 if terminal(fell, stalled, done, stall_terminal, fall_terminal) \
                    else lr.discount * vn
                acc[8] += v
                acc[9] += reward(progress, fell, done, timed_out) + future
                acc[10] += vn
                acc[11] += a == arg
                acc[12] += p_a
                acc[13] += done
            row = nxt
            if done:
                break
        out[game, 0] = rec.t_s[0] + rec.penalty_s[0]
        out[game, 1] = rec.falls[0]
        out[game, 2] = steps
        out[game, 3:8] = acc[3:8] / steps
        out[game, 8:14] = acc[8:14] / max(n_fall, 1)
        if n_fall == 0:
            out[game, 8:14] = np.nan
        out[game, 14] = t.n_rows[0]
        out[game, 15] = rec.stalls[0]
        if eval_every > 0 and (game + 1) % eval_every == 0:
            for _ in range(eval_games):
                g_steps = _greedy_game(t, lr, ga, greedy_stream, g_draws, g_state, g_rec, g_cs,
                                       cum)
                g_draws += g_steps
                greedy[g_row, 0] = game + 1
                greedy[g_row, 1] = g_rec.t_s[0] + g_rec.penalty_s[0]
                greedy[g_row, 2] = g_rec.falls[0]
                greedy[g_row, 3] = g_steps
                g_row += 1
    return t


@njit(cache=True)
def _greedy_game(t: QTable, lr: Learner, ga: GameArrays, stream: np.uint64, draws: int,
                 state: np.ndarray, rec, cs, cum: np.ndarray) -> int:
    """One game of the table's greedy policy, learning nothing (a state never visited: a
    uniform action); the game's record is left in rec. Returns its control steps."""
    new_game(state, rec, 0, ga.rules)
    steps = 0
    while True:
        u = uniform(stream, draws + steps)
        row = table_find(t, state_key(state, lr))
        if row < 0:
            a = min(int(u * lr.rates.shape[0]), lr.rates.shape[0] - 1)
        else:  # argmax, ties at random: the softmax in the limit t -> 0
            a = softmax_action(t.values, row, u, lr.q_init, 1e-9, cum)
        steps += 1
        done = game_step(state, lr.rates[a, 0], lr.rates[a, 1], rec, cs, 0, ga)[3]
        if done:
            return steps


def measure_trial(cfg: DirectQConfig, variant: str, trial: int, eval_every: int = 0,
                  eval_games: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One trial of *variant* (its seeds, demo picks and games as ``maze direct-q``'s) with the
    measures: (games, greedy games)."""
    board = Board.load(resolve_path(cfg.board))
    games = MazeGames(board, 1, cfg.physics, cfg.rules)
    lr = learner(tuple(board.spec.size_cm), cfg.learner, games.dt)
    streams, gens = trial_streams(cfg.seed, variant, [trial])
    t = start_table(games, cfg.learner, lr, demo_picks(cfg, variant, gens)[0], cfg.demo_passes)
    out = np.zeros((cfg.n_games, len(GAME_COLUMNS)))
    n_eval = (cfg.n_games // eval_every) * eval_games if eval_every > 0 else 0
    greedy = np.zeros((n_eval, len(GREEDY_COLUMNS)))
    _measured(t, lr, game_arrays(games), np.uint64(streams[0]), cfg.n_games,
              cfg.stall == "terminal", cfg.fall == "terminal", eval_every, eval_games,
              np.uint64(streams[0]) ^ np.uint64(0x5DEECE66D), out, greedy)
    frame = pd.DataFrame(out, columns=GAME_COLUMNS)
    frame.insert(0, "game", np.arange(cfg.n_games))
    frame.insert(0, "trial", trial)
    g = pd.DataFrame(greedy, columns=GREEDY_COLUMNS)
    g.insert(0, "trial", trial)
    return frame, g


def _one(args: tuple[dict, str, int, int, int]) -> tuple[pd.DataFrame, pd.DataFrame]:
    params, variant, trial, eval_every, eval_games = args
    return measure_trial(DirectQConfig.model_validate(params), variant, trial, eval_every,
                         eval_games)


def blocks(n_games: int) -> list[tuple[int, int]]:
    """Blocks of games to summarise: the first 100, then up to the last 100, by decades."""
    edges = sorted({0, *[g for g in (100, 1000, 10000) if g < n_games], n_games})
    out = [(a, min(a + 100, b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    if n_games > 100:
        out.append((n_games - 100, n_games))
    return sorted(set(out))


def summary(games: pd.DataFrame, greedy: pd.DataFrame) -> str:
    """Per block of games: the measures' means over trials and games."""
    lines = ["games      time_s falls stalls steps  V(s)   spread p_greedy greedy novel  "
             "V(fall) target V(put) fall_greedy fall_p in_goal"]
    for a, b in blocks(int(games.game.max()) + 1):
        m = games[(games.game >= a) & (games.game < b)].mean(numeric_only=True)
        lines.append(f"{a:>5}-{b:<5} {m.time_s:6.1f} {m.falls:5.1f} {m.stalls:6.2f} "
                     f"{m.steps:5.0f} "
                     f"{m.v_mean:7.1f} {m.spread_mean:6.2f} {m.p_greedy:8.3f} "
                     f"{m.greedy_frac:6.3f} {m.novel_frac:5.3f} {m.fall_v:7.1f} "
                     f"{m.fall_target:6.0f} {m.putdown_v:6.1f} {m.fall_greedy:11.3f} "
                     f"{m.fall_p:6.3f} {m.fall_done:7.3f}")
    if len(greedy):
        lines.append("greedy policy (learning off): after games, time_s, falls per game")
        for after, g in greedy.groupby("after_games"):
            lines.append(f"  {int(after):>6}: {g.time_s.mean():6.1f} s, {g.falls.mean():5.2f} "
                         f"falls ({len(g)} games)")
    return "\n".join(lines)


@click.command()
@click.option("--games", type=click.IntRange(1), default=2000, show_default=True)
@click.option("--trials", type=click.IntRange(1), default=2, show_default=True)
@click.option("--variant", type=click.Choice(["direct", "direct_demo"]), default="direct",
              show_default=True)
@click.option("--seed", type=click.IntRange(0), default=100, show_default=True,
              help="Not the reported runs' seed 0.")
@click.option("--eval-every", type=click.IntRange(0), default=0,
              help="Greedy games after every N games (0: none).")
@click.option("--eval-games", type=click.IntRange(1), default=5, show_default=True)
@click.option("--workers", type=click.IntRange(1), default=1, show_default=True)
@click.option("--scale", type=click.Choice(SCALES), default="quick", show_default=True)
@set_option
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Folder for games.csv and greedy.csv (default: print only).")
def main(games: int, trials: int, variant: str, seed: int, eval_every: int, eval_games: int,
         workers: int, scale: str, overrides: tuple[str, ...], out: Path | None) -> None:
    """DIRECT's values, choices and falls per game (direct_q.yaml, compiled engine)."""
    cfg, _ = load(CONFIG, DirectQConfig, scale, [*overrides, f"seed={seed}",
                                                 f"n_games={games}"])
    try:
        board = load_board(cfg.board, resolve_path(CONFIG))
    except ConfigError as exc:
        fail(str(exc))
    if cfg.physics.engine != "compiled" or len(board.rects):
        fail(f"{CONFIG}: physics.engine: this diagnostic runs the compiled engine "
             "(capsule walls only)")
    params = cfg.model_dump(mode="json")
    jobs = [(params, variant, k, eval_every, eval_games) for k in range(trials)]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            results = list(pool.map(_one, jobs))
    else:
        results = [_one(j) for j in jobs]
    frames = pd.concat([r[0] for r in results], ignore_index=True)
    greedy = pd.concat([r[1] for r in results], ignore_index=True)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_csv_atomic(out / "games.csv", frames)
        write_csv_atomic(out / "greedy.csv", greedy)
    click.echo(f"{cfg.board}, {variant}, seed {seed}, {trials} trials x {games} games, "
               f"t = {cfg.learner.temperature:g}, fall: {cfg.fall}, stall: {cfg.stall}")
    click.echo(summary(frames, greedy))


if __name__ == "__main__":
    main()
