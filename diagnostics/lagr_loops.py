"""LAGR obstacle fields: where the learned robot's collisions come from (the journal's "Most
learned collisions are loops after the shift").

Reruns ``lagr eval``'s unit of one learner variant (same config, seed and unit stream, so the
same runs) with every control tick logged: pose, goal heading, command, the latent distance to
the example the 1-NN copies and that example's session kind, and the shortest range within 20 deg
of straight ahead. Prints, per kind of moment (a run's first second, the first second after a
collision's shift manoeuvre, later), the median latent distance, how often an obstacle is
within 1.5 m ahead and the mean speed command; and how many collisions come from runs caught
in a loop (at least 5 collisions)::

    .venv/bin/python -m diagnostics lagr-loops [--scale paper] [--variant paper] [--set K=V]
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np
import pandas as pd

import experiments.lagr.evaluate as E
from diagnostics.config import fail, load, set_option
from experiments.config import SCALES
from experiments.engine.seeds import seed_sequence
from experiments.lagr.eval_config import EvalConfig
from experiments.lagr.train_config import load_worlds, single_threaded_blas

COLUMNS = ["course", "t", "x", "y", "th", "goal_h", "v", "w", "d", "idx", "front"]


def logged_unit(cfg: EvalConfig, resolved: dict, worlds, variant: str
                ) -> tuple[pd.DataFrame, np.ndarray, pd.DataFrame]:
    """(tick log, session kind of every training instance, the unit's runs)."""
    log: list[tuple] = []
    state: dict = {}

    def learner_policy(controller):
        model = controller.model
        ahead = np.abs(cfg.obstacles.sim.rays.angles()) < np.radians(20)  # rays straight ahead

        def policy(sim):
            r, h = sim.ranges(), sim.goal_heading()
            v, w = controller.act(r, h, sim.robot.speed_m_s)
            # A learner that copies no example (boost) has no latent distance to log.
            d, i = model.query_one(r, h) if hasattr(model, "query_one") else ([np.nan], [-1])
            log.append((state["k"], sim.time_s, *sim.robot.pose, h, v, w, float(d[0]),
                        int(i[0]), float(r[ahead].min())))
            return float(v), float(w)
        return policy

    measure, corrective = E.measure, E.corrective_course

    def logged_measure(cfg_, k, *a, **kw):
        state["k"] = k
        return measure(cfg_, k, *a, **kw)

    def grab(t, *a, **kw):
        state["t"] = t
        return corrective(t, *a, **kw)

    saved = E.learner_policy, E.measure, E.corrective_course
    E.learner_policy, E.measure, E.corrective_course = learner_policy, logged_measure, grab
    try:
        unit = next(u for u in E.eval_units(cfg, resolved, worlds) if u.key == ("variant", variant))
        out = E.dispatch(unit.params, seed_sequence(cfg.seed, unit.key))
    finally:
        E.learner_policy, E.measure, E.corrective_course = saved
    t = state["t"]
    sessions = pd.DataFrame(t.sessions).set_index("session")
    # Instances only ever append, so a query's index into the training set at the time is
    # its index into the final one.
    kind = sessions.kind.reindex(t.arrays()["session"]).to_numpy()
    return pd.DataFrame(log, columns=COLUMNS), kind, out["runs"]


def summary(log: pd.DataFrame, kind: np.ndarray, runs: pd.DataFrame) -> None:
    """Print the figures the journal quotes."""
    new_run = (log.t.diff() < 0) | (log.course != log.course.shift())
    restart = (log.t.diff() > 0.5) & ~new_run  # back-off and shift between two ticks
    seg = (restart | new_run).cumsum()
    since = log.t - log.t.groupby(seg).transform("min")
    after_shift = restart.groupby(seg).transform("first")
    log = log.assign(example=np.where(log.idx >= 0, kind[log.idx], "none"))
    for name, m in (("a run's first second", ~after_shift & (since < 1)),
                    ("the first second after a shift", after_shift & (since < 1)),
                    ("later than 1 s after a shift", after_shift & (since >= 1)),
                    ("every tick", since >= 0)):
        g = log[m]
        print(f"{name}: {len(g)} ticks, median latent distance to the copied example "
              f"{g.d.median():.2f}, an obstacle within 1.5 m ahead in "
              f"{100 * (g.front < 1.5).mean():.0f}%, mean speed command {g.v.mean():.2f} m/s, "
              f"copied example from a corrective demonstration in "
              f"{100 * (g.example == 'corrective').mean():.0f}%")
    loop = runs.collisions >= 5
    total = runs.collisions.sum()
    hit = runs.collisions > 0
    print(f"collision-free runs {100 * (~hit).mean():.0f}% (paper: 48% over courses 3-8); "
          f"collisions per colliding run {runs.collisions[hit].mean():.2f} (paper: about 1.5, "
          f"0.79 per run / 52% colliding)")
    print(f"finished runs {100 * runs.finished.mean():.0f}%, mean time {runs.time_s.mean():.1f} s "
          "(unfinished: the cap)")
    print(f"{len(runs)} runs, {total} collisions ({total / len(runs):.2f} per run); "
          f"{int(loop.sum())} runs with >= 5 collisions hold "
          f"{100 * runs.collisions[loop].sum() / max(total, 1):.0f}% of them; the other runs "
          f"{runs.collisions[~loop].mean():.2f} per run; collisions after an earlier one's "
          f"shift: {int(total - (runs.collisions > 0).sum())}")


@click.command()
@click.option("--config", default="configs/lagr/eval.yaml", show_default=True)
@click.option("--scale", type=click.Choice(SCALES), default="paper", show_default=True)
@click.option("--variant", default="paper", show_default=True, help="lagr eval's variant")
@set_option
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="CSV of the tick log.")
def main(config: str, scale: str, variant: str, overrides: tuple[str, ...],
         out: Path | None) -> None:
    """Where the learned robot's collisions come from: lagr eval's unit, every tick logged."""
    cfg, resolved = load(config, EvalConfig, scale, list(overrides))
    if variant not in cfg.variants:
        fail(f"--variant: {variant!r} is not in {config}'s variants")
    single_threaded_blas()
    log, kind, runs = logged_unit(cfg, resolved, load_worlds(cfg.worlds, Path(config)), variant)
    if out:
        log.to_csv(out, index=False)
    summary(log, kind, runs)


if __name__ == "__main__":
    main()
