"""``maze sweep``: parameter sweeps over an experiment's validated config (Fig 9 by default).

A sweep config names the experiment and its base config, overrides applied to every point, and
a list of grids: each grid is a cartesian product of ``key: [values]``, the sweep is their union
(Fig 9 varies one weight at a time, so it has three one-key grids). ``--grid KEY=V1,V2`` on the
command line replaces the grids with one cartesian grid. ``--config`` may also be an experiment
config itself (``configs/maze/practice.yaml``, ``configs/maze/observe.yaml``); then ``--grid``
is required.

Every point's units run in one engine call, keyed by the point, so the sweep resumes unit by
unit, runs on a local pool or Dask, and splits into ``--shard K/N`` slices for CI matrix jobs;
a run without ``--shard`` over a folder holding every shard's unit files only aggregates.
Points whose configs resolve the same (Fig 9's default weights, in each of its three grids)
run once and share the results.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from common.yaml_safe import YamlError, parse_yaml
from experiments.claims import write_claims
from experiments.config import (
    ConfigError,
    Override,
    config_hash,
    load_config,
    read_config_data,
)
from experiments.engine import Unit, run_units, write_csv_atomic, write_text_atomic
from experiments.maze.config import Grid, SweepConfig
from experiments.maze.sweep_report import (
    fig9_claims,
    fig9_frame,
    fig9_report,
    plot_fig9,
    teacher_mean,
)
from experiments.paths import resolve_path


# --- parsing ----------------------------------------------------------------------------------
def _split_values(text: str) -> list[str]:
    """Split on commas outside brackets, so list values like [1,2] survive."""
    out, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return [v.strip() for v in out]


def parse_grid(specs: tuple[str, ...] | list[str]) -> Grid:
    """``("a.b=1,2", "c=x,y")`` -> one cartesian grid ``[{"a.b": [1, 2], "c": ["x", "y"]}]``."""
    grid: dict[str, list[Any]] = {}
    for spec in specs:
        key, sep, values = spec.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise ConfigError(f"--grid {spec!r}: expected KEY=V1,V2,...")
        if key in grid:
            raise ConfigError(f"--grid {spec!r}: key {key} given twice")
        try:  # read as --set values are (YAML limits, 1e-3 a number)
            grid[key] = [parse_yaml(v)[0] for v in _split_values(values)]
        except YamlError as exc:
            raise ConfigError(f"--grid {spec!r}: bad value ({exc})") from None
        if any(v is None for v in grid[key]):
            raise ConfigError(f"--grid {spec!r}: empty value")
    return [grid]


def parse_shard(text: str) -> tuple[int, int]:
    """``"2/4"`` -> (2, 4): the second of four slices (1-based)."""
    k, sep, n = text.partition("/")
    try:
        k_i, n_i = int(k), int(n)
    except ValueError:
        k_i = n_i = 0
    if not sep or n_i < 1 or not 1 <= k_i <= n_i:
        raise ConfigError(f"--shard {text!r}: expected K/N with 1 <= K <= N")
    return k_i, n_i


def grid_points(grids: Grid) -> list[dict[str, Any]]:
    """Every point of the union of cartesian grids, in order, duplicates dropped."""
    points, seen = [], set()
    for grid in grids:
        keys = list(grid)
        for combo in itertools.product(*(grid[k] for k in keys)):
            point = dict(zip(keys, combo, strict=True))
            tag = yaml.safe_dump(point, sort_keys=True)
            if tag not in seen:
                seen.add(tag)
                points.append(point)
    return points


def _override(key: str, value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True).strip()
    return f"{key}={text.removesuffix('...').strip()}"


def _leaves(tree: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """Nested mappings as dotted keys, so ``set: {practice: {n_games: 10}}`` changes only
    practice.n_games and keeps the base config's other practice values."""
    out = []
    for k, v in tree.items():
        if isinstance(v, dict) and v:
            out += _leaves(v, f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", v))
    return out


def point_label(point: dict[str, Any]) -> str:
    """``{"a.b": 10}`` -> ``"a.b=10"`` (several keys joined by ``,``)."""
    return ",".join(f"{k}={v}" for k, v in point.items())


# --- experiments ------------------------------------------------------------------------------
def _experiment(name: str):
    """(config model, units(cfg, resolved), unit fn, results table, engine check(file, cfg))
    per experiment."""
    if name == "practice":
        from experiments.maze.config import PracticeConfig
        from experiments.maze.practice import check_engine, practice_units, run_unit

        return (PracticeConfig, lambda c, r: practice_units(c, r, curves=False), run_unit,
                "fig7", check_engine)
    from experiments.maze.config import ObserveConfig
    from experiments.maze.lfo import check_engine
    from experiments.maze.observe import run_unit

    def units(cfg, resolved):
        return [Unit(("n", n, "trial", t), {"config": resolved, "n_games": n, "trial": t})
                for n in cfg.n_observed for t in range(cfg.n_trials)]

    return ObserveConfig, units, run_unit, "fig7_observe", check_engine


def load_sweep(config_file: Path, grid: Grid | None, *, scale: str) -> tuple[SweepConfig, Path]:
    """The sweep config and its base config file, or a synthetic sweep when *config_file* is
    an experiment config (then *grid*, from --grid, is required)."""
    # Read as load_config reads it (a pipe, --config <(...), once; errors name the file).
    data = read_config_data(config_file)
    if isinstance(data, dict) and "experiment" in data:
        sweep, _ = load_config(config_file, SweepConfig, scale=scale)
        if grid is not None:
            sweep = sweep.model_copy(update={"grids": grid})
        return sweep, resolve_path(sweep.base)
    if grid is None:
        raise ConfigError(f"{config_file}: not a sweep config (no experiment key); give --grid")
    errors = {}
    for name in ("practice", "observe"):
        model = _experiment(name)[0]
        try:
            load_config(config_file, model, scale=scale)
        except ConfigError as exc:
            errors[name] = exc
            continue
        return SweepConfig(experiment=name, base=str(config_file), grids=grid), Path(config_file)
    # Neither loads: report what is wrong with it as the experiment it most looks like.
    if isinstance(data, dict) and ("fig5" in data or "methods" in data):
        raise errors["observe" if "fig5" in data else "practice"]
    raise ConfigError(f"{config_file}: neither a sweep config nor a practice/observe config "
                      f"(as a practice config: {errors['practice']})")


def check_inputs(config_file: Path, cfgs: list[Any], workers: int | None,
                 scale: str | None = None) -> None:
    """The board and the teacher database that points sharing them read (one line, exit 2
    if bad), and each point's observed games against the database's size."""
    from experiments.maze.demos import load_board, load_database
    from experiments.maze.lfo import check_n_observed

    load_board(cfgs[0].board, config_file)
    _, teacher = load_database(resolve_path(cfgs[0].demos_dir), workers=workers,
                               expect=cfgs[0], config_file=config_file, scale=scale)
    for cfg in cfgs:
        check_n_observed(config_file, cfg, len(teacher))


def run_sweep(sweep: SweepConfig, base: Path, out: Path, *, config_file: Path, scale: str,
              overrides: tuple[str, ...], engine: dict, manifest_extra: dict, from_grid: bool,
              shard: tuple[int, int] | None) -> str:
    """Run (or resume) the sweep's units; without a shard, aggregate; returns a message.

    *sweep* and *base* as :func:`load_sweep` gives them; *overrides* (``--set``/``--seed``)
    apply to every point after the sweep's own; *from_grid*: the grids came from --grid
    (a bad value blames it). The manifest records *manifest_extra* with ``config`` set to the
    base config as resolved, the sweep and the shard."""
    if not sweep.grids or not any(sweep.grids):
        raise ConfigError(f"{config_file}: grids: the sweep has no points")
    model, make_units, unit_fn, table, check_engine = _experiment(sweep.experiment)
    fixed = tuple(Override(_override(k, v), f"{config_file}: set.{k}")
                  for k, v in _leaves(sweep.set))
    base_cfg, base_resolved = load_config(base, model, scale=scale,
                                          overrides=fixed + overrides)
    points = grid_points(sweep.grids)
    units, per_point = [], []
    inputs: dict[tuple[str, str], list[Any]] = {}
    # Points whose configs resolve the same (Fig 9's default weights, one per swept key) run
    # once, under the first such point's label, and share its results.
    first: dict[str, str] = {}
    for point in points:  # validate every point before anything runs
        # A bad grid value blames where it came from: --grid, or the sweep file's grids.
        where = "--grid {}" if from_grid else f"{config_file}: grids: {{}}"
        over = fixed + tuple(Override(_override(k, v), where.format(k))
                             for k, v in point.items()) + overrides
        cfg, resolved = load_config(base, model, scale=scale, overrides=over)
        check_engine(base, cfg)
        inputs.setdefault((cfg.board, cfg.demos_dir), []).append(cfg)
        own = point_label(point)
        label = first.setdefault(config_hash(resolved), own)
        if label == own:
            for u in make_units(cfg, resolved):
                units.append(Unit(("p", label, *u.key), u.params))
        per_point.append((point, label))
    for cfgs in inputs.values():  # then the files the units will read, once each
        check_inputs(base, cfgs, engine.get("workers"), scale)
    if shard is not None:
        k, n = shard
        units = units[k - 1::n]
    results = run_units(units, unit_fn, out, seed=base_cfg.seed,
                        config_hash=config_hash(base_resolved), label="maze sweep",
                        manifest_extra={**manifest_extra, "config": base_resolved,
                                        "sweep": sweep.model_dump(mode="json"),
                                        "shard": list(shard) if shard else None},
                        **engine)
    if shard is not None:
        return f"shard {shard[0]}/{shard[1]}: {len(units)} units done in {out}"
    frames = []
    for point, label in per_point:
        tabs = [v[table] for key, v in results.items() if key[1] == label and table in v]
        if not tabs:
            continue
        df = pd.concat(tabs, ignore_index=True)
        for j, (k, v) in enumerate(point.items()):
            df.insert(j, k, v if not isinstance(v, list | dict) else yaml.safe_dump(v).strip())
        frames.append(df)
    df = pd.concat(frames, ignore_index=True)
    write_csv_atomic(out / "sweep.csv", df)
    wrote = ["sweep.csv"]
    shared = len(points) - len(first)  # points that reuse an earlier point's units
    same = (f" ({shared} of them the same config as an earlier point, sharing its units)"
            if shared else "")
    report = [f"# Sweep over `{base}` (`maze sweep`)", "",
              f"Experiment `{sweep.experiment}`, scale `{scale}`, {len(points)} points{same}, "
              f"{len(units)} units.", "", *_summary(df, points, table), ""]
    is_fig9 = sweep.figure == "fig9" and sweep.experiment == "practice"
    fig9 = fig9_frame(df, swept_keys(points)) if is_fig9 else pd.DataFrame()
    if len(fig9):  # a --grid without the weights has no Fig 9 to draw
        write_csv_atomic(out / "fig9.csv", fig9)
        teacher = teacher_mean(base_cfg)
        plot_fig9(fig9, teacher, out / "fig9.png", base_cfg.n_observed)
        write_claims(out, fig9_claims(fig9), scale)
        report = fig9_report(fig9, base_cfg, teacher, scale)
        if shared:  # before the figure, after the claims
            at = next((i for i, line in enumerate(report) if line.startswith("![")), len(report))
            report[at:at] = [f"{shared} of the {len(points)} points have the config of an "
                             "earlier one (the default weights, in each row) and share its "
                             "runs.", ""]
        wrote += ["fig9.csv", "fig9.png", "claims.csv"]
    write_text_atomic(out / "report.md", "\n".join(report))
    return f"wrote {out}/{{{','.join(wrote + ['report.md'])}}}"


def swept_keys(points: list[dict]) -> list[str]:
    """Every key some point sets, in first-seen order."""
    return list(dict.fromkeys(k for p in points for k in p))


def _summary(df: pd.DataFrame, points: list[dict], table: str) -> list[str]:
    keys = swept_keys(points)
    by = keys + (["method"] if "method" in df else [])
    per = df.groupby([*by, "trial"], dropna=False).time_s.mean().reset_index()
    g = per.groupby(by, dropna=False).time_s
    rows = [f"| {' | '.join(str(x) for x in (i if isinstance(i, tuple) else (i,)))} | "
            f"{m:.1f} | {s:.1f} |"
            for i, m, s in zip(g.mean().index, g.mean(), g.std(ddof=1).fillna(0), strict=True)]
    head = "| " + " | ".join(by) + " | mean time (s) | std over trials (s) |"
    return [head, "|" + "---|" * (len(by) + 2), *rows]

