"""``maze practice``: learning from practice after observation (paper A, Fig 7 and Fig 10's
primitive curves).

A Fig 7 unit is one (n observed games, method, trial). The n teacher games and the policies
learned from them depend on (seed, n, trial) only, so the three methods of a trial start from
the same learning-from-observation agent (a paired comparison):

- ``observe``: no practice;
- ``practice_table``: practice games while Q values, stored in sparse tables per experience,
  reshape the memory's distance function;
- ``practice_lwpr``: the same with the Q values encoded by LWPR models.

Then test games are played with learning frozen, under the paper's penalty rules.

A curve unit (``primitives`` with the primitives' reward, ``primitives2`` with the DIRECT
baseline's reward) observes 5 games and records the time of every practice game, for Fig 10.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.claims import write_claims
from experiments.config import ConfigError, config_hash
from experiments.engine import (
    Unit,
    concat_tables,
    run_units,
    seed_sequence,
    write_csv_atomic,
    write_text_atomic,
)
from experiments.maze.config import LfoConfig, PracticeConfig
from experiments.maze.data import load_board, load_database
from experiments.maze.lfo import (
    LearnedSkills,
    learn_from_observation,
    play_test_games,
    segmented_database,
    start_offsets,
)
from experiments.maze.lfo import check_engine as check_lfo_engine
from experiments.maze.observe_report import plot_test_games
from experiments.maze.practice_report import (
    plot_fig7,
    practice_claims,
    practice_report,
    variant_claims,
    variants_section,
)
from experiments.maze.variants import PAPER, check_variants, info_rows, variant_skills
from experiments.paths import resolve_path
from learn.maze.policies import LwprParams
from learn.maze.practice import PrimitiveReward
from sim.maze.board import Board
from sim.maze.game import MazeGames

FIG7_COLUMNS = ["n_games", "variant", "method", "trial", "test_game", "time_s", "falls",
                "finished"]
LOG_COLUMNS = ["n_games", "variant", "method", "trial", "game", "time_s", "falls"]
CURVE_COLUMNS = ["method", "trial", "game", "time_s", "falls"]
# PRIMITIVES2: the DIRECT baseline's reward (10 x distTrav - 1 per 60 Hz step, -1000 for a
# hole, 0 at the goal) summed over each primitive.
DIRECT_REWARD = PrimitiveReward(per_cm=10.0, per_second=-60.0, no_progress=0.0, timeout=0.0,
                                corner=0.0, hole=-1000.0, goal=0.0)


# --- one trial's pieces -----------------------------------------------------------------------
def observed_skills(cfg: LfoConfig, n: int, trial: int, board: Board
                    ) -> tuple[LearnedSkills, np.ndarray]:
    """LfO on n teacher games drawn for (seed, n, trial): every method of the trial gets the
    same games and the same fitted policies."""
    skills, picks, _ = observed_trial(cfg, n, trial, board)
    return skills, picks


def observed_trial(cfg: LfoConfig, n: int, trial: int, board: Board
                   ) -> tuple[LearnedSkills, np.ndarray, list]:
    """:func:`observed_skills` and the observed games' instances."""
    _, per_game = segmented_database(str(resolve_path(cfg.demos_dir) / "games.csv"),
                                     str(resolve_path(cfg.board)))
    rng = np.random.default_rng(seed_sequence(cfg.seed, ("lfo", n, trial)))
    picks = rng.choice(sorted(per_game), size=n, replace=False)
    instances = [i for g in picks for i in per_game[int(g)]]
    return learn_from_observation(cfg, instances, board, rng), picks, instances


def practice_trial(cfg: PracticeConfig, skills: LearnedSkills, board: Board,
                   representation: str, reward: PrimitiveReward, n_games: int,
                   rng: np.random.Generator):
    """Practice n_games games from the LfO skills. Returns the games' log and what was learned
    (``learn.maze.practice.QState``, for the test games)."""
    from experiments.maze.play import practise

    s = cfg.practice
    rng.integers(2**31)  # a draw kept so the start offsets stay those of earlier versions
    games = MazeGames(board, s.lanes, cfg.physics, cfg.rules)
    return practise(games, skills, cfg, representation, reward,
                    start_offsets(rng, n_games, cfg.start_noise_cm), s.lanes)


# --- units ------------------------------------------------------------------------------------
def run_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Dispatch: a Fig 7 unit, a variant's Fig 7 unit or a learning-curve unit."""
    if "curve" in params:
        return run_curve(params, seedseq)
    return run_variant(params, seedseq) if "variant" in params else run_fig7(params, seedseq)


def run_fig7(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: LfO on n games, practice with the method (none for ``observe``), test games."""
    cfg = PracticeConfig.model_validate(params["config"])
    n, method, trial = params["n_games"], params["method"], params["trial"]
    board = Board.load(resolve_path(cfg.board))
    skills, _ = observed_skills(cfg, n, trial, board)
    return method_trial(cfg, skills, board, n, PAPER, method, trial,
                        np.random.default_rng(seedseq), paths=trial == 0)


def method_trial(cfg: PracticeConfig, skills: LearnedSkills, board: Board, n: int,
                 variant: str, method: str, trial: int, rng: np.random.Generator,
                 paths: bool, trace: np.ndarray | None = None) -> dict[str, pd.DataFrame]:
    """Practice with the method (none for ``observe``) from *skills*, then the test games;
    *rng* the method unit's (the practice games' and the test games' starts); *trace*
    receives the test games' steps (``play.run_games``)."""
    out, learned = {}, None
    keys = (("trial", trial), ("method", method), ("variant", variant), ("n_games", n))
    if method != "observe":
        log, learned = practice_trial(cfg, skills, board, method.removeprefix("practice_"),
                                      cfg.practice.reward, cfg.practice.n_games, rng)
        for col, val in keys:
            log.insert(0, col, val)
        out["practice"] = log[LOG_COLUMNS]
    df, path = play_test_games(cfg, skills, board, rng, paths=paths, learned=learned,
                               trace=trace)
    for col, val in keys:
        df.insert(0, col, val)
        path.insert(0, col, val)
    return {**out, "fig7": df[FIG7_COLUMNS], "paths": path}


def run_variant(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: a variant of the Guide's learning on one trial, every method: the paper's LfO of
    the trial, the Guide learned by the variant (this unit's generator), then each method as
    the paper's learner's unit of that method plays it (its seed: the same practice and test
    starts)."""
    cfg = PracticeConfig.model_validate(params["config"])
    n, name, trial = params["n_games"], params["variant"], params["trial"]
    board = Board.load(resolve_path(cfg.board))
    skills, picks, instances = observed_trial(cfg, n, trial, board)
    skills, info = variant_skills(name, cfg, skills, instances, picks, board,
                                  np.random.default_rng(seedseq))
    tables: dict[str, list[pd.DataFrame]] = {}
    for m in cfg.variant_methods_run():
        rng = np.random.default_rng(seed_sequence(cfg.seed, fig7_key(n, m, trial)))
        for k, v in method_trial(cfg, skills, board, n, name, m, trial, rng,
                                 paths=False).items():
            tables.setdefault(k, []).append(v)
    out = {k: pd.concat(v, ignore_index=True) for k, v in tables.items() if k != "paths"}
    return out | {"variant_info": info_rows(info, n_games=n, variant=name, trial=trial)}


def fig7_key(n: int, method: str, trial: int) -> tuple:
    """The unit key of the paper's learner's Fig 7 unit (its seed is the variants' too)."""
    return ("fig7", n, method, trial)


def variant_key(n: int, variant: str, trial: int) -> tuple:
    """The unit key of a variant's unit (its seed learns the variant's Guide)."""
    return ("variant", n, variant, trial)


def run_curve(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Unit: one Fig 10 curve trial: LfO on 5 games, then the practice games' times."""
    cfg = PracticeConfig.model_validate(params["config"])
    c, method, trial = cfg.curves, params["curve"], params["trial"]
    board = Board.load(resolve_path(cfg.board))
    skills, _ = observed_skills(cfg, c.n_observed, trial, board)
    rng = np.random.default_rng(seedseq)
    reward = cfg.practice.reward if method == "primitives" else DIRECT_REWARD
    log, _ = practice_trial(cfg, skills, board, c.representation, reward, c.n_games, rng)
    log.insert(0, "trial", trial)
    log.insert(0, "method", method)
    return {"curves": log[CURVE_COLUMNS]}


def check_observed(config_file, cfg: PracticeConfig, n_database: int) -> None:
    """A trial cannot observe more games than the teacher database holds."""
    for key, n in (("n_observed", max(cfg.n_observed)), ("curves.n_observed",
                                                         cfg.curves.n_observed)):
        if n > n_database and (key == "n_observed" or cfg.curves.n_trials):
            raise ConfigError(f"{config_file}: {key}: {n} observed games, but the teacher "
                              f"database {cfg.demos_dir} has {n_database}")


def practice_units(cfg: PracticeConfig, resolved: dict, curves: bool = True,
                   variants: bool = False) -> list[Unit]:
    """Fig 7 units (n, method, trial), with *variants* the variants' units (n, variant,
    trial) and with *curves* the learning-curve units."""
    units = [Unit(fig7_key(n, m, t), {"config": resolved, "n_games": n, "method": m, "trial": t})
             for n in cfg.n_observed for t in range(cfg.n_trials) for m in cfg.methods]
    if variants:
        units += [Unit(variant_key(n, v, t),
                       {"config": resolved, "n_games": n, "variant": v, "trial": t})
                  for v in cfg.variants for n in cfg.n_observed for t in range(cfg.n_trials)]
    if curves:
        units += [Unit(("curve", m, t), {"config": resolved, "curve": m, "trial": t})
                  for m in cfg.curves.methods for t in range(cfg.curves.n_trials)]
    return units


def check_engine(config_file, cfg: PracticeConfig) -> None:
    """:func:`experiments.maze.lfo.check_engine`, and the LWPR-encoded Q (when a method
    uses it) needs models the agent's compact diagonal fields suit (on either physics: the
    agent is one)."""
    check_lfo_engine(config_file, cfg)
    uses_q_lwpr = "practice_lwpr" in cfg.methods or cfg.curves.representation == "lwpr"
    if uses_q_lwpr:
        from learn.lwpr_jit import compact_diagonal  # numba: only when it is needed

        if not compact_diagonal(LwprParams.model_validate(cfg.practice.q.lwpr)):
            raise ConfigError(f"{config_file}: practice.q.lwpr: LWPR-encoded Q needs "
                              "diag_only: true and w_prune >= 1")


def run_practice(cfg: PracticeConfig, resolved: dict, out, *, config_file, scale: str,
                 engine: dict, manifest_extra: dict):
    """Run (or resume) every unit; write fig7.csv/.png, practice.csv, curves.csv, report.md."""
    load_board(cfg.board, config_file)  # bad board: a config error before anything is written
    check_engine(config_file, cfg)
    _, teacher = load_database(resolve_path(cfg.demos_dir), expect=cfg,
                               config_file=config_file, scale=scale)
    check_observed(config_file, cfg, len(teacher))
    check_variants(config_file, cfg)
    results = run_units(practice_units(cfg, resolved, variants=True), run_unit, out,
                        seed=cfg.seed,
                        config_hash=config_hash(resolved), label="maze practice",
                        manifest_extra=manifest_extra, **engine)
    fig7 = {k: v for k, v in results.items() if k[0] == "fig7"}
    variants = {k: v for k, v in results.items() if k[0] == "variant"}
    every = {**fig7, **variants}
    df_all = concat_tables(every, "fig7")
    write_csv_atomic(out / "fig7.csv", df_all)
    df = df_all[df_all.variant == PAPER]
    log_all = concat_tables({k: v for k, v in every.items() if "practice" in v}, "practice") \
        if any("practice" in v for v in every.values()) else None
    if log_all is not None:
        write_csv_atomic(out / "practice.csv", log_all)
    log = log_all[log_all.variant == PAPER] if log_all is not None else None
    curves = None
    if cfg.curves.n_trials and cfg.curves.methods:
        curves = concat_tables({k: v for k, v in results.items() if k[0] == "curve"}, "curves")
        write_csv_atomic(out / "curves.csv", curves)
    teacher_mean = float(teacher.time_s.mean())
    plot_fig7(df, teacher_mean, out / "fig7.png")
    paths = concat_tables(fig7, "paths")
    show = "practice_table" if "practice_table" in cfg.methods else cfg.methods[0]
    paths = paths[(paths.n_games == max(cfg.n_observed)) & (paths.method == show)]
    plot_test_games(Board.load(resolve_path(cfg.board)), paths, out / "fig6_practice.png",
                    f"Test games after {max(cfg.n_observed)} observed games and "
                    f"{cfg.practice.n_games} practice games ({show}, trial 0); falls circled")
    claims, var = practice_claims(df, teacher_mean), ""
    if cfg.variants:
        from experiments.maze.plots import plot_variants
        from experiments.maze.variants_report import summary

        info = concat_tables(variants, "variant_info")
        write_csv_atomic(out / "variants.csv", summary(df_all, ["n_games", "variant", "method"]))
        write_csv_atomic(out / "variant_info.csv", info)
        plot_variants(df_all[df_all.method.isin(cfg.variant_methods_run())], teacher_mean,
                      out / "fig7_variants.png",
                      "Fig 7 beside variants of the Guide's learning, then practice")
        claims += variant_claims(df_all, teacher_mean)
        var = variants_section(cfg, df_all, info, log_all, teacher_mean)
    write_claims(out, claims, scale)
    write_text_atomic(out / "report.md",
                      practice_report(cfg, df, curves, log, teacher_mean, scale, claims) + var)
    return out
