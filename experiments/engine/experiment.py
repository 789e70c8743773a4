"""What an experiment declares so that code that runs experiments it does not know (the CLI, a
sweep, a bench) can run it: its config model, how a whole run goes, and, when a sweep can run
it, its units, how a unit runs and what a run's results hold (the per-run table, the columns
that group and replicate it, the measures in it).

The engine itself knows no experiment; ``experiments.registry`` names them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .runner import Unit

UnitFn = Callable[[dict, np.random.SeedSequence], dict[str, pd.DataFrame]]
# (cfg, resolved, out, *, config_file, scale, engine, manifest_extra, **options) -> out
RunFn = Callable[..., Path]


def _no_check(*_args: Any) -> None:
    return None


@dataclass(frozen=True)
class Measure:
    """A column of the per-run table a summary averages: ``mean time (s)``."""

    column: str
    name: str
    unit: str = ""

    def label(self, prefix: str) -> str:
        return f"{prefix} {self.name}" + (f" ({self.unit})" if self.unit else "")


@dataclass(frozen=True)
class Experiment:
    """One experiment, as the run engine's callers see it.

    - *config*: its config model (a ``StrictModel``);
    - *run* ``(cfg, resolved, out, *, config_file, scale, engine, manifest_extra, **options)``:
      the whole run (every unit, run or resumed, then its CSVs, figures and report in *out*;
      returns *out*); *options* are the command's own (``lagr train --behaviour``).

    The sweep part, all given or none (then the experiment is not :attr:`sweepable`: its
    results are not a table of runs a summary averages):

    - *units* ``(cfg, resolved, config_file) -> [Unit]``: the units of one config (their params
      carry *resolved*, so a worker rebuilds the config);
    - *run_unit* ``(params, seedseq) -> {table: DataFrame}``: one unit;
    - *table*: the per-run table of a unit's results that a sweep gathers; *groups*: its
      columns that name what was run (a method, a behaviour); *replicate*: the column whose
      values repeat a measurement (trials), averaged first; *measures*: what a summary reports;
    - *check_config* ``(config_file, cfg)``: per config, before anything runs (ConfigError);
    - *check_inputs* ``(config_file, cfgs, workers, scale)``: the files a group of configs
      reads (boards, databases, worlds), once, before anything runs (ConfigError).
    """

    config: type
    run: RunFn
    units: Callable[[Any, dict, Path], list[Unit]] | None = None
    run_unit: UnitFn | None = None
    table: str | None = None
    measures: tuple[Measure, ...] = ()
    groups: tuple[str, ...] = ()
    replicate: str | None = None
    check_config: Callable[[Path, Any], None] = _no_check
    check_inputs: Callable[[Path, list[Any], int | None, str | None], None] = field(
        default=_no_check)

    def __post_init__(self) -> None:
        # Half a sweep part would fail inside a sweep, after its points were validated.
        given = [self.units is not None, self.run_unit is not None, self.table is not None,
                 bool(self.measures)]
        if any(given) and not all(given):
            raise ValueError("an experiment's sweep part needs units, run_unit, table and "
                             "measures together")

    @property
    def sweepable(self) -> bool:
        """Whether a sweep can run it (it declares units and a per-run table)."""
        return self.units is not None
