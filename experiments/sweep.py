"""``maze sweep``: parameter sweeps over any experiment's validated config (Fig 9 by default).

A sweep config names the experiment (one of :data:`experiments.registry.SWEEPABLE`: maze
practice and observe, LAGR's obstacle-field evaluation) and its base config, overrides applied
to every point, and a list of grids: each grid is a cartesian product of ``key: [values]``, the
sweep is their union (Fig 9 varies one weight at a time, so it has three one-key grids).
``--grid KEY=V1,V2`` on the command line replaces the grids with one cartesian grid.
``--config`` may also be an experiment config itself (``configs/maze/practice.yaml``,
``configs/lagr/eval.yaml``, ...); then ``--grid`` is required. The experiment's declaration
(:class:`experiments.engine.experiment.Experiment`) gives the units of each point, how they run
and what the summary reports; nothing here knows an experiment by name.

Every point's units run in one engine call, keyed by the point, so the sweep resumes unit by
unit, runs on a local pool or Dask, and splits into ``--shard K/N`` slices for CI matrix jobs;
a run without ``--shard`` over a folder holding every shard's unit files only aggregates.
Points whose configs resolve the same (Fig 9's default weights, in each of its three grids)
run once and share the results.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, Literal

import pandas as pd
import yaml
from pydantic import model_validator

from common.yaml_safe import YamlError, parse_yaml
from experiments.claims import write_claims
from experiments.config import (
    ConfigError,
    Override,
    StrictModel,
    config_hash,
    load_config,
    read_config_data,
)
from experiments.engine import Unit, run_units, write_csv_atomic, write_text_atomic
from experiments.engine.experiment import Experiment, Measure
from experiments.maze.sweep_report import (
    fig9_claims,
    fig9_frame,
    fig9_report,
    plot_fig9,
    teacher_mean,
)
from experiments.paths import resolve_path
from experiments.registry import SWEEPABLE, config_model, experiment

Grid = list[dict[str, list[Any]]]


class SweepConfig(StrictModel):
    """A named sweep: which experiment (:data:`experiments.registry.SWEEPABLE`), its base
    config, fixed overrides, the grids."""

    experiment: Literal[SWEEPABLE] = "practice"
    base: str = "configs/maze/practice.yaml"
    figure: Literal["fig9", "none"] = "none"  # fig9: also write fig9.csv/.png
    set: dict[str, Any] = {}  # dotted key -> value, applied to every point
    grids: Grid = []

    @model_validator(mode="after")
    def _consistent(self) -> SweepConfig:
        # A key both fixed and swept runs every point with the swept value under a label
        # that hides the fixed one; a value twice gives two points one label.
        def leaves(tree: dict[str, Any], prefix: str = "") -> list[str]:
            return [k for key, v in tree.items() for k in (
                leaves(v, f"{prefix}{key}.") if isinstance(v, dict) and v else [prefix + key])]

        fixed = leaves(self.set)
        for grid in self.grids:
            for key, values in grid.items():
                for i, value in enumerate(values):
                    if value in values[:i]:
                        raise ValueError(f"grids: {key}: {value!r} given twice")
                for f in fixed:
                    if f == key or f.startswith(key + ".") or key.startswith(f + "."):
                        raise ValueError(f"set: {f} is also swept by grids ({key})")
        return self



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
    for name in SWEEPABLE:
        try:
            load_config(config_file, config_model(name), scale=scale)
        except ConfigError as exc:
            errors[name] = exc
            continue
        return SweepConfig(experiment=name, base=str(config_file), grids=grid), Path(config_file)
    # None loads: report what is wrong with it as the experiment it most looks like.
    if isinstance(data, dict) and ("fig5" in data or "methods" in data):
        raise errors["observe" if "fig5" in data else "practice"]
    if isinstance(data, dict) and ("variants" in data or "voting" in data):
        raise errors["lagr-eval"]
    raise ConfigError(f"{config_file}: neither a sweep config nor the config of an experiment "
                      f"a sweep runs ({', '.join(SWEEPABLE)}; as a practice config: "
                      f"{errors['practice']})")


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
    exp = experiment(sweep.experiment)
    # SweepConfig names sweepable experiments only
    assert exp.units is not None and exp.run_unit is not None and exp.table is not None
    model = exp.config
    fixed = tuple(Override(_override(k, v), f"{config_file}: set.{k}")
                  for k, v in _leaves(sweep.set))
    base_cfg, base_resolved = load_config(base, model, scale=scale,
                                          overrides=fixed + overrides)
    points = grid_points(sweep.grids)
    units, per_point, configs = [], [], []
    # Points whose configs resolve the same (Fig 9's default weights, one per swept key) run
    # once, under the first such point's label, and share its results.
    first: dict[str, str] = {}
    for point in points:  # validate every point before anything runs
        # A bad grid value blames where it came from: --grid, or the sweep file's grids.
        where = "--grid {}" if from_grid else f"{config_file}: grids: {{}}"
        over = fixed + tuple(Override(_override(k, v), where.format(k))
                             for k, v in point.items()) + overrides
        cfg, resolved = load_config(base, model, scale=scale, overrides=over)
        exp.check_config(base, cfg)
        configs.append(cfg)
        own = point_label(point)
        label = first.setdefault(config_hash(resolved), own)
        if label == own:
            for u in exp.units(cfg, resolved, base):
                units.append(Unit(("p", label, *u.key), u.params))
        per_point.append((point, label))
    # then the files the units will read, once for the configs sharing them
    for cfgs in _sharing_inputs(configs).values():
        exp.check_inputs(base, cfgs, engine.get("workers"), scale)
    if shard is not None:
        k, n = shard
        units = units[k - 1::n]
    results = run_units(units, exp.run_unit, out, seed=base_cfg.seed,
                        config_hash=config_hash(base_resolved), label="maze sweep",
                        manifest_extra={**manifest_extra, "config": base_resolved,
                                        "sweep": sweep.model_dump(mode="json"),
                                        "shard": list(shard) if shard else None},
                        **engine)
    if shard is not None:
        return f"shard {shard[0]}/{shard[1]}: {len(units)} units done in {out}"
    frames = []
    for point, label in per_point:
        tabs = [v[exp.table] for key, v in results.items() if key[1] == label and exp.table in v]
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
              f"{len(units)} units.", "", *_summary(df, points, exp), ""]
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


def _sharing_inputs(cfgs: list[Any]) -> dict[tuple, list[Any]]:
    """The configs grouped by the input files they name (board and database, worlds)."""
    groups: dict[tuple, list[Any]] = {}
    for cfg in cfgs:
        key = tuple(getattr(cfg, k, None) for k in ("board", "demos_dir", "worlds"))
        groups.setdefault(key, []).append(cfg)
    return groups


def _summary(df: pd.DataFrame, points: list[dict], exp: Experiment) -> list[str]:
    """Per point (and group: method, behaviour), the mean of each measure; with a replicate
    column (trials), the mean over replicates of their means and the spread between them."""
    keys = swept_keys(points)
    by = keys + [g for g in exp.groups if g in df]
    cols = [m.column for m in exp.measures]
    per = df.groupby([*by, exp.replicate], dropna=False)[cols].mean().reset_index() \
        if exp.replicate else df
    g = per.groupby(by, dropna=False)[cols]
    # rows by position: a key may be NaN (a point that leaves a key unset), which .loc misses
    mean, std, size = g.mean(), g.std(ddof=1).fillna(0), g.size()
    head = list(by)
    for m in exp.measures:
        head.append(m.label("mean"))
        if exp.replicate:  # "std over trials (s)"; several measures: "std of ... over"
            what = "std" if len(exp.measures) == 1 else f"std of {m.name}"
            head.append(f"{what} over {exp.replicate}s" + (f" ({m.unit})" if m.unit else ""))
    if not exp.replicate:
        head.append("runs")
    rows = []
    for k, idx in enumerate(mean.index):
        cells = [str(x) for x in (idx if isinstance(idx, tuple) else (idx,))]
        for m in exp.measures:
            cells.append(_fmt(mean[m.column].iloc[k], m))
            if exp.replicate:
                cells.append(_fmt(std[m.column].iloc[k], m))
        if not exp.replicate:
            cells.append(str(int(size.iloc[k])))
        rows.append("| " + " | ".join(cells) + " |")
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *rows]


def _fmt(x: float, m: Measure) -> str:
    return f"{x:.1f}" if m.unit == "s" else f"{x:.2f}"  # seconds to a tenth, counts to 0.01

