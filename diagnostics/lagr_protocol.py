"""LAGR: does a training-protocol change help a behaviour closed-loop? (the journal's
corrective training pages).

For each seed, trains one behaviour exactly as ``lagr train`` does (its unit seed), with
``--set`` overrides of the training config, then drives the model and the trainer on fresh
scorecard courses the way ``lagr eval``'s scorecards do (``scorecard_unit``, with a stream of
its own, ``SeedSequence([seed, 99])``: not ``lagr eval``'s courses, but the same for every
variant of a seed, so variants are paired), and prints the scorecard headline beside the
training's instance count and LOO figure. ``--learner`` drives the scorecard's learned runs with
another learner fitted on the same instances (``lagr eval``'s ``raw`` or ``boost`` driver)::

    .venv/bin/python -m diagnostics lagr-protocol --behaviour path --seeds 1,2 --courses 10 \\
        --set 'behaviours.path.corrective={initial_courses: 2, courses: 6}'
"""

from __future__ import annotations

import tempfile
from contextlib import contextmanager
from pathlib import Path

import click
import numpy as np
import pandas as pd

import experiments.lagr.scorecards as S
from diagnostics.config import fail, load, set_option
from experiments.config import SCALES
from experiments.engine.seeds import seed_sequence
from experiments.lagr.drivers import fitted_policy
from experiments.lagr.eval_config import EvalConfig
from experiments.lagr.protocol import timed_run
from experiments.lagr.scorecards import scorecard_unit, summarise
from experiments.lagr.train import (
    arrays_from_instances,
    consistency,
    own_sessions,
    save_behaviour_model,
    train_behaviour,
)
from experiments.lagr.train_config import (
    LearnerConfig,
    TrainConfig,
    load_worlds,
    single_threaded_blas,
)

LEARNERS = ("raw", "boost")  # lagr eval's drivers: 1-NN on every ray, gradient boosting


def trial(behaviour: str, seed: int, overrides: list[str], courses: int, tmp: Path,
          learner: str = "paper", scale: str = "quick") -> tuple[dict, pd.DataFrame]:
    """Train, save, score: one row of figures, and the scorecard's runs. *learner* other than
    ``paper``: the scorecard's learned runs are driven by that one of :data:`LEARNERS`, fitted
    on the same instances (same courses and runs)."""
    path = Path("configs/lagr/train.yaml")
    cfg, resolved = load(path, TrainConfig, scale, [*overrides, f"seed={seed}"])
    worlds = load_worlds(cfg.worlds, path)
    wd = worlds.model_dump(mode="json")
    tables = train_behaviour({"config": resolved, "behaviour": behaviour, "worlds": wd},
                             seed_sequence(seed, ("behaviour", behaviour)))
    arrays = arrays_from_instances(tables["instances"], getattr(cfg.behaviours, behaviour))
    model = tmp / f"model_{behaviour}_{seed}.npz"
    save_behaviour_model(model, arrays, cfg, resolved, behaviour)
    c = consistency(arrays, cfg.learner.n_components, cfg.learner.n_bins,
                    own=own_sessions(arrays, tables["sessions"]))
    ecfg, eres = load("configs/lagr/eval.yaml", EvalConfig, scale,
                      [f"scorecards.courses={courses}"])
    unit = {"config": eres, "behaviour": behaviour, "model": str(model), "worlds": wd}
    with driven_by(learner, arrays, cfg, behaviour):
        card = scorecard_unit(unit, np.random.SeedSequence([seed, 99]))["scorecard"]
    s = summarise(card, ecfg.scorecards)
    learned = s[s.driver == "learned"].iloc[0].to_dict()
    trainer = s[s.driver == "trainer"].iloc[0].to_dict()
    return {"seed": seed, "instances": len(arrays["v_m_s"]), "loo_w": c["loo_nmse_w"],
            "own_loo_w": c["own_loo_nmse_w"], "empty_bins": c["empty_bins"],
            **{f"learned_{k}": v for k, v in learned.items() if k not in ("behaviour", "driver")},
            "trainer_finished_pct": trainer["finished_pct"],
            "trainer_collisions_per_run": trainer["collisions_per_run"]}, card.assign(seed=seed)


@contextmanager
def driven_by(learner: str, arrays: dict[str, np.ndarray], cfg: TrainConfig,
              behaviour: str):
    """Within: the scorecards' autonomous runs are driven by *learner* (the same protocol)."""
    if learner == "paper":
        yield
        return
    robot = getattr(cfg.behaviours, behaviour).sim.robot
    if learner == "boost":
        make = fitted_policy(arrays, LearnerConfig(kind="boost"), robot)
    else:  # raw: the paper's learner with every ray kept
        make = fitted_policy(arrays, cfg.learner.model_copy(
            update={"n_components": arrays["ranges_m"].shape[1]}), robot)

    def run(sim, controller, control_hz, until_s, p):
        policy, reset = make()
        reset()
        p = p.model_copy(update={"run_cap_s": until_s, "control_hz": control_hz})
        return timed_run(sim, policy, p, on_restart=reset)
    saved = S.autonomous_run
    S.autonomous_run = run
    try:
        yield
    finally:
        S.autonomous_run = saved


@click.command()
@click.option("--behaviour", required=True,
              type=click.Choice(["slalom", "stealth", "path", "general"]))
@click.option("--seeds", default="1,2", show_default=True, help="Comma-separated seeds.")
@click.option("--courses", type=click.IntRange(min=1), default=10, show_default=True,
              help="Scorecard courses per seed.")
@click.option("--learner", type=click.Choice(["paper", *LEARNERS]), default="paper",
              show_default=True,
              help="Who drives the scorecard's learned runs (fitted on the same data).")
@click.option("--scale", type=click.Choice(SCALES), default="quick", show_default=True,
              help="Of both configs (train.yaml's quick: the paper's amounts of training).")
@set_option
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="CSV of the rows (the scorecard runs beside it: OUT.runs.csv).")
def main(behaviour: str, seeds: str, courses: int, learner: str, scale: str,
         overrides: tuple[str, ...], out: Path | None) -> None:
    """Does a training-protocol change help a behaviour closed-loop? Train, then scorecards."""
    try:
        seed_list = [int(s) for s in seeds.split(",")]
    except ValueError:
        fail(f"--seeds: {seeds!r} is not a comma-separated list of integers")
    single_threaded_blas()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [trial(behaviour, s, list(overrides), courses, Path(tmp), learner, scale)
                for s in seed_list]
    df = pd.DataFrame([row for row, _ in rows])
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        click.echo(df.round(2).to_string(index=False))
    if out:  # the rows, and every scorecard run beside them
        df.to_csv(out, index=False)
        pd.concat([card for _, card in rows]).to_csv(out.with_suffix(".runs.csv"), index=False)


if __name__ == "__main__":
    main()
