"""Every experiment, by name: what its command is (name, help, default config and ``--out``,
what it writes) and, imported only when used, its declaration as an
:class:`experiments.engine.experiment.Experiment` (config model, run, sweep part).

The CLI makes a command of each entry, ``config show/keys`` reads the config models from here,
a sweep runs the :data:`SWEEPABLE` ones and the benches time their units. Adding an experiment:
its protocol module, one :class:`Entry` in :data:`EXPERIMENTS` and the function declaring it
(a sweepable one also goes into :data:`SWEEPABLE`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.engine import Unit
from experiments.engine.experiment import Experiment, Measure

TIME = Measure("time_s", "time", "s")


@dataclass(frozen=True)
class Entry:
    """An experiment as the CLI knows it without importing its protocol.

    *command*: the CLI and its command (``"maze demos"``); *config*: the config model as
    ``"module:Class"``; *default_config*, *default_out*: the command's ``--config`` and
    ``--out`` defaults; *help*: the command's help; *wrote*: what a run writes, as said after
    ``wrote <out>/``; *declare*: the :class:`Experiment` (imports the protocol).
    """

    command: str
    config: str
    default_config: str
    default_out: str
    help: str
    wrote: str
    declare: Callable[[], Experiment]

    @property
    def cli(self) -> str:
        return self.command.split()[0]

    @property
    def name(self) -> str:
        """The command's name within its CLI."""
        return self.command.split()[-1]


def _maze_inputs(config_file: Path, cfgs: list[Any], _workers: int | None,
                 scale: str | None) -> None:
    """The board and the teacher database that configs sharing them read, and each config's
    observed games against the database's size."""
    from experiments.maze.data import load_board, load_database
    from experiments.maze.lfo import check_n_observed
    from experiments.paths import resolve_path

    load_board(cfgs[0].board, config_file)
    _, teacher = load_database(resolve_path(cfgs[0].demos_dir), expect=cfgs[0],
                               config_file=config_file, scale=scale)
    for cfg in cfgs:
        check_n_observed(config_file, cfg, len(teacher))


def _demos() -> Experiment:
    """Not sweepable: a run's result is a teacher database, one game per unit."""
    from experiments.maze.config import DemosConfig
    from experiments.maze.demos import run_demos

    return Experiment(DemosConfig, run_demos)


def _observe() -> Experiment:
    from experiments.maze.config import ObserveConfig
    from experiments.maze.lfo import check_engine
    from experiments.maze.observe import run_observe, run_unit

    def units(cfg: ObserveConfig, resolved: dict, _file: Path) -> list[Unit]:
        return [Unit(("n", n, "trial", t), {"config": resolved, "n_games": n, "trial": t})
                for n in cfg.n_observed for t in range(cfg.n_trials)]

    return Experiment(ObserveConfig, run_observe, units, run_unit, table="fig7_observe",
                      measures=(TIME,), groups=("variant",), replicate="trial",
                      check_config=check_engine, check_inputs=_maze_inputs)


def _practice() -> Experiment:
    from experiments.maze.config import PracticeConfig
    from experiments.maze.practice import check_engine, practice_units, run_practice, run_unit

    return Experiment(
        PracticeConfig, run_practice,
        lambda cfg, resolved, _file: practice_units(cfg, resolved, curves=False), run_unit,
        table="fig7", measures=(TIME,), groups=("variant", "method"), replicate="trial",
        check_config=check_engine, check_inputs=_maze_inputs)


def _direct_q() -> Experiment:
    """Not sweepable: its checks (the engine against the board, the state grid's size, the
    database) run inside its run, where a sweep's points would not get them."""
    from experiments.maze.config import DirectQConfig
    from experiments.maze.direct_q import run_direct_q

    return Experiment(DirectQConfig, run_direct_q)


def _lagr_train() -> Experiment:
    """Not sweepable: a unit is a behaviour's whole training; its results are the model files
    and Table I, made after the units."""
    from experiments.lagr.train import run_train
    from experiments.lagr.train_config import TrainConfig

    return Experiment(TrainConfig, run_train)


def _lagr_eval() -> Experiment:
    """A sweep runs ``lagr eval``'s obstacle fields (variants, the hand-coded robot, drivers,
    more seeds); not its scorecards, which read saved models."""
    from experiments.lagr.eval_config import EvalConfig
    from experiments.lagr.evaluate import dispatch, eval_units, run_eval
    from experiments.lagr.train_config import load_worlds

    def units(cfg: EvalConfig, resolved: dict, config_file: Path) -> list[Unit]:
        return eval_units(cfg, resolved, load_worlds(cfg.worlds, config_file))

    def inputs(config_file: Path, cfgs: list[Any], _workers: int | None,
               _scale: str | None) -> None:
        for worlds in dict.fromkeys(c.worlds for c in cfgs):
            load_worlds(worlds, config_file)

    return Experiment(
        EvalConfig, run_eval, units, dispatch, table="runs",
        measures=(Measure("collisions", "collisions per run"), TIME,
                  Measure("finished", "share finished")),
        groups=("behaviour",), check_inputs=inputs)


# In each CLI's order (its config show/keys lists them so).
EXPERIMENTS: dict[str, Entry] = {
    "demos": Entry(
        "maze demos", "experiments.maze.config:DemosConfig", "configs/maze/demos.yaml",
        "results/maze-demos/", "Record the simulated teacher's game database.",
        "{games.csv,games_summary.csv,games.png,game.gif,report.md}", _demos),
    "observe": Entry(
        "maze observe", "experiments.maze.config:ObserveConfig", "configs/maze/observe.yaml",
        "results/maze-observe/",
        "Figs 3, 5, 7 (LfO): learning from observation with primitives.",
        "{fig7_observe.csv,fig5.csv,fig3.png,report.md}", _observe),
    "practice": Entry(
        "maze practice", "experiments.maze.config:PracticeConfig",
        "configs/maze/practice.yaml", "results/maze-practice/",
        "Fig 7: learning from observation, then practice (tables, LWPR); Fig 10's primitive "
        "curves.", "{fig7.csv,fig7.png,curves.csv,report.md}", _practice),
    "direct-q": Entry(
        "maze direct-q", "experiments.maze.config:DirectQConfig", "configs/maze/direct_q.yaml",
        "results/maze-direct-q/",
        "Fig 10: direct state-to-action Q-learning baseline (DIRECT).",
        "{fig10.csv,fig10.png,report.md}", _direct_q),
    "lagr-train": Entry(
        "lagr train", "experiments.lagr.train_config:TrainConfig", "configs/lagr/train.yaml",
        "results/lagr-train/", "Train behaviours with the synthetic trainer; models and Table I.",
        "{table1.csv,table1.md,model_*.npz,trajectories.png,fig11.png,loo.csv,report.md}",
        _lagr_train),
    "lagr-eval": Entry(
        "lagr eval", "experiments.lagr.eval_config:EvalConfig", "configs/lagr/eval.yaml",
        "results/lagr-eval/",
        "Random obstacle fields: learned vs hand-coded (Tables II-IV, Figs 8-9), the proposed "
        "fixes, and scorecards of saved models.",
        "{table2,table3,table4}.{csv,md}, fig8.png, fig9.png, fixes.md, scorecards.csv, "
        "report.md", _lagr_eval),
}
# The experiments a sweep runs, in the order it tries a config file as each.
SWEEPABLE = ("practice", "observe", "lagr-eval")


def experiment(name: str) -> Experiment:
    """The experiment called *name* (one of :data:`EXPERIMENTS`)."""
    return EXPERIMENTS[name].declare()


def config_model(name: str) -> type:
    """The config model of experiment *name* (its protocol not imported)."""
    module, _, cls = EXPERIMENTS[name].config.partition(":")
    return getattr(importlib.import_module(module), cls)


def commands(cli: str) -> dict[str, str]:
    """The experiments of the CLI *cli* (``maze``, ``lagr``): command name -> experiment."""
    return {e.name: name for name, e in EXPERIMENTS.items() if e.cli == cli}
