"""The diagnostics' config loading: the experiments' YAML configs with ``--set`` overrides; bad
input is one line on stderr and exit status 2, as in the CLI."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TypeVar

import click
import pydantic

from experiments.config import ConfigError, load_config
from experiments.paths import resolve_path

M = TypeVar("M", bound=pydantic.BaseModel)


def set_option(f):
    """``--set KEY=VALUE`` (repeatable), as the CLI's."""
    return click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                        help="Override a config value (dotted key; YAML value).")(f)


def load(path: str | Path, model: type[M], scale: str, overrides: list[str]) -> tuple[M, dict]:
    """``load_config`` of *path* (relative to the CWD, then the repository), or exit 2."""
    try:
        return load_config(resolve_path(path), model, scale=scale, overrides=overrides)
    except ConfigError as exc:
        fail(str(exc))


def fail(message: str):
    """One line, exit 2 (bad input)."""
    click.echo(f"error: {message}", err=True)
    sys.exit(2)
