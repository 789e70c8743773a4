"""``maze observe``: learning from observation with primitives (paper A, Fig 7 LfO bars).

A unit is one trial for one number n of observed games: n games drawn at random from the teacher
database are segmented into primitive instances; the instances (with their shorter versions)
fill the selection/subgoal memory and train one policy per primitive type; the agent then plays
test games under the paper's penalty rules, the test games in lockstep lanes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
import pandas as pd
from pydantic import Field, NonNegativeInt, PositiveInt

from experiments.config import ConfigError, StrictModel, config_hash
from experiments.engine import (
    Unit,
    atomic_path,
    concat_tables,
    run_units,
    write_csv_atomic,
    write_text_atomic,
)
from experiments.maze.demos import load_board, load_database
from experiments.paths import resolve_path
from learn.execution import ExecutionParams
from learn.memory import PrimitiveMemory
from learn.policies import LwprParams, fit_policies, start_ranges
from learn.segmentation import STATE_COLS
from sim.maze.board import Board
from sim.maze.game import MazeGames, RuleParams
from sim.maze.physics import PhysicsParams

FIG5_COLUMNS = ["n_train", "trial", "test", "velocity_error_cm_s"]
TRACKING_COLUMNS = ["n_train", "trial", "test", "position_error_cm", "fell"]
FIG7_COLUMNS = ["n_games", "trial", "test_game", "time_s", "falls", "finished"]


class WeightsConfig(StrictModel):
    """The distance weights on marble position, velocity and board angle (paper: 100/10/1)."""

    position: float = Field(100.0, ge=0)
    velocity: float = Field(10.0, ge=0)
    angle: float = Field(1.0, ge=0)

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.position, self.velocity, self.angle)


class MemoryConfig(StrictModel):
    """Selection and subgoal generation (paper: weights 100/10/1, N = 4)."""

    weights: WeightsConfig = WeightsConfig()
    n_neighbours: int = Field(4, ge=1)
    kernel_width: float = Field(1.0, gt=0)
    shorter_stride: int = Field(15, ge=1)  # steps between the start points of shorter instances


class PolicyConfig(StrictModel):
    """Action generation: LWPR as in the paper, or k-NN as a quick stand-in."""

    regressor: Literal["lwpr", "knn"] = "lwpr"
    knn_neighbours: int = Field(5, ge=1)
    # Inputs divided by norm_in (cm, cm/s, rad) so every dimension, board angle included,
    # shapes the receptive fields; init_D 2 in those units (ours: the best held-out R^2 of
    # the teacher's rates of 0.5, 2 and 8, docs/deviations.md).
    lwpr: LwprParams = LwprParams(init_D=2.0, w_gen=0.2, norm_in=[2.0, 2.0, 5.0, 5.0, 0.01, 0.01])


class Fig5Config(StrictModel):
    """Fig 5: velocity error at the end of rolling along a wall vs amount of training data."""

    kind: Literal["roll_off_wall", "roll_to_corner", "guide"] = "roll_off_wall"
    n_train: list[NonNegativeInt] = Field([0, 1, 2, 5, 10, 20, 40],
                                          min_length=1)  # 0 = the default policy
    n_trials: int = Field(10, ge=0)
    n_test: int = Field(10, ge=1)  # held-out teacher instances giving starts and subgoals
    max_steps: int = Field(300, ge=1)


class TrackingConfig(Fig5Config):
    """Guide tracking (ours, beside Fig 5): the position error when a learned Guide ends."""

    kind: Literal["guide"] = "guide"
    n_train: list[NonNegativeInt] = Field([0, 10, 40, 160, 640], min_length=1)
    n_trials: int = Field(5, ge=0)
    n_test: int = Field(20, ge=1)


class LfoConfig(StrictModel):
    """What every learning-from-observation experiment shares: board, teacher database,
    memory, policies, execution, physics and game rules, test games."""

    seed: int = Field(0, ge=0)
    board: str = "configs/mazes/labyrinth.yaml"
    demos_dir: str = "results/maze-demos"
    n_observed: list[PositiveInt] = Field([1, 2, 3, 4, 5], min_length=1)
    n_trials: int = Field(30, ge=1)
    n_test_games: int = Field(5, ge=1)
    start_noise_cm: float = Field(0.2, ge=0)  # ours: test games start this far from the start
    learn: MemoryConfig = MemoryConfig()
    policy: PolicyConfig = PolicyConfig()
    execution: ExecutionParams = ExecutionParams()
    physics: PhysicsParams = PhysicsParams()
    rules: RuleParams = RuleParams()


class ObserveConfig(LfoConfig):
    """``maze observe``: Fig 7's learning-from-observation bars and Fig 5."""

    fig5: Fig5Config = Fig5Config()
    tracking: TrackingConfig = TrackingConfig()
    # policy fit report: rows of each primitive the held-out fits use (0: no report)
    fit_rows: int = Field(8000, ge=0)


@lru_cache(maxsize=2)
def segmented_database(games_csv: str, board_file: str) -> tuple[pd.DataFrame, dict]:
    """The teacher games and their primitive instances per game (segmented once per process).

    The ``contact`` column is dropped before segmentation: the learner never sees it.
    """
    from learn.segmentation import segment_frame

    games = pd.read_csv(games_csv).drop(columns=["contact"])
    return games, segment_frame(games, Board.load(board_file))


def make_regressor(cfg: PolicyConfig, rng: np.random.Generator):
    """A fresh, unfitted regressor for one primitive's policy (LWPR's data order seeded from
    the trial's generator, so trials are reproducible)."""
    if cfg.regressor == "lwpr":
        from learn.lwpr import LWPR

        return LWPR(**cfg.lwpr.model_dump(), random_state=int(rng.integers(2**31)))
    from sklearn.neighbors import KNeighborsRegressor

    return KNeighborsRegressor(n_neighbors=cfg.knn_neighbours, weights="distance")


@dataclass
class LearnedSkills:
    """What learning from observation produces: the memory and the per-type policies."""

    memory: PrimitiveMemory
    policies: dict
    start_range: dict[str, float]
    press_tilt: dict[str, float]


def learn_from_observation(cfg: LfoConfig, instances: list, board: Board,
                           rng: np.random.Generator) -> LearnedSkills:
    """Memory (instances and their shorter versions) and policies from observed instances."""
    from learn.segmentation import expand_instances

    all_inst = expand_instances(instances, cfg.learn.shorter_stride)
    memory = PrimitiveMemory(cfg.learn.weights.as_tuple(), cfg.learn.n_neighbours,
                             cfg.learn.kernel_width).fit(
        np.stack([i.start_state for i in all_inst]), np.array([i.kind for i in all_inst]),
        np.stack([i.subgoal for i in all_inst]))
    policies = fit_policies(instances, lambda: make_regressor(cfg.policy, rng))
    return LearnedSkills(memory, policies, start_ranges(instances), press_tilts(instances, board))


def start_offsets(rng: np.random.Generator, n: int, radius_cm: float) -> np.ndarray:
    """Uniform points in a disc: where games start relative to the board's start (a
    deterministic agent needs them for its games to differ)."""
    angle = rng.uniform(0, 2 * np.pi, n)
    radius = radius_cm * np.sqrt(rng.uniform(0, 1, n))
    return np.stack([np.cos(angle), np.sin(angle)], axis=1) * radius[:, None]


def play_test_games(cfg: LfoConfig, skills: LearnedSkills, board: Board,
                    rng: np.random.Generator, paths: bool, learned=None
                    ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """cfg.n_test_games test games in lanes (no learning), starts jittered by start_noise_cm,
    using what practice *learned* (``learn.practice.QState``) if given; with *paths*, the
    marble paths sampled at 10 Hz (for the Fig 6 picture)."""
    from experiments.maze.play import play

    games = MazeGames(board, cfg.n_test_games, cfg.physics, cfg.rules)
    offsets = start_offsets(rng, cfg.n_test_games, cfg.start_noise_cm)
    return play(games, skills, cfg, offsets, 6 if paths else 0, learned)


def wall_normals(board: Board, pos: np.ndarray) -> np.ndarray:
    """Unit vectors (k, 2) from marble positions toward the nearest wall surface."""
    _, foot = board.nearest_wall_point(pos)
    v = foot - pos
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def press_tilts(instances: list, board: Board) -> dict[str, float]:
    """Per wall primitive, the median tilt toward the wall the teacher held (from data)."""
    from learn.execution import WALL_KINDS

    out = {}
    for kind in WALL_KINDS:
        s = [i.states for i in instances if i.kind == kind]
        if s:
            s = np.concatenate(s)
            out[kind] = float(np.median((s[:, 4:6] * wall_normals(board, s[:, 0:2])).sum(1)))
    return out


def run_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Dispatch a unit: a Fig 7 trial or a Fig 5 trial."""
    return run_fig5_trial(params, seedseq) if "n_games" not in params else \
        run_trial(params, seedseq)


def run_trial(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: one trial with n observed games."""
    cfg = ObserveConfig.model_validate(params["config"])
    n, trial = params["n_games"], params["trial"]
    board_file = str(resolve_path(cfg.board))
    _, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"), board_file)
    rng = np.random.default_rng(seedseq)
    picks = rng.choice(sorted(per_game), size=n, replace=False)
    instances = [i for g in picks for i in per_game[int(g)]]
    board = Board.load(board_file)
    skills = learn_from_observation(cfg, instances, board, rng)
    # Paths only for trial 0 (the Fig 6 picture).
    df, paths = play_test_games(cfg, skills, board, rng, paths=trial == 0)
    df.insert(0, "trial", trial)
    df.insert(0, "n_games", n)
    paths.insert(0, "n_games", n)
    return {"fig7_observe": df[FIG7_COLUMNS], "paths": paths,
            "picks": pd.DataFrame({"n_games": n, "trial": trial, "game": picks})}


def run_fig5_trial(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: one Fig 5 trial (or, with ``part: tracking``, one Guide tracking trial). Held-out
    teacher instances of the primitive give start states and subgoals; policies trained on
    growing numbers of other instances run that one primitive from each start; Fig 5's error
    is final speed minus the subgoal's speed (cm/s), tracking's the distance from the end
    position to the subgoal's (cm), and whether the marble fell on the way."""
    from experiments.maze.play import SteppedAgent, agent_arrays
    from learn.policies import RegressorPolicy, training_pairs
    from learn.practice import PracticeParams

    cfg = ObserveConfig.model_validate(params["config"])
    part = params.get("part", "fig5")
    f5 = cfg.tracking if part == "tracking" else cfg.fig5
    columns = TRACKING_COLUMNS if part == "tracking" else FIG5_COLUMNS
    board_file = str(resolve_path(cfg.board))
    _, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"), board_file)
    pool = [i for g in sorted(per_game) for i in per_game[g] if i.kind == f5.kind]
    rng = np.random.default_rng(seedseq)
    order = rng.permutation(len(pool))
    test = [pool[k] for k in order[: f5.n_test]]
    train = [pool[k] for k in order[f5.n_test:]]
    if not test:  # no such primitive in the teacher's games on this board: nothing to test
        return {part: pd.DataFrame(columns=columns)}
    board = Board.load(board_file)
    n = len(test)
    starts = np.stack([i.start_state for i in test])
    goals = np.stack([i.subgoal for i in test])
    rows = []
    for n_train in f5.n_train:
        if n_train > 0 and not train:  # nothing to train on: no bar (the report says so)
            continue
        policies = {}
        if n_train > 0:
            X, y = training_pairs(train[:n_train])
            policies[f5.kind] = RegressorPolicy(make_regressor(cfg.policy, rng)).fit(X, y)
        games = MazeGames(board, n, cfg.physics, cfg.rules)
        memory = PrimitiveMemory().fit(starts, np.array([f5.kind] * n), goals)
        skills = LearnedSkills(memory, policies, {f5.kind: 1e9},
                               press_tilts(train[:max(n_train, 1)], board))
        agent = SteppedAgent(agent_arrays(skills, board, cfg.execution, PracticeParams(),
                                          games.dt), n, policies)
        games.physics.set_lanes(np.arange(n), starts[:, 0:2], starts[:, 2:4], starts[:, 4:6])
        agent.start(np.arange(n), f5.kind, goals, games.state())
        end = np.full((n, 6), np.nan)
        fell = np.zeros(n, dtype=bool)
        everyone = np.ones(n, dtype=bool)
        for _ in range(f5.max_steps):
            running = agent.kind >= 0
            if not running.any():
                break
            res = games.step(agent.act(games.state(), everyone, select=False))
            stopped = running & ((agent.kind < 0) | res.fell)
            end[stopped] = games.state()[stopped]
            fell |= running & res.fell
            agent.kind[res.fell] = -1
        left = np.isnan(end[:, 0])
        end[left] = games.state()[left]
        if part == "tracking":
            err = np.linalg.norm(end[:, 0:2] - goals[:, 0:2], axis=1)
            rows += [{"n_train": n_train, "trial": params["trial"], "test": k,
                      "position_error_cm": float(e), "fell": int(f)}
                     for k, (e, f) in enumerate(zip(err, fell, strict=True))]
            continue
        err = np.linalg.norm(end[:, 2:4], axis=1) - np.linalg.norm(goals[:, 2:4], axis=1)
        rows += [{"n_train": n_train, "trial": params["trial"], "test": k,
                  "velocity_error_cm_s": float(e)} for k, e in enumerate(err)]
    return {part: pd.DataFrame(rows, columns=columns)}


def plot_fig5(df: pd.DataFrame, out_png, column: str = "velocity_error_cm_s",
              what: str = "the wall primitive",
              ylabel: str = "speed error at primitive end (cm/s)",
              title: str = "Fig 5: velocity error of rolling along a wall") -> None:
    """Mean and std of the error per amount of training data (first bar: default)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = df.groupby("n_train")[column]
    labels = ["default" if n == 0 else str(n) for n in g.mean().index]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.bar(labels, g.mean().to_numpy(), yerr=g.std(ddof=1).fillna(0).to_numpy(), capsize=4)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel(f"training instances of {what} (first bar: default policy)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def fig5_report(df: pd.DataFrame, kind: str, cfg: ObserveConfig) -> str:
    if df.empty:  # e.g. a board where the teacher never rolls along a wall
        return "\n".join([
            "## Fig 5: velocity error at the end of rolling along a wall", "",
            f"Not drawn: the teacher's games on `{cfg.board}` hold no `{kind}` instance to test on "
            f"(`fig5.kind` picks the primitive).", ""])
    missing = sorted(set(cfg.fig5.n_train) - set(df.n_train))
    note = ([f"No bars for {', '.join(map(str, missing))} training instances: the teacher's "
             "games hold no instance beyond the test ones.", ""] if missing else [])
    g = df.groupby("n_train").velocity_error_cm_s
    rows = [f"| {'default' if n == 0 else n} | {g.mean()[n]:+.2f} | {g.std(ddof=1)[n]:.2f} |"
            for n in g.mean().index]
    return "\n".join([
        "## Fig 5: velocity error at the end of rolling along a wall", "",
        "Paper: the error (cm/s, mean and std) shrinks as training data grows; errors are "
        "negative (the marble ends slower than desired); the first bar is the default policy.",
        "", f"Ours (`{kind}`, held-out teacher starts and subgoals):", "",
        "| training instances | mean error (cm/s) | std (cm/s) |", "|---|---|---|", *rows, "",
        *note, "![fig5](fig5.png)", ""])


def tracking_report(df: pd.DataFrame) -> str:
    """The Guide tracking section: position error and falls per amount of training data."""
    head = ["## Guide tracking (ours, beside Fig 5; `tracking.csv`)", "",
            "Issue 15 traced most falls to Guides that do not reach their subgoals. Held-out "
            "teacher Guides give starts and subgoals; a Guide policy trained on the given number "
            "of other Guide instances runs alone from each start: the distance from where it "
            "ends to its subgoal, and the share that fell into a hole on the way.", ""]
    if df.empty:
        return "\n".join(head + ["Not drawn: the teacher's games hold no Guide.", ""])
    g = df.groupby("n_train")
    rows = [f"| {'default' if n == 0 else n} | {d.position_error_cm.mean():.2f} | "
            f"{d.position_error_cm.median():.2f} | {100 * d.fell.mean():.0f}% |"
            for n, d in g]
    return "\n".join(head + ["| training instances | mean error (cm) | median (cm) | fell |",
                             "|---|---|---|---|", *rows, "", "![tracking](tracking.png)", ""])


PAPER_FIG7 = ("Learning from observation alone (paper Fig 7, LfO bars): with 1-5 observed games "
              "the learner plays, but above human level and with high variance; practice then "
              "reaches human level.")


def plot_test_games(board: Board, paths: pd.DataFrame, out_png, title: str) -> None:
    """Fig 6 style: the test games' marble paths on the board, hole falls circled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.maze.plots import draw_board

    fig, ax = plt.subplots(figsize=(9, 7.8))
    draw_board(ax, board)
    for game, g in paths.groupby("test_game"):
        # Break the line where the marble was moved forward after a fall.
        xy = g[["x_cm", "y_cm"]].to_numpy()
        cut = np.flatnonzero(g.fell.to_numpy()) + 1
        for seg in np.split(xy, cut):
            ax.plot(seg[:, 0], seg[:, 1], lw=0.8, alpha=0.8, color=f"C{int(game) % 10}")
    falls = paths[paths.fell == 1]
    ax.plot(falls.x_cm, falls.y_cm, "o", ms=14, mfc="none", mec="tab:red", mew=1.5,
            label=f"falls ({len(falls)})")
    ax.legend(loc="upper right")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def plot_fig7_observe(df: pd.DataFrame, teacher_mean_s: float, out_png) -> None:
    """Mean +- std of time to goal per number of observed games, human level as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    per_trial = df.groupby(["n_games", "trial"]).time_s.mean().reset_index()
    g = per_trial.groupby("n_games").time_s
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.bar(g.mean().index, g.mean().to_numpy(), yerr=g.std(ddof=1).fillna(0).to_numpy(),
           capsize=4, color="tab:blue", alpha=0.8, label="learning from observation")
    ax.axhline(teacher_mean_s, color="k", ls="--", label=f"teacher {teacher_mean_s:.1f} s")
    ax.set_xlabel("observed games")
    ax.set_ylabel("time to goal (s), mean +- std over trials")
    ax.set_title("Fig 7 (LfO): time to goal vs observed games", fontsize=10)
    ax.legend()
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def observe_report(cfg: ObserveConfig, df: pd.DataFrame, teacher: pd.DataFrame,
                   scale: str) -> str:
    per_trial = df.groupby(["n_games", "trial"]).time_s.mean().reset_index()
    g = per_trial.groupby("n_games").time_s
    rows = [f"| {n} | {g.mean()[n]:.1f} | {g.std(ddof=1).fillna(0)[n]:.1f} | "
            f"{df[df.n_games == n].falls.mean():.2f} | "
            f"{df[df.n_games == n].finished.mean() * 100:.0f}% |" for n in g.mean().index]
    return "\n".join([
        "# Fig 7 (learning from observation): `maze observe`", "",
        f"Scale `{scale}`: {cfg.n_trials} trials per n, {cfg.n_test_games} test games each, "
        f"policy regressor `{cfg.policy.regressor}`.", "",
        f"Paper: {PAPER_FIG7}", "",
        f"Teacher (human stand-in) mean time: {teacher.time_s.mean():.1f} s.", "",
        "| observed games | mean time (s) | std over trials (s) | falls per game | reached goal |",
        "|---|---|---|---|---|", *rows, "",
        f"Games that did not reach the goal stop at the game-time cap of "
        f"{cfg.rules.max_game_s:g} s and count with that time, so the means above are lower "
        f"bounds where the goal share is below 100%.", "",
        "![fig7](fig7_observe.png)", "",
        f"Test games of trial 0 after {max(cfg.n_observed)} observed games (paper Fig 6 "
        "style), falls circled:", "", "![fig6](fig6_observe.png)", ""])


def check_n_observed(config_file, cfg: LfoConfig, n_database: int) -> None:
    """A trial cannot observe more games than the teacher database holds."""
    if max(cfg.n_observed) > n_database:
        raise ConfigError(f"{config_file}: n_observed: {max(cfg.n_observed)} observed games, "
                          f"but the teacher database {cfg.demos_dir} has {n_database}")


def check_engine(config_file, cfg: LfoConfig) -> None:
    """The compiled engine runs LWPR policies only: anything else is a config error."""
    if cfg.physics.engine == "compiled" and cfg.policy.regressor != "lwpr":
        raise ConfigError(f"{config_file}: policy.regressor: {cfg.policy.regressor} needs "
                          "physics.engine: pymunk (the compiled engine runs LWPR policies)")


def run_observe(cfg: ObserveConfig, resolved: dict, out, *, config_file, scale: str,
                engine: dict, manifest_extra: dict):
    """Run (or resume) every trial; write fig7_observe.csv/.png and report.md."""

    load_board(cfg.board, config_file)  # bad board: a config error before anything is written
    check_engine(config_file, cfg)
    _, teacher = load_database(resolve_path(cfg.demos_dir), workers=engine.get("workers"))
    check_n_observed(config_file, cfg, len(teacher))
    units = [Unit(("n", n, "trial", t), {"config": resolved, "n_games": n, "trial": t})
             for n in cfg.n_observed for t in range(cfg.n_trials)]
    units += [Unit(("fig5", t), {"config": resolved, "trial": t})
              for t in range(cfg.fig5.n_trials)]
    units += [Unit(("tracking", t), {"config": resolved, "trial": t, "part": "tracking"})
              for t in range(cfg.tracking.n_trials)]
    results = run_units(units, run_unit, out, seed=cfg.seed, config_hash=config_hash(resolved),
                        label="maze observe", manifest_extra=manifest_extra, **engine)
    fig7 = {k: v for k, v in results.items() if k[0] == "n"}
    df = concat_tables(fig7, "fig7_observe")
    write_csv_atomic(out / "fig7_observe.csv", df)
    write_csv_atomic(out / "picks.csv", concat_tables(fig7, "picks"))
    paths = concat_tables(fig7, "paths")
    write_csv_atomic(out / "test_paths.csv", paths)
    n_show = max(cfg.n_observed)
    plot_test_games(Board.load(resolve_path(cfg.board)), paths[paths.n_games == n_show],
                    out / "fig6_observe.png",
                    f"Test games after learning from {n_show} observed games (trial 0); "
                    "falls circled")
    extra = ""
    if cfg.fig5.n_trials:
        f5 = concat_tables({k: v for k, v in results.items() if k[0] == "fig5"}, "fig5")
        write_csv_atomic(out / "fig5.csv", f5)
        if len(f5):
            plot_fig5(f5, out / "fig5.png")
        extra = fig5_report(f5, cfg.fig5.kind, cfg)
    if cfg.tracking.n_trials:
        tr = concat_tables({k: v for k, v in results.items() if k[0] == "tracking"},
                           "tracking")
        write_csv_atomic(out / "tracking.csv", tr)
        if len(tr):
            plot_fig5(tr, out / "tracking.png", "position_error_cm", "Guide",
                      "distance to the subgoal at primitive end (cm)",
                      "Guide tracking: position error when a Guide ends")
        extra += tracking_report(tr)
    plot_fig7_observe(df, float(teacher.time_s.mean()), out / "fig7_observe.png")
    seg = write_segmentation(cfg, out)
    fit = write_policy_fit(cfg, out) if cfg.fit_rows else ""
    write_text_atomic(out / "report.md",
                      observe_report(cfg, df, teacher, scale) + extra + seg + fit)
    return out


def write_policy_fit(cfg: ObserveConfig, out) -> str:
    """policy_fit.csv: per primitive, the held-out R^2 (5 folds by game, the whole database)
    of the teacher's rates from the policy input for the configured policy regressor beside a
    linear fit and gradient boosting (what the data hold); returns the report section."""
    from experiments.maze.learnability import learnability

    _, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"),
                                     str(resolve_path(cfg.board)))
    rng = np.random.default_rng(cfg.seed)
    fit = learnability([i for g in per_game.values() for i in g], seed=cfg.seed,
                       max_rows=cfg.fit_rows,
                       policy=lambda: make_regressor(cfg.policy, rng))
    write_csv_atomic(out / "policy_fit.csv", fit)
    lines = ["", "## Policy fit (`policy_fit.csv`)", "",
             f"Held-out R^2 of the teacher's tilt rates from the policy input, whole games held "
             f"out (5 folds over the database), up to {cfg.fit_rows} rows per primitive: the "
             f"policies' regressor (`{cfg.policy.regressor}`) against a linear fit and "
             f"gradient boosting (the issue asks for the policy within 0.1 of boosting).", "",
             "| primitive | rows | R^2 policy | R^2 linear | R^2 boosting |",
             "|---|---|---|---|---|"]
    lines += [f"| {r.primitive} | {r.rows_used} | {r.r2_policy:.3f} | {r.r2_linear:.3f} | "
              f"{r.r2_boosting:.3f} |" for r in fit.itertuples()]
    return "\n".join(lines) + "\n"


def write_segmentation(cfg: ObserveConfig, out) -> str:
    """segmentation.csv (contact precision/recall against pymunk's ground truth and instance
    counts per kind), fig3.png (one segmented game); returns the report section."""
    from experiments.maze.plots import plot_segmented_game
    from learn.segmentation import infer_contact, score_contact, segment_game

    board = Board.load(resolve_path(cfg.board))
    games = pd.read_csv(resolve_path(cfg.demos_dir) / "games.csv")
    _, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"),
                                     str(resolve_path(cfg.board)))
    score = score_contact(games, board, instances=per_game)  # the one reader of the truth
    rows = [{"measure": m, "value": score[m]} for m in ("precision", "recall", "f1", "steps")]
    rows += [{"measure": f"count_{k}", "value": v} for k, v in score["counts"].items()]
    write_csv_atomic(out / "segmentation.csv", pd.DataFrame(rows))
    g0 = games[games.game == games.game.min()]
    states = g0[list(STATE_COLS)].to_numpy()
    plot_segmented_game(board, states, infer_contact(states, 1 / 60, board),
                        segment_game(states, 1 / 60, board), out / "fig3.png",
                        f"Teacher game {int(g0.game.iloc[0])}: inferred contact, primitive starts")
    counts = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in score["counts"].items())
    return "\n".join([
        "## Segmentation of the teacher games (paper Fig 3)", "",
        f"Wall contact inferred from observed states only, scored against pymunk's ground "
        f"truth over {len(score['per_game'])} games: precision {score['precision']:.3f}, "
        f"recall {score['recall']:.3f} (target >= 0.9; {score['tp'] + score['fn']} steps "
        f"in contact, {score['tp'] + score['fp']} inferred). Instances: {counts}.", "",
        "![fig3](fig3.png)", ""])
