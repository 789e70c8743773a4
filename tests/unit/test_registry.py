"""The experiment registry: each entry is what its command, ``config show/keys`` and a sweep
use, and a new entry alone makes a command."""

from __future__ import annotations

from pathlib import Path
from typing import get_args

import click
import pytest
from click.testing import CliRunner
from engine_toy import toy_unit

from cli.common import OneLineGroup, add_registered
from experiments.config import StrictModel, config_hash
from experiments.engine import Unit, concat_tables, run_units, write_csv_atomic
from experiments.engine.experiment import Experiment, Measure
from experiments.registry import (
    EXPERIMENTS,
    SWEEPABLE,
    Entry,
    commands,
    config_model,
    experiment,
)


def test_each_entry_is_its_command() -> None:
    """Every registered experiment is a command of its CLI with the entry's help and
    defaults, ``config show/keys`` offers it, and the entry's config model is the one its
    declaration loads with."""
    from cli.lagr import main as lagr
    from cli.maze import main as maze

    clis = {"maze": maze, "lagr": lagr}
    assert {e.cli for e in EXPERIMENTS.values()} == set(clis)
    for name, entry in EXPERIMENTS.items():
        command = clis[entry.cli].commands[entry.name]
        assert command.help == entry.help
        defaults = {p.name: p.default for p in command.params}
        assert defaults["config"] == entry.default_config
        assert Path(entry.default_config).is_file() or \
            (Path(__file__).parents[2] / entry.default_config).is_file()
        assert f"[default: {entry.default_out}]" in (
            next(p for p in command.params if p.name == "out").help or "")
        assert config_model(name) is experiment(name).config, name
    for cli, group in clis.items():
        show = group.commands["config"].commands["show"]
        choices = next(p for p in show.params if p.name == "command").type.choices
        assert list(choices)[:len(commands(cli))] == list(commands(cli))


def test_sweepable_experiments_are_the_sweeps() -> None:
    """A sweep config names exactly the experiments that declare a sweep part."""
    from experiments.sweep import SweepConfig

    assert [n for n in EXPERIMENTS if experiment(n).sweepable] == sorted(
        SWEEPABLE, key=list(EXPERIMENTS).index)
    assert get_args(SweepConfig.model_fields["experiment"].annotation) == SWEEPABLE


def test_half_a_sweep_part_is_refused() -> None:
    with pytest.raises(ValueError, match="sweep part needs"):
        Experiment(StrictModel, lambda *a, **k: Path(), table="runs")
    with pytest.raises(ValueError, match="sweep part needs"):
        Experiment(StrictModel, lambda *a, **k: Path(), units=lambda *a: [],
                   run_unit=toy_unit, table="summary")  # no measures
    assert Experiment(StrictModel, lambda *a, **k: Path(), units=lambda *a: [],
                      run_unit=toy_unit, table="summary",
                      measures=(Measure("mean_x", "x"),)).sweepable


class ToyConfig(StrictModel):
    seed: int = 0
    n_units: int = 3


def _toy_run(cfg: ToyConfig, resolved: dict, out: Path, *, config_file: Path, scale: str,
             engine: dict, manifest_extra: dict) -> Path:
    units = [Unit(("game", i), {"i": i}) for i in range(cfg.n_units)]
    results = run_units(units, toy_unit, out, seed=cfg.seed, config_hash=config_hash(resolved),
                        label="toy", manifest_extra=manifest_extra, **engine)
    write_csv_atomic(out / "summary.csv", concat_tables(results, "summary"))
    return out


def test_a_new_entry_makes_a_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Adding an experiment is its entry: the CLI gains the command, with the common options,
    the entry's defaults, and its run's closing line."""
    config = tmp_path / "toy.yaml"
    config.write_text("seed: 3\nscales: {smoke: {n_units: 2}}\n")
    entry = Entry("toy run", f"{__name__}:ToyConfig", str(config), str(tmp_path / "default"),
                  "Run the toy.", "{summary.csv}", lambda: Experiment(ToyConfig, _toy_run))
    monkeypatch.setitem(EXPERIMENTS, "toy-run", entry)

    @click.group(cls=OneLineGroup)
    def toy() -> None:
        """Toy."""

    add_registered(toy, "toy")
    assert list(toy.commands) == ["run"] and toy.commands["run"].help == "Run the toy."
    out = tmp_path / "out"
    res = CliRunner().invoke(toy, ["run", "--scale", "smoke", "--out", str(out),
                                   "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0] == f"wrote {out}/{{summary.csv}}"
    assert len((out / "summary.csv").read_text().splitlines()) == 1 + 2  # the smoke preset
    bad = CliRunner().invoke(toy, ["run", "--set", "n_unit=2", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "n_unit" in bad.stderr and not (tmp_path / "b").exists()


def test_config_keys_of_every_experiment() -> None:
    """``config keys`` lists every registered experiment's keys (lagr eval's variants default
    to models, which once made it fail)."""
    from cli.lagr import main as lagr
    from cli.maze import main as maze

    for entry in EXPERIMENTS.values():
        group = {"maze": maze, "lagr": lagr}[entry.cli]
        res = CliRunner().invoke(group, ["config", "keys", entry.name])
        assert res.exit_code == 0, (entry.command, res.output)
        assert res.stdout.splitlines()[0].startswith("seed ")
    res = CliRunner().invoke(lagr, ["config", "keys", "eval", "variants"])
    assert '"paper"' in res.stdout.splitlines()[0]
