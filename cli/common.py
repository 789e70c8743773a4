"""The options and error handling every experiment command shares.

Usage::

    @experiment_command(main, "demos", "configs/maze/demos.yaml", help="Record demos.")
    @click.option("--plot/--no-plot", default=True)   # command-specific options go below
    def demos(opts: RunOptions, plot: bool) -> None:
        cfg, resolved = opts.load(DemosConfig)
        ...
        run_units(units, fn, opts.out, seed=cfg.seed, config_hash=config_hash(resolved),
                  manifest_extra=opts.manifest_extra(resolved), **opts.engine_kwargs())

Exit statuses: 0 done; 2 for anything the user can fix -- a click usage error, a
:class:`~experiments.config.ConfigError`, a :class:`~experiments.engine.RunRefused` (``--out``
unwritable or in use by another run, a malformed ``--scheduler``) -- printed as one
``error: <line>`` with nothing created or changed under ``--out``; 1 for a runtime failure (a
failed unit, an unreachable scheduler, any other exception): one ``error: <line>`` naming the
failed units, the full traceback in ``<out>/error.log`` (and on screen with ``--debug``).
The command runs inside :func:`~experiments.engine.run_session`, so ``--out`` stays locked
until the command has written its last file.
"""

from __future__ import annotations

import functools
import importlib
import math
import os
import shlex
import sys
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, TypeVar

import click
import pydantic

from experiments import figures
from experiments.config import DEFAULT_SCALE, SCALES, ConfigError, Override, load_config
from experiments.engine import (
    ERROR_LOG,
    EngineError,
    OutDirError,
    OutDirInUse,
    RunRefused,
    SchedulerAddressError,
    UnitFailed,
    run_session,
    write_text_atomic,
)
from experiments.engine.runner import CONNECT_TIMEOUT_S, WORKER_RESTARTS, WORKER_WAIT_S
from experiments.engine.session import RunSession
from experiments.engine.workers import check_scheduler_address
from experiments.paths import REPO_ROOT, resolve_path

M = TypeVar("M", bound=pydantic.BaseModel)
MAX_WAIT_S = 86_400.0  # a day: longer waits for a scheduler are typos
_OPTION_NAMES = ("config", "scale", "overrides", "seed", "out", "workers", "scheduler", "force",
                 "debug", "connect_timeout", "worker_wait", "worker_restarts", "formats")


class CliError(click.ClickException):
    """A user error: prints ``error: <message>`` to stderr and exits with status 2."""

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))

    def show(self, file: IO[Any] | None = None) -> None:
        click.echo(f"error: {self.format_message()}", err=True, file=file)


class RunFailed(CliError):
    """A runtime failure: prints ``error: <message>`` to stderr and exits with status 1."""

    exit_code = 1


class OneLineUsageError(click.UsageError):
    """A click usage error shown as one ``error:`` line instead of click's usage block."""

    def __init__(self, message: str, ctx: click.Context | None = None,
                 command_path: str | None = None) -> None:
        super().__init__(message, ctx)
        self.command_path = ctx.command_path if ctx is not None else command_path

    def show(self, file: IO[Any] | None = None) -> None:
        hint = f" (see: {self.command_path} --help)" if self.command_path else ""
        click.echo(f"error: {' '.join(self.format_message().split())}{hint}", err=True,
                   file=file)


def _one_line_usage(exc: click.UsageError, info_name: str | None = None,
                    parent: click.Context | None = None) -> click.UsageError:
    if isinstance(exc, OneLineUsageError | click.exceptions.NoArgsIsHelpError):
        return exc  # NoArgsIsHelpError prints the help, which is what a bare group wants
    # Some parser errors carry no context; name the command from what make_context knew.
    path = " ".join(p for p in (parent.command_path if parent else None, info_name) if p)
    return OneLineUsageError(exc.format_message(), ctx=exc.ctx, command_path=path or None)


class _OneLineUsage:
    """Mixin for click commands and groups: usage errors while parsing print one line."""

    def make_context(self, info_name: str | None, args: list[str],
                     parent: click.Context | None = None, **extra: Any) -> click.Context:
        try:
            return super().make_context(info_name, args, parent, **extra)  # type: ignore[misc]
        except click.UsageError as exc:
            raise _one_line_usage(exc, info_name, parent) from None


class OneLineCommand(_OneLineUsage, click.Command):
    """A command whose usage errors print one line (exit status 2)."""


class OneLineGroup(_OneLineUsage, click.Group):
    """A group whose usage errors, and its commands', print one line (exit status 2)."""

    command_class = OneLineCommand

    def resolve_command(self, ctx: click.Context, args: list[str]
                        ) -> tuple[str | None, click.Command | None, list[str]]:
        try:
            return super().resolve_command(ctx, args)
        except click.UsageError as exc:  # "No such command"
            raise _one_line_usage(exc) from None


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
    debug: bool = False
    connect_timeout_s: float = CONNECT_TIMEOUT_S
    worker_wait_s: float = WORKER_WAIT_S
    worker_restarts: int = WORKER_RESTARTS

    @property
    def all_overrides(self) -> tuple[str, ...]:
        """``--set`` values, then ``--seed`` as ``seed=<n>`` (so it wins; a bad one blames
        ``--seed``)."""
        seed = (Override(f"seed={self.seed}", "--seed"),) if self.seed is not None else ()
        return self.overrides + seed

    def load(self, model: type[M]) -> tuple[M, dict]:
        """Load and validate the config with *model* (raises ConfigError), and refuse an
        ``--out`` that is one of the folders the config reads (``demos_dir``, the board's,
        ...): the run would write over its own inputs."""
        cfg, resolved = load_config(self.config, model, scale=self.scale,
                                    overrides=self.all_overrides)
        self.refuse_inputs(config_inputs(resolved, self.config))
        return cfg, resolved

    def refuse_inputs(self, inputs: Mapping[str, str | Path]) -> None:
        """``fail`` if ``--out`` is one of *inputs* (label -> folder), before anything runs."""
        out = os.path.realpath(self.out)
        for label, folder in inputs.items():
            if out == os.path.realpath(folder):
                fail(f"--out {self.out}: is {label}, an input of this run (writing there would "
                     "overwrite it); use another --out")

    def engine_kwargs(self) -> dict[str, Any]:
        """The executor options for :func:`experiments.engine.run_units` (pass as ``**``)."""
        return {"workers": self.workers, "scheduler": self.scheduler, "force": self.force,
                "connect_timeout_s": self.connect_timeout_s, "worker_wait_s": self.worker_wait_s,
                "worker_restarts": self.worker_restarts}

    def manifest_extra(self, resolved: dict) -> dict[str, Any]:
        """What the manifest records about this invocation."""
        return {"config": resolved, "config_path": str(self.config), "scale": self.scale,
                "command": self.command}


def _command_line() -> str:
    return shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])


# Config keys that name inputs: a folder, or a file (whose folder is then an input folder).
INPUT_KEYS = {"demos_dir": False, "board": True, "worlds": True, "base": True,
              "practice_curves": True}


def config_inputs(resolved: Mapping[str, Any], config_file: Path) -> dict[str, Path]:
    """The folders a resolved config reads from, by the key that names them."""
    found = {f"the folder of --config {config_file}": Path(config_file).parent}
    for key, is_file in INPUT_KEYS.items():
        value = resolved.get(key)
        if isinstance(value, str) and value:
            path = resolve_path(value)
            label = f"the folder of {key} ({value})" if is_file else f"{key} ({value})"
            found[label] = path.parent if is_file else path
    return found


def check_out_place(out: Path) -> None:
    """Refuse an ``--out`` that is no place for results: the current folder (``--out ''``
    or ``.``), the repository itself, or anything inside ``configs/``."""
    real = Path(os.path.realpath(out))
    if not str(out).strip() or real == Path(os.getcwd()).resolve():
        fail(f"--out {str(out)!r}: is the current folder; name a folder for the results")
    if real == REPO_ROOT:
        fail(f"--out {out}: is the repository itself; results go under results/")
    configs = REPO_ROOT / "configs"
    if real == configs or configs in real.parents:
        fail(f"--out {out}: is inside configs/ (the project's configs and boards); results go "
             "under results/")


def _finite_seconds(ctx: click.Context, param: click.Parameter, value: float) -> float:
    # click's FloatRange lets nan through (every comparison with nan is false).
    if not math.isfinite(value):
        raise click.BadParameter(f"{value} is not a finite number of seconds", ctx=ctx,
                                 param=param)
    return value


def _check_scheduler(ctx: click.Context, param: click.Parameter, value: str | None
                     ) -> str | None:
    # Checked while parsing, so a malformed address is refused before anything runs.
    if value is not None:
        try:
            check_scheduler_address(value)
        except SchedulerAddressError as exc:
            raise click.BadParameter(str(exc), ctx=ctx, param=param) from None
        if value.strip().startswith("inproc://"):
            # Only a scheduler inside this very process answers there (a test's in-process
            # cluster); any other is refused now, not after a timeout and a client's traceback.
            inproc = sys.modules.get("distributed.comm.inproc")
            listening = getattr(getattr(inproc, "global_manager", None), "listeners", {})
            if value.strip().removeprefix("inproc://") not in listening:
                raise click.BadParameter(f"{value!r}: no scheduler in this process listens "
                                         "there; give the cluster's tcp://HOST:PORT", ctx=ctx,
                                         param=param)
    return value


def _check_formats(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    try:
        return figures.parse_formats(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def _user_error(exc: Exception, opts: RunOptions) -> CliError:
    if isinstance(exc, OutDirError | OutDirInUse) and exc.path == opts.out:
        return CliError(f"--out {opts.out}: {exc.reason}")
    return CliError(str(exc))


def run_failed(exc: Exception, debug: bool, *, text: str | None = None,
               context: str | None = None,
               write_log: Callable[[str], Path | None] | None = None) -> RunFailed:
    """A runtime failure on screen: the traceback under ``--debug``, and one line to raise.

    With *debug*, echoes *text* (default: *exc*'s traceback) to stderr. The line is *exc*'s
    message (``Type: message`` unless it is the engine's own), after ``<context>: `` if given,
    and says where the traceback is: in the file ``write_log(text)`` returns (None: it could
    not write one), else rerun with --debug.
    """
    if text is None:
        text = "".join(traceback.format_exception(exc))
    if debug:
        click.echo(text, err=True, nl=False)
    if isinstance(exc, UnitFailed | EngineError):
        line = str(exc)
    else:
        line = f"{type(exc).__name__}: {exc}"
    if context is not None:
        line = f"{context}: {line}"
    log = write_log(text) if write_log is not None else None
    if log is not None:
        return RunFailed(f"{line} (traceback in {log})")
    # An EngineError's message is the whole story; for anything else, say where the rest is.
    plain = debug or isinstance(exc, EngineError)
    return RunFailed(line if plain else f"{line} (rerun with --debug for the traceback)")


def _runtime_failure(exc: Exception, opts: RunOptions, session: RunSession) -> RunFailed:
    """One line for the screen; the whole story in ``<out>/error.log`` (and with --debug)."""
    text = "".join(traceback.format_exception(exc))
    if isinstance(exc, UnitFailed):
        for name, tb in exc.tracebacks.items():
            text += f"\n--- unit {name} ---\n{tb}"

    def write_log(text: str) -> Path | None:
        # Only into a folder this run holds: never into one another run is using.
        log = opts.out / ERROR_LOG
        try:
            if not session.try_lock(opts.out):
                return None
            write_text_atomic(log, text)
        except OSError:
            return None
        return log

    return run_failed(exc, opts.debug, text=text, write_log=write_log)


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
            # Figures are drawn in this process; the setting is read where they are saved.
            os.environ[figures.ENV] = ",".join(common["formats"])
            out = common["out"]
            if out is None:
                out = default_out or f"results/{ctx.info_name}/"
            check_out_place(Path(out))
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
                debug=common["debug"],
                connect_timeout_s=common["connect_timeout"],
                worker_wait_s=common["worker_wait"],
                worker_restarts=common["worker_restarts"],
            )
            try:
                return _in_session(func, opts, kwargs)
            except KeyboardInterrupt:
                # The session has recorded the interruption; finished units stay in --out.
                click.echo(f"interrupted: finished units are kept in {opts.out}; run the same "
                           "command again to resume" if opts.out.exists() else
                           "interrupted before anything was written", err=True)
                raise click.exceptions.Exit(1) from None

        def _in_session(func: Callable[..., Any], opts: RunOptions,
                        kwargs: dict[str, Any]) -> Any:
            done: click.exceptions.Exit | None = None
            # The session keeps --out locked until the command has written its last file.
            with run_session(opts.out) as session:
                try:
                    return func(opts, **kwargs)
                except click.exceptions.Exit as exc:  # ctx.exit(): not a failure if 0
                    if exc.exit_code != 0:
                        raise
                    done = exc
                except (click.ClickException, click.Abort):
                    raise
                except (ConfigError, RunRefused) as exc:
                    raise _user_error(exc, opts) from None
                except Exception as exc:
                    raise _runtime_failure(exc, opts, session) from None
            assert done is not None  # the body returned or raised otherwise
            raise done  # the session has marked the run complete

        # A copy, so adding our options does not mutate func's own parameter list.
        callback.__click_params__ = list(getattr(func, "__click_params__", []))  # type: ignore

        options = [
            click.option("--config", "config", default=default_config, show_default=True,
                         metavar="PATH", help="YAML config (relative to CWD, then repo root)."),
            click.option("--scale", type=click.Choice(SCALES), default=DEFAULT_SCALE,
                         show_default=True, help="Size preset from the config's scales:."),
            click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                         help="Override a config value (dotted key; YAML value). Repeatable."),
            click.option("--seed", type=int, default=None,
                         help="Override the config's seed."),
            click.option("--out", type=click.Path(file_okay=False, path_type=str),
                         default=None, metavar="DIR",
                         help=f"Output folder [default: {default_out or 'results/<command>/'}]"),
            click.option("--workers", type=click.IntRange(min=1, max=1024), default=None,
                         metavar="N",
                         help="Worker processes [default: all cores]; 1 = in-process."),
            click.option("--scheduler", default=None, metavar="ADDRESS",
                         callback=_check_scheduler,
                         help="dask scheduler address, e.g. tcp://127.0.0.1:8786."),
            click.option("--connect-timeout", "connect_timeout", default=CONNECT_TIMEOUT_S,
                         type=click.FloatRange(min=0, min_open=True, max=MAX_WAIT_S),
                         callback=_finite_seconds, metavar="SECONDS", show_default=True,
                         help="Give up connecting to --scheduler after this."),
            click.option("--worker-wait", "worker_wait", default=WORKER_WAIT_S,
                         type=click.FloatRange(min=0, min_open=True, max=MAX_WAIT_S),
                         callback=_finite_seconds, metavar="SECONDS", show_default=True,
                         help="Fail if --scheduler has had no workers for this long."),
            click.option("--worker-restarts", "worker_restarts", default=WORKER_RESTARTS,
                         type=click.IntRange(min=0, max=1000), metavar="N", show_default=True,
                         help="Times a dead worker process is replaced before the run fails."),
            click.option("--force", is_flag=True, help="Recompute units already done."),
            click.option("--debug", is_flag=True,
                         help="Also print the full traceback of a failure on screen."),
            click.option("--format", "formats", default="png", show_default=True,
                         metavar="LIST", callback=_check_formats,
                         help="Figure formats, comma-separated (png, svg, pdf); a PNG is "
                              "always written."),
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
        return group.command(name, help=help, cls=OneLineCommand)(wrapped)

    return decorator


# --------------------------------------------------------------------------- registered experiments
def registered_command(group: click.Group, name: str
                       ) -> Callable[[Callable[..., Any]], click.Command]:
    """:func:`experiment_command` for the experiment *name* of :mod:`experiments.registry`:
    its command name, help, default config and ``--out``. For a command with options of its
    own; the body calls :func:`run_registered`."""
    from experiments.registry import EXPERIMENTS

    entry = EXPERIMENTS[name]
    return experiment_command(group, entry.name, entry.default_config, help=entry.help,
                              default_out=entry.default_out)


def run_registered(opts: RunOptions, name: str, *,
                   options: Callable[[Any], Mapping[str, Any]] | None = None,
                   before_run: Callable[[], None] | None = None) -> None:
    """Run the experiment *name*: load and validate its config, then ``options(cfg)`` (the
    command's own options, checked against the config, as keywords of its run), then
    *before_run*; run it; say what it wrote and the run's claims."""
    from experiments.claims import closing_lines
    from experiments.registry import EXPERIMENTS, experiment

    exp = experiment(name)
    cfg, resolved = opts.load(exp.config)
    own = options(cfg) if options is not None else {}
    if before_run is not None:
        before_run()
    out = exp.run(cfg, resolved, opts.out, config_file=opts.config, scale=opts.scale,
                  engine=opts.engine_kwargs(), manifest_extra=opts.manifest_extra(resolved),
                  **own)
    click.echo(f"wrote {out}/{EXPERIMENTS[name].wrote}")
    for line in closing_lines(out):
        click.echo(line)


def add_registered(group: click.Group, cli: str,
                   before_run: Callable[[], None] | None = None) -> None:
    """A command on *group* for each registered experiment of *cli* that it lacks (those with
    no options of their own): adding an experiment to the registry adds its command."""
    from experiments.registry import commands

    def command_for(name: str) -> Callable[[RunOptions], None]:
        def command(opts: RunOptions) -> None:
            run_registered(opts, name, before_run=before_run)
        return command

    for command, name in commands(cli).items():
        if command not in group.commands:
            registered_command(group, name)(command_for(name))


def registered_configs(cli: str) -> dict[str, str]:
    """Command name -> config model (``"module:Class"``) of *cli*'s registered experiments,
    for :func:`config_group`."""
    from experiments.registry import EXPERIMENTS, commands

    return {command: EXPERIMENTS[name].config for command, name in commands(cli).items()}


# --------------------------------------------------------------------------- config show/keys
def _option_default(command: click.Command, name: str) -> Any:
    return next(p.default for p in command.params if p.name == name)


def config_group(experiments: click.Group, models: Mapping[str, str]) -> click.Group:
    """``config show|keys COMMAND``: the resolved config of an experiment command, or every key
    of its schema with type, default and bounds. *models* maps each command of *experiments*
    to its config model (``"module:Class"``, imported when used); the default config is the
    command's own ``--config`` default."""
    names = list(models)

    def model_of(command: str) -> type[pydantic.BaseModel]:
        module, _, cls = models[command].partition(":")
        return getattr(importlib.import_module(module), cls)

    @click.group("config", cls=OneLineGroup,
                 help="Show a command's resolved config, or list every key it takes.")
    def group() -> None:
        """Config inspection."""

    @group.command("show", cls=OneLineCommand,
                   help="Print COMMAND's config as the run would use it (--scale, --set and "
                        "--seed applied, every default filled in), as YAML.")
    @click.argument("command", type=click.Choice(names))
    @click.option("--config", "config", default=None, metavar="PATH",
                  help="YAML config [default: the command's].")
    @click.option("--scale", type=click.Choice(SCALES), default=DEFAULT_SCALE, show_default=True)
    @click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE")
    @click.option("--seed", type=int, default=None)
    def show(command: str, config: str | None, scale: str, overrides: tuple[str, ...],
             seed: int | None) -> None:
        import yaml

        path = resolve_config_path(config or _option_default(experiments.commands[command],
                                                             "config"))
        over = tuple(overrides) + ((Override(f"seed={seed}", "--seed"),) if seed is not None
                                   else ())
        try:
            _, resolved = load_config(path, model_of(command), scale=scale, overrides=over)
        except ConfigError as exc:
            raise CliError(str(exc)) from None
        prog = click.get_current_context().find_root().info_name
        click.echo(f"# {prog} {command}: {path}, scale {scale}")
        click.echo(yaml.safe_dump(resolved, sort_keys=False, default_flow_style=None,
                                  width=100).rstrip())

    @group.command("keys", cls=OneLineCommand,
                   help="List every key COMMAND's config takes (those starting with PREFIX): "
                        "type, default and bounds.")
    @click.argument("command", type=click.Choice(names))
    @click.argument("prefix", required=False, default="")
    def keys(command: str, prefix: str) -> None:
        import json

        from experiments.schema import describe

        rows = [r for r in describe(model_of(command)) if r["key"].startswith(prefix)]
        if not rows:
            raise CliError(f"{prefix}: no key of {command}'s config starts so")
        width = max(len(r["key"]) for r in rows)
        for r in rows:
            # a default may hold models (lagr eval's variants: name -> Variant)
            default = "" if r["type"].startswith("section") else json.dumps(
                r["default"], default=lambda m: m.model_dump(mode="json"))
            text = f"{r['key']:<{width}}  {r['type']}"
            if default:
                text += f"  default {default}"
            if r["bounds"]:
                text += f"  ({r['bounds']})"
            click.echo(text)

    return group


def refuse_grid_conflicts(overrides: Iterable[str], grids: list[dict[str, list[Any]]],
                          from_grid: bool) -> None:
    """``fail`` on options that contradict a sweep: a ``--set`` (or ``--seed``) of a key a
    grid sweeps (every point would run with the ``--set`` value, labelled with its own), and
    a ``--grid`` value given twice (two points with one label)."""
    swept = list(dict.fromkeys(k for g in grids for k in g))
    for text in overrides:
        key = text.partition("=")[0].strip()
        blame = getattr(text, "blame", None) or f"--set {key}"
        for g in swept:
            if key == g or key.startswith(g + ".") or g.startswith(key + "."):
                where = f"--grid {g}" if from_grid else f"the sweep config's grids ({g})"
                fail(f"{blame}: also swept by {where}; every point would run with this "
                     "value under its own label (drop one of them)")
    if from_grid:
        for g in grids:
            for key, values in g.items():
                for i, v in enumerate(values):
                    if v in values[:i]:
                        fail(f"--grid {key}: {v!r} given twice")
