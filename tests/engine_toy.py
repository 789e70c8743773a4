"""Module-level unit functions and a toy CLI for the engine tests (importable by workers)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import click
import numpy as np
import pandas as pd

from cli.common import OneLineGroup, RunOptions, experiment_command


def toy_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Random tables whose content depends only on params and the seed sequence."""
    rng = np.random.default_rng(seedseq)
    if params.get("sleep"):
        time.sleep(params["sleep"])
    if params.get("fail"):
        raise ValueError(f"boom in unit {params.get('i')}")
    if params.get("die_always"):
        os._exit(3)  # like a segfault: the worker process is gone, no exception
    marker = params.get("die_once")
    if marker and not Path(marker).exists():
        Path(marker).write_text("died\n")
        os._exit(3)
    n = int(params.get("n", 5))
    steps = pd.DataFrame({
        "i": np.full(n, params.get("i", 0)),
        "t": np.arange(n),
        "x": rng.normal(size=n),
        "y": rng.random(n) * 1e-7,
        "label": rng.choice(["a", "b", "c"], size=n),
    })
    summary = pd.DataFrame({"i": [params.get("i", 0)], "mean_x": [steps["x"].mean()],
                            "third": [1 / 3]})
    return {"steps": steps, "summary": summary}


def peek_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """What the run's manifest said about finished units when this unit started."""
    manifest = json.loads((Path(params["out"]) / "manifest.json").read_text())
    done = sorted(u["name"] for u in manifest["units"] if u["status"] == "done")
    return {"seen": pd.DataFrame({"i": [params["i"]], "done": [" ".join(done)],
                                  "status": [manifest["status"]]})}


# ---------------------------------------------------------------------------- a toy CLI


@click.group(cls=OneLineGroup)
def toy_cli() -> None:
    """A toy experiment CLI built like maze and lagr."""


@experiment_command(toy_cli, "run", "tests/toy.yaml", help="Run toy units, write summary.csv.")
def toy_run(opts: RunOptions) -> None:
    from experiments.config import StrictModel, config_hash
    from experiments.engine import Unit, atomic_path, concat_tables, run_units

    class ToyConfig(StrictModel):
        seed: int = 0
        n_units: int = 4
        sleep: float = 0.0
        fail: list[int] = []
        crash: bool = False  # raise in the main process after the units
        hold: str | None = None  # while writing summary.csv: touch <hold>.ready, wait for it

    cfg, resolved = opts.load(ToyConfig)
    units = [Unit(("game", i), {"i": i, "n": 4 + i, "sleep": cfg.sleep, "fail": i in cfg.fail})
             for i in range(cfg.n_units)]
    results = run_units(units, toy_unit, opts.out, seed=cfg.seed,
                        config_hash=config_hash(resolved), label="toy",
                        manifest_extra=opts.manifest_extra(resolved), **opts.engine_kwargs())
    if cfg.crash:
        print(1 / 0)
    summary = concat_tables(results, "summary")
    with atomic_path(opts.out / "summary.csv") as tmp:
        tmp.write_text(summary.to_csv(index=False))
        if cfg.hold:
            Path(cfg.hold + ".ready").touch()
            deadline = time.monotonic() + 60
            while not Path(cfg.hold).exists() and time.monotonic() < deadline:
                time.sleep(0.05)
    click.echo(f"wrote {opts.out}/summary.csv")


if __name__ == "__main__":
    toy_cli()
