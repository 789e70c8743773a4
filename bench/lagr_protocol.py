"""LAGR: does a training-protocol change help a behaviour closed-loop? A diagnostic, not part of
``make figures`` (docs/lagr.md, "Corrective training for the other behaviours").

For each seed, trains one behaviour exactly as ``lagr train`` does (its unit seed), with
``--set`` overrides of the training config, then drives the model and the trainer on fresh
scorecard courses the way ``lagr eval``'s scorecards do (``scorecard_unit``, with a stream of
its own, ``SeedSequence([seed, 99])``: not ``lagr eval``'s courses, but the same for every
variant of a seed, so variants are paired), and prints the scorecard headline beside the
training's instance count and LOO figure. ``--learner`` drives the scorecard's learned runs with
another learner fitted on the same instances (``bench.lagr_drivers.LEARNERS``)::

    .venv/bin/python -m bench.lagr_protocol --behaviour path --seeds 1,2 --courses 10 \\
        --set 'behaviours.path.corrective={initial_courses: 2, courses: 6}'
"""

from __future__ import annotations

import argparse
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd

import experiments.lagr.scorecards as S
from bench.lagr_drivers import LEARNERS, learner_maker
from experiments.config import load_config
from experiments.engine.seeds import seed_sequence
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
from experiments.lagr.train_config import TrainConfig, load_worlds, single_threaded_blas


def trial(behaviour: str, seed: int, overrides: list[str], courses: int, tmp: Path,
          learner: str = "paper") -> tuple[dict, pd.DataFrame]:
    """Train, save, score: one row of figures, and the scorecard's runs. *learner* other than
    ``paper``: the scorecard's learned runs are driven by that one of
    :data:`bench.lagr_drivers.LEARNERS`, fitted on the same instances (same courses and runs)."""
    path = Path("configs/lagr/train.yaml")
    cfg, resolved = load_config(path, TrainConfig, scale="quick",
                                overrides=[*overrides, f"seed={seed}"])
    worlds = load_worlds(cfg.worlds, path)
    wd = worlds.model_dump(mode="json")
    tables = train_behaviour({"config": resolved, "behaviour": behaviour, "worlds": wd},
                             seed_sequence(seed, ("behaviour", behaviour)))
    arrays = arrays_from_instances(tables["instances"], getattr(cfg.behaviours, behaviour))
    model = tmp / f"model_{behaviour}_{seed}.npz"
    save_behaviour_model(model, arrays, cfg, resolved, behaviour)
    c = consistency(arrays, cfg.learner.n_components, cfg.learner.n_bins,
                    own=own_sessions(arrays, tables["sessions"]))
    ecfg, eres = load_config(Path("configs/lagr/eval.yaml"), EvalConfig, scale="quick",
                             overrides=[f"scorecards.courses={courses}"])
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
    make = learner_maker(learner, arrays, cfg.learner,
                         getattr(cfg.behaviours, behaviour).sim.robot)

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--behaviour", required=True,
                    choices=["slalom", "stealth", "path", "general"])
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--courses", type=int, default=10, help="scorecard courses per seed")
    ap.add_argument("--learner", default="paper", choices=["paper", *LEARNERS],
                    help="who drives the scorecard's learned runs (fitted on the same data)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", default=None, help="CSV of the rows (runs: OUT.runs.csv)")
    a = ap.parse_args()
    single_threaded_blas()
    with tempfile.TemporaryDirectory() as tmp:
        out = [trial(a.behaviour, int(s), a.overrides, a.courses, Path(tmp), a.learner)
               for s in a.seeds.split(",")]
    df = pd.DataFrame([row for row, _ in out])
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(df.round(2).to_string(index=False))
    if a.out:  # the rows, and every scorecard run beside them
        df.to_csv(a.out, index=False)
        pd.concat([card for _, card in out]).to_csv(Path(a.out).with_suffix(".runs.csv"),
                                                    index=False)


if __name__ == "__main__":
    main()
