"""``maze observe``: learning from observation with primitives (paper A, Fig 7 LfO bars), the
protocol (the LfO library it runs is ``experiments.maze.lfo``).

A unit is one trial for one number n of observed games: n games drawn at random from the teacher
database are segmented into primitive instances; the instances (with their shorter versions)
fill the selection/subgoal memory and train one policy per primitive type; the agent then plays
test games under the paper's penalty rules, the test games in lockstep lanes.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.claims import write_claims
from experiments.config import config_hash
from experiments.engine import (
    Unit,
    concat_tables,
    run_units,
    seed_sequence,
    write_csv_atomic,
    write_text_atomic,
)
from experiments.maze.config import ObserveConfig
from experiments.maze.data import load_board, load_database
from experiments.maze.lfo import (
    LearnedSkills,
    check_engine,
    check_n_observed,
    framed_kinds,
    learn_from_observation,
    make_regressor,
    play_test_games,
    policy_pairs,
    press_tilts,
    segmented_database,
)
from experiments.maze.observe_report import (
    fig5_report,
    observe_claims,
    observe_report,
    plot_fig5,
    plot_fig7_observe,
    plot_test_games,
    tracking_report,
    variants_report,
)
from experiments.maze.variants import PAPER, check_variants, info_rows, variant_skills
from experiments.paths import resolve_path
from learn.maze.memory import PrimitiveMemory
from learn.maze.segmentation import STATE_COLS
from sim.maze.board import Board
from sim.maze.game import MazeGames

FIG5_COLUMNS = ["n_train", "trial", "test", "velocity_error_cm_s"]
TRACKING_COLUMNS = ["n_train", "trial", "test", "position_error_cm", "fell"]
FIG7_COLUMNS = ["n_games", "variant", "trial", "test_game", "time_s", "falls", "finished"]
INFO_COLUMNS = ["n_games", "variant", "trial", "measure", "value"]


def run_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Dispatch a unit: a Fig 7 trial (the paper's learner or a variant) or a Fig 5 trial."""
    if "n_games" not in params:
        return run_fig5_trial(params, seedseq)
    return run_variant_trial(params, seedseq) if "variant" in params else \
        run_trial(params, seedseq)


def observe_trial(cfg: ObserveConfig, n: int, rng: np.random.Generator):
    """A trial's learning from observation: n games drawn by *rng*, their instances, the
    skills learned from them (the rest of *rng* draws the test starts)."""
    board_file = str(resolve_path(cfg.board))
    _, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"), board_file)
    picks = rng.choice(sorted(per_game), size=n, replace=False)
    instances = [i for g in picks for i in per_game[int(g)]]
    board = Board.load(board_file)
    return picks, instances, board, learn_from_observation(cfg, instances, board, rng)


def run_trial(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: one trial with n observed games."""
    cfg = ObserveConfig.model_validate(params["config"])
    n, trial = params["n_games"], params["trial"]
    rng = np.random.default_rng(seedseq)
    picks, _, board, skills = observe_trial(cfg, n, rng)
    # Paths only for trial 0 (the Fig 6 picture).
    df, paths = play_test_games(cfg, skills, board, rng, paths=trial == 0)
    df.insert(0, "trial", trial)
    df.insert(0, "variant", PAPER)
    df.insert(0, "n_games", n)
    paths.insert(0, "n_games", n)
    return {"fig7_observe": df[FIG7_COLUMNS], "paths": paths,
            "picks": pd.DataFrame({"n_games": n, "trial": trial, "game": picks})}


def run_variant_trial(params: dict, seedseq: np.random.SeedSequence
                      ) -> dict[str, pd.DataFrame]:
    """Unit: a variant of the Guide's learning on one trial: the paper's trial again (its
    unit's seed: the same observed games, skills and test starts), the Guide learned by the
    variant (with this unit's own generator), the test games."""
    cfg = ObserveConfig.model_validate(params["config"])
    n, trial, name = params["n_games"], params["trial"], params["variant"]
    paper = np.random.default_rng(seed_sequence(cfg.seed, paper_key(n, trial)))
    picks, instances, board, skills = observe_trial(cfg, n, paper)
    skills, info = variant_skills(name, cfg, skills, instances, picks, board,
                                  np.random.default_rng(seedseq))
    df, _ = play_test_games(cfg, skills, board, paper, paths=False)
    for col, val in (("trial", trial), ("variant", name), ("n_games", n)):
        df.insert(0, col, val)
    return {"fig7_observe": df[FIG7_COLUMNS],
            "variant_info": info_rows(info, n_games=n, variant=name, trial=trial)}


def paper_key(n: int, trial: int) -> tuple:
    """The unit key of the paper's learner's trial (its seed is the variants' too)."""
    return ("n", n, "trial", trial)


def run_fig5_trial(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: one Fig 5 trial (or, with ``part: tracking``, one Guide tracking trial). Held-out
    teacher instances of the primitive give start states and subgoals; policies trained on
    growing numbers of other instances run that one primitive from each start; Fig 5's error
    is final speed minus the subgoal's speed (cm/s), tracking's the distance from the end
    position to the subgoal's (cm), and whether the marble fell on the way."""
    from experiments.maze.play import SteppedAgent, agent_arrays
    from learn.maze.policies import RegressorPolicy
    from learn.maze.practice import PracticeParams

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
            X, y = policy_pairs(f5.kind, train[:n_train], board, framed_kinds(cfg.policy))
            policies[f5.kind] = RegressorPolicy(make_regressor(cfg.policy, rng)).fit(X, y)
        games = MazeGames(board, n, cfg.physics, cfg.rules)
        memory = PrimitiveMemory().fit(starts, np.array([f5.kind] * n), goals)
        skills = LearnedSkills(memory, policies, {f5.kind: 1e9},
                               press_tilts(train[:max(n_train, 1)], board),
                               framed_kinds(cfg.policy))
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


def run_observe(cfg: ObserveConfig, resolved: dict, out, *, config_file, scale: str,
                engine: dict, manifest_extra: dict):
    """Run (or resume) every trial; write fig7_observe.csv/.png and report.md."""

    load_board(cfg.board, config_file)  # bad board: a config error before anything is written
    check_engine(config_file, cfg)
    _, teacher = load_database(resolve_path(cfg.demos_dir), expect=cfg,
                               config_file=config_file, scale=scale)
    check_n_observed(config_file, cfg, len(teacher))
    check_variants(config_file, cfg)
    units = [Unit(paper_key(n, t), {"config": resolved, "n_games": n, "trial": t})
             for n in cfg.n_observed for t in range(cfg.n_trials)]
    units += [Unit((*paper_key(n, t), "variant", v),
                   {"config": resolved, "n_games": n, "trial": t, "variant": v})
              for v in cfg.variants for n in cfg.n_observed for t in range(cfg.n_trials)]
    units += [Unit(("fig5", t), {"config": resolved, "trial": t})
              for t in range(cfg.fig5.n_trials)]
    units += [Unit(("tracking", t), {"config": resolved, "trial": t, "part": "tracking"})
              for t in range(cfg.tracking.n_trials)]
    results = run_units(units, run_unit, out, seed=cfg.seed, config_hash=config_hash(resolved),
                        label="maze observe", manifest_extra=manifest_extra, **engine)
    fig7 = {k: v for k, v in results.items() if k[0] == "n" and "variant" not in k}
    variants = {k: v for k, v in results.items() if k[0] == "n" and "variant" in k}
    df = concat_tables({**fig7, **variants}, "fig7_observe")
    write_csv_atomic(out / "fig7_observe.csv", df)
    write_csv_atomic(out / "picks.csv", concat_tables(fig7, "picks"))
    info = concat_tables(variants, "variant_info") if variants else \
        pd.DataFrame(columns=INFO_COLUMNS)
    if cfg.variants:
        from experiments.maze.variants_report import summary

        write_csv_atomic(out / "variants.csv", summary(df, ["n_games", "variant"]))
        write_csv_atomic(out / "variant_info.csv", info[INFO_COLUMNS])
    paths = concat_tables(fig7, "paths")
    write_csv_atomic(out / "test_paths.csv", paths)
    n_show = max(cfg.n_observed)
    plot_test_games(Board.load(resolve_path(cfg.board)), paths[paths.n_games == n_show],
                    out / "fig6_observe.png",
                    f"Test games after learning from {n_show} observed games (trial 0); "
                    "falls circled")
    extra, f5 = "", None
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
    teacher_mean = float(teacher.time_s.mean())
    paper = df[df.variant == PAPER]
    plot_fig7_observe(paper, teacher_mean, out / "fig7_observe.png")
    seg, score = write_segmentation(cfg, out)
    fit = write_policy_fit(cfg, out) if cfg.fit_rows else ""
    var = ""
    if cfg.variants:
        from experiments.maze.plots import plot_variants

        plot_variants(df, teacher_mean, out / "fig7_variants.png",
                      "Fig 7 (LfO) beside variants of the Guide's learning")
        var = variants_report(df, info, teacher_mean, cfg)
    claims = observe_claims(df, teacher_mean, score, f5 if cfg.fig5.n_trials else None)
    write_claims(out, claims, scale)
    write_text_atomic(out / "report.md",
                      observe_report(cfg, paper, teacher, scale, claims) + var + extra + seg
                      + fit)
    return out


def write_policy_fit(cfg: ObserveConfig, out) -> str:
    """policy_fit.csv: per primitive, the held-out R^2 (5 folds by game, the whole database)
    of the teacher's rates from the policy input for the configured policy regressor beside a
    linear fit and gradient boosting (what the data hold); returns the report section."""
    from experiments.maze.learnability import learnability

    _, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"),
                                     str(resolve_path(cfg.board)))
    rng = np.random.default_rng(cfg.seed)
    board, framed = Board.load(resolve_path(cfg.board)), framed_kinds(cfg.policy)
    fit = learnability([i for g in per_game.values() for i in g], seed=cfg.seed,
                       max_rows=cfg.fit_rows,
                       pairs=lambda kind, inst: policy_pairs(kind, inst, board, framed),
                       policy=lambda: make_regressor(cfg.policy, rng))
    write_csv_atomic(out / "policy_fit.csv", fit)
    lines = ["", "## Policy fit (`policy_fit.csv`)", "",
             f"Held-out R^2 of the teacher's tilt rates from the policy input, whole games held "
             f"out (5 folds over the database), up to {cfg.fit_rows} rows per primitive: the "
             f"policies' regressor (`{cfg.policy.regressor}`) against a linear fit and "
             f"gradient boosting (a policy within 0.1 of boosting learns what the data hold)."
             + (f" {', '.join(framed)}: in the wall frame, the rate along the wall "
                f"(`policy.wall_frame`)." if framed else ""), "",
             "| primitive | rows | R^2 policy | R^2 linear | R^2 boosting |",
             "|---|---|---|---|---|"]
    lines += [f"| {r.primitive} | {r.rows_used} | {r.r2_policy:.3f} | {r.r2_linear:.3f} | "
              f"{r.r2_boosting:.3f} |" for r in fit.itertuples()]
    return "\n".join(lines) + "\n"


def write_segmentation(cfg: ObserveConfig, out) -> tuple[str, dict]:
    """segmentation.csv (contact precision/recall against pymunk's ground truth and instance
    counts per kind), fig3.png (one segmented game); returns the report section and the
    scores."""
    from experiments.maze.plots import plot_segmented_game
    from learn.maze.contact import infer_contact
    from learn.maze.segmentation import score_contact, segment_game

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
        "![fig3](fig3.png)", ""]), score
