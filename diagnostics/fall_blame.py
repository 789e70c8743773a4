"""Which experiences does practice blame for a fall, and had it blamed them there before?

A diagnostic of learning from practice (``maze practice``), for the question why practice
gains so little: it runs one trial's practice on pymunk lanes, the agent stepped from Python
(slow, but every event is visible), and records each hole event the learner turns into a -50,000
update: the running primitive, how long it had run, where it was selected, the largest
normalised kernel weight among the experiences used, and their Q values at that query just
before the update. ``warned`` means at least one of them had a negative Q there: only a
penalty (hole, no progress, the 4 s limit), received there or discounted from a later state,
takes Q below 0, since the other reward terms are tens per primitive against C = 10,000. An
unwarned fall is one the learner had learned nothing against at that query.

    .venv/bin/python -m diagnostics fall-blame --games 200 --out results/maze-fall-blame

writes ``falls.csv`` (one row per fall) and prints a summary. ``--set`` takes the keys of
``configs/maze/practice.yaml`` (``physics.engine`` is always ``pymunk`` here).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import click
import numpy as np
import pandas as pd

from diagnostics.config import fail, load, set_option
from diagnostics.guide_probe import GuideLaw
from experiments.config import SCALES, ConfigError
from experiments.engine.atomic import write_csv_atomic
from experiments.maze.config import PracticeConfig
from experiments.maze.data import load_board
from experiments.maze.demos import load_or_play
from experiments.maze.lfo import start_offsets
from experiments.maze.play import SteppedAgent, run_stepped
from experiments.maze.practice import observed_skills
from experiments.paths import resolve_path
from learn.maze.agent import agent_arrays
from learn.maze.practice import QState, learner_arrays
from learn.maze.q_values import new_scratch, q_of
from sim.maze.board import Board
from sim.maze.game import MazeGames

COLUMNS = ["fall", "kind", "running_s", "x_cm", "y_cm", "max_weight", "value", "min_q",
           "warned"]


class _Recording(SteppedAgent):
    """The agent and learner, unchanged, recording each hole event before the learner's
    update: what ran, since when, where it was selected, and the Q of the experiences used."""

    def __init__(self, *args, kinds: np.ndarray, record: bool):
        super().__init__(*args)
        self.kinds, self.record, self.rows = kinds, record, []

    def events(self, states, live, res) -> None:
        la, lr, X = self.la, self.lr, self.ag.mem.X
        sc = new_scratch(len(X), la.idx.shape[1])
        for k in np.flatnonzero(live & res.fell & la.pending) if self.record else []:
            q = np.array([q_of(self.table, lr.q, la.query[k], X, int(i), sc)
                          for i in la.idx[k]])
            w = la.wt[k]
            q_min = q[w > 0].min()
            self.rows.append((len(self.rows), str(self.kinds[la.idx[k, 0]]), la.duration_s[k],
                              la.query[k, 0], la.query[k, 1], w.max(), float(w @ q), q_min,
                              bool(q_min < 0)))
        super().events(states, live, res)


def blame_falls(cfg: PracticeConfig, n_observed: int, trial: int, representation: str,
                n_games: int, seed: int = 1, record: bool = True, guide: object | None = None
                ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Practise n_games after LfO on n_observed games of *trial*; returns (falls, games).
    ``record=False`` plays the same practice without looking (recording must change nothing).
    *guide*: a policy to play Guide with instead of the learned one (e.g. ``guide_probe``'s
    feedback law), the rest of what was learned from observation unchanged."""
    board = Board.load(resolve_path(cfg.board))
    skills, _ = observed_skills(cfg, n_observed, trial, board)
    if guide is not None:
        skills.policies["guide"] = guide
    s = cfg.practice
    games = MazeGames(board, s.lanes, cfg.physics, cfg.rules)
    ag = agent_arrays(skills, board, cfg.execution, s.q, games.dt)
    state = QState.new(representation, len(ag.mem.X), s.q)
    lr = learner_arrays(state, s.reward, learn=True, scaled=True)
    agent = _Recording(ag, s.lanes, skills.policies, lr, state.table,
                       kinds=np.asarray(skills.memory.kinds_), record=record)
    times, falls, _, _ = run_stepped(
        games, agent, start_offsets(np.random.default_rng(seed), n_games, cfg.start_noise_cm), 0)
    log = pd.DataFrame({"game": np.arange(1, n_games + 1), "time_s": times, "falls": falls})
    return pd.DataFrame(agent.rows, columns=COLUMNS), log


def summary(falls: pd.DataFrame, log: pd.DataFrame) -> str:
    """Plain-text summary: where falls happen, under which primitive, how many were warned."""
    if falls.empty:
        return f"{len(log)} games, no falls"
    q = len(falls) // 4 or 1
    first, last = falls.iloc[:q], falls.iloc[-q:]
    cells = Counter(zip((falls.x_cm // 2 * 2).astype(int), (falls.y_cm // 2 * 2).astype(int),
                        strict=True))
    kinds = falls.kind.value_counts(normalize=True)
    return "\n".join([
        f"{len(log)} practice games, mean {log.time_s.mean():.1f} s, {len(falls)} falls "
        f"({len(falls) / len(log):.2f} per game)",
        "running primitive: " + ", ".join(f"{k} {v:.0%}" for k, v in kinds.items()),
        "time it had run (s), quartiles: "
        + " / ".join(f"{v:.2f}" for v in falls.running_s.quantile([0.25, 0.5, 0.75])),
        f"warned (an experience used had Q < 0 there): first quarter of falls "
        f"{first.warned.mean():.0%}, last quarter {last.warned.mean():.0%}; the learner's "
        f"value there (median): {first.value.median():.0f} / {last.value.median():.0f}",
        "most falls selected in (2 cm cells, x, y): "
        + ", ".join(f"({x}, {y}) {n}" for (x, y), n in cells.most_common(5)),
    ])


@click.command()
@click.option("--games", type=click.IntRange(min=1), default=200, show_default=True,
              help="Practice games.")
@click.option("--observed", type=click.IntRange(min=1), default=5, show_default=True,
              help="Observed teacher games.")
@click.option("--trial", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--q", "representation", type=click.Choice(["table", "lwpr"]), default="table",
              show_default=True)
@click.option("--guide", type=click.Choice(["learned", "law"]), default="learned",
              show_default=True,
              help="law: guide_probe's hand-written Guide law in place of the learned one.")
@click.option("--scale", type=click.Choice(SCALES), default="paper", show_default=True)
@set_option
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              default=Path("results/maze-fall-blame"), show_default=True)
def main(games: int, observed: int, trial: int, representation: str, guide: str, scale: str,
         overrides: tuple[str, ...], out: Path) -> None:
    """Which experiences practice blames for a fall (practice.yaml, pymunk, stepped)."""
    config = "configs/maze/practice.yaml"
    cfg, _ = load(config, PracticeConfig, scale, [*overrides, "physics.engine=pymunk"])
    try:
        load_board(cfg.board, resolve_path(config))
        load_or_play(resolve_path(cfg.demos_dir), workers=1)  # checked before it is read
    except ConfigError as exc:
        fail(str(exc))
    law = GuideLaw() if guide == "law" else None
    falls, log = blame_falls(cfg, observed, trial, representation, games, guide=law)
    out.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(out / "falls.csv", falls)
    write_csv_atomic(out / "games.csv", log)
    click.echo(summary(falls, log))


if __name__ == "__main__":
    main()
