"""Every experiment a sweep can run, by name, each declared as an
:class:`experiments.engine.experiment.Experiment` (imported when named: a maze sweep never
imports LAGR, nor LAGR numba)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from experiments.engine import Unit
from experiments.engine.experiment import Experiment, Measure

TIME = Measure("time_s", "time", "s")


def _maze_inputs(config_file: Path, cfgs: list[Any], workers: int | None,
                 scale: str | None) -> None:
    """The board and the teacher database that configs sharing them read, and each config's
    observed games against the database's size."""
    from experiments.maze.demos import load_board, load_database
    from experiments.maze.lfo import check_n_observed
    from experiments.paths import resolve_path

    load_board(cfgs[0].board, config_file)
    _, teacher = load_database(resolve_path(cfgs[0].demos_dir), workers=workers,
                               expect=cfgs[0], config_file=config_file, scale=scale)
    for cfg in cfgs:
        check_n_observed(config_file, cfg, len(teacher))


def _practice() -> Experiment:
    from experiments.maze.config import PracticeConfig
    from experiments.maze.practice import check_engine, practice_units, run_unit

    return Experiment(
        "practice", "maze practice", PracticeConfig,
        lambda cfg, resolved, _file: practice_units(cfg, resolved, curves=False), run_unit,
        table="fig7", measures=(TIME,), groups=("variant", "method"), replicate="trial",
        check_config=check_engine, check_inputs=_maze_inputs)


def _observe() -> Experiment:
    from experiments.maze.config import ObserveConfig
    from experiments.maze.lfo import check_engine
    from experiments.maze.observe import run_unit

    def units(cfg: ObserveConfig, resolved: dict, _file: Path) -> list[Unit]:
        return [Unit(("n", n, "trial", t), {"config": resolved, "n_games": n, "trial": t})
                for n in cfg.n_observed for t in range(cfg.n_trials)]

    return Experiment("observe", "maze observe", ObserveConfig, units, run_unit,
                      table="fig7_observe", measures=(TIME,), groups=("variant",),
                      replicate="trial",
                      check_config=check_engine, check_inputs=_maze_inputs)


def _lagr_eval() -> Experiment:
    """``lagr eval``'s obstacle fields (variants, the hand-coded robot, drivers, more seeds);
    not its scorecards, which read saved models."""
    from experiments.lagr.eval_config import EvalConfig
    from experiments.lagr.evaluate import dispatch, eval_units
    from experiments.lagr.train_config import load_worlds

    def units(cfg: EvalConfig, resolved: dict, config_file: Path) -> list[Unit]:
        return eval_units(cfg, resolved, load_worlds(cfg.worlds, config_file))

    def inputs(config_file: Path, cfgs: list[Any], _workers: int | None,
               _scale: str | None) -> None:
        for worlds in dict.fromkeys(c.worlds for c in cfgs):
            load_worlds(worlds, config_file)

    return Experiment(
        "lagr-eval", "lagr eval", EvalConfig, units, dispatch, table="runs",
        measures=(Measure("collisions", "collisions per run"), TIME,
                  Measure("finished", "share finished")),
        groups=("behaviour",), check_inputs=inputs)


EXPERIMENTS: dict[str, Callable[[], Experiment]] = {
    "practice": _practice, "observe": _observe, "lagr-eval": _lagr_eval}
# Each experiment's config model alone, so that telling which experiment a config file is
# imports no protocol.
CONFIGS = {"practice": "experiments.maze.config:PracticeConfig",
           "observe": "experiments.maze.config:ObserveConfig",
           "lagr-eval": "experiments.lagr.eval_config:EvalConfig"}


def experiment(name: str) -> Experiment:
    """The experiment called *name* (one of :data:`EXPERIMENTS`)."""
    return EXPERIMENTS[name]()


def config_model(name: str) -> type:
    """The config model of experiment *name* (its protocol not imported)."""
    module, _, cls = CONFIGS[name].partition(":")
    return getattr(importlib.import_module(module), cls)
