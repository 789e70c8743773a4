"""Where does a game's time go: the teacher's games against the learner's test games.

A diagnostic of the gap between practice and the teacher's time (``maze practice``): it learns
from observation as ``maze practice`` does (the same observed games, variant and seeds per
trial), practises with the method, plays the trial's test games on the compiled engine with
their steps traced, and splits every game's time by primitive, by marble speed and by what the
Guide does: its marble speed and board tilt, the path's length, the penalties. The teacher's
games of the database are split the same way (their primitives as segmentation finds them).

    .venv/bin/python -m diagnostics time-budget --observed 3 --observed 5 --trials 6 \\
        --variant servo_dagger --method practice_table --out results/maze-time-budget

writes ``budget.csv`` (one row per game, teacher and learner) and prints the means.
``--set`` takes the keys of ``configs/maze/practice.yaml``. A game's played steps are those up
to its last step with a primitive running (a learner's game ends within a step of it).
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np
import pandas as pd

from diagnostics.config import fail, load, set_option
from experiments.config import SCALES, ConfigError
from experiments.engine.atomic import write_csv_atomic
from experiments.engine.seeds import seed_sequence
from experiments.maze.config import PracticeConfig
from experiments.maze.data import load_board
from experiments.maze.demos import load_or_play
from experiments.maze.lfo import segmented_database
from experiments.maze.play import TRACE_STATE, TRACE_WIDTH
from experiments.maze.practice import fig7_key, method_trial, observed_trial, variant_key
from experiments.maze.variant_config import VARIANT_NAMES
from experiments.maze.variants import PAPER, variant_skills
from experiments.paths import resolve_path
from learn.maze.execution import PRIMITIVES
from sim.maze.board import Board

SLOW_CM_S = 1.5  # "slow": below this marble speed
JUMP_CM = 1.0  # a step moving the marble further was a penalty's move, not rolling
NO_KIND = -9  # the trace's fill before the run: steps never played


def game_budget(kinds: np.ndarray, states: np.ndarray, dt: float) -> dict[str, float]:
    """One game's split: *kinds* (steps,) the primitive run at each step (index into
    PRIMITIVES), *states* (steps, 6) the state it acted on."""
    speed = np.hypot(states[:, 2], states[:, 3])
    step = np.hypot(*np.diff(states[:, 0:2], axis=0).T)
    guide = kinds == PRIMITIVES.index("guide")
    row = {"played_s": len(kinds) * dt, "slow_s": float((speed < SLOW_CM_S).sum() * dt),
           "path_cm": float(step[step <= JUMP_CM].sum()),
           "guide_speed_cm_s": float(speed[guide].mean()) if guide.any() else np.nan,
           "guide_tilt_rad": float(np.hypot(states[guide, 4], states[guide, 5]).mean())
           if guide.any() else np.nan}
    return row | {f"{name}_s": float((kinds == k).sum() * dt) for k, name in enumerate(PRIMITIVES)}


def teacher_budget(cfg: PracticeConfig) -> pd.DataFrame:
    """The database's games, split as the learner's (primitives: segmentation's)."""
    games, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"),
                                         str(resolve_path(cfg.board)))
    cols = ["x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "bx_rad", "by_rad"]
    dt = 1.0 / cfg.physics.control_hz
    rows = []
    for g, d in games.groupby("game"):
        kinds = np.full(len(d), -1)
        for inst in per_game[int(g)]:
            kinds[inst.start:inst.end + 1] = PRIMITIVES.index(inst.kind)
        row = game_budget(kinds, d[cols].to_numpy(), dt)
        rows.append({"source": "teacher", "n_games": 0, "trial": -1, "game": int(g),
                     "time_s": row["played_s"], "falls": 0} | row)
    return pd.DataFrame(rows)


def learner_budget(cfg: PracticeConfig, n: int, trial: int, variant: str, method: str,
                   board: Board) -> pd.DataFrame:
    """Trial *trial*'s test games after LfO on *n* games (the Guide of *variant*) and
    *method*, as ``maze practice``'s units play them (their seeds); split per game."""
    skills, picks, instances = observed_trial(cfg, n, trial, board)
    if variant != PAPER:
        skills, _ = variant_skills(variant, cfg, skills, instances, picks, board,
                                   np.random.default_rng(seed_sequence(
                                       cfg.seed, variant_key(n, variant, trial))))
    dt = 1.0 / cfg.physics.control_hz
    G = cfg.n_test_games
    trace = np.zeros((int(cfg.rules.max_game_s / dt) + 2, G, TRACE_WIDTH))
    trace[:, :, 2] = NO_KIND
    rng = np.random.default_rng(seed_sequence(cfg.seed, fig7_key(n, method, trial)))
    games = method_trial(cfg, skills, board, n, variant, method, trial, rng, paths=False,
                         trace=trace)["fig7"]
    rows = []
    for g in range(G):
        kinds = trace[:, g, 2]
        running = np.flatnonzero(kinds >= 0)
        end = running[-1] + 1 if len(running) else 0
        row = game_budget(kinds[:end].astype(int), trace[:end, g, TRACE_STATE], dt)
        rows.append({"source": f"{variant}/{method}", "n_games": n, "trial": trial, "game": g,
                     "time_s": float(games.time_s.iloc[g]), "falls": int(games.falls.iloc[g])}
                    | row)
    return pd.DataFrame(rows)


def summary(df: pd.DataFrame) -> str:
    """The means per source and number of observed games, and the Guide's ratios."""
    cols = ["time_s", "falls", "played_s", "guide_s", "slow_s", "path_cm", "guide_speed_cm_s",
            "guide_tilt_rad"]
    m = df.groupby(["source", "n_games"], sort=False)[cols].mean()
    m.insert(0, "games", df.groupby(["source", "n_games"], sort=False).size())
    lines = [m.round({"time_s": 1, "falls": 2, "played_s": 1, "guide_s": 1, "slow_s": 1,
                      "path_cm": 1, "guide_speed_cm_s": 2, "guide_tilt_rad": 4}).to_string()]
    teacher = m.loc["teacher"].iloc[0]
    for (source, n), r in m.iterrows():
        if source != "teacher":
            speed = r.guide_speed_cm_s / teacher.guide_speed_cm_s
            tilt = r.guide_tilt_rad / teacher.guide_tilt_rad
            lines.append(
                f"{source}, n = {n}: Guide speed {speed:.0%} of the teacher's, Guide tilt "
                f"{tilt:.0%}, "
                f"time in the Guide {r.guide_s - teacher.guide_s:+.1f} s, "
                f"path {r.path_cm / teacher.path_cm:.0%}")
    return "\n".join(lines)


@click.command()
@click.option("--observed", "observed", type=click.IntRange(min=1), multiple=True,
              default=(5,), show_default=True, help="Observed teacher games (repeatable).")
@click.option("--trials", type=click.IntRange(min=1), default=3, show_default=True)
@click.option("--variant", type=click.Choice([PAPER, *VARIANT_NAMES]), default="servo_dagger",
              show_default=True, help="The Guide's learning (paper: the paper's learner).")
@click.option("--method", type=click.Choice(["observe", "practice_table", "practice_lwpr"]),
              default="practice_table", show_default=True)
@click.option("--scale", type=click.Choice(SCALES), default="paper", show_default=True)
@set_option
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              default=Path("results/maze-time-budget"), show_default=True)
def main(observed: tuple[int, ...], trials: int, variant: str, method: str, scale: str,
         overrides: tuple[str, ...], out: Path) -> None:
    """Where a game's time goes, teacher against learner (practice.yaml, compiled engine)."""
    config = "configs/maze/practice.yaml"
    cfg, _ = load(config, PracticeConfig, scale, [*overrides, "physics.engine=compiled"])
    try:
        board = load_board(cfg.board, resolve_path(config))
        load_or_play(resolve_path(cfg.demos_dir), workers=1)  # checked before it is read
    except ConfigError as exc:
        fail(str(exc))
    parts = [teacher_budget(cfg)]
    parts += [learner_budget(cfg, n, t, variant, method, board)
              for n in observed for t in range(trials)]
    df = pd.concat(parts, ignore_index=True)
    out.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(out / "budget.csv", df)
    click.echo(summary(df))


if __name__ == "__main__":
    main()
