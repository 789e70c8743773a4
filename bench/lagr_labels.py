"""LAGR trainer consistency, measured on the same visited states (docs/deviations-lagr.md).

``lagr train``'s sessions (no demo runs) are driven once; shadow operators ride along: at every
control tick each shadow decides from the same state (its own route and turn-in-place state
follow the real robot), and every recorded instance gets each shadow's command as an extra
label. The leave-one-out error of each label (6 components, 8 heading bins, the learner's) is
then computed on identical ranges and headings, so the labels differ only by the decision law.

Labels: ``exec`` (what training records: the delayed decision plus stick noise), ``delayed``
(without the noise), ``now`` (the decision without delay), and one per ``--shadow NAME=JSON``
(trainer overrides, its label delayed by its own ``reaction_s``). Example::

    .venv/bin/python -m bench.lagr_labels --seeds 7 --shadow 'map5={"sees": "map", "sight_m": 5}'

An operator with only the learner's information (its rays, no delay; ``--flexible`` adds a
gradient-boosting figure)::

    .venv/bin/python -m bench.lagr_labels --seeds 1,2 --flexible \
        --shadow 'rays0={"reaction_s": 0, "sees": "rays", "sight_m": 5}'

``--set`` overrides the training config (as ``lagr train --set``). Each seed draws from
``SeedSequence([seed, 12345])``, not from ``lagr train``'s unit streams.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
import pandas as pd
from sklearn.ensemble import HistGradientBoostingRegressor
from sklearn.model_selection import GroupKFold

import experiments.lagr.train as train
from experiments.config import load_config
from experiments.lagr.train_config import TrainConfig, single_threaded_blas
from learn.example_nn import loo_curve
from sim.lagr.sim import Drive, LagrSim
from sim.lagr.sim import drive as plain_drive
from sim.lagr.trainer import Trainer, TrainerParams
from sim.lagr.world import Course, Worlds, make_course


class _Shadowed(Trainer):
    """The trainer, with shadow operators deciding alongside; its labels of the last tick."""

    shadows_from: dict[str, dict] = {}
    last: dict[str, tuple[float, float]] = {}

    def __init__(self, course: Course, p: TrainerParams, rng: np.random.Generator,
                 start: tuple[float, float, float]) -> None:
        super().__init__(course, p, rng, start)
        self.shadows = {name: Trainer(course, p.model_copy(update=upd),
                                      np.random.default_rng(0), start)
                        for name, upd in self.shadows_from.items()}

    def reset(self) -> None:
        super().reset()
        for sh in self.shadows.values():
            sh.reset()

    def command(self, sim: LagrSim) -> tuple[float, float]:
        out = super().command(sim)
        labels = {"exec": out, "delayed": self._decided[0], "now": self._decided[-1]}
        for name, sh in self.shadows.items():
            sh._decided.append(sh.decide(sim))
            labels[name] = sh._decided[0]
        _Shadowed.last = labels
        return out


def _labelled_drive(sim: LagrSim, policy: Callable[[LagrSim], tuple[float, float]],
                    **kw: float | bool | None) -> Drive:
    """:func:`sim.lagr.sim.drive`, with the shadows' labels appended to each trainer record."""
    labels: list[dict] = []

    def tracking(s: LagrSim) -> tuple[float, float]:
        _Shadowed.last = {}
        cmd = policy(s)
        labels.append(_Shadowed.last)
        return cmd

    d = plain_drive(sim, tracking, **kw)
    # drive() records on the control tick the policy was just asked on: match them by time
    times = [p[0] for p in d.path]
    d.records = [(*r, labels[times.index(r[0])] if r[0] in times else {}) for r in d.records]
    return d


@contextmanager
def shadowed(shadows: dict[str, dict]) -> Iterator[None]:
    """Training in ``experiments.lagr.train`` uses the shadowed trainer while inside."""
    old = train.Trainer, train.drive
    _Shadowed.shadows_from = shadows
    train.Trainer, train.drive = _Shadowed, _labelled_drive
    try:
        yield
    finally:
        train.Trainer, train.drive = old


def sessions(cfg: TrainConfig, behaviour: str, seed: int) -> train.Training:
    """``lagr train``'s sessions of one behaviour (no demo runs), on this seed's stream."""
    worlds = Worlds.load("configs/lagr/worlds.yaml")
    t = train.Training(cfg, behaviour)
    course_seq, session_seq = np.random.SeedSequence([seed, 12345]).spawn(2)
    course_rng, rng = np.random.default_rng(course_seq), np.random.default_rng(session_seq)
    b, c = t.bcfg, t.bcfg.corrective
    if c is None:
        k = 0
        while len(t.records) < b.target_instances:
            course = make_course(behaviour, worlds, course_rng)
            train.trainer_session(t, rng, k, course, k % len(course.starts), True)
            for _ in range(b.recovery_sessions):
                if len(t.records) < b.target_instances:
                    train.trainer_session(t, rng, k, course, 0, False, recovery=True)
            k += 1
        return t
    for k in range(c.initial_courses):
        course = make_course(behaviour, worlds, course_rng)
        for s in range(c.starts or len(course.starts)):
            train.trainer_session(t, rng, k, course, s, s == 0)
    for k in range(c.initial_courses, c.initial_courses + c.courses):
        course = make_course(behaviour, worlds, course_rng)
        train.corrective_course(t, rng, k, course, range(c.starts or len(course.starts)))
    return t


def loo_by_label(t: train.Training, n_components: int = 6, n_bins: int = 8,
                 flexible: bool = False) -> dict[str, float]:
    """Normalised LOO error of v and w for every label, on the instances that have labels
    (:func:`learn.example_nn.loo_curve`, every label's v and w as columns of one command):
    over all instances (``v_NAME``, ``w_NAME``) and within the trainer's own sessions
    (``..._own``, without the corrective demonstrations). *flexible*: also ``w_NAME_gbm``, the
    error of gradient boosting on every ray and the goal heading's sine and cosine, each
    session predicted by a model of the others (5 folds by session): how far the turn rate is
    a function of what the learner sees, without the paper's PCA, bins and 1-NN."""
    recs = [r for r in t.records if r[-1]]
    names = list(recs[0][-1])
    cmds = np.column_stack([np.array([r[-1][name] for r in recs]) for name in names])
    ranges, heading = np.array([r[6] for r in recs]), np.array([r[2] for r in recs])
    own = np.array([t.sessions[r[0]]["kind"] == "trainer" for r in recs])
    out: dict[str, float] = {"n": float(len(recs)), "n_own": float(own.sum())}
    for rows, suffix in ((slice(None), ""), (own, "_own")):
        row = loo_curve(ranges[rows], heading[rows], cmds[rows], [n_components], n_bins)[0]
        var = cmds[rows].var(axis=0)
        var[var == 0] = 1.0
        for k, name in enumerate(names):
            for i, cmd in enumerate("vw"):
                out[f"{cmd}_{name}{suffix}"] = float(row[f"rmse_{2 * k + i}"] ** 2
                                                     / var[2 * k + i])
    if flexible:
        X = np.column_stack([ranges, np.sin(heading), np.cos(heading)])
        groups = np.array([r[0] for r in recs])
        for k, name in enumerate(names):
            w = cmds[:, 2 * k + 1]
            pred = np.empty(len(w))
            for tr, te in GroupKFold(5).split(X, w, groups):
                gbm = HistGradientBoostingRegressor(max_iter=300, learning_rate=0.05,
                                                    random_state=0)
                pred[te] = gbm.fit(X[tr], w[tr]).predict(X[te])
            out[f"w_{name}_gbm"] = float(((pred - w) ** 2).mean() / max(w.var(), 1e-12))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="7")
    ap.add_argument("--behaviours", default="slalom,stealth,path,obstacles,general")
    ap.add_argument("--shadow", action="append", default=[], help="NAME=JSON trainer overrides")
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE config override")
    ap.add_argument("--flexible", action="store_true",
                    help="also gradient boosting's turn-rate error, folds by session")
    a = ap.parse_args()
    single_threaded_blas()
    cfg, _ = load_config("configs/lagr/train.yaml", TrainConfig, scale="quick",
                         overrides=a.set)
    shadows = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.shadow)}
    rows = []
    with shadowed(shadows):
        for seed in (int(s) for s in a.seeds.split(",")):
            for b in a.behaviours.split(","):
                rows.append({"seed": seed, "behaviour": b, **loo_by_label(sessions(cfg, b, seed),
                                                                flexible=a.flexible)})
    table = pd.DataFrame(rows)
    cols = ["seed", "behaviour", "n", "n_own"] + [c for c in table.columns if c.startswith("w_")] \
        + [c for c in table.columns if c.startswith("v_")]
    print(table[cols].round(3).to_string(index=False))


if __name__ == "__main__":
    main()
