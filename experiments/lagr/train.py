"""``lagr train``: train each behaviour with the synthetic trainer, save models, Table I.

One run-engine unit per behaviour. After every session the instances are appended and the
learner (PCA + heading-bin KD-trees) is rebuilt on all of them. Every behaviour follows the
paper's corrective protocol (``corrective``): trainer sessions from every start on a few
courses, then corrective training on fresh ones (autonomous runs; on a collision the robot backs
away and the trainer demonstrates the way round; with ``off_route_m`` / ``edge_m`` it also takes
over off its slalom zigzag or near the course's edge), moving on after enough successes or
attempts per start. Every other course-start session starts turned nearly away from the course
(``turned_starts_deg``), so the demonstrations cover large heading errors and the goal-heading
bins.
After training, the final model drives from every start of a few fresh courses, beside the
trainer on the same courses (the trajectory figure shows the first).

The unit's tables are deterministic. Table I's two timing columns (post-training processing,
online recall) are wall-clock measurements made afterwards in the main process.

The config schema is :mod:`experiments.lagr.train_config`, the report and Table I's markdown
:mod:`experiments.lagr.train_report`; this module is the protocol and the command.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from experiments.claims import write_claims
from experiments.config import ConfigError, config_hash
from experiments.engine import Unit, run_units, write_csv_atomic, write_text_atomic
from experiments.lagr.model import LEARNER_KEYS, build_learner, save_model
from experiments.lagr.plots import plot_components, plot_loo, plot_runs
from experiments.lagr.protocol import Protocol, timed_run
from experiments.lagr.train_config import (
    BehaviourConfig,
    Corrective,
    LearnerConfig,
    TrainConfig,
    learner_problem,
    load_worlds,
    single_threaded_blas,
    unit_inputs,
)
from experiments.lagr.train_report import OLD_LOO, table1_markdown, train_claims, train_report
from learn.lagr.boosted import BoostedCommands, BoostedController
from learn.lagr.example_nn import ExampleController, ExampleNN, heading_bins, loo_curve
from sim.lagr.robot import RobotParams
from sim.lagr.sim import Drive, LagrSim, drive
from sim.lagr.trainer import Trainer
from sim.lagr.world import Course, Worlds, make_course

# --------------------------------------------------------------------------- one behaviour


class Training:
    """The growing data set of one behaviour and the learner rebuilt after each session."""

    def __init__(self, cfg: TrainConfig, behaviour: str) -> None:
        self.cfg, self.behaviour = cfg, behaviour
        self.bcfg: BehaviourConfig = getattr(cfg.behaviours, behaviour)
        self.records: list[tuple] = []  # session, t, heading, v, w, speed, ranges
        self.sessions: list[dict] = []
        self.model = None
        self.course_starts = 0  # trainer sessions from a course start (turned_starts_deg cycle)

    def add_session(self, kind: str, course: int, start: int, drives: list[Drive],
                    duration_s: float, operator_s: float, collisions: int,
                    finished: bool, interventions: int = 0) -> None:
        """Append a session's instances and rebuild the learner on everything so far."""
        sid = len(self.sessions)
        n = 0
        for d in drives:
            for rec in d.records:
                self.records.append((sid, *rec))
                n += 1
        self.sessions.append({"session": sid, "kind": kind, "course": course, "start": start,
                              "duration_s": duration_s, "instances": n,
                              "collisions": collisions, "interventions": interventions,
                              "finished": int(finished), "operator_s": operator_s})
        if n:
            self.model = build_learner(self.arrays(), self.cfg.learner.model_dump())

    def arrays(self) -> dict[str, np.ndarray]:
        """The data set in the model file's layout."""
        rec = self.records
        return {"ranges_m": np.array([r[6] for r in rec], float),
                "goal_heading_rad": np.array([r[2] for r in rec], float),
                "v_m_s": np.array([r[3] for r in rec], float),
                "w_rad_s": np.array([r[4] for r in rec], float),
                "speed_m_s": np.array([r[5] for r in rec], float),
                "session": np.array([r[0] for r in rec], int),
                "ray_angles_rad": self.bcfg.sim.rays.angles()}

    def controller(self) -> ExampleController | BoostedController:
        return make_controller(self.model, self.cfg.learner, self.bcfg.sim.robot)


def make_controller(model: ExampleNN | BoostedCommands, learner: LearnerConfig,
                    robot: RobotParams) -> ExampleController | BoostedController:
    """The autonomous controller for *model* with the config's hysteresis settings (a boosted
    model: its commands clipped to the robot's limits)."""
    if isinstance(model, BoostedCommands):
        return BoostedController(model, (-robot.max_reverse_m_s, -robot.max_w_rad_s),
                                 (robot.max_v_m_s, robot.max_w_rad_s))
    return ExampleController(model, learner.hysteresis, learner.hysteresis_candidates,
                             (robot.max_v_m_s, robot.max_w_rad_s))


def learner_policy(controller: ExampleController):
    """A driving policy for :func:`sim.lagr.sim.drive`: the learner on the robot's perception."""

    def policy(sim: LagrSim) -> tuple[float, float]:
        v, w = controller.act(sim.ranges(), sim.goal_heading(), sim.robot.speed_m_s)
        return float(v), float(w)
    return policy


def back_away(sim: LagrSim, c: Corrective) -> None:
    """Reverse straight away from what the robot hit (forward, when it touched it behind its
    centre), from rest; not recorded."""
    sim.robot.halt()  # the collision stopped it
    away = -1.0 if sim.robot.contact_ahead() else 1.0  # touched behind the centre: forward
    sim.advance(away * c.back_away_m_s, 0.0, int(round(c.back_away_s * sim.p.robot.physics_hz)))
    sim.advance(0.0, 0.0, int(round(0.5 * sim.p.robot.physics_hz)))


def autonomous_run(sim: LagrSim, controller: ExampleController, control_hz: float,
                   until_s: float, p: Protocol) -> tuple[dict, list[Drive]]:
    """The learner drives fully autonomously to the finish. On a collision it makes the measured
    runs' manoeuvre (:func:`experiments.lagr.protocol.timed_run`: back off, shift sideways,
    carry on): the paper's robot, "running fully autonomously, ... execute[s] a similar
    automatic maneuver". Returns timed_run's (result row, drives): the time is the timed
    driving (the cap *until_s* if unfinished)."""
    controller.reset()
    p = p.model_copy(update={"run_cap_s": until_s, "control_hz": control_hz})
    return timed_run(sim, learner_policy(controller), p, on_restart=controller.reset)


def trainer_session(t: Training, rng: np.random.Generator, course_id: int, course: Course,
                    start: int, setup: bool) -> None:
    """The trainer drives one course from (near) one start, recording instances."""
    b = t.bcfg
    sim = LagrSim(course, b.sim, rng)
    x, y, th = course.starts[start]
    jx, jy, jth = rng.uniform(-1, 1, 3)
    turned = b.turned_starts_deg[t.course_starts % len(b.turned_starts_deg)] \
        if b.turned_starts_deg else 0.0
    t.course_starts += 1
    pose = (x + b.start_jitter_m * jx, y + b.start_jitter_m * jy,
            th + np.radians(turned + b.start_jitter_deg * jth))
    sim.reset(pose)
    trainer = Trainer(course, b.trainer, rng, pose)
    d = drive(sim, trainer.command, control_hz=b.trainer.control_hz,
              until_s=b.max_session_s, record_hz=b.record_hz)
    operator = sim.time_s + t.cfg.run_reset_s + (t.cfg.course_setup_s if setup else 0.0)
    t.add_session("trainer", course_id, start, [d], sim.time_s, operator, int(d.bumped),
                  d.finished)


def initial_course(t: Training, rng: np.random.Generator, course_id: int, course: Course,
                   starts: range) -> None:
    """The corrective protocol's initial training on one course: a trainer session from each
    start (the first pays the course set-up)."""
    for s in starts:
        trainer_session(t, rng, course_id, course, s, s == starts[0])


def _corrective_attempt(t: Training, rng: np.random.Generator, course_id: int, course: Course,
                        start: int) -> bool:
    """One autonomous attempt with interruptions; True if it finished without a collision."""
    b, c, lc = t.bcfg, t.bcfg.corrective, t.cfg.learner
    sim = LagrSim(course, b.sim, rng)
    pose = course.starts[start]
    sim.reset(pose)
    controller = t.controller()
    drives: list[Drive] = []
    recorded: list[Drive] = []
    collisions = interventions = 0
    trainer = Trainer(course, b.trainer, rng, pose)
    policy = learner_policy(controller)
    labelled = Drive()
    if c.dagger:
        policy = _dagger_policy(policy, trainer, labelled, b.record_hz)
        recorded.append(labelled)
    off = None
    unsure = np.inf  # confidence-based requests: hand over beyond this latent distance
    if c.request_quantile is not None:
        spacing = controller.model.spacing()
        unsure = float(np.quantile(spacing[np.isfinite(spacing)], c.request_quantile))
    if c.off_route_m is not None or c.edge_m is not None or np.isfinite(unsure):
        def off(s: LagrSim) -> bool:
            """What else makes the watching trainer take over: the robot off the zigzag, about
            to drive off the course, or the learner asking (far from every example)."""
            return ((c.off_route_m is not None and (trainer.off_route_m(s) or 0.0) > c.off_route_m)
                    or (c.edge_m is not None and s.edge_m() < c.edge_m)
                    or (np.isfinite(unsure) and controller.model.query_one(
                        s.ranges(), s.goal_heading(), s.robot.speed_m_s)[0][0] > unsure))
    while sim.time_s < b.max_session_s:
        d = drive(sim, policy, control_hz=lc.control_hz, until_s=b.max_session_s,
                  stop_on=c.collision, stop_if=off)
        drives.append(d)
        if d.collided(c.collision):
            collisions += 1
            back_away(sim, c)
        elif d.stopped:
            interventions += 1  # off the zigzag or the course: take over where the robot is
        else:
            break
        trainer.reset()
        demo = drive(sim, trainer.command, control_hz=b.trainer.control_hz,
                     until_s=min(sim.time_s + c.demo_s, b.max_session_s), record_hz=b.record_hz)
        recorded.append(demo)
        controller.reset()
    finished = drives[-1].finished
    t.add_session("corrective", course_id, start, recorded, sim.time_s,
                  sim.time_s + t.cfg.run_reset_s, collisions, finished, interventions)
    return collisions == 0 and interventions == 0 and finished


def corrective_course(t: Training, rng: np.random.Generator, course_id: int, course: Course,
                      starts: range) -> None:
    """Corrective training on one course: from each start, autonomous attempts until enough
    clean runs or the attempt limit; the course set-up goes on the operator's time."""
    c = t.bcfg.corrective
    first = len(t.sessions)
    for s in starts:
        successes = 0
        for _attempt in range(c.max_attempts):
            successes += _corrective_attempt(t, rng, course_id, course, s)
            if successes >= c.successes:
                break
    if len(t.sessions) > first:
        t.sessions[first]["operator_s"] += t.cfg.course_setup_s


def _dagger_policy(policy, trainer: Trainer, into: Drive, record_hz: float):
    """The learner drives; the trainer's command for each visited state is recorded in *into*.

    The trainer is queried on every control tick (it is stateful: stealth and path routes follow
    the robot), and its label is kept at the record rate, like the trainer's own sessions.
    """
    state = {"next": 0.0}

    def labelling(sim: LagrSim) -> tuple[float, float]:
        label = trainer.command(sim)
        t = sim.time_s
        if t + 1e-9 >= state["next"]:
            into.records.append((t, sim.goal_heading(), *label, sim.robot.speed_m_s,
                                 sim.ranges()))
            state["next"] = t + 1.0 / record_hz
        return policy(sim)
    return labelling


def train_behaviour(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: the whole training of one behaviour, then autonomous runs on fresh courses."""
    cfg, worlds = unit_inputs(params, TrainConfig)
    behaviour = params["behaviour"]
    t = Training(cfg, behaviour)
    course_seq, session_seq, demo_seq = seedseq.spawn(3)
    course_rng = np.random.default_rng(course_seq)
    rng = np.random.default_rng(session_seq)
    courses = 0
    c = t.bcfg.corrective
    for _ in range(c.initial_courses):
        course = make_course(behaviour, worlds, course_rng)
        initial_course(t, rng, courses, course, range(c.starts or len(course.starts)))
        courses += 1
    for _ in range(c.courses):
        course = make_course(behaviour, worlds, course_rng)
        corrective_course(t, rng, courses, course, range(c.starts or len(course.starts)))
        courses += 1
    tables = _tables(t)
    tables.update(_demo(t, worlds, demo_seq))
    return tables


def _tables(t: Training) -> dict[str, pd.DataFrame]:
    cfg, b = t.cfg, t.bcfg
    arrays = t.arrays()
    inst = pd.DataFrame({"session": arrays["session"],
                         "t_s": [r[1] for r in t.records],
                         "goal_heading_rad": arrays["goal_heading_rad"],
                         "v_m_s": arrays["v_m_s"], "w_rad_s": arrays["w_rad_s"],
                         "speed_m_s": arrays["speed_m_s"]})
    ranges = pd.DataFrame(arrays["ranges_m"],
                          columns=[f"range{i:02d}_m" for i in range(arrays["ranges_m"].shape[1])])
    instances = pd.concat([inst, ranges], axis=1)
    sessions = pd.DataFrame(t.sessions)
    loo = pd.DataFrame(loo_curve(arrays["ranges_m"], arrays["goal_heading_rad"],
                                 np.column_stack([arrays["v_m_s"], arrays["w_rad_s"]]),
                                 cfg.loo_components, cfg.learner.n_bins))
    loo = loo.rename(columns={"rmse_0": "rmse_v_m_s", "rmse_1": "rmse_w_rad_s"})
    recorded = sessions.kind.eq("trainer") | sessions.instances.gt(0)
    training_s = float(len(instances) / b.record_hz)
    summary = pd.DataFrame([{
        "instances": len(instances), "record_hz": b.record_hz,
        "training_mode_min": training_s / 60,
        "trainer_driving_min": float(sessions.duration_s[sessions.kind == "trainer"].sum()) / 60,
        "operator_min": float(sessions.operator_s.sum()) / 60,
        "courses": int(sessions.course.nunique()), "sessions": len(sessions),
        "recorded_sessions": int(recorded.sum()),
        "corrective_runs": int((sessions.kind == "corrective").sum()),
        "corrective_collisions": int(sessions.collisions[sessions.kind == "corrective"].sum()),
        "corrective_interventions": int(sessions.interventions.sum()),
        "trainer_collisions": int(sessions.collisions[sessions.kind == "trainer"].sum()),
    }])
    return {"instances": instances, "sessions": sessions, "loo": loo, "summary": summary}


def course_table(course: Course) -> pd.DataFrame:
    """A course's obstacles as a long table (obstacle, kind, vertex, x_m, y_m)."""
    return pd.DataFrame([(i, ob.kind, j, float(v[0]), float(v[1]))
                         for i, ob in enumerate(course.obstacles)
                         for j, v in enumerate(ob.vertices)],
                        columns=["obstacle", "kind", "vertex", "x_m", "y_m"])


def path_table(run: str, drives: list[Drive]) -> pd.DataFrame:
    """Control-tick trajectory rows of one run."""
    rows = [(run, *p) for d in drives for p in d.path]
    return pd.DataFrame(rows, columns=["run", "t_s", "x_m", "y_m", "heading_rad", "v_m_s",
                                       "w_rad_s", "bumped", "touched"])


def _demo(t: Training, worlds: Worlds, seedseq: np.random.SeedSequence
          ) -> dict[str, pd.DataFrame]:
    """The trainer and the final model from every start of fresh courses (first one plotted).
    Courses and each run draw from their own streams, so the courses do not depend on how the
    learner drives."""
    cfg, b = t.cfg, t.bcfg
    course_seq, run_seq = seedseq.spawn(2)
    course_rng = np.random.default_rng(course_seq)
    paths, runs, obstacles = [], [], []
    for k in range(cfg.demo_courses):
        course = make_course(t.behaviour, worlds, course_rng)
        for s, pose in enumerate(course.starts):
            g_trainer, g_learner = (np.random.default_rng(q) for q in run_seq.spawn(2))
            sim = LagrSim(course, b.sim, g_trainer)
            sim.reset(pose)
            d = drive(sim, Trainer(course, b.trainer, g_trainer, pose).command,
                      control_hz=b.trainer.control_hz, until_s=cfg.demo_run_s)
            trainer_time = sim.time_s
            paths.append(path_table(f"trainer course {k} start {s}", [d]))
            sim = LagrSim(course, b.sim, g_learner)
            sim.reset(pose)
            row, drives = autonomous_run(sim, t.controller(), cfg.learner.control_hz,
                                         cfg.demo_run_s, cfg.protocol)
            paths.append(path_table(f"learned course {k} start {s}", drives))
            runs.append({"course": k, "start": s, "time_s": row["time_s"],
                         "collisions": row["collisions"], "finished": row["finished"],
                         "trainer_time_s": trainer_time, "trainer_finished": int(d.finished)})
        table = course_table(course)
        table.insert(0, "course", k)
        table["finish_x_m"] = course.finish_x_m
        obstacles.append(table)
    return {"demo_course": pd.concat(obstacles, ignore_index=True),
            "demo_paths": pd.concat(paths, ignore_index=True), "demo_runs": pd.DataFrame(runs)}


# --------------------------------------------------------------------------- the command


def _timings(arrays: dict[str, np.ndarray], learner: dict, repeats: int,
             rng: np.random.Generator) -> tuple[float, float]:
    """Median ms of the post-training processing and of one online recall (project + query)."""
    build = []
    for _ in range(repeats):
        start = time.perf_counter()
        model = build_learner(arrays, learner)
        build.append(time.perf_counter() - start)
    idx = rng.integers(len(arrays["v_m_s"]), size=500)
    queries = arrays["ranges_m"][idx] + rng.normal(0, 0.05, (len(idx), arrays["ranges_m"].shape[1]))
    heads = arrays["goal_heading_rad"][idx]
    speeds = arrays["speed_m_s"][idx]
    start = time.perf_counter()
    for q, h, s in zip(queries, heads, speeds, strict=True):
        model.predict_one(q, h, s)
    recall = (time.perf_counter() - start) / len(idx)
    return float(np.median(build) * 1e3), recall * 1e3


def run_train(cfg: TrainConfig, resolved: dict, out: Path, *, behaviours: list[str],
              config_file: Path, scale: str, engine: dict, manifest_extra: dict) -> Path:
    """Train (or resume) the chosen behaviours; write models, CSVs, figures and the report."""
    if cfg.learner.kind != "nearest":  # a model file holds the paper's learner only
        raise ConfigError(f"{config_file}: learner.kind: {cfg.learner.kind!r} is for lagr "
                          "eval's variants only; lagr train saves the paper's learner")
    single_threaded_blas()
    worlds = load_worlds(cfg.worlds, config_file)
    units = [Unit(("behaviour", b), {"config": resolved, "behaviour": b,
                                     "worlds": worlds.model_dump(mode="json")})
             for b in behaviours]
    results = run_units(units, train_behaviour, out, seed=cfg.seed,
                        config_hash=config_hash(resolved), label="lagr train",
                        manifest_extra=manifest_extra, **engine)
    learner = cfg.learner.model_dump()
    rows, comps, loos, panels, consist = [], [], [], [], []
    timing_rng = np.random.default_rng(cfg.seed)
    for b in behaviours:
        tables = results[("behaviour", b)]
        bcfg: BehaviourConfig = getattr(cfg.behaviours, b)
        arrays = arrays_from_instances(tables["instances"], bcfg)
        found = learner_problem(learner, bcfg.sim.rays.n_rays, len(arrays["v_m_s"]))
        if found is not None:  # e.g. more neighbours than the protocol gathered instances
            key, msg = found
            raise ConfigError(f"{config_file}: learner.{key}: {msg} (behaviours.{b})")
        save_behaviour_model(out / f"model_{b}.npz", arrays, cfg, resolved, b)
        for name in ("instances", "sessions", "demo_paths", "demo_runs"):
            write_csv_atomic(out / b / f"{name}.csv", tables[name])
        processing_ms, recall_ms = _timings(arrays, learner, cfg.timing_repeats, timing_rng)
        s = tables["summary"].iloc[0]
        demo = tables["demo_runs"]
        rows.append({"behaviour": b, "instances": int(s.instances), "record_hz": s.record_hz,
                     "training_mode_min": s.training_mode_min, "operator_min": s.operator_min,
                     "courses": int(s.courses), "sessions": int(s.sessions),
                     "corrective_collisions": int(s.corrective_collisions),
                     "corrective_interventions": int(s.corrective_interventions),
                     "processing_ms": processing_ms, "recall_ms": recall_ms,
                     "demo_finished": int(demo.finished.sum()), "demo_runs": len(demo),
                     "demo_collisions": int(demo.collisions.sum()),
                     "trainer_finished": int(demo.trainer_finished.sum())})
        model = build_learner(arrays, learner)
        own = own_sessions(arrays, tables["sessions"])
        consist.append({"behaviour": b, "instances": len(arrays["v_m_s"]),
                        **consistency(arrays, cfg.learner.n_components, cfg.learner.n_bins,
                                      loo=tables["loo"],
                                      counts=[len(m) for m in model.members_], own=own),
                        "old_loo_nmse_v": OLD_LOO.get(b, (float("nan"),) * 2)[0],
                        "old_loo_nmse_w": OLD_LOO.get(b, (float("nan"),) * 2)[1]})
        angles = np.degrees(arrays["ray_angles_rad"])
        for k, comp in enumerate(model.components_[:6]):
            comps.append(pd.DataFrame({"behaviour": b, "component": k, "ray_angle_deg": angles,
                                       "loading": comp}))
        loo = tables["loo"].copy()
        loo.insert(0, "behaviour", b)
        loos.append(loo)
        course = tables["demo_course"]
        course = course[course.course == 0]
        paths = tables["demo_paths"]
        runs = [(name.replace(" course 0", ""), df) for name, df in
                paths[paths.run.str.contains(" course 0 ")].groupby("run", sort=False)]
        panels.append({"behaviour": b, "obstacles": course,
                       "finish_x_m": float(course.finish_x_m.iloc[0]) if len(course) else None,
                       "runs": runs[:6]})
    table1 = pd.DataFrame(rows)
    components = pd.concat(comps, ignore_index=True)
    loo = pd.concat(loos, ignore_index=True)
    write_csv_atomic(out / "table1.csv", table1)
    write_csv_atomic(out / "fig11_components.csv", components)
    write_csv_atomic(out / "loo.csv", loo)
    consist_table = pd.DataFrame(consist)
    write_csv_atomic(out / "consistency.csv", consist_table)
    write_text_atomic(out / "table1.md", table1_markdown(table1))
    plot_components(components, out / "fig11.png")
    plot_loo(loo, out / "loo.png")
    plot_runs(panels, out / "trajectories.png",
              "Trainer (dashed) and learned behaviour (solid) on a fresh course; x: collisions")
    write_claims(out, train_claims(table1, loo), scale)
    write_text_atomic(out / "report.md", train_report(cfg, table1, loo, scale, consist_table))
    return out


def save_behaviour_model(path: Path, arrays: dict[str, np.ndarray], cfg: TrainConfig,
                         resolved: dict, behaviour: str) -> None:
    """Write one behaviour's model file (``lagr train``'s layout and meta)."""
    learner = cfg.learner.model_dump()
    bcfg: BehaviourConfig = getattr(cfg.behaviours, behaviour)
    save_model(path, arrays,
               {"behaviour": behaviour, "learner": {k: learner[k] for k in LEARNER_KEYS},
                "controller": {k: learner[k] for k in ("hysteresis", "hysteresis_candidates",
                                                       "control_hz")},
                "rays": bcfg.sim.rays.model_dump(), "record_hz": bcfg.record_hz,
                "seed": cfg.seed, "config": resolved})


def own_sessions(arrays: dict[str, np.ndarray], sessions: pd.DataFrame) -> np.ndarray:
    """Which instances were recorded in the trainer's own sessions (not corrective ones)."""
    return np.isin(arrays["session"], sessions.session[sessions.kind == "trainer"])


def arrays_from_instances(instances: pd.DataFrame, bcfg: BehaviourConfig) -> dict[str, np.ndarray]:
    """The model arrays from a stored ``instances`` table."""
    cols = [c for c in instances.columns if c.startswith("range")]
    return {"ranges_m": instances[cols].to_numpy(float),
            "goal_heading_rad": instances.goal_heading_rad.to_numpy(float),
            "v_m_s": instances.v_m_s.to_numpy(float), "w_rad_s": instances.w_rad_s.to_numpy(float),
            "speed_m_s": instances.speed_m_s.to_numpy(float),
            "session": instances.session.to_numpy(int),
            "ray_angles_rad": bcfg.sim.rays.angles()}


def consistency(arrays: dict[str, np.ndarray], n_components: int, n_bins: int, *,
                loo: pd.DataFrame | None = None, counts: list[int] | None = None,
                own: np.ndarray | None = None) -> dict:
    """How consistent the trainer is, as the paper's learner sees it: leave-one-out error of
    v and w at *n_components* (MSE / variance: 1.0 is no better than the mean command), and
    the training instances in each goal-heading bin.

    *loo*: the LOO table already computed on these arrays and *n_bins* (``_tables``' ``loo``,
    columns ``n_components``, ``rmse_v_m_s``, ``rmse_w_rad_s``); its row at *n_components* is
    used, the curve is computed only if it has none. *counts*: the instances per heading bin,
    if already known (``len(m) for m in model.members_`` of a learner with *n_bins*)."""
    cmd = np.column_stack([arrays["v_m_s"], arrays["w_rad_s"]])

    def nmse(rows: np.ndarray | slice, rmse: tuple[float, float] | None = None
             ) -> tuple[float, float]:
        if rmse is None:
            row = loo_curve(arrays["ranges_m"][rows], arrays["goal_heading_rad"][rows],
                            cmd[rows], [n_components], n_bins)[0]
            rmse = row["rmse_0"], row["rmse_1"]
        var = cmd[rows].var(axis=0)
        var[var == 0] = 1.0
        return rmse[0] ** 2 / var[0], rmse[1] ** 2 / var[1]

    at = loo[loo.n_components == n_components] if loo is not None else None
    nmse_v, nmse_w = nmse(slice(None), (at.rmse_v_m_s.iloc[0], at.rmse_w_rad_s.iloc[0])
                          if at is not None and len(at) else None)
    # The same figure within the trainer's own sessions (corrective demonstrations are from
    # wherever the learner went wrong: sparse by design, so they raise the figure).
    own_v = own_w = float("nan")
    if own is not None and 2 < own.sum() < len(own):
        own_v, own_w = nmse(own)
    if counts is None:
        counts = np.bincount(heading_bins(arrays["goal_heading_rad"], n_bins), minlength=n_bins)
    counts = np.asarray(counts)
    return {"n_components": n_components, "loo_nmse_v": nmse_v, "loo_nmse_w": nmse_w,
            "own_loo_nmse_v": own_v, "own_loo_nmse_w": own_w,
            **{f"bin{k}": int(c) for k, c in enumerate(counts)},
            "empty_bins": int((counts == 0).sum())}
