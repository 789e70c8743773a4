"""LAGR part 2: the voting baseline, the timing/collision protocol, Tables II-IV, bootstrap CIs,
scorecard geometry, and ``lagr eval --scale smoke`` end to end (files, columns, determinism)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from cli.lagr import main
from experiments.lagr import tables as tb
from experiments.lagr.protocol import (
    Protocol,
    approach_kind,
    shift_manoeuvre,
    timed_run,
    window_kinds,
)
from experiments.lagr.scorecards import slalom_skips
from sim.lagr.robot import RobotParams
from sim.lagr.sim import Drive, LagrSim, SimParams, drive
from sim.lagr.voting import VotingController, VotingParams
from sim.lagr.world import Course, Obstacle, Worlds, make_course, rect

NOISELESS = SimParams().model_copy(update={"perception": SimParams().perception.noiseless()})
VOTING = VotingParams()  # the frozen values (configs/lagr/eval.yaml repeats them)


def _course(obstacles: list[np.ndarray]) -> Course:
    return Course("obstacles", [Obstacle("bin", v) for v in obstacles], [(0.0, 0.0, 0.0)],
                  (30.0, 0.0), 15.0, (-3.0, -8.0, 18.0, 8.0))


def _drive_voting(course: Course, until_s: float) -> tuple[LagrSim, dict]:
    sim = LagrSim(course, NOISELESS, np.random.default_rng(0))
    sim.reset(course.starts[0])
    row, _ = timed_run(sim, VotingController(VOTING).command,
                       Protocol(run_cap_s=until_s, start_jitter_m=0.0))
    return sim, row


# --------------------------------------------------------------------------- voting baseline


def test_voting_picks_goal_direction_in_free_space() -> None:
    ctl = VotingController(VOTING)
    angles = np.radians(np.linspace(-88.5, 88.5, 60))
    for goal_deg in (-60, -20, 0, 35, 70):
        total, veto = ctl.votes(np.full(60, 5.0), angles, 5.0, np.radians(goal_deg),
                                np.zeros((0, 2)), 0.375, 0.6)
        assert not veto.any()
        best = np.degrees(ctl.directions[int(np.argmax(total))])
        assert abs(best - goal_deg) <= 180 / 36 / 2 + 1e-9  # the nearest candidate


def test_voting_never_picks_a_vetoed_direction() -> None:
    ctl = VotingController(VOTING)
    angles = np.radians(np.linspace(-88.5, 88.5, 60))
    # A wall 0.9 m ahead (0.3 m from the nose) from y = -2 to y = 1: straight and right are
    # blocked, left is open.
    wall = np.column_stack([np.full(31, 0.9), np.linspace(-2.0, 1.0, 31)])
    ranges = np.full(60, 5.0)
    ranges[np.abs(angles) < np.radians(35)] = 0.9
    total, veto = ctl.votes(ranges, angles, 5.0, 0.0, wall, 0.375, 0.6)
    assert veto[len(veto) // 2]  # straight at the goal is vetoed
    k = int(np.argmax(np.where(veto, -np.inf, total)))
    assert not veto[k] and ctl.directions[k] > 0


def test_voting_heads_to_goal_and_avoids_a_wall() -> None:
    sim, row = _drive_voting(_course([]), 20.0)
    assert row["finished"] == 1 and row["collisions"] == 0
    assert abs(sim.robot.pose[1]) < 0.3  # straight down the goal line
    sim, row = _drive_voting(_course([rect(4.0, 0.0, 0.6, 5.0)]), 40.0)
    assert row["finished"] == 1 and row["collisions"] == 0


def test_voting_sees_only_the_robots_flawed_perception() -> None:
    """The baseline faces the learner's perception: a sensor that drops every
    obstacle cell (false gaps) leaves it blind, so it drives into a wall it avoids otherwise."""
    wall = _course([rect(4.0, 0.0, 0.6, 5.0)])
    blind = SimParams().model_copy(update={"perception": SimParams().perception.model_copy(
        update={"false_gap_p": 1.0, "false_obstacle_p": 0.0})})
    sim = LagrSim(wall, blind, np.random.default_rng(0))
    sim.reset(wall.starts[0])
    row, _ = timed_run(sim, VotingController(VOTING).command,
                       Protocol(run_cap_s=15.0, start_jitter_m=0.0, max_collisions=1))
    assert row["collisions"] == 1
    _, row = _drive_voting(wall, 40.0)
    assert row["collisions"] == 0


def test_voting_few_collisions_on_seeded_obstacle_fields() -> None:
    worlds = Worlds.load(Path(__file__).parents[2] / "configs/lagr/worlds.yaml")
    g = np.random.default_rng(2024)
    collisions, finished = 0, 0
    for _ in range(2):
        course = make_course("obstacles", worlds, g)
        for pose in course.starts:
            sim = LagrSim(course, SimParams(), g)
            sim.reset(pose)
            row, _ = timed_run(sim, VotingController(VOTING).command, Protocol())
            collisions += row["collisions"]
            finished += row["finished"]
    # The paper's hand-coded behaviour: 0 to 0.36 collisions per run.
    assert finished >= 9 and collisions <= 3


# --------------------------------------------------------------------------- protocol


def test_timer_stops_on_collision_and_shift_clears_the_obstacle() -> None:
    # A short wall just right of the robot's line: driving straight hits it; the left side is
    # the open one, so the shift goes left and the straight run then finishes.
    course = _course([rect(4.0, -0.4, 0.4, 1.4)])
    sim = LagrSim(course, NOISELESS, np.random.default_rng(0))
    sim.reset((0.0, 0.0, 0.0))
    restarts = []
    p = Protocol(back_s=1.0, shift_m=1.0)
    row, drives = timed_run(sim, lambda s: (1.0, 0.0), p, lambda: restarts.append(s_y(sim)))
    assert row["collisions"] == 1 and row["finished"] == 1 and len(restarts) == 1
    assert restarts[0] == pytest.approx(1.0, abs=0.05)  # shifted 1 m to the left
    # Timed seconds are the driving only: the back-off is not on the clock.
    assert row["manoeuvre_s"] == pytest.approx(1.0, abs=1e-9)
    assert row["time_s"] == pytest.approx(sim.time_s - row["manoeuvre_s"])
    assert drives[0].bumped and not drives[1].bumped
    assert row["approach_straight"] == 1 and row["approach_turning"] == 0  # w = 0 into it


def test_the_manoeuvre_backs_off_from_rest_and_never_shifts_through_an_obstacle() -> None:
    # Driving at cruise into the wall, then: a bar along the robot's left flank (its left end
    # pose is clear, the way there is not) and a block where the right shift would end.
    wall, bar = rect(4.0, -0.4, 0.4, 1.4), rect(2.9, 0.5, 1.8, 0.1)
    block = rect(2.9, -1.3, 1.8, 0.6)
    sim = LagrSim(_course([wall, bar, block]), NOISELESS, np.random.default_rng(0))
    sim.reset((0.0, 0.0, 0.0))
    d = drive(sim, lambda s: (1.0, 0.0), control_hz=8.0, until_s=10.0, stop_on="contact")
    assert d.collided("contact") and sim.robot.speed_m_s == pytest.approx(0.0, abs=0.05)
    x_hit = sim.robot.pose[0]
    side = shift_manoeuvre(sim, Protocol())
    # 1 s at 0.4 m/s from rest (1 m/s^2): ~0.32 m back, although it hit at 1 m/s.
    assert x_hit - sim.robot.pose[0] == pytest.approx(0.32, abs=0.03)
    # The open left side's end pose is clear but the way there crosses the bar; the right
    # side's 1 m ends in the block: half of it, to the right.
    assert side == "right" and sim.robot.pose[1] == pytest.approx(-0.5, abs=0.02)


def test_a_rear_corner_in_contact_moves_the_robot_forward_off_it() -> None:
    # Turning in place swings a rear corner into a bin behind: backing off would push into it.
    rear = -RobotParams().length_m / 2 - 0.3
    sim = LagrSim(_course([rect(rear, 0.0, 0.5, 0.4)]), NOISELESS, np.random.default_rng(0))
    sim.reset((0.0, 0.0, 0.0))
    d = drive(sim, lambda s: (0.0, 1.0), control_hz=8.0, until_s=3.0, stop_on="contact")
    assert d.collided("contact") and not sim.robot.contact_ahead()
    x0, y0, th = sim.robot.pose
    assert shift_manoeuvre(sim, Protocol()) != "none" and not sim.robot.touching()
    x1, y1, _ = sim.robot.pose
    assert (x1 - x0) * np.cos(th) + (y1 - y0) * np.sin(th) > 0.2  # forward along its heading


def test_corrective_training_backs_away_its_full_distance_after_a_collision_at_cruise() -> None:
    from experiments.lagr.train import back_away
    from experiments.lagr.train_config import Corrective

    sim = LagrSim(_course([rect(4.0, -0.4, 0.4, 1.4)]), NOISELESS, np.random.default_rng(0))
    sim.reset((0.0, 0.0, 0.0))
    drive(sim, lambda s: (1.0, 0.0), control_hz=8.0, until_s=10.0, stop_on="contact")
    x_hit = sim.robot.pose[0]
    back_away(sim, Corrective())  # 1.5 s at 0.4 m/s, then 0.5 s of stopping
    assert x_hit - sim.robot.pose[0] == pytest.approx(0.6, abs=0.03)


def test_the_learner_running_autonomously_makes_the_same_shift_after_a_collision() -> None:
    # Scorecards and lagr train's runs after training: "running fully autonomously" the paper's
    # robot makes "a similar automatic maneuver" to the measured runs' shift. A learner that
    # only ever saw "straight on" hits the wall, is shifted left, then finishes; backing
    # straight off instead would meet the same scene and the same command again.
    from experiments.lagr.train import autonomous_run
    from learn.lagr.example_nn import ExampleController, ExampleNN

    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(0.5, 5.0, (40, 60)), rng.uniform(-np.pi, np.pi, 40)])
    model = ExampleNN().fit(X, np.tile([1.0, 0.0], (40, 1)))
    course = _course([rect(4.0, -0.4, 0.4, 1.4)])
    sim = LagrSim(course, NOISELESS, np.random.default_rng(0))
    sim.reset((0.0, 0.0, 0.0))
    row, drives = autonomous_run(sim, ExampleController(model), 8.0, 30.0, Protocol())
    assert row["collisions"] == 1 and row["finished"] == 1 and len(drives) == 2
    assert drives[1].path[0][2] == pytest.approx(1.0, abs=0.05)  # restarted 1 m to the left


def test_a_corner_touch_is_a_collision_only_when_any_contact_counts() -> None:
    # A bin behind the rear face: turning in place swings a rear corner into it while the
    # front bumper stays free. People timing a run count it; the bumper does not.
    rear = -RobotParams().length_m / 2 - 0.3
    course = _course([rect(rear, 0.0, 0.5, 0.4)])
    rows = {}
    for kind in ("contact", "bumper"):
        sim = LagrSim(course, NOISELESS, np.random.default_rng(0))
        sim.reset((0.0, 0.0, 0.0))
        p = Protocol(collision=kind, run_cap_s=2.0, back_s=0.0, max_collisions=1)
        rows[kind], _ = timed_run(sim, lambda s: (0.0, 1.0), p)
    assert rows["contact"]["collisions"] == 1 and rows["contact"]["bumper"] == 0
    assert rows["contact"]["driven_s"] < 2.0  # the touch stopped the timer
    assert rows["contact"]["approach_turning"] == 1  # one steady turn into it
    assert rows["bumper"]["collisions"] == 0 and rows["bumper"]["contacts"] == 1
    assert rows["bumper"]["driven_s"] == pytest.approx(2.0)


def test_approach_kind_reads_the_turns_before_the_collision() -> None:
    def ending(ws: list[float]) -> Drive:  # control ticks at 8 Hz, the last one the collision
        return Drive(path=[(k / 8, 0, 0, 0, 1.0, w, 0, 0) for k, w in enumerate(ws)])
    assert approach_kind(ending([0.5, -0.5] * 8), 1.5, 0.3) == "oscillating"
    assert approach_kind(ending([0.5] * 16), 1.5, 0.3) == "turning"
    assert approach_kind(ending([0.1, -0.1] * 8), 1.5, 0.3) == "straight"  # below 0.3 rad/s
    # Only the last 1.5 s count: a turn each way 3 s before, then straight in.
    assert approach_kind(ending([1.0, -1.0] + [0.0] * 24), 1.5, 0.3) == "straight"
    assert approach_kind(ending([1.0, -1.0] + [0.0] * 24), 4.0, 0.3) == "oscillating"
    assert window_kinds(ending([0.0, 0.5, 0.0, -0.5]), 1.5, 0.3) == [
        "straight", "turning", "turning", "oscillating"]


def s_y(sim: LagrSim) -> float:
    return sim.robot.pose[1]


def test_unfinished_run_scores_the_cap() -> None:
    course = _course([rect(3.0, 0.0, 0.4, 12.0)])  # a wall across the whole field
    sim = LagrSim(course, NOISELESS, np.random.default_rng(0))
    sim.reset((0.0, 0.0, 0.0))
    row, _ = timed_run(sim, lambda s: (1.0, 0.0), Protocol(run_cap_s=20.0, max_collisions=3))
    assert row["finished"] == 0 and row["collisions"] == 3 and row["time_s"] == 20.0
    assert row["driven_s"] < 20.0 and row["left_area"] == 0
    sim.reset((0.0, 0.0, np.pi / 2))  # straight out of the side of the map
    row, _ = timed_run(sim, lambda s: (1.0, 0.0), Protocol(run_cap_s=20.0))
    assert row == {**row, "finished": 0, "collisions": 0, "left_area": 1, "time_s": 20.0}
    assert row["driven_s"] < 20.0


# --------------------------------------------------------------------------- tables


def _log() -> pd.DataFrame:
    rows = []
    # course 3: learned collides in run (0, 0) only; hand-coded never, but its body touches a
    # bin once in run (1, 0).
    for beh, data in (("paper", [(0, 0, 25.0, 2, 1), (1, 0, 20.0, 0, 1)]),
                      ("handcoded", [(0, 0, 22.0, 0, 1), (1, 0, 24.0, 0, 1)])):
        for start, run, t, c, f in data:
            rows.append({"behaviour": beh, "course": 3, "start": start, "run": run,
                         "time_s": t, "collisions": c, "finished": f,
                         "contacts": c + int(beh == "handcoded" and start == 1),
                         "bumper": min(c, 1)})
    # course 7: both collide once in the same run; otherwise clean.
    for beh, times in (("paper", (30.0, 18.0)), ("handcoded", (26.0, 21.0))):
        for start, t in enumerate(times):
            rows.append({"behaviour": beh, "course": 7, "start": start, "run": 0,
                         "time_s": t, "collisions": int(start == 0), "finished": 1,
                         "contacts": int(start == 0), "bumper": int(start == 0)})
    return pd.DataFrame(rows)


def test_tables_from_a_hand_made_log() -> None:
    runs = _log()
    t2 = tb.table2(runs).set_index(["course", "behaviour"])
    assert t2.loc[(3, "learned"), "collision_free_pct"] == 50
    assert t2.loc[(3, "learned"), "collisions_per_run"] == 1.0
    assert t2.loc[(3, "handcoded"), "collision_free_pct"] == 100
    assert t2.loc[(7, "handcoded"), "collisions_per_run"] == 0.5
    assert t2.loc[(3, "learned"), "paper_collision_free_pct"] == 49
    t3 = tb.time_table(runs, tb.PAPER_TABLE3, False).set_index(["course", "behaviour"])
    assert t3.loc[(3, "learned"), "mean_time_s"] == 22.5
    assert t3.loc[(7, "handcoded"), "mean_time_s"] == 23.5
    t4 = tb.time_table(runs, tb.PAPER_TABLE4, True).set_index(["course", "behaviour"])
    # Only the pairs where neither collided: course 3 start 1, course 7 start 1.
    assert t4.loc[(3, "learned"), "mean_time_s"] == 20.0
    assert t4.loc[(3, "handcoded"), "mean_time_s"] == 24.0
    assert t4.loc[(7, "learned"), "runs"] == 1
    hit = runs.copy()
    hit.loc[(hit.course == 7) & (hit.start == 1), "collisions"] = 1
    t4 = tb.time_table(hit, tb.PAPER_TABLE4, True).set_index(["course", "behaviour"])
    assert t4.loc[(7, "learned"), "runs"] == 0 and np.isnan(t4.loc[(7, "learned"),
                                                                   "mean_time_s"])
    assert "| 7 | 0 | n/a / 23.6 | n/a / 21.0 |" in tb.time_markdown(t4.reset_index())
    per_start, per_course = tb.differences(runs, 0.9, 200, 0)
    allc = per_course[per_course.subset == "all"].set_index("course")
    assert allc.loc[3, "mean_diff_s"] == pytest.approx(((22 - 25) + (24 - 20)) / 2)
    free = per_start[per_start.subset == "collision_free"]
    assert list(zip(free.course, free.start, free.mean_diff_s, strict=True)) == [(3, 1, 4.0),
                                                                                (7, 1, 3.0)]
    # Collisions counted as any contact: the extra columns are the bumper presses ...
    md = tb.table2_markdown(tb.table2(runs), "contact")
    assert "bumper presses/run" in md
    assert "| 3 | 2/2 | 50 / 49 | 100 / 100 | 1.00 / 0.69 | 0.00 / 0.00 | 0.50 | 0.00 |" in md
    # ... counted as bumper presses: they are the contacts.
    md = tb.table2_markdown(tb.table2(runs), "bumper")
    assert "| 3 | 2/2 | 50 / 49 | 100 / 100 | 1.00 / 0.69 | 0.00 / 0.00 | 1.00 | 0.50 |" in md
    assert t2.loc[(7, "learned"), "contacts_per_run"] == 0.5
    assert np.isnan(tb.table2(runs.drop(columns="contacts")).contacts_per_run).all()
    assert np.isnan(tb.table2(runs.drop(columns="bumper")).bumper_per_run).all()
    fixes = tb.fixes_table(runs, 0.9, 200, 0).set_index("behaviour")
    # Paired: hand-coded (0, 0, 1, 0) minus learned (2, 0, 1, 0), averaged.
    assert fixes.loc["handcoded", "collisions_vs_paper"] == pytest.approx(-0.5)


def test_bootstrap_ci_known_case() -> None:
    x = np.random.default_rng(5).normal(10.0, 2.0, 400)
    m, lo, hi = tb.bootstrap_ci(x, 0.9, 4000, 1)
    half = 1.645 * x.std(ddof=1) / np.sqrt(len(x))  # the normal-theory 90% half-width
    assert m == pytest.approx(x.mean())
    assert lo < m < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.15)
    assert (m - lo) == pytest.approx(hi - m, rel=0.3)
    assert tb.bootstrap_ci(np.array([3.0, 3.0, 3.0])) == (3.0, 3.0, 3.0)
    assert np.isnan(tb.bootstrap_ci(np.array([1.0]))[1])


def test_slalom_skips() -> None:
    barrels = np.array([[2.0, 0.0], [4.0, 0.0], [6.0, 0.0], [8.0, 0.0]])
    xs = np.linspace(0, 10, 101)
    zigzag = np.column_stack([xs, np.where((xs // 2) % 2 == 0, 1.0, -1.0)])
    zigzag[:, 1] = np.where(np.isin(np.round(xs, 6), [2, 6]), 1.0, zigzag[:, 1])
    zigzag[:, 1] = np.where(np.isin(np.round(xs, 6), [4, 8]), -1.0, zigzag[:, 1])
    assert slalom_skips(zigzag, barrels) == (0, False, 4)
    straight_left = np.column_stack([xs, np.ones_like(xs)])
    assert slalom_skips(straight_left, barrels) == (3, True, 4)
    assert slalom_skips(straight_left[:50], barrels)[2] == 2  # stopped at x = 4.9


# --------------------------------------------------------------------------- the command


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


@pytest.fixture()
def models(lagr_models: Path) -> Path:
    """The session's ``lagr train --scale smoke`` models (conftest). Read-only."""
    return lagr_models


@pytest.fixture(scope="module")
def smoke(lagr_models: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    models = lagr_models
    out = tmp_path_factory.mktemp("lagr-eval") / "eval"
    result = invoke("eval", "--scale", "smoke", "--out", str(out), "--workers", "1",
                    "--models", str(models))
    assert result.exit_code == 0, (result.output, result.exception)
    return out


def test_more_seeds_repeat_the_comparison_as_lagr_eval_seed_would(smoke: Path,
                                                                  tmp_path: Path) -> None:
    """``more_seeds``: the paper's learner and the hand-coded robot again with another seed,
    each seed's row the runs ``lagr eval --seed S`` makes: seed 1's run with more_seeds [0, 1]
    gives seed 0 the row of the plain seed-0 run (the module's smoke run)."""
    out = tmp_path / "eval1"
    result = invoke("eval", "--scale", "smoke", "--seed", "1", "--set", "more_seeds=[0, 1]",
                    "--set", "scorecards.behaviours=[]", "--set", "run_variants=[paper]",
                    "--set", "drivers=[raw]", "--out", str(out), "--workers", "1")
    assert result.exit_code == 0, (result.output, result.exception)
    seeds = pd.read_csv(out / "seeds.csv").set_index("seed")
    assert list(seeds.index) == [1, 0]  # the main seed first; more_seeds skips it
    plain = pd.read_csv(smoke / "seeds.csv").set_index("seed")
    assert list(plain.index) == [0]
    pd.testing.assert_series_equal(seeds.loc[0], plain.loc[0])
    runs = pd.read_csv(smoke / "runs.csv")
    learned = runs[runs.behaviour == "paper"]
    assert seeds.loc[0, "learned_collisions_per_run"] == pytest.approx(learned.collisions.mean())
    assert seeds.loc[0, "runs"] == len(learned)
    report = (out / "report.md").read_text()
    assert "The same comparison with other seeds" in report
    assert "Over seeds 1, 0 (the seeds table below)" in report  # claims 1-3 judged again
    assert "Claim 3 over the same seeds" in report
    both = pd.read_csv(out / "seed_runs.csv")
    assert set(both.seed) == {0, 1} and set(both.behaviour) == {"paper", "handcoded"}
    assert "The same comparison with other seeds" not in (smoke / "report.md").read_text()
    driven = pd.read_csv(out / "drivers.csv")  # drivers on every seed, the main one first
    assert list(driven.seed) == [1, 1, 0, 0] and list(driven.driver) == ["paper", "raw"] * 2
    smoke_raw = pd.read_csv(smoke / "drivers.csv").set_index("driver").loc["raw"]
    assert driven.iloc[3].collisions_per_run == pytest.approx(smoke_raw.collisions_per_run)


def test_drivers_make_the_paper_learners_runs_on_its_training(smoke: Path) -> None:
    """``drivers``: each driver makes the paper's learner's measured runs (the same course,
    start and run keys) with its training as it stands (the same instance counts course by
    course), and is really another driver (other runs); the drivers table's paper row is the
    seeds table's learned row, and the report has the section."""
    runs = pd.read_csv(smoke / "driver_runs.csv")
    assert list(dict.fromkeys(runs.behaviour)) == ["paper", "operator_rays", "raw", "boost"]
    key = ["seed", "course", "start", "run"]
    paper = runs[runs.behaviour == "paper"].set_index(key)
    plain = pd.read_csv(smoke / "runs.csv")
    plain = plain[plain.behaviour == "paper"].assign(seed=0).set_index(key)
    assert paper.collisions.equals(plain.collisions.reindex(paper.index))
    for d, g in runs.groupby("behaviour"):
        g = g.set_index(key)
        assert g.index.equals(paper.index), d
        assert g.instances.equals(paper.instances), d
        if d != "paper":
            assert not g.time_s.equals(paper.time_s), d
    table = pd.read_csv(smoke / "drivers.csv").set_index("driver")
    seeds = pd.read_csv(smoke / "seeds.csv")
    assert table.loc["paper", "collisions_per_run"] == pytest.approx(
        seeds.learned_collisions_per_run.iloc[0])
    assert "other drivers on the paper's learner's training" in (smoke / "report.md").read_text()


def test_outputs_a_run_does_not_make_do_not_stay_behind(tmp_path: Path) -> None:
    """A run without drivers or scorecards, into a folder an earlier run wrote them to, leaves
    none of those files (they would pass for this run's)."""
    out = tmp_path / "eval"
    out.mkdir()
    stale = ("drivers.csv", "driver_runs.csv", "scorecards.csv", "scorecard_runs.csv")
    for name in stale:
        (out / name).write_text("old\n")
    result = invoke("eval", "--scale", "smoke", "--set", "drivers=[]", "--set",
                    "run_variants=[paper]", "--set", "starts=1", "--no-scorecards",
                    "--out", str(out), "--workers", "1")
    assert result.exit_code == 0, (result.output, result.exception)
    assert (out / "report.md").is_file()
    assert not any((out / name).exists() for name in stale)


def test_eval_smoke_outputs(smoke: Path) -> None:
    for name in ("table2.csv", "table2.md", "table3.csv", "table3.md", "table4.csv",
                 "table4.md", "fig8.png", "fig9.png", "fig8_differences.csv",
                 "fig9_differences.csv", "fixes.csv", "fixes.md", "fixes.png", "runs.csv",
                 "scorecards.csv", "scorecard_runs.csv", "report.md", "manifest.json", "seeds.csv",
                 "seed_runs.csv", "drivers.csv", "driver_runs.csv",
                 "course_paths.csv", "runs.png"):
        assert (smoke / name).is_file() and (smoke / name).stat().st_size > 0, name
    runs = pd.read_csv(smoke / "runs.csv")
    assert {"behaviour", "course", "start", "run", "time_s", "driven_s", "collisions",
            "contacts", "bumper", "finished", "left_area", "manoeuvre_s"} <= set(runs.columns)
    # A collision is any contact (the config's protocol): each ends a drive, so the contacts
    # are the collisions, and bumper presses are some of them.
    assert (runs.contacts == runs.collisions).all() and runs.collisions.sum() > 0
    assert (runs.bumper <= runs.collisions).all()
    # Every collision has one approach kind (protocol.approach_kind), reported for the learner.
    kinds = runs[["approach_oscillating", "approach_straight", "approach_turning"]]
    assert (kinds.sum(axis=1) == runs.collisions).all()
    ticks = runs[["ticks_oscillating", "ticks_straight", "ticks_turning"]].sum(axis=1)
    assert (ticks >= runs.driven_s * 8 - 1).all()  # every 8 Hz control tick has a kind
    assert "How the learned robot approached its collisions" in (smoke / "report.md").read_text()
    assert set(runs.behaviour) == {"paper", "dagger", "handcoded"}
    assert (runs.time_s <= 30.0).all() and (runs.driven_s <= runs.time_s + 1e-9).all()
    t2 = pd.read_csv(smoke / "table2.csv")
    assert {"course", "behaviour", "collision_free_pct", "collisions_per_run",
            "paper_collision_free_pct", "paper_collisions_per_run",
            "contacts_per_run", "bumper_per_run"} <= set(t2.columns)
    assert (t2.contacts_per_run >= t2.collisions_per_run).all()
    assert set(t2.behaviour) == {"learned", "handcoded"}
    paths = pd.read_csv(smoke / "course_paths.csv")
    assert set(paths.behaviour) == {"paper", "dagger", "handcoded"}
    assert {"run", "t_s", "x_m", "y_m", "bumped", "touched"} <= set(paths.columns)
    assert (paths.touched >= paths.bumped).all()
    cards = pd.read_csv(smoke / "scorecards.csv")
    assert set(cards.behaviour) == {"slalom", "path"}
    assert "slalom_success_pct" in cards.columns and "mean_on_path_s" in cards.columns
    report = (smoke / "report.md").read_text()
    for text in ("Learned collides more often", "front-bumper presses only", "Table II", "Table IV",
                 "fixes", "Slalom"):
        assert text in report
    assert "/ 49 |" in (smoke / "table2.md").read_text()  # the paper's value beside ours


@pytest.mark.slow  # the executor: test_engine.py; LAGR units in workers: test_lagr_cli.py
def test_eval_deterministic_across_worker_counts(smoke: Path) -> None:
    out = smoke.parent / "eval-2"
    result = invoke("eval", "--scale", "smoke", "--out", str(out), "--workers", "2",
                    "--no-scorecards")
    assert result.exit_code == 0, result.output
    for name in ("runs.csv", "table2.csv", "table3.csv", "fixes.csv", "training_sessions.csv",
                 "course_paths.csv", "driver_runs.csv", "drivers.csv"):
        assert (out / name).read_bytes() == (smoke / name).read_bytes(), name


@pytest.mark.parametrize("args, words", [
    (("--models", "no/such/dir"), ["model_slalom.npz", "file not found"]),
    (("--behaviour", "dance"), ["--behaviour", "dance"]),
    (("--set", "run_variants=[nope]"), ["run_variants", "nope"]),
])
def test_eval_bad_input(tmp_path: Path, args: tuple[str, ...], words: list[str]) -> None:
    out = tmp_path / "out"
    result = invoke("eval", "--scale", "smoke", "--out", str(out), *args)
    assert result.exit_code == 2, result.output
    line = result.output.strip()
    assert line.startswith("error:") and "\n" not in line and "Traceback" not in line
    for w in words:
        assert w in line
    assert not out.exists()


def test_eval_corrupt_model(models: Path, tmp_path: Path) -> None:
    bad = tmp_path / "models"
    bad.mkdir()
    (bad / "model_slalom.npz").write_bytes(b"not a zip")
    result = invoke("eval", "--scale", "smoke", "--out", str(tmp_path / "o"), "--models",
                    str(bad), "--behaviour", "slalom")
    assert result.exit_code == 2 and "model_slalom.npz" in result.output
    assert "not a model file" in result.output


def _one_corrective_attempt(**variant) -> tuple:
    """An obstacle-field learner of the lagr eval variant *variant* after one trainer session,
    then one corrective attempt (20 s); returns (training, instances before the attempt)."""
    from experiments.lagr.eval_config import EvalConfig, Variant
    from experiments.lagr.train import Training, _corrective_attempt, trainer_session

    worlds = Worlds.load(Path(__file__).parents[2] / "configs/lagr/worlds.yaml")
    cfg = EvalConfig(obstacles={"max_session_s": 20.0, "record_hz": 3.0,
                                "corrective": {"max_attempts": 1}})
    t = Training(cfg.train_config(Variant(**variant)), "obstacles")
    g = np.random.default_rng(3)
    course = make_course("obstacles", worlds, np.random.default_rng(7))
    trainer_session(t, g, 1, course, 2, True)
    before = len(t.records)
    _corrective_attempt(t, g, 3, course, 2)
    return t, before


def test_confidence_requests_hand_over_where_the_learner_is_far_from_its_examples() -> None:
    """With request_quantile the learner asks for a demonstration (an intervention, no
    collision needed) when its latent distance to the nearest example exceeds that quantile of
    its examples' spacing; a low quantile makes it ask often, none never."""
    sessions = {q: _one_corrective_attempt(request_quantile=q)[0].sessions[-1]
                for q in (None, 0.05)}
    assert sessions[None]["interventions"] == 0  # obstacle fields: collisions only
    assert sessions[0.05]["interventions"] >= 2


def test_dagger_labels_every_visited_state() -> None:
    """With dagger, an autonomous corrective attempt records the trainer's label for the states
    the learner drove through (at the record rate), not only demonstrations after collisions."""
    counts = {}
    for dagger in (False, True):
        t, before = _one_corrective_attempt(dagger=dagger)
        session = t.sessions[-1]
        counts[dagger] = len(t.records) - before
        if dagger:
            # About 3 Hz over the attempt's driving (the back-offs after collisions unlabelled).
            assert counts[dagger] >= 0.6 * session["duration_s"] * 3.0
            times = [r[1] for r in t.records[before:before + 5]]
            assert np.allclose(np.diff(times), 1 / 3.0, atol=1 / 8.0 + 1e-9)
    assert counts[True] > counts[False]


def test_maze_sweep_runs_a_grid_over_lagr_eval(tmp_path: Path) -> None:
    """The sweep is generic: a grid over ``lagr eval``'s obstacle fields (its config given as
    the sweep's), every point's runs gathered with the point's value, summarised per
    behaviour; the experiments a sweep config may name are the registry's."""
    from typing import get_args

    from cli.maze import main as maze
    from experiments.registry import SWEEPABLE
    from experiments.sweep import SweepConfig

    assert get_args(SweepConfig.model_fields["experiment"].annotation) == SWEEPABLE
    out = tmp_path / "sweep"
    res = CliRunner().invoke(maze, [
        "sweep", "--config", "configs/lagr/eval.yaml", "--scale", "smoke", "--out", str(out),
        "--grid", "protocol.run_cap_s=20,30", "--set", "run_variants=[paper]",
        "--set", "drivers=[]", "--workers", "1"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    df = pd.read_csv(out / "sweep.csv")
    assert sorted(df["protocol.run_cap_s"].unique()) == [20, 30]
    assert set(df.behaviour) == {"paper", "handcoded"}
    assert (df.time_s <= df["protocol.run_cap_s"] + 1e-9).all()  # each point's own cap
    report = (out / "report.md").read_text()
    assert "Experiment `lagr-eval`" in report and "mean collisions per run" in report
    assert "| 30 | handcoded |" in report
