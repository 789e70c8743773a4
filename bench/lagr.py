"""LAGR speed: post-training processing for 2,560 instances and online recall, beside the paper.

Prints (best of several repeats, this machine):

- processing: PCA + eight KD-trees on 2,560 general-purpose instances (paper Table I: 227 ms;
  our goal <= 10 ms), and one online recall: projection + query (paper < 1 ms; goal <= 0.05 ms);
- ray casting: the learner's 60 rays in a course's obstacle map (vectorised numpy) against the
  same rays as pymunk segment queries on the obstacle shapes, and one stereo sensor frame;
- ``lagr eval`` at paper scale: one learner-variant unit and one hand-coded course timed, and
  the projected wall time of the whole evaluation on 2 workers (goal: 15 minutes).

The 2,560 instances come from ``results/lagr-train/model_general.npz`` when that file holds at
least that many; otherwise the synthetic trainer drives general-purpose courses until it has
them (a few seconds). Run from the project root: ``.venv/bin/python -m bench.lagr``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pymunk
from threadpoolctl import threadpool_limits

from experiments.config import load_config
from experiments.lagr.model import ModelFileError, build_learner, load_model
from experiments.lagr.train_config import TrainConfig
from sim.lagr.perception import cast_rays
from sim.lagr.sim import LagrSim, drive
from sim.lagr.trainer import Trainer
from sim.lagr.world import Worlds, make_course

ROOT = Path(__file__).resolve().parents[1]
N = 2560
PAPER_PROCESSING_MS, GOAL_PROCESSING_MS = 227.0, 10.0
PAPER_RECALL_MS, GOAL_RECALL_MS = 1.0, 0.05
LEARNER = {"n_components": 6, "n_bins": 8, "n_neighbors": 1, "use_speed": False,
           "speed_scale": 1.0}


def _best_s(fn, calls: int = 1, repeats: int = 7) -> float:
    """Best-of-``repeats`` seconds per call of ``fn`` (which makes ``calls`` calls)."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, (time.perf_counter() - t) / calls)
    return best


def instances() -> tuple[dict[str, np.ndarray], str]:
    """2,560 general-purpose training instances, from the trained model or freshly driven."""
    path = ROOT / "results" / "lagr-train" / "model_general.npz"
    try:
        _, _, arrays = load_model(path)
        if len(arrays["v_m_s"]) >= N:
            return {k: (v[:N] if k != "ray_angles_rad" else v) for k, v in arrays.items()}, \
                str(path.relative_to(ROOT))
    except ModelFileError:
        pass
    cfg, _ = load_config(ROOT / "configs" / "lagr" / "train.yaml", TrainConfig)
    bc = cfg.behaviours.general
    worlds = Worlds.load(ROOT / "configs" / "lagr" / "worlds.yaml")
    rng = np.random.default_rng(0)
    recs: list[tuple] = []
    while len(recs) < N:
        course = make_course("general", worlds, rng)
        sim = LagrSim(course, bc.sim, rng)
        sim.reset(course.starts[0])
        d = drive(sim, Trainer(course, bc.trainer, rng, course.starts[0]).command,
                  control_hz=bc.trainer.control_hz, until_s=bc.max_session_s,
                  record_hz=bc.record_hz)
        recs += d.records
    recs = recs[:N]
    arrays = {"goal_heading_rad": np.array([r[1] for r in recs]),
              "v_m_s": np.array([r[2] for r in recs]), "w_rad_s": np.array([r[3] for r in recs]),
              "speed_m_s": np.array([r[4] for r in recs]),
              "ranges_m": np.array([r[5] for r in recs]), "session": np.zeros(N, int),
              "ray_angles_rad": bc.sim.rays.angles()}
    return arrays, "driven now by the synthetic trainer (general-purpose courses)"


def learner_bench() -> None:
    arrays, source = instances()
    print(f"LAGR learner, {N} instances ({source}), 60 rays -> 6 components, 8 heading bins")
    threads = "BLAS on 1 thread (as lagr train runs it)"
    with threadpool_limits(1):
        build = _best_s(lambda: build_learner(arrays, LEARNER)) * 1e3
        model = build_learner(arrays, LEARNER)
        rng = np.random.default_rng(1)
        idx = rng.integers(N, size=2000)
        qs = arrays["ranges_m"][idx] + rng.normal(0, 0.05, (len(idx), 60))
        hs = arrays["goal_heading_rad"][idx]

        def recall() -> None:
            for q, h in zip(qs, hs, strict=True):
                model.predict_one(q, h)

        recall_ms = _best_s(recall, calls=len(idx), repeats=5) * 1e3
    default_build = _best_s(lambda: build_learner(arrays, LEARNER), repeats=3) * 1e3
    print(f"  processing (PCA + KD-trees)  {build:8.2f} ms   paper {PAPER_PROCESSING_MS:g} ms, "
          f"goal <= {GOAL_PROCESSING_MS:g} ms   [{threads}]")
    print(f"  same, default BLAS threads   {default_build:8.2f} ms")
    print(f"  recall (project + query)     {recall_ms:8.4f} ms   paper < {PAPER_RECALL_MS:g} ms, "
          f"goal <= {GOAL_RECALL_MS:g} ms")


def ray_bench() -> None:
    cfg, _ = load_config(ROOT / "configs" / "lagr" / "train.yaml", TrainConfig)
    worlds = Worlds.load(ROOT / "configs" / "lagr" / "worlds.yaml")
    rng = np.random.default_rng(2)
    course = make_course("general", worlds, rng)
    sim = LagrSim(course, cfg.behaviours.general.sim, rng)
    rays = cfg.behaviours.general.sim.rays
    angles = rays.angles()
    poses = [(float(x), float(y), float(th)) for x, y, th in
             zip(rng.uniform(0, course.finish_x_m, 200), rng.uniform(-5, 5, 200),
                 rng.uniform(-np.pi, np.pi, 200), strict=True)]

    def numpy_rays() -> None:
        for p in poses:
            cast_rays(sim.truth, sim.grid, p, angles, rays.max_range_m)

    space = sim.robot.space
    only_static = pymunk.ShapeFilter()

    def pymunk_rays() -> None:
        for x, y, th in poses:
            for a in angles:
                end = (x + rays.max_range_m * np.cos(th + a), y + rays.max_range_m * np.sin(th + a))
                space.segment_query_first((x, y), end, 0.0, only_static)

    t_np = _best_s(numpy_rays, calls=len(poses), repeats=3) * 1e6
    t_pm = _best_s(pymunk_rays, calls=len(poses), repeats=3) * 1e6
    stealth = cfg.behaviours.stealth.sim.rays

    def stealth_rays() -> None:
        for p in poses:
            cast_rays(sim.truth, sim.grid, p, stealth.angles(), stealth.max_range_m)

    t_st = _best_s(stealth_rays, calls=len(poses), repeats=3) * 1e6

    def frames() -> None:
        for p in poses[:50]:
            sim.map._frame(p)

    t_frame = _best_s(frames, calls=50, repeats=3) * 1e3
    print(f"ray casting on a general-purpose course ({len(course.obstacles)} obstacles, "
          f"{sim.grid.shape[0]} x {sim.grid.shape[1]} cells of {sim.grid.cell:g} m)")
    print(f"  60 rays x 5 m, numpy in the grid          {t_np:8.1f} us per perception")
    print(f"  60 rays x 5 m, pymunk segment queries     {t_pm:8.1f} us (exact geometry)")
    print(f"  60 rays x 10 m (stealth), numpy           {t_st:8.1f} us")
    print(f"  one stereo sensor frame (visibility)      {t_frame:8.2f} ms "
          f"(at {sim.p.perception.sensor_hz:g} Hz)")


def eval_bench() -> None:
    """Wall time of ``lagr eval``'s pieces at paper scale, and the projection for 2 cores."""
    from experiments.registry import experiment

    exp = experiment("lagr-eval")  # its units and how one runs, as a sweep would run them
    config = ROOT / "configs" / "lagr" / "eval.yaml"
    cfg, resolved = load_config(config, exp.config, scale="paper")
    units = {u.key: u for u in exp.units(cfg, resolved, config)}

    def unit_s(key: tuple) -> float:
        start = time.perf_counter()
        exp.run_unit(units[key].params, np.random.SeedSequence(0))
        return time.perf_counter() - start

    hand_s = unit_s(("handcoded", 3))
    variant_s = unit_s(("variant", "paper"))
    # the paper's learner's training again, another driver's runs
    driver_s = {d: unit_s(("driver", d)) for d in cfg.drivers}
    n_courses = len(cfg.course_numbers())
    n_variants = len(cfg.selected())
    n_seeds = len(cfg.other_seeds())  # each: the paper's learner, hand-coded courses, drivers
    cpu = (n_variants + n_seeds) * variant_s + (1 + n_seeds) * (n_courses * hand_s
                                                                + sum(driver_s.values()))
    print(f"lagr eval (paper scale: {n_variants} learner variants, {n_courses} measured courses "
          f"x {cfg.runs_per_start} runs x 5 starts, {n_seeds} more seeds): one variant unit "
          f"(training + measurement) {variant_s:.0f} s, one hand-coded course {hand_s:.1f} s; "
          "driver units " + ", ".join(f"{d} {t:.0f} s" for d, t in driver_s.items()))
    print(f"  projection (every variant costing as the paper's learner): {cpu:.0f} s of unit "
          f"time, ~{cpu / 2 / 60:.1f} min on 2 workers (+ scorecards, ~1 min); goal: full eval "
          "within 15 min")


def main() -> None:
    """Print the LAGR learner's and perception's costs, and lagr eval's projection."""
    learner_bench()
    ray_bench()
    eval_bench()
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs while timing)")


if __name__ == "__main__":
    main()
