"""Issue 16: why the learned slalom fails. A diagnostic, not part of ``make figures``.

Retrains the slalom model exactly as ``lagr train`` does (same config, same unit seed), logging
where every training instance was recorded, then replays the learned controller on fresh courses
step by step and logs, per control step: the goal-heading bin, the chosen example (its PCA
distance, session, place on its course), the nearest example over all bins, and what the trainer
would command in that state (``Trainer.decide``: no delay, no stick noise).

It also drives scorecard-like runs (back away after a collision, 120 s cap, the scorecards'
skip rule) of the model and of diagnostic variants (``--variant``: ``paper``, the config as it
is; ``sessions``, the protocol before corrective training; three times its data; DAgger-style
labels of the learner's states; the corrective protocol stopped at 682 instances or with 4
initial courses).

``python -m bench.lagr_slalom [--variant NAME ...] [--set KEY=VALUE ...] [--seed S] [--out DIR]``
writes the tables under ``DIR/<variant>-s<seed>/`` and prints the figures quoted in docs/lagr.md;
``--set`` overrides go to every variant's config after its own (e.g.
``--set behaviours.slalom.trainer.stick_w_rad_s=0.3``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

import experiments.lagr.train as T
from experiments.config import load_config
from experiments.engine.seeds import seed_sequence
from experiments.lagr.train import consistency
from experiments.lagr.train_config import TrainConfig, load_worlds, single_threaded_blas
from learn.example_nn import heading_bins
from sim.lagr.sim import LagrSim, contact_episodes
from sim.lagr.sim import drive as _drive
from sim.lagr.trainer import Trainer
from sim.lagr.world import Course, make_course


class _Rays(np.ndarray):
    """Range rays that remember where they were cast (pose, course): training data's places."""


def barrel_place(course: Course, x: float, y: float, first_side: float = 1.0
                 ) -> tuple[int, float, float]:
    """(index of the next barrel ahead, robot y - its y, side the zigzag passes it on)."""
    c = np.array(sorted((o.vertices.mean(axis=0) for o in course.obstacles),
                        key=lambda v: v[0]))
    ahead = np.flatnonzero(c[:, 0] > x - 0.3)
    k = int(ahead[0]) if len(ahead) else len(c)
    if k == len(c):
        return k, float("nan"), 0.0
    return k, float(y - c[k, 1]), first_side * (1.0 if k % 2 == 0 else -1.0)


def retrain(cfg_path: str, seed: int, overrides: tuple[str, ...] = ()):
    """The slalom unit of ``lagr train`` with every drive logged; (Training, log, cfg, worlds)."""
    cfg, resolved = load_config(Path(cfg_path), TrainConfig, scale="quick",
                                overrides=[*overrides, f"seed={seed}"])
    worlds = load_worlds(cfg.worlds, Path(cfg_path))
    log: list[tuple] = []
    holder: dict = {}

    def drive(sim, policy, **kw):
        d = _drive(sim, policy, **kw)
        log.append((sim.course, d, kw.get("record_hz")))
        return d

    def ranges(sim):
        rays = plain_ranges(sim).view(_Rays)
        rays.pose, rays.course = sim.robot.pose, sim.course
        return rays

    class Training(T.Training):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            holder["t"] = self

    original, plain_ranges = T.Training, LagrSim.ranges
    T.drive, T.Training, LagrSim.ranges = drive, Training, ranges
    try:
        T.train_behaviour({"config": resolved, "behaviour": "slalom",
                           "worlds": worlds.model_dump(mode="json")},
                          seed_sequence(seed, ("behaviour", "slalom")))
    finally:
        T.drive, T.Training, LagrSim.ranges = _drive, original, plain_ranges
    return holder["t"], log, cfg, worlds


def train_places(t) -> pd.DataFrame:
    """Where each training instance was recorded (the pose and course its rays carry)."""
    rows = []
    kinds = [s["kind"] for s in t.sessions]
    for sid, ts, _h, v, w, _speed, rays in t.records:
        x, y, th = rays.pose
        nb, dy, side = barrel_place(rays.course, x, y)
        rows.append({"session": sid, "kind": kinds[sid], "t_s": ts, "x_m": x, "y_m": y,
                     "heading_rad": th, "next_barrel": nb, "dy_barrel_m": dy,
                     "zig_side": side, "v": v, "w": w})
    return pd.DataFrame(rows)


def _fresh(worlds, b, rng: np.random.Generator) -> tuple[Course, tuple, LagrSim]:
    """A fresh slalom course, its start pose and a sim with the robot there."""
    course = make_course("slalom", worlds, rng)
    pose = course.starts[0]
    sim = LagrSim(course, b.sim, rng)
    sim.reset(pose)
    return course, pose, sim


def replay(t, cfg, worlds, n_courses: int, rng: np.random.Generator,
           handover_x: float = 0.0) -> pd.DataFrame:
    """The learner on fresh courses (no collision handling: stop at the first bump); with
    *handover_x*, the trainer drives until the robot is past that x."""
    b = t.bcfg
    model = t.model
    rows = []
    for k in range(n_courses):
        course, pose, sim = _fresh(worlds, b, rng)
        oracle = Trainer(course, b.trainer, rng, pose)
        if handover_x > 0:
            driver = Trainer(course, b.trainer, rng, pose)
            while sim.robot.pose[0] < handover_x:
                _drive(sim, driver.command, control_hz=b.trainer.control_hz,
                       until_s=sim.time_s + 0.1)
        ctl = t.controller()
        ticks = int(round(b.sim.robot.physics_hz / cfg.learner.control_hz))
        while sim.time_s < 60.0 and not (sim.finished() or sim.out_of_bounds()):
            r, h = sim.ranges(), sim.goal_heading()
            d, i = model.query_one(r, h)
            z = model.components_ @ (r - model.mean_)
            dall = np.linalg.norm(model.latent_ - z, axis=1)
            j = int(np.argmin(dall))
            tree = model.trees_[model._bin_one(h)]
            v, w = ctl.act(r, h)
            ov, ow = oracle.decide(sim)
            x, y, th = sim.robot.pose
            nb, dy, side = barrel_place(course, x, y)
            rows.append({"course": k, "t_s": sim.time_s, "x_m": x, "y_m": y, "heading_rad": th,
                         "bin": int(heading_bins(np.array([h]), model.n_bins)[0]),
                         "ex": int(i[0]), "d_bin": float(d[0]), "ex_all": j,
                         "d_all": float(dall[j]), "bin_all": int(model.bin_[j]),
                         "n_05": len(tree.query_ball_point(z, 0.5)),
                         "n_10": len(tree.query_ball_point(z, 1.0)),
                         "v": v, "w": w, "oracle_v": ov, "oracle_w": ow,
                         "next_barrel": nb, "dy_barrel_m": dy, "zig_side": side,
                         "off_route_m": y - float(oracle.route.spline(x)),
                         "rays_min_m": float(r.min()), "rays_empty": bool(r.min() >= 4.999)})
            if sim.advance(v, w, ticks):
                rows[-1]["bumped"] = True
                break
    return pd.DataFrame(rows)


def loo_sides(t, places: pd.DataFrame, other_sessions: bool) -> tuple[float, float]:
    """Leave-one-out over the training instances with a barrel ahead (in-bin nearest other
    instance, PCA space; *other_sessions*: only from other sessions, i.e. other courses): share
    whose neighbour passes its next barrel on the same zigzag side, share of agreeing turn signs
    (instances with |w| > 0.2)."""
    m, w = t.model, t.model.y_[:, 1]
    z, bins, sess = m.latent_, m.bin_, places.session.to_numpy()
    side, nb = places.zig_side.to_numpy(), places.next_barrel.to_numpy()
    same_side, same_sign = [], []
    for i in np.flatnonzero(nb < nb.max()):
        ok = (bins == bins[i]) & (np.arange(len(z)) != i)
        if other_sessions:
            ok &= sess != sess[i]
        idx = np.flatnonzero(ok)
        if not len(idx):
            continue
        j = idx[np.argmin(np.linalg.norm(z[idx] - z[i], axis=1))]
        same_side.append(side[j] == side[i])
        if abs(w[i]) > 0.2:
            same_sign.append(np.sign(w[j]) == np.sign(w[i]))
    return float(np.mean(same_side)), float(np.mean(same_sign))


# The slalom protocol before corrective training (trainer and recovery sessions to 682
# instances): the figures of docs/lagr.md's "Why the learned slalom fails" were measured on it.
SESSIONS = ("behaviours.slalom.corrective=null", "behaviours.slalom.target_instances=682",
            "behaviours.slalom.recovery_sessions=1",
            "behaviours.slalom.recovery_clearance_m=[0.9, 4.0]")
VARIANTS = {
    "paper": (),  # configs/lagr/train.yaml as it is
    "sessions": SESSIONS,
    "data_x3": (*SESSIONS, "behaviours.slalom.target_instances=2046"),
    "dagger": ("behaviours.slalom.corrective={initial_courses: 3, courses: 3, max_attempts: 2, "
               "successes: 1, dagger: true, off_route_m: null}",),
    # The adopted corrective protocol (takeover 0.8 m off the zigzag) stopped at the paper's
    # 682 instances; with 4 initial courses (the whole turned-start cycle) instead of 2.
    "intervene682": ("behaviours.slalom.corrective={initial_courses: 4, courses: 40, "
                     "until_target: true}", "behaviours.slalom.target_instances=682"),
    "intervene4": ("behaviours.slalom.corrective={initial_courses: 4}",),
}


def summary(name: str, t, places, rep: pd.DataFrame, held: pd.DataFrame,
            runs: pd.DataFrame, log: list[tuple]) -> None:
    """Print the figures docs/lagr.md quotes."""
    w = t.model.y_[:, 1]
    var = w.var()
    hw = w[held.ex]
    big = rep.oracle_w.abs() > 0.3
    off = rep[rep.off_route_m.abs() > 0.8].groupby("course")
    first, first_barrel = off.t_s.min(), off.next_barrel.first()
    start = rep[rep.t_s == 0]
    empty0 = int(((places.rays_min_m >= 4.999) & (t.model.bin_ == 0)).sum())
    agree = 100 * (np.sign(rep.w) == np.sign(rep.oracle_w))[big].mean()
    print(f"[{name}] {len(w)} instances, {len(t.sessions)} sessions, per bin "
          f"{np.bincount(t.model.bin_, minlength=8).tolist()}, |w| > 1 in "
          f"{100 * (np.abs(w) > 1).mean():.0f}%")
    n_comp = t.cfg.learner.n_components
    c = consistency(t.arrays(), n_comp, t.cfg.learner.n_bins)
    demos = [d for _c, d, hz in log if hz is not None]  # the trainer's recorded sessions
    print(f"  trainer sessions: {sum(d.finished for d in demos)} of {len(demos)} finished, "
          f"bumper pressed in {sum(d.bumped for d in demos)}, any contact in "
          f"{sum(d.touched for d in demos)} ({sum(map(contact_episodes, demos))} contacts); "
          f"LOO nmse at {n_comp} components: w {c['loo_nmse_w']:.2f}, v {c['loo_nmse_v']:.2f}")
    print(f"  start state: example(s) chosen {sorted(set(start.ex))}, their w "
          f"{sorted(set(np.round(w[start.ex], 2)))}, distance {start.d_bin.max():.2f}; "
          f"empty-ray instances in bin 0: {empty0}")
    print(f"  learner ({rep.course.nunique()} courses, stop at first bump): first > 0.8 m off "
          f"the zigzag at median {first.median():.1f} s (before barrel "
          f"{first_barrel.median():.0f}); turn sign = trainer's {agree:.0f}%"
          f"; trainer would command |w| > 1 in {100 * (rep.oracle_w.abs() > 1).mean():.0f}% "
          f"of steps, learner there mean |w| {rep.w[rep.oracle_w.abs() > 1].abs().mean():.2f}; "
          f"median PCA distance {rep.d_bin.median():.2f}; no example within 0.5: "
          f"{100 * (rep.n_05 == 0).mean():.0f}%; steps in bins 2-6: "
          f"{100 * rep.bin.between(2, 6).mean():.0f}%")
    print(f"  trainer's own states ({held.course.nunique()} fresh courses): model w nmse "
          f"{((hw - held.w) ** 2).mean() / var:.2f}, turn sign agrees "
          f"{100 * (np.sign(hw) == np.sign(held.w))[held.w.abs() > 0.2].mean():.0f}%, "
          f"median PCA distance {held.d_bin.median():.2f}, no example within 0.5: "
          f"{100 * (held.n_05 == 0).mean():.0f}%; true rays as query: nmse "
          f"{((w[held.ex_true] - held.w) ** 2).mean() / var:.2f}; spurious short rays per "
          f"state {held.spurious_rays.mean():.2f}")
    for label, d in (("learner", rep), ("trainer", held)):
        a = d[d.next_barrel < places.next_barrel.max()]
        ex = places.iloc[a.ex.to_numpy()]
        print(f"  {label}'s states with a barrel ahead: the neighbour is before the same barrel in "
              f"{100 * (ex.next_barrel.to_numpy() == a.next_barrel.to_numpy()).mean():.0f}%, "
              f"passes its barrel on the same zigzag side in "
              f"{100 * (ex.zig_side.to_numpy() == a.zig_side.to_numpy()).mean():.0f}%")
    for other in (False, True):
        s, g = loo_sides(t, places, other)
        print(f"  LOO ({'other sessions' if other else 'any other instance'}): neighbour's zigzag"
              f" side agrees {100 * s:.0f}%, turn sign {100 * g:.0f}%")
    print(f"  scorecard-like runs ({len(runs)}): success {100 * runs.success.mean():.0f}%, "
          f"finished {100 * runs.finished.mean():.0f}%, skips {runs.skips.mean():.1f}, "
          f"collisions {runs.collisions.mean():.1f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/lagr/train.yaml")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--courses", type=int, default=20, help="replay courses")
    ap.add_argument("--runs", type=int, default=30, help="scorecard-like runs per variant")
    ap.add_argument("--variant", action="append", choices=sorted(VARIANTS))
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for every variant (repeatable)")
    ap.add_argument("--handover", type=float, default=0.0,
                    help="scorecard-like runs: the trainer drives until x >= this (m)")
    ap.add_argument("--out", default="/tmp/lagr-slalom")
    a = ap.parse_args()
    single_threaded_blas()
    for name in a.variant or ["paper"]:
        out = Path(a.out) / f"{name}-s{a.seed}" / (f"handover{a.handover:g}" if a.handover else "")
        out.mkdir(parents=True, exist_ok=True)
        t, log, cfg, worlds = retrain(a.config, a.seed, (*VARIANTS[name], *a.overrides))
        places = train_places(t)
        places["rays_min_m"] = t.arrays()["ranges_m"].min(axis=1)
        rep = replay(t, cfg, worlds, a.courses, np.random.default_rng([a.seed, 16]),
                     handover_x=a.handover)
        held = heldout(t, worlds, 10, np.random.default_rng([a.seed, 17]))
        runs = takeover(t, cfg, worlds, a.runs, np.random.default_rng([a.seed, 18]),
                        [a.handover])
        for k, df in (("train_places", places), ("replay", rep), ("heldout", held),
                      ("runs", runs), ("sessions", pd.DataFrame(t.sessions))):
            df.to_csv(out / f"{k}.csv", index=False)
        summary(name, t, places, rep, held, runs, log)


def true_rays(course: Course, sim_params, pose) -> np.ndarray:
    """The rays cast in the true occupancy grid (no lag, gaps, false obstacles, full sight)."""
    from sim.lagr.perception import cast_rays
    sim = LagrSim(course, sim_params, np.random.default_rng(0))
    r = sim_params.rays
    return cast_rays(sim.truth, sim.grid, pose, r.angles(), r.max_range_m)


def heldout(t, worlds, n_courses: int, rng: np.random.Generator) -> pd.DataFrame:
    """The trainer on fresh courses (its own states), each state at 3 Hz queried on the model."""
    b, model = t.bcfg, t.model
    rows = []
    for k in range(n_courses):
        course, pose, sim = _fresh(worlds, b, rng)
        d = _drive(sim, Trainer(course, b.trainer, rng, pose).command,
                   control_hz=b.trainer.control_hz, until_s=60.0, record_hz=b.record_hz)
        by_t = {round(p[0], 6): p for p in d.path}
        for rec in d.records:
            p = by_t[round(rec[0], 6)]
            dist, i = model.query_one(rec[5], rec[1])
            nb, dy, side = barrel_place(course, p[1], p[2])
            tr = true_rays(course, b.sim, (p[1], p[2], p[3]))
            dt, it = model.query_one(tr, rec[1])
            z = model.components_ @ (rec[5] - model.mean_)
            tree = model.trees_[model._bin_one(rec[1])]
            rows.append({"course": k, "t_s": rec[0], "x_m": p[1], "y_m": p[2],
                         "bin": int(heading_bins(np.array([rec[1]]), model.n_bins)[0]),
                         "w": rec[3], "v": rec[2], "ex": int(i[0]), "d_bin": float(dist[0]),
                         "ex_true": int(it[0]), "d_true": float(dt[0]),
                         "n_05": len(tree.query_ball_point(z, 0.5)),
                         "n_10": len(tree.query_ball_point(z, 1.0)),
                         "next_barrel": nb, "dy_barrel_m": dy, "zig_side": side,
                         "spurious_rays": int(((rec[5] < tr - 0.3)).sum())})
    return pd.DataFrame(rows)


def takeover(t, cfg, worlds, n_courses: int, rng: np.random.Generator,
             handover: list[float]) -> pd.DataFrame:
    """The trainer drives until x >= each handover point (or not at all: 0), then the learner
    (after a collision the measured runs' shift manoeuvre, as in the scorecards); the slalom score
    of the whole run."""
    from experiments.lagr.scorecards import slalom_skips
    from experiments.lagr.train import autonomous_run
    b = t.bcfg
    rows = []
    for k in range(n_courses):
        course = make_course("slalom", worlds, rng)
        seeds = rng.integers(2**32, size=len(handover))
        barrels = np.array([o.vertices.mean(axis=0) for o in course.obstacles])
        for x0, s in zip(handover, seeds, strict=True):
            g = np.random.default_rng(s)
            pose = course.starts[0]
            sim = LagrSim(course, b.sim, g)
            sim.reset(pose)
            path = []
            if x0 > 0:
                trainer = Trainer(course, b.trainer, g, pose)
                while sim.robot.pose[0] < x0:
                    d = _drive(sim, trainer.command, control_hz=b.trainer.control_hz,
                               until_s=sim.time_s + 0.1)
                    path += d.path
            t_hand = sim.time_s
            run, drives = autonomous_run(sim, t.controller(), cfg.learner.control_hz, 120.0,
                                         cfg.protocol)
            coll = run["collisions"]
            path += [q for d in drives for q in d.path]
            pts = np.array([(q[1], q[2]) for q in path])
            skips, consec, reached = slalom_skips(pts, barrels)
            fin = drives[-1].finished
            rows.append({"course": k, "handover_x_m": x0, "handover_t_s": t_hand,
                         "finished": int(fin), "collisions": coll, "skips": skips,
                         "consecutive": int(consec), "barrels_reached": reached,
                         "success": int(fin and skips <= 2 and not consec)})
    return pd.DataFrame(rows)


if __name__ == "__main__":
    main()
