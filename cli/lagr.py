"""``lagr``: LAGR robot learning-by-example experiments (paper B, Roberts, Pippin & Balch)."""

from __future__ import annotations

import click

from cli.common import (
    OneLineGroup,
    RunOptions,
    add_registered,
    config_group,
    fail,
    registered_command,
    registered_configs,
    run_failed,
    run_registered,
)


@click.group(cls=OneLineGroup, help="LAGR robot learning-by-example experiments.")
@click.version_option(package_name="lfo-lab", message="%(prog)s (lfo-lab) %(version)s")
def main() -> None:
    """LAGR robot learning-by-example experiments."""


@registered_command(main, "lagr-train")
@click.option("--behaviour", "behaviours", multiple=True, default=("all",), show_default=True,
              metavar="NAME", help="slalom, stealth, path, obstacles, general or all. Repeatable.")
def train(opts: RunOptions, behaviours: tuple[str, ...]) -> None:
    from experiments.lagr.train_config import check_behaviours

    try:
        names = check_behaviours(list(behaviours))
    except ValueError as exc:
        fail(f"--behaviour: {exc}")
    run_registered(opts, "lagr-train", options=lambda _cfg: {"behaviours": names})


@registered_command(main, "lagr-eval")
@click.option("--models", default="results/lagr-train", show_default=True, metavar="DIR",
              help="Folder with lagr train's model_<behaviour>.npz files (scorecards).")
@click.option("--behaviour", "behaviours", multiple=True, default=None, metavar="NAME",
              help="Scorecard behaviours (slalom, stealth, path, general) [default: config].")
@click.option("--no-scorecards", is_flag=True, help="Skip the scorecards (no models needed).")
def eval_(opts: RunOptions, models: str, behaviours: tuple[str, ...],
          no_scorecards: bool) -> None:
    from pathlib import Path

    from experiments.lagr.eval_config import SCORECARD_BEHAVIOURS, EvalConfig
    from experiments.lagr.model import ModelFileError

    def options(cfg: EvalConfig) -> dict:
        opts.refuse_inputs({f"--models ({models})": Path(models)})
        names = list(behaviours) or list(cfg.scorecards.behaviours)
        for i, name in enumerate(names):
            if name in names[:i]:
                fail(f"--behaviour: {name!r} given twice")
            if name not in SCORECARD_BEHAVIOURS:
                fail(f"--behaviour: unknown scorecard behaviour {name!r} (expected one of "
                     f"{', '.join(SCORECARD_BEHAVIOURS)})")
        return {"models": Path(models), "scorecards": [] if no_scorecards else names}

    try:
        run_registered(opts, "lagr-eval", options=options)
    except ModelFileError as exc:
        fail(f"{exc} (train it with: lagr train --behaviour NAME, or pass --models DIR)")


@main.command("inspect", help="Load a saved model file and summarise it (checks the file).")
@click.argument("model", type=click.Path(dir_okay=False, path_type=str))
@click.option("--debug", is_flag=True, help="Also print the full traceback of a failure.")
def inspect(model: str, debug: bool) -> None:
    from experiments.lagr.model import ModelFileError, load_model

    try:
        learner, meta, arrays = load_model(model)
        counts = [len(m) for m in learner.members_]
        summary = (f"{model}: behaviour {meta.get('behaviour')}, {len(arrays['v_m_s'])} "
                   f"instances ({meta.get('record_hz')} Hz), {len(arrays['ray_angles_rad'])} "
                   f"rays, {learner.n_components_} components, heading bins {counts}")
    except ModelFileError as exc:
        fail(str(exc))
    except Exception as exc:  # whatever the file checks missed: still one line, exit 1
        raise run_failed(exc, debug, context=model) from None
    click.echo(summary)


@main.command("export-minari", help="Export lagr train's demonstrations as Minari datasets "
                                     "(one per behaviour; needs the minari extra).")
@click.option("--models", default="results/lagr-train", show_default=True, metavar="DIR",
              help="lagr train's --out (model_<behaviour>.npz, <behaviour>/instances.csv).")
@click.option("--behaviour", "behaviours", multiple=True, metavar="NAME",
              help="Behaviours to export. Repeatable [default: every model file in --models].")
@click.option("--dataset-id", default="lfo-lab/lagr-{behaviour}/trainer-v0", show_default=True,
              metavar="ID", help="Minari id; {behaviour} is the behaviour's name.")
@click.option("--root", default=None, metavar="DIR",
              help="Minari's datasets folder [default: $MINARI_DATASETS_PATH, else "
                   "~/.minari/datasets].")
@click.option("--force", is_flag=True, help="Replace datasets with those ids.")
@click.option("--debug", is_flag=True, help="Also print the full traceback of a failure.")
def export_minari(models: str, behaviours: tuple[str, ...], dataset_id: str, root: str | None,
                  force: bool, debug: bool) -> None:
    from pathlib import Path

    from experiments.config import ConfigError
    from experiments.lagr.minari_export import export_behaviour
    from sim.lagr.world import BEHAVIOURS

    folder = Path(models)
    names = list(behaviours) or [b for b in BEHAVIOURS if (folder / f"model_{b}.npz").exists()]
    if not names:
        fail(f"--models {folder}: no model_<behaviour>.npz (train with: lagr train --out "
             f"{folder})")
    for name in names:
        if name not in BEHAVIOURS:
            fail(f"--behaviour: unknown behaviour {name!r} (expected one of "
                 f"{', '.join(BEHAVIOURS)})")
    if len(names) > 1 and "{behaviour}" not in dataset_id:
        fail(f"--dataset-id {dataset_id}: several behaviours need {{behaviour}} in the id")
    from experiments.minari_io import check_dataset_id, default_root

    where = f" with MINARI_DATASETS_PATH={root}" if root is not None else ""
    for name in names:  # every id checked before anything is written
        try:
            check_dataset_id(dataset_id.replace("{behaviour}", name),
                             default_root() if root is None else Path(root), force)
        except ConfigError as exc:
            fail(str(exc))
    for name in names:
        try:
            ds, path, episodes, steps = export_behaviour(
                folder, name, dataset_id, root=None if root is None else Path(root), force=force)
        except ConfigError as exc:
            fail(str(exc))
        except Exception as exc:
            raise run_failed(exc, debug, context=name) from None
        click.echo(f"wrote {path} ({episodes} episodes, {steps} steps): "
                   f"minari.load_dataset({ds!r}){where}")


add_registered(main, "lagr")  # any registered lagr experiment without options of its own
main.add_command(config_group(main, registered_configs("lagr")))

if __name__ == "__main__":
    main()
