"""Diagnostic (docs/maze.md, why the cloned Guide falls): ``guide_probe`` on oracle Guides.

Replays a ``maze demos`` database's games (each slot's attempts from the slot's own seed, as
``maze demos`` draws them) with a teacher that logs the waypoint it aims at on every step, checks
that the replay reproduces ``games.csv``, and cuts each Guide instance of the learner's
segmentation at the teacher's own waypoint switches, each piece's subgoal position being the
waypoint the teacher aimed at during it. The other primitives keep the learner's segmentation.
Then runs ``experiments.maze.guide_probe.probe`` on those instances, so the Guide's input is the
state relative to the teacher's true aim: what is left between the clone and the law is the
teacher's hand and eye, not a hidden aim.

``python -m bench.guide_oracle --demos DIR [--trials 3] [--games 5] [--seed 100] [--lwpr JSON]``
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

import sim.maze.teacher as teacher_mod
from experiments.engine.seeds import seed_sequence
from experiments.maze import guide_probe
from experiments.maze.config import DemosConfig
from experiments.maze.demos import _games
from experiments.maze.lfo import segmented_database
from experiments.paths import resolve_path
from learn.segmentation import STATE_COLS


class _LoggingTeacher(teacher_mod.Teacher):
    """The teacher, logging per step the waypoint it steers toward (after skipping past ones)."""

    made: list[list[tuple[int, float, float]]] = []  # every teacher's log, in play order

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.log: list[tuple[int, float, float]] = []
        _LoggingTeacher.made.append(self.log)

    def _advance_leg(self, pos: np.ndarray) -> None:
        super()._advance_leg(pos)
        self.log.append((self.leg, *self.route[self.leg].at))


def demos_config(demos_dir: Path) -> DemosConfig:
    """The config a database was played with (its manifest's)."""
    return DemosConfig.model_validate(json.loads((demos_dir / "manifest.json").read_text())
                                      ["config"])


def teacher_aims(demos_dir: Path) -> dict[int, np.ndarray]:
    """Per game, (steps, 3): the leg index and the waypoint aimed at on each row of games.csv."""
    cfg = demos_config(demos_dir)
    games_df = pd.read_csv(demos_dir / "games.csv")
    summary = pd.read_csv(demos_dir / "games_summary.csv")
    out = {}
    for row in summary.itertuples():
        games = _games(str(resolve_path(cfg.board)), cfg.physics.model_dump_json(),
                       cfg.rules.model_dump_json())
        children = seed_sequence(cfg.seed, ("game", int(row.game))).spawn(cfg.max_attempts)
        for child in children[:int(row.attempts)]:  # the same scene, attempt by attempt
            res = teacher_mod.play_game(games.board, cfg.teacher, np.random.default_rng(child),
                                        games=games, teacher_class=_LoggingTeacher)
        recorded = games_df[games_df.game == row.game][list(STATE_COLS)].to_numpy()
        if not np.allclose(res["steps"][:, 1:7], recorded, atol=1e-6):
            raise RuntimeError(f"game {row.game}: the replay differs from games.csv")
        out[int(row.game)] = np.asarray(_LoggingTeacher.made[-1], dtype=float)
    return out


def oracle_instances(per_game: dict, aims: dict[int, np.ndarray], min_steps: int = 15
                     ) -> tuple[dict, dict]:
    """The learner's instances with every Guide cut at the teacher's switches, subgoal = aim."""
    out, gaps = {}, []
    for g, insts in per_game.items():
        aim = aims[g]
        new = []
        for inst in insts:
            if inst.kind != "guide":
                new.append(inst)
                continue
            legs = aim[inst.start:inst.end + 1, 0]
            cuts = [0, *(np.flatnonzero(np.diff(legs)) + 1), len(legs) - 1]
            for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
                if hi - lo < min_steps:
                    continue
                sub = inst.states[hi].copy()
                sub[0:2] = aim[inst.start + lo, 1:3]
                gaps.append(np.linalg.norm(sub[0:2] - inst.subgoal[0:2]))
                new.append(replace(inst, start=inst.start + lo, end=inst.start + hi,
                                   start_state=inst.states[lo].copy(), subgoal=sub,
                                   states=inst.states[lo:hi + 1],
                                   actions=inst.actions[lo:hi + 1]))
        out[g] = new
    n_old = sum(i.kind == "guide" for v in per_game.values() for i in v)
    n_new = sum(i.kind == "guide" for v in out.values() for i in v)
    return out, {"guides_learner": n_old, "guides_oracle": n_new,
                 "aim_to_learner_subgoal_cm_median": float(np.median(gaps))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", required=True)
    ap.add_argument("--n-observed", type=int, default=3)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--games", type=int, default=5)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--lwpr", default="{}")
    a = ap.parse_args(argv)
    demos = resolve_path(a.demos)
    _, per_game = segmented_database(str(demos / "games.csv"),
                                     str(resolve_path(demos_config(demos).board)))
    oracle, stats = oracle_instances(per_game, teacher_aims(demos))
    print(stats)
    guide_probe.print_results(guide_probe.probe(a.demos, a.n_observed, a.trials, a.games,
                                                seed=a.seed, lwpr=json.loads(a.lwpr),
                                                per_game=oracle))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
