"""The options and error handling every experiment command shares.

Usage::

    @experiment_command(main, "demos", "configs/maze/demos.yaml", help="Record demos.")
    @click.option("--plot/--no-plot", default=True)   # command-specific options go below
    def demos(opts: RunOptions, plot: bool) -> None:
        cfg, resolved = opts.load(DemosConfig)
        ...
        run_units(units, fn, opts.out, seed=cfg.seed, config_hash=config_hash(resolved),
                  manifest_extra=opts.manifest_extra(resolved), **opts.engine_kwargs())

A :class:`~experiments.config.ConfigError` raised by the command prints ``error: <line>``
and exits with status 2, no traceback. Nothing is created under ``--out`` by this module.
"""

from __future__ import annotations

import functools
import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, TypeVar

import click
import pydantic

from experiments.config import SCALES, ConfigError, Override, load_config
from experiments.paths import resolve_path

M = TypeVar("M", bound=pydantic.BaseModel)
_OPTION_NAMES = ("config", "scale", "overrides", "seed", "out", "workers", "scheduler", "force")


class CliError(click.ClickException):
    """A user error: prints ``error: <message>`` to stderr and exits with status 2."""

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))

    def show(self, file: IO[Any] | None = None) -> None:
        click.echo(f"error: {self.format_message()}", err=True, file=file)


def fail(msg: str) -> None:
    """Abort the command as a user error (``error: msg``, exit status 2)."""
    raise CliError(msg)


def resolve_config_path(value: str | Path) -> Path:
    """*value* relative to the CWD if it exists there, else relative to the repository root."""
    return resolve_path(value)


@dataclass(frozen=True)
class RunOptions:
    """The common options of an experiment command."""

    command: str
    config: Path
    scale: str
    overrides: tuple[str, ...]
    seed: int | None
    out: Path
    workers: int | None
    scheduler: str | None
    force: bool

    @property
    def all_overrides(self) -> tuple[str, ...]:
        """``--set`` values, then ``--seed`` as ``seed=<n>`` (so it wins; a bad one blames
        ``--seed``)."""
        seed = (Override(f"seed={self.seed}", "--seed"),) if self.seed is not None else ()
        return self.overrides + seed

    def load(self, model: type[M]) -> tuple[M, dict]:
        """Load and validate the config with *model* (raises ConfigError)."""
        return load_config(self.config, model, scale=self.scale, overrides=self.all_overrides)

    def engine_kwargs(self) -> dict[str, Any]:
        """``workers``, ``scheduler`` and ``force`` for :func:`experiments.engine.run_units`."""
        return {"workers": self.workers, "scheduler": self.scheduler, "force": self.force}

    def manifest_extra(self, resolved: dict) -> dict[str, Any]:
        """What the manifest records about this invocation."""
        return {"config": resolved, "config_path": str(self.config), "scale": self.scale,
                "command": self.command}


def _command_line() -> str:
    return shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])


def experiment_options(default_config: str, default_out: str | None = None
                       ) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Add the common options to a function taking ``(opts: RunOptions, **own_options)``.

    Apply it below ``@click.command()``. *default_out* defaults to ``results/<command>/``.
    """

    def decorator(func: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(func)  # also carries over func's own @click.option params
        def callback(**kwargs: Any) -> Any:
            ctx = click.get_current_context()
            common = {name: kwargs.pop(name) for name in _OPTION_NAMES}
            out = common["out"]
            if out is None:
                out = default_out or f"results/{ctx.info_name}/"
            opts = RunOptions(
                command=_command_line(),
                config=resolve_config_path(common["config"]),
                scale=common["scale"],
                overrides=tuple(common["overrides"]),
                seed=common["seed"],
                out=Path(out),
                workers=common["workers"],
                scheduler=common["scheduler"],
                force=common["force"],
            )
            try:
                return func(opts, **kwargs)
            except ConfigError as exc:
                raise CliError(str(exc)) from None

        # A copy, so adding our options does not mutate func's own parameter list.
        callback.__click_params__ = list(getattr(func, "__click_params__", []))  # type: ignore

        options = [
            click.option("--config", "config", default=default_config, show_default=True,
                         metavar="PATH", help="YAML config (relative to CWD, then repo root)."),
            click.option("--scale", type=click.Choice(SCALES), default="quick",
                         show_default=True, help="Size preset from the config's scales:."),
            click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                         help="Override a config value (dotted key; YAML value). Repeatable."),
            click.option("--seed", type=int, default=None,
                         help="Override the config's seed."),
            click.option("--out", type=click.Path(file_okay=False, path_type=str),
                         default=None, metavar="DIR",
                         help=f"Output folder [default: {default_out or 'results/<command>/'}]"),
            click.option("--workers", type=click.IntRange(min=1), default=None, metavar="N",
                         help="Worker processes [default: all cores]; 1 = in-process."),
            click.option("--scheduler", default=None, metavar="ADDRESS",
                         help="dask scheduler address, e.g. tcp://127.0.0.1:8786."),
            click.option("--force", is_flag=True, help="Recompute units already done."),
        ]
        for option in reversed(options):
            callback = option(callback)
        return callback

    return decorator


def experiment_command(group: click.Group, name: str, default_config: str, help: str,
                       default_out: str | None = None
                       ) -> Callable[[Callable[..., Any]], click.Command]:
    """Register an experiment command *name* on *group* with the common options.

    *default_out* defaults to ``results/<name>/``.
    """

    def decorator(func: Callable[..., Any]) -> click.Command:
        wrapped = experiment_options(default_config, default_out or f"results/{name}/")(func)
        return group.command(name, help=help)(wrapped)

    return decorator
