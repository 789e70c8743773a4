"""``maze``: the marble-maze experiments of paper A (Bentivegna, Atkeson & Cheng)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from cli.common import (
    CliError,
    OneLineCommand,
    OneLineGroup,
    RunOptions,
    add_registered,
    check_out_place,
    config_group,
    experiment_command,
    refuse_grid_conflicts,
    registered_configs,
    resolve_config_path,
    run_failed,
)


@click.group(cls=OneLineGroup)
@click.version_option(package_name="lfo-lab", message="%(prog)s (lfo-lab) %(version)s")
def main() -> None:
    """Marble-maze experiments: learning from observation and practice with primitives."""


def _compile_notice() -> None:
    """Before a run: say that the first one after a change compiles (to a person only)."""
    from common.jit_cache import is_cold

    if is_cold() and sys.stderr.isatty():  # chatter for a person; logs and tests stay clean
        click.echo("compiling the simulator and learner kernels: the first run after install "
                   "or a code change, about a minute on 2 cores", err=True)


@main.command("record", cls=OneLineCommand,
              help="A person plays: the mouse tilts the board, and the games kept become a "
                   "teacher database (any command's demos_dir). Needs the record extra.")
@click.option("--config", default="configs/maze/record.yaml", show_default=True, metavar="PATH",
              help="YAML config (relative to CWD, then repo root).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a config value (dotted key; YAML value). Repeatable.")
@click.option("--out", default="results/maze-record/", show_default=True, metavar="DIR",
              type=click.Path(file_okay=False, path_type=Path), help="The database's folder.")
@click.option("--append", is_flag=True, help="Add the games to the database already in --out.")
@click.option("--debug", is_flag=True, help="Also print the full traceback of a failure.")
def record(config: str, overrides: tuple[str, ...], out: Path, append: bool,
           debug: bool) -> None:
    from experiments.config import ConfigError, load_config
    from experiments.engine import ERROR_LOG, RunRefused, write_text_atomic
    from experiments.maze.record import RecordConfig, run_record

    def write_log(text: str) -> Path | None:
        if not out.is_dir():
            return None
        write_text_atomic(out / ERROR_LOG, text)
        return out / ERROR_LOG

    check_out_place(out)
    config_file = resolve_config_path(config)
    try:
        cfg, _ = load_config(config_file, RecordConfig, overrides=overrides)
        click.echo(run_record(cfg, out, config_file=config_file, append=append))
    except (ConfigError, RunRefused) as exc:
        raise CliError(str(exc)) from None
    except Exception as exc:
        raise run_failed(exc, debug, write_log=write_log) from None


@experiment_command(main, "sweep", "configs/maze/fig9.yaml",
                    help="Cartesian parameter sweeps over an experiment config (default: Fig 9, "
                         "the distance weights).",
                    default_out="results/maze-sweep/")
@click.option("--grid", "grids", multiple=True, metavar="KEY=V1,V2,...",
              help="Sweep KEY over the values (YAML each); several --grid make a cartesian "
                   "product and replace the sweep config's grids.")
@click.option("--shard", default=None, metavar="K/N",
              help="Run only the K-th of N deterministic slices of the units (CI matrix jobs); "
                   "a later run without --shard aggregates.")
def sweep(opts: RunOptions, grids: tuple[str, ...], shard: str | None) -> None:
    from experiments.sweep import load_sweep, parse_grid, parse_shard, run_sweep

    grid = parse_grid(grids) if grids else None
    shard_kn = parse_shard(shard) if shard else None
    sweep_cfg, base = load_sweep(opts.config, grid, scale=opts.scale)
    refuse_grid_conflicts(opts.all_overrides, sweep_cfg.grids, from_grid=grid is not None)
    # The manifest's "config" is the base config as resolved, which run_sweep fills in.
    click.echo(run_sweep(sweep_cfg, base, opts.out, config_file=opts.config, scale=opts.scale,
                         overrides=opts.all_overrides, engine=opts.engine_kwargs(),
                         manifest_extra=opts.manifest_extra({}), from_grid=grid is not None,
                         shard=shard_kn))


@main.command("export-minari", cls=OneLineCommand,
              help="Export a teacher database as a Minari dataset (one episode per game; "
                   "needs the minari extra).")
@click.option("--demos", default="results/maze-demos/", show_default=True, metavar="DIR",
              type=click.Path(file_okay=False, path_type=Path),
              help="The teacher database (maze demos' or maze record's --out).")
@click.option("--dataset-id", default="lfo-lab/maze-{board}/teacher-v0", show_default=True,
              metavar="ID", help="Minari id; {board} is the board's name.")
@click.option("--root", default=None, metavar="DIR", type=click.Path(path_type=Path),
              help="Minari's datasets folder [default: $MINARI_DATASETS_PATH, else "
                   "~/.minari/datasets].")
@click.option("--force", is_flag=True, help="Replace a dataset with that id.")
@click.option("--debug", is_flag=True, help="Also print the full traceback of a failure.")
def export_minari(demos: Path, dataset_id: str, root: Path | None, force: bool,
                  debug: bool) -> None:
    from experiments.config import ConfigError
    from experiments.maze.minari_export import export_teacher

    try:
        name, path, episodes, steps = export_teacher(demos, dataset_id, root=root, force=force)
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    except Exception as exc:
        raise run_failed(exc, debug) from None
    where = f" with MINARI_DATASETS_PATH={root}" if root is not None else ""
    click.echo(f"wrote {path} ({episodes} episodes, {steps} steps): "
               f"minari.load_dataset({name!r}){where}")


# demos, observe, practice, direct-q: the registry's maze experiments, none with options of its own
add_registered(main, "maze", before_run=_compile_notice)
main.add_command(config_group(main, {**registered_configs("maze"),
                                     "record": "experiments.maze.record:RecordConfig",
                                     "sweep": "experiments.sweep:SweepConfig"}))
