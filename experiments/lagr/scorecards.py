"""Behaviour scorecards: saved models of slalom, stealth, path and general driven on fresh courses.

Per run (learned model and, for reference, the trainer on the same course and start):

- slalom: barrels passed on the wrong side of the zigzag (a barrel is *skipped* when the robot
  passes it on the same side as the previous one); success = finished with at most
  ``slalom_max_skips`` skips, none consecutive (the paper: about 80% of runs);
- stealth: share of driving time within ``stealth_near_m`` of an obstacle (true clearance);
- path: seconds until the robot centre first leaves every path corridor;
- general: goal reached, collisions, and for runs from a cul-de-sac mouth whether the robot got
  ``culdesac_escape_m`` past its start in x (out round the cul-de-sac).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import ndimage

from experiments.engine import Unit
from experiments.lagr.eval_config import EvalConfig
from experiments.lagr.model import ModelFileError, load_model
from experiments.lagr.train import autonomous_run, make_controller
from experiments.lagr.train_config import TrainConfig, unit_inputs
from sim.lagr.sim import Drive, LagrSim, drive
from sim.lagr.trainer import Trainer
from sim.lagr.world import Course, Worlds, make_course, on_corridors


def file_digest(path: Path) -> str:
    """sha256 of a file (unit params carry it, so a retrained model is not resumed over)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def scorecard_units(cfg, resolved: dict, worlds: Worlds, models: Path,
                    behaviours: list[str]) -> list[Unit]:
    """One unit per behaviour; raises ModelFileError (one line) for a missing or bad model."""
    units = []
    for b in behaviours:
        path = models / f"model_{b}.npz"
        _, meta, _ = load_model(path)  # validates the file before any unit runs
        if meta.get("behaviour") != b:
            raise ModelFileError(f"{path}: meta.behaviour: {meta.get('behaviour')!r}, "
                                 f"expected {b!r}")
        units.append(Unit(("scorecard", b), {"config": resolved, "behaviour": b,
                                             "model": str(path), "digest": file_digest(path),
                                             "worlds": worlds.model_dump(mode="json")}))
    return units


def slalom_skips(path: np.ndarray, barrels: np.ndarray) -> tuple[int, bool, int]:
    """(skipped barrels, whether two skips were consecutive, barrels reached) along a path.

    *path*: (n, 2) x, y in driving order; *barrels*: (m, 2) centres.
    """
    barrels = barrels[np.argsort(barrels[:, 0])]
    sides = []
    for bx, by in barrels:
        past = np.flatnonzero(path[:, 0] >= bx)
        if not len(past):
            break
        sides.append(np.sign(path[past[0], 1] - by) or 1.0)
    skips = [sides[i] == sides[i - 1] for i in range(1, len(sides))]
    consecutive = any(a and b for a, b in zip(skips, skips[1:], strict=False))
    return int(sum(skips)), bool(consecutive), len(sides)


def _metrics(behaviour: str, course: Course, sim: LagrSim, drives: list[Drive], sc,
             start: int) -> dict:
    pts = np.array([(p[1], p[2]) for d in drives for p in d.path]) if any(
        d.path for d in drives) else np.zeros((0, 2))
    ts = np.array([p[0] for d in drives for p in d.path])
    out: dict = {}
    if behaviour == "slalom":
        barrels = np.array([o.vertices.mean(axis=0) for o in course.obstacles])
        skips, consecutive, reached = slalom_skips(pts, barrels)
        out.update(skipped_barrels=skips, consecutive_skips=int(consecutive),
                   barrels_reached=reached)
    elif behaviour == "stealth":
        clearance = ndimage.distance_transform_edt(~sim.truth) * sim.grid.cell
        i, j = sim.grid.index(pts) if len(pts) else (np.zeros(0, int), np.zeros(0, int))
        i = np.clip(i, 0, sim.grid.shape[0] - 1)
        j = np.clip(j, 0, sim.grid.shape[1] - 1)
        near = clearance[i, j] < sc.stealth_near_m
        out["near_obstacle_share"] = float(near.mean()) if len(near) else float("nan")
    elif behaviour == "path":
        left = np.flatnonzero(~on_corridors(course, pts))
        out["on_path_s"] = float(ts[left[0]]) if len(left) else float(sim.time_s)
        out["left_path"] = int(len(left) > 0)
    elif behaviour == "general":
        x0 = course.starts[start][0]
        escaped = bool(len(pts)) and float(pts[:, 0].max()) >= x0 + sc.culdesac_escape_m
        out["culdesac_start"] = int(start > 0)
        out["escaped"] = int(escaped) if start > 0 else -1
    return out


def scorecard_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Drive one behaviour's saved model and the trainer from every start of fresh courses."""
    cfg, worlds = unit_inputs(params, EvalConfig)
    sc = cfg.scorecards
    behaviour = params["behaviour"]
    model, meta, _ = load_model(params["model"])
    tcfg = TrainConfig.model_validate(meta["config"])
    b = getattr(tcfg.behaviours, behaviour)
    c = b.corrective
    # Courses from their own stream, each run's perception and trainer from one of its own, so
    # how one run drives never changes the courses or the runs after it (the comparisons
    # between learners stay paired).
    course_seq, run_seq = seedseq.spawn(2)
    g_course = np.random.default_rng(course_seq)
    rows = []
    for k in range(sc.courses):
        course = make_course(behaviour, worlds, g_course)
        for s, pose in enumerate(course.starts):
            g_trainer, g_learner = (np.random.default_rng(q) for q in run_seq.spawn(2))
            sim = LagrSim(course, b.sim, g_trainer)
            sim.reset(pose)
            d = drive(sim, Trainer(course, b.trainer, g_trainer, pose).command,
                      control_hz=b.trainer.control_hz, until_s=sc.run_cap_s,
                      stop_on=c.collision)
            rows.append({"behaviour": behaviour, "driver": "trainer", "course": k, "start": s,
                         "time_s": sim.time_s, "finished": int(d.finished),
                         "collisions": int(d.collided(c.collision)),
                         **_metrics(behaviour, course, sim, [d], sc, s)})
            sim = LagrSim(course, b.sim, g_learner)
            sim.reset(pose)
            controller = make_controller(model, tcfg.learner, b.sim.robot)
            run, drives = autonomous_run(sim, controller, tcfg.learner.control_hz,
                                         sc.run_cap_s, cfg.protocol)
            rows.append({"behaviour": behaviour, "driver": "learned", "course": k, "start": s,
                         "time_s": run["time_s"], "finished": run["finished"],
                         "collisions": run["collisions"],
                         **_metrics(behaviour, course, sim, drives, sc, s)})
    return {"scorecard": pd.DataFrame(rows)}


def summarise(card: pd.DataFrame, sc) -> pd.DataFrame:
    """One row per (behaviour, driver): the headline number of each scorecard."""
    rows = []
    for (beh, driver), g in card.groupby(["behaviour", "driver"], sort=False):
        row = {"behaviour": beh, "driver": driver, "runs": len(g),
               "finished_pct": 100 * float(g.finished.mean()),
               "collisions_per_run": float(g.collisions.mean())}
        if beh == "slalom":
            ok = (g.finished == 1) & (g.skipped_barrels <= sc.slalom_max_skips) & (
                g.consecutive_skips == 0)
            row["slalom_success_pct"] = 100 * float(ok.mean())
            row["mean_skipped_barrels"] = float(g.skipped_barrels.mean())
        elif beh == "stealth":
            row["near_obstacle_pct"] = 100 * float(g.near_obstacle_share.mean())
        elif beh == "path":
            row["mean_on_path_s"] = float(g.on_path_s.mean())
            row["left_path_pct"] = 100 * float(g.left_path.mean())
        elif beh == "general":
            cul = g[g.culdesac_start == 1]
            row["culdesac_escape_pct"] = 100 * float(cul.escaped.mean()) if len(cul) \
                else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)
