"""Bad input, second corpus: data from the wrong place, degenerate boards, absurd values,
options that contradict, outputs where they do not belong, model files, what used to exit 1,
and the messages themselves (one class per section below; :data:`CLASSES` counts them).

Every case runs in-process (click's CliRunner) at smoke scale and must be refused before any
unit runs, as the README's contract says (``bad_input_kit.assert_refused``): exit status 2,
one ``error:`` line holding every expected text, no traceback, ``--out`` neither created nor
changed, and the folders the case names as kept (a teacher database, a models folder,
``configs/``, the current folder) byte for byte as they were.

Placeholders: ``{out}`` the case's --out; ``{db}`` a valid synthetic teacher database and
``{db:NAME}`` one played elsewhere or recorded badly; ``{board:NAME}``, ``{cfg:NAME}``,
``{worlds:NAME}`` files; ``{model:NAME}`` a model file and ``{models:NAME}`` a folder holding
it as ``model_slalom.npz``; ``{dir:NAME}`` a folder; ``{fifo:NAME}`` a named pipe the test
writes a config into (``--config <(...)``).
"""

from __future__ import annotations

import json
import os
import shutil
import threading
from pathlib import Path

import bad_input_kit as kit
import numpy as np
import pytest
import yaml
from bad_input_kit import (
    DEMOS,
    DIRECT,
    INSPECT,
    OBSERVE,
    PLAYED_ON,
    PRACTICE,
    REPO,
    SMOKE,
    SWEEP,
    TRAIN,
    E,
    S,
)

from experiments.config import config_hash, load_config
from experiments.lagr.model import save_model
from experiments.maze.config import DemosConfig
from experiments.maze.data import write_database
from sim.maze.game import RuleParams
from sim.maze.physics import PhysicsParams

EASY = yaml.safe_load((REPO / "configs/mazes/easy.yaml").read_text())
EASY_TEXT = (REPO / "configs/mazes/easy.yaml").read_text()
EVAL = [S, "eval", *SMOKE, "--behaviour", "slalom", "--models", "{models:good}"]
BIG = 10**30


def _bomb(levels: int = 6) -> str:
    """An alias bomb: each level ten aliases of the one before (10**levels values)."""
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]")
    return "\n".join(lines) + "\n"


def _deep(levels: int = 60) -> str:
    return "n_games: " + "[" * levels + "1" + "]" * levels + "\n"


# Boards: the easy board with one thing wrong (a change to its keys, or its text).
BOARDS: dict[str, dict | str] = {
    "start_in_goal": {"start": [3.0, 4.0]},
    "start_at_goal": {"start": [3.0, 5.9]},  # the marble's edge touches the goal's
    "size_huge": {"size_cm": [1e5, 23.5]},
    "many_holes": {"holes": [[1.0 + 0.02 * i, 0.5] for i in range(1001)]},
    "marble_huge": {"marble_radius_cm": 50.0},
    "typo_key": {"hole": [[8.0, 22.0]]},
    "dup_key": EASY_TEXT + "start: [2.0, 19.0]\n",
    "dup_nested": EASY_TEXT.replace("goal: {center: [3.0, 4.0], radius: 1.5}",
                                    "goal: {center: [3.0, 4.0], center: [4.0, 4.0], "
                                    "radius: 1.5}"),
    "deep": EASY_TEXT + "path: " + "[" * 60 + "]" * 60 + "\n",
    "bomb": EASY_TEXT + _bomb().replace("a0:", "x0:").replace("\na", "\nx"),
    "recursive": EASY_TEXT + "path: &p [[1.0, 1.0], *p]\n",
    "huge": EASY_TEXT + "# " + "x" * (1 << 20) + "\n",
    "not_mapping": "- 1\n- 2\n",
    "empty": "",
    "python_tag": EASY_TEXT + "extra: !!python/object/apply:os.getcwd []\n",
}

# Configs (text).
CONFIGS: dict[str, str] = {
    "bomb": "seed: 0\n" + _bomb(),
    "deep": _deep(),
    "huge": "seed: 0\n# " + "x" * (1 << 20) + "\n",
    "typo": (REPO / "configs/maze/observe.yaml").read_text().replace("n_trials: 30",
                                                                   "n_trails: 30"),
    "sweep_set_grid": "experiment: practice\nbase: configs/maze/practice.yaml\n"
                      "set: {learn: {n_neighbours: 2}}\n"
                      "grids: [{learn.n_neighbours: [1, 4]}]\n"
                      "scales: {smoke: {}, quick: {}, paper: {}}\n",
    "sweep_twice": "experiment: practice\nbase: configs/maze/practice.yaml\n"
                   "grids: [{learn.weights.position: [10.0, 10.0]}]\n"
                   "scales: {smoke: {}, quick: {}, paper: {}}\n",
    "plain": "not a database\n",
}
FIFOS = {
    "sweep_bad": (REPO / "configs/maze/fig9.yaml").read_text().replace("figure: fig9",
                                                                      "figure: fig9\nfigur: x"),
    "sweep_good": (REPO / "configs/maze/fig9.yaml").read_text(),
}
WORLDS = {
    "barrels": {"slalom": {"n_barrels": 10**9}},
    "arena": {"obstacles": {"arena_m": [1e5, 10.0]}},
}

# Databases played elsewhere: (board, physics changes, rules changes).
PLAYED = {
    "easy": ("configs/mazes/easy.yaml", {}, {}),
    "hz120": (PLAYED_ON["board"], {"control_hz": 120.0}, {}),
    "substeps8": (PLAYED_ON["board"], {"substeps": 8}, {}),
    "restitution": (PLAYED_ON["board"], {"wall_restitution": 0.2}, {}),
    "friction": (PLAYED_ON["board"], {"wall_friction": 0.01}, {}),
    "penalty": (PLAYED_ON["board"], {}, {"penalty_s": 5.0}),
    "no_progress": (PLAYED_ON["board"], {}, {"no_progress_s": 20.0}),
}

CLASSES = ("provenance", "boards", "bounds", "contradictions", "outputs", "models",
           "was_exit_1", "messages")

# (class, id, argv, expected texts, kept folders by placeholder). One bad input per line.
CASES: list[tuple] = [
    # --- data from the wrong place: the database against the command's board and physics ---
    ("provenance", "observe-db-other-board", [*OBSERVE, "--set", "demos_dir={db:easy}"],
     ["games.meta.json: board:", "played on configs/mazes/easy.yaml",
      "board is configs/mazes/labyrinth.yaml"], ["{db:easy}"]),
    ("provenance", "practice-db-other-board", [*PRACTICE, "--set", "demos_dir={db:easy}"],
     ["board:", "configs/mazes/easy.yaml", "maze demos"], ["{db:easy}"]),
    ("provenance", "direct-db-other-board", [*DIRECT, "--set", "demos_dir={db:easy}"],
     ["board:", "configs/mazes/easy.yaml"], ["{db:easy}"]),
    ("provenance", "sweep-db-other-board", [*SWEEP, "--set", "demos_dir={db:easy}"],
     ["board:", "configs/mazes/easy.yaml"], ["{db:easy}"]),
    ("provenance", "practice-board-vs-db",
     [*PRACTICE, "--set", "board=configs/mazes/easy.yaml"],
     ["board: the teacher database was played on configs/mazes/labyrinth.yaml",
      "--set board=configs/mazes/easy.yaml"], ["{db}"]),
    ("provenance", "observe-db-control-hz", [*OBSERVE, "--set", "demos_dir={db:hz120}"],
     ["physics.control_hz: the teacher database was played with 120.0",
      "runs with 60.0"], []),
    ("provenance", "sweep-db-control-hz", [*SWEEP, "--set", "demos_dir={db:hz120}"],
     ["physics.control_hz"], []),
    ("provenance", "observe-set-control-hz", [*OBSERVE, "--set", "physics.control_hz=120"],
     ["physics.control_hz: the teacher database was played with 60.0", "runs with 120.0",
      "--set physics.control_hz=120.0"], ["{db}"]),
    ("provenance", "observe-db-substeps", [*OBSERVE, "--set", "demos_dir={db:substeps8}"],
     ["physics.substeps"], []),
    ("provenance", "practice-db-restitution", [*PRACTICE, "--set", "demos_dir={db:restitution}"],
     ["physics.wall_restitution"], []),
    ("provenance", "direct-db-friction", [*DIRECT, "--set", "demos_dir={db:friction}"],
     ["physics.wall_friction"], []),
    ("provenance", "observe-db-penalty", [*OBSERVE, "--set", "demos_dir={db:penalty}"],
     ["rules.penalty_s: the teacher database was played with 5.0"], []),
    ("provenance", "practice-db-no-progress", [*PRACTICE, "--set", "demos_dir={db:no_progress}"],
     ["rules.no_progress_s"], []),
    ("provenance", "direct-db-penalty", [*DIRECT, "--set", "demos_dir={db:penalty}"],
     ["rules.penalty_s"], []),
    ("provenance", "observe-board-file-changed",
     [*OBSERVE, "--set", "demos_dir={db:copyboard}", "--set", "board={board:copy}"],
     ["board:", "the board file changed since"], ["{db:copyboard}"]),
    ("provenance", "observe-db-old-version", [*OBSERVE, "--set", "demos_dir={db:v1}"],
     ["games.meta.json: version: 1 is not 2", "maze demos"], []),
    ("provenance", "observe-db-no-board-hash", [*OBSERVE, "--set", "demos_dir={db:no_hash}"],
     ["games.meta.json: board_sha256:"], []),
    ("provenance", "observe-db-missing", [*OBSERVE, "--set", "demos_dir={out}-typo"],
     ["demos_dir: no teacher database in", "make it with: maze demos --scale smoke --out"], []),
    ("provenance", "observe-db-missing-easy",
     [*OBSERVE, "--set", "demos_dir={out}-typo", "--set", "board=configs/mazes/easy.yaml"],
     ["no teacher database", "maze demos --scale smoke --set board=configs/mazes/easy.yaml"],
     []),
    ("provenance", "practice-db-missing", [*PRACTICE, "--set", "demos_dir={out}-typo"],
     ["practice.yaml: demos_dir: no teacher database", "maze demos --scale smoke"], []),
    ("provenance", "direct-db-missing", [*DIRECT, "--set", "demos_dir={out}-typo"],
     ["direct_q.yaml: demos_dir: no teacher database"], []),
    ("provenance", "sweep-db-missing", [*SWEEP, "--set", "demos_dir={out}-typo"],
     ["demos_dir: no teacher database", "maze demos"], []),
    ("provenance", "observe-db-empty-folder", [*OBSERVE, "--set", "demos_dir={dir:empty}"],
     ["no teacher database in"], ["{dir:empty}"]),
    ("provenance", "observe-db-physics-missing-hz",
     [*OBSERVE, "--set", "demos_dir={out}-typo", "--set", "physics.control_hz=120"],
     ["no teacher database", "--set physics.control_hz=120.0"], []),
    # --- degenerate boards ---------------------------------------------------------------
    ("boards", "demos-board-start-in-goal", [*DEMOS, "--set", "board={board:start_in_goal}"],
     ["board:", "start:", "inside or against the goal"], []),
    ("boards", "demos-board-start-at-goal", [*DEMOS, "--set", "board={board:start_at_goal}"],
     ["start:", "against the goal"], []),
    ("boards", "observe-board-start-in-goal",
     [*OBSERVE, "--set", "board={board:start_in_goal}"], ["start:", "goal"], []),
    ("boards", "demos-board-dup-key", [*DEMOS, "--set", "board={board:dup_key}"],
     ["board-dup_key.yaml: start (line", "duplicate key"], []),
    ("boards", "direct-board-dup-key", [*DIRECT, "--set", "board={board:dup_key}"],
     ["duplicate key"], []),
    ("boards", "demos-board-dup-nested", [*DEMOS, "--set", "board={board:dup_nested}"],
     ["goal.center (line", "duplicate key"], []),
    ("boards", "demos-board-deep", [*DEMOS, "--set", "board={board:deep}"],
     ["board-deep.yaml: line", "nested deeper than 32 levels"], []),
    ("boards", "demos-board-alias-bomb", [*DEMOS, "--set", "board={board:bomb}"],
     ["board-bomb.yaml", "aliases expand to more than"], []),
    ("boards", "demos-board-recursive", [*DEMOS, "--set", "board={board:recursive}"],
     ["refers to a value that contains it"], []),
    ("boards", "demos-board-huge-file", [*DEMOS, "--set", "board={board:huge}"],
     ["board-huge.yaml: larger than 1024 KiB"], []),
    ("boards", "demos-board-size-huge", [*DEMOS, "--set", "board={board:size_huge}"],
     ["size_cm.0", "less than or equal to 200"], []),
    ("boards", "demos-board-many-holes", [*DEMOS, "--set", "board={board:many_holes}"],
     ["holes:", "at most 1000"], []),
    ("boards", "demos-board-marble-huge", [*DEMOS, "--set", "board={board:marble_huge}"],
     ["marble_radius_cm"], []),
    ("boards", "demos-board-typo-key", [*DEMOS, "--set", "board={board:typo_key}"],
     ["hole: unknown key (did you mean holes?)"], []),
    ("boards", "demos-board-not-mapping", [*DEMOS, "--set", "board={board:not_mapping}"],
     ["expected a mapping"], []),
    ("boards", "demos-board-empty", [*DEMOS, "--set", "board={board:empty}"],
     ["board-empty.yaml", "expected a mapping"], []),
    ("boards", "demos-board-python-tag", [*DEMOS, "--set", "board={board:python_tag}"],
     ["could not determine a constructor"], []),
    # --- unbounded and absurd values ---------------------------------------------------
    ("bounds", "demos-substeps-1e9", [*DEMOS, "--set", "physics.substeps=1000000000"],
     ["error: --set physics.substeps: must be between 1 and 100"], []),
    ("bounds", "demos-control-hz-1e308", [*DEMOS, "--set", "physics.control_hz=1e308"],
     ["error: --set physics.control_hz: must be between 1 and 1000, got 1e+308"], []),
    ("bounds", "demos-control-hz-5000", [*DEMOS, "--set", "physics.control_hz=5000"],
     ["--set physics.control_hz"], []),
    ("bounds", "demos-steps-per-second",
     [*DEMOS, "--set", "physics.control_hz=500", "--set", "physics.substeps=50"],
     ["physics.substeps", "physics steps per simulated second"], []),
    ("bounds", "demos-substeps-true", [*DEMOS, "--set", "physics.substeps=true"],
     ["error: --set physics.substeps: expected a number, got true"], []),
    ("bounds", "demos-control-hz-text", [*DEMOS, "--set", 'physics.control_hz="60"'],
     ["--set physics.control_hz: expected a number, got '60'"], []),
    ("bounds", "demos-n-games-1e30", [*DEMOS, "--set", f"n_games={BIG}"],
     ["error: --set n_games: "], []),
    ("bounds", "demos-attempts-1e6", [*DEMOS, "--set", "max_attempts=1000000"],
     ["--set max_attempts"], []),
    ("bounds", "demos-pilot-games-1e6", [*DEMOS, "--set", "accept.pilot_games=1000000"],
     ["--set accept.pilot_games"], []),
    ("bounds", "demos-max-game-1e9", [*DEMOS, "--set", "rules.max_game_s=1e9"],
     ["--set rules.max_game_s: must be at most 86400"], []),
    ("bounds", "demos-iterations-1e6", [*DEMOS, "--set", "physics.iterations=1000000"],
     ["--set physics.iterations"], []),
    ("bounds", "demos-teacher-brake-1e308", [*DEMOS, "--set", "teacher.brake_cm_s2=1e308"],
     ["--set teacher.brake_cm_s2: 1e+308 is larger than any quantity"], []),
    ("bounds", "demos-teacher-delay-1e9", [*DEMOS, "--set", "teacher.delay_s=[0.1, 1e9]"],
     ["--set teacher.delay_s.1: "], []),
    ("bounds", "demos-seed-2-40", [*DEMOS, "--seed", str(2**40)], ["error: --seed: "], []),
    ("bounds", "demos-config-alias-bomb", [E, "demos", "--config", "{cfg:bomb}", *SMOKE],
     ["bomb.yaml", "aliases expand to more than"], []),
    ("bounds", "demos-config-deep", [E, "demos", "--config", "{cfg:deep}", *SMOKE],
     ["deep.yaml: line 1: nested deeper than 32 levels"], []),
    ("bounds", "demos-config-huge", [E, "demos", "--config", "{cfg:huge}", *SMOKE],
     ["huge.yaml: larger than 1024 KiB"], []),
    ("bounds", "demos-set-deep", [*DEMOS, "--set", _deep().strip().replace(": ", "=")],
     ["--set n_games: cannot parse value", "nested deeper"], []),
    ("bounds", "observe-weight-1e308", [*OBSERVE, "--set", "learn.weights.position=1e308"],
     ["--set learn.weights.position: "], []),
    ("bounds", "observe-trials-1e6", [*OBSERVE, "--set", "n_trials=1000000"],
     ["--set n_trials"], []),
    ("bounds", "observe-observed-1e6", [*OBSERVE, "--set", "n_observed=[1000000]"],
     ["--set n_observed.0"], []),
    ("bounds", "observe-lwpr-epochs", [*OBSERVE, "--set", "policy.lwpr.n_epochs=1000000"],
     ["--set policy.lwpr.n_epochs"], []),
    ("bounds", "observe-lwpr-alpha-1e300", [*OBSERVE, "--set", "policy.lwpr.init_alpha=1e300"],
     ["--set policy.lwpr.init_alpha"], []),
    ("bounds", "observe-knn-1e6", [*OBSERVE, "--set", "policy.knn_neighbours=1000000"],
     ["--set policy.knn_neighbours"], []),
    ("bounds", "practice-games-1e9", [*PRACTICE, "--set", "practice.n_games=1000000000"],
     ["--set practice.n_games"], []),
    ("bounds", "practice-lanes-1e6", [*PRACTICE, "--set", "practice.lanes=1000000"],
     ["--set practice.lanes"], []),
    ("bounds", "practice-reward-1e12", [*PRACTICE, "--set", "practice.reward.goal=1e12"],
     ["--set practice.reward.goal: 1e+12 is larger than any quantity"], []),
    ("bounds", "direct-games-1e9", [*DIRECT, "--set", "n_games=1000000000"],
     ["--set n_games"], []),
    ("bounds", "direct-temperature-1e300", [*DIRECT, "--set", "learner.temperature=1e300"],
     ["--set learner.temperature"], []),
    ("bounds", "direct-q-init-true", [*DIRECT, "--set", "learner.q_init=true"],
     ["--set learner.q_init: expected a number, got true"], []),
    ("bounds", "train-record-hz-1e6", [*TRAIN, "--set", "behaviours.slalom.record_hz=1e6"],
     ["--set behaviours.slalom.record_hz"], []),
    ("bounds", "train-cell-tiny",
     [*TRAIN, "--set", "behaviours.path.sim.perception.cell_m=0.0001"],
     ["--set behaviours.path.sim.perception.cell_m: must be between 0.02 and 5"], []),
    ("bounds", "train-rays-1e6", [*TRAIN, "--set", "behaviours.slalom.sim.rays.n_rays=1000000"],
     ["--set behaviours.slalom.sim.rays.n_rays"], []),
    ("bounds", "train-components-100", [*TRAIN, "--set", "learner.n_components=100"],
     ["--set learner.n_components: 100 is more than the", "range rays"], []),
    ("bounds", "train-neighbors-5000", [*TRAIN, "--set", "learner.n_neighbors=5000"],
     ["--set learner.n_neighbors: Input should be less than or equal to 1000"], []),
    ("bounds", "train-loo-beyond-rays", [*TRAIN, "--set", "loo_components=[1, 500]"],
     ["--set loo_components: 500 components, more than the"], []),
    ("bounds", "train-use-speed-1", [*TRAIN, "--set", "learner.use_speed=1"],
     ["--set learner.use_speed: expected true or false, got 1"], []),
    ("bounds", "train-worlds-barrels", [*TRAIN, "--set", "worlds={worlds:barrels}"],
     ["train.yaml: worlds:", "slalom.n_barrels: must be between 2 and 1,000"], []),
    ("bounds", "train-worlds-arena", [*TRAIN, "--set", "worlds={worlds:arena}"],
     ["worlds:", "obstacles.arena_m.0"], []),
    ("bounds", "eval-more-seeds-2-40", [*EVAL, "--set", f"more_seeds=[{2**40}]"],
     ["--set more_seeds.0"], []),
    ("bounds", "eval-resamples-1e9", [*EVAL, "--set", "bootstrap_resamples=1000000000"],
     ["--set bootstrap_resamples"], []),
    ("bounds", "eval-variant-components",
     [*EVAL, "--set", "variants.big={learner: {n_components: 100}}"],
     ["--set variants.big.learner.n_components: 100 is more than the"], []),
    ("bounds", "eval-voting-directions", [*EVAL, "--set", "voting.n_directions=1000000"],
     ["--set voting.n_directions"], []),
    ("bounds", "eval-starts-1e6", [*EVAL, "--set", "starts=1000000"], ["--set starts"], []),
    # --- options that contradict -----------------------------------------------------
    ("contradictions", "sweep-set-vs-grid",
     [*SWEEP, "--set", "learn.n_neighbours=3", "--grid", "learn.n_neighbours=1,2"],
     ["error: --set learn.n_neighbours: also swept by --grid learn.n_neighbours"], []),
    ("contradictions", "sweep-set-parent-of-grid",
     [*SWEEP, "--set", "learn.weights={position: 1.0}", "--grid", "learn.weights.position=1,2"],
     ["--set learn.weights: also swept by --grid learn.weights.position"], []),
    ("contradictions", "sweep-seed-vs-grid", [*SWEEP, "--seed", "3", "--grid", "seed=1,2"],
     ["error: --seed: also swept by --grid seed"], []),
    ("contradictions", "sweep-set-vs-file-grid", [*SWEEP, "--set", "learn.weights.velocity=1"],
     ["--set learn.weights.velocity: also swept by the sweep config's grids"], []),
    ("contradictions", "sweep-grid-value-twice", [*SWEEP, "--grid", "learn.n_neighbours=1,1"],
     ["--grid learn.n_neighbours: 1 given twice"], []),
    ("contradictions", "sweep-file-set-vs-grid",
     [E, "sweep", "--config", "{cfg:sweep_set_grid}", *SMOKE],
     ["sweep_set_grid.yaml: set (line", "learn.n_neighbours is also swept by grids"], []),
    ("contradictions", "sweep-file-grid-twice",
     [E, "sweep", "--config", "{cfg:sweep_twice}", *SMOKE],
     ["sweep_twice.yaml: grids (line", "learn.weights.position: 10.0 given twice"], []),
    ("contradictions", "observe-observed-twice", [*OBSERVE, "--set", "n_observed=[1, 1]"],
     ["--set n_observed: each entry once (1 is given twice)"], []),
    ("contradictions", "practice-methods-twice",
     [*PRACTICE, "--set", "methods=[observe, observe]"], ["--set methods: each entry once"], []),
    ("contradictions", "practice-curves-methods-twice",
     [*PRACTICE, "--set", "curves.methods=[primitives, primitives]"],
     ["--set curves.methods: each entry once"], []),
    ("contradictions", "direct-variants-twice", [*DIRECT, "--set", "variants=[direct, direct]"],
     ["--set variants: each entry once"], []),
    ("contradictions", "observe-fig5-train-twice", [*OBSERVE, "--set", "fig5.n_train=[0, 0]"],
     ["--set fig5.n_train: each entry once"], []),
    ("contradictions", "eval-run-variants-twice", [*EVAL, "--set", "run_variants=[paper, paper]"],
     ["--set run_variants: each entry once"], []),
    ("contradictions", "eval-scorecards-twice",
     [*EVAL, "--set", "scorecards.behaviours=[slalom, slalom]"],
     ["--set scorecards.behaviours: each entry once"], []),
    ("contradictions", "train-loo-twice", [*TRAIN, "--set", "loo_components=[1, 1]"],
     ["--set loo_components: each entry once"], []),
    ("contradictions", "train-behaviour-twice",
     [*TRAIN, "--behaviour", "slalom", "--behaviour", "slalom"],
     ["error: --behaviour: 'slalom' given twice"], []),
    ("contradictions", "train-behaviour-all-and-one",
     [*TRAIN, "--behaviour", "all", "--behaviour", "path"], ["--behaviour: all already"], []),
    ("contradictions", "eval-behaviour-twice", [*EVAL, "--behaviour", "slalom"],
     ["error: --behaviour: 'slalom' given twice"], []),
    # --- outputs where they do not belong ----------------------------------------------
    ("outputs", "demos-out-empty", [E, "demos", "--scale", "smoke", "--out", ""],
     ["--out", "is the current folder"], ["<cwd>"]),
    ("outputs", "demos-out-dot", [E, "demos", "--scale", "smoke", "--out", "."],
     ["is the current folder"], ["<cwd>"]),
    ("outputs", "demos-out-configs-mazes",
     [E, "demos", "--scale", "smoke", "--out", "configs/mazes"],
     ["--out configs/mazes: is inside configs/"], ["{repo}/configs"]),
    ("outputs", "demos-out-configs-new",
     [E, "demos", "--scale", "smoke", "--out", "configs/maze/new"],
     ["inside configs/"], ["{repo}/configs"]),
    ("outputs", "demos-out-repo", [E, "demos", "--scale", "smoke", "--out", "{repo}"],
     [f"{REPO}", "is the "], ["<cwd>"]),  # the repository (or the current folder, run there)
    ("outputs", "observe-out-is-db",
     [E, "observe", "--scale", "smoke", "--set", "demos_dir={db}", "--out", "{db}"],
     ["is demos_dir", "an input of this run"], ["{db}"]),
    ("outputs", "practice-out-is-db",
     [E, "practice", "--scale", "smoke", "--set", "demos_dir={db}", "--out", "{db}"],
     ["is demos_dir"], ["{db}"]),
    ("outputs", "direct-out-is-db",
     [E, "direct-q", "--scale", "smoke", "--set", "demos_dir={db}", "--out", "{db}"],
     ["is demos_dir"], ["{db}"]),
    ("outputs", "sweep-out-is-db",
     [E, "sweep", "--scale", "smoke", "--set", "demos_dir={db:with_manifest}",
      "--out", "{db:with_manifest}"],
     ["holds the results of maze demos", "not maze sweep"], ["{db:with_manifest}"]),
    ("outputs", "eval-out-is-models",
     [S, "eval", "--scale", "smoke", "--models", "{models:good}", "--out", "{models:good}"],
     ["is --models", "an input of this run"], ["{models:good}"]),
    ("outputs", "demos-out-board-folder",
     [E, "demos", "--scale", "smoke", "--set", "board={dir:boards}/easy.yaml",
      "--out", "{dir:boards}"], ["the folder of board"], ["{dir:boards}"]),
    ("outputs", "demos-out-config-folder",
     [E, "demos", "--config", "{dir:configs}/demos.yaml", "--scale", "smoke",
      "--out", "{dir:configs}"], ["the folder of --config"], ["{dir:configs}"]),
    ("outputs", "train-out-worlds-folder",
     [S, "train", "--scale", "smoke", "--set", "worlds={dir:worlds}/worlds.yaml",
      "--out", "{dir:worlds}"], ["the folder of worlds"], ["{dir:worlds}"]),
    ("outputs", "demos-out-other-seed", [*DEMOS, "--prefill", "other_seed"],
     ["--out", "holds results made with seed 1 (this run: 0)", "--force"], []),
    ("outputs", "demos-out-other-config", [*DEMOS, "--prefill", "other_config"],
     ["holds results made with another config (n_games: 2 there, 3 here)"], []),
    ("outputs", "direct-out-other-command", [*DIRECT, "--prefill", "other_seed"],
     ["holds the results of maze demos", "not maze direct-q"], []),
    # --- model files ---------------------------------------------------------------------
    ("models", "inspect-no-config", [*INSPECT, "{model:no_config}"],
     ["model-no_config.npz: meta.config: missing"], []),
    ("models", "inspect-half-rays", [*INSPECT, "{model:half_rays}"],
     ["ray_angles_rad: 4 rays, but meta.config's behaviours.slalom.sim.rays gives 8"], []),
    ("models", "inspect-bad-config", [*INSPECT, "{model:bad_config}"],
     ["meta.config.bogus:"], []),
    ("models", "inspect-learner-vs-config", [*INSPECT, "{model:learner_mismatch}"],
     ["meta.learner.n_components: 3, but meta.config.learner.n_components is 6"], []),
    ("models", "inspect-record-hz", [*INSPECT, "{model:record_hz}"],
     ["meta.record_hz: 10.0, but"], []),
    ("models", "inspect-behaviour", [*INSPECT, "{model:behaviour}"],
     ["meta.behaviour: 'dance' is not one of"], []),
    ("models", "inspect-over-rays", [*INSPECT, "{model:over_rays}"],
     ["meta.learner.n_components: 9 is more than the 8 range rays"], []),
    ("models", "eval-model-half-rays",
     [S, "eval", *SMOKE, "--behaviour", "slalom", "--models", "{models:half_rays}"],
     ["model_slalom.npz: ray_angles_rad:"], ["{models:half_rays}"]),
    ("models", "eval-model-no-config",
     [S, "eval", *SMOKE, "--behaviour", "slalom", "--models", "{models:no_config}"],
     ["model_slalom.npz: meta.config: missing"], []),
    # --- bad input that used to exit 1 ------------------------------------------------------
    ("was_exit_1", "inspect-npy", [*INSPECT, "{model:npy}"],
     ["model-npy.npy: not a model file (a single numpy array"], []),
    ("was_exit_1", "observe-db-files-list", [*OBSERVE, "--set", "demos_dir={db:files_list}"],
     ["games.meta.json: files: expected a mapping, got list"], []),
    ("was_exit_1", "demos-connect-timeout-nan", [*DEMOS, "--connect-timeout", "nan"],
     ["'--connect-timeout': nan is not a finite number"], []),
    ("was_exit_1", "demos-connect-timeout-inf", [*DEMOS, "--connect-timeout", "inf"],
     ["'--connect-timeout'"], []),
    ("was_exit_1", "demos-worker-wait-nan", [*DEMOS, "--worker-wait", "nan"],
     ["'--worker-wait'"], []),
    ("was_exit_1", "demos-scheduler-inproc", [*DEMOS, "--scheduler", "inproc://10.0.0.1/1/2"],
     ["'--scheduler'", "no scheduler in this process listens there"], []),
    ("was_exit_1", "practice-methods-repeated", [*PRACTICE, "--set", "methods=[observe,observe]"],
     ["--set methods"], []),
    # --- the messages themselves --------------------------------------------------------------
    ("messages", "eval-run-variants-blame", [*EVAL, "--set", "run_variants=[nope]"],
     ["error: --set run_variants: 'nope' is not in variants"], []),
    ("messages", "demos-relative-blame", [*DEMOS, "--set", "accept.relative=[1.2, 0.9]"],
     ["error: --set accept.relative: 1.2 is not below 0.9"], []),
    ("messages", "observe-db-is-a-file", [*OBSERVE, "--set", "demos_dir={cfg:plain}"],
     ["observe.yaml: demos_dir:", "is a file, not a teacher database folder"], []),
    ("messages", "demos-did-you-mean", [*DEMOS, "--set", "physics.substep=3"],
     ["--set physics.substep: unknown key (did you mean substeps?)"], []),
    ("messages", "train-did-you-mean", [*TRAIN, "--set", "learner.n_neighbours=2"],
     ["unknown key (did you mean n_neighbors?)"], []),
    ("messages", "observe-file-did-you-mean", [E, "observe", "--config", "{cfg:typo}", *SMOKE],
     ["typo.yaml: n_trails (line", "unknown key (did you mean n_trials?)"], []),
    ("messages", "sweep-pipe-config", [E, "sweep", "--config", "{fifo:sweep_bad}", *SMOKE],
     ["sweep_bad.yaml: figur (line", "unknown key (did you mean figure?)"], []),
    ("messages", "sweep-pipe-config-read",
     [E, "sweep", "--config", "{fifo:sweep_good}", *SMOKE, "--set", "demos_dir={out}-none"],
     ["no teacher database in"], []),  # the pipe's config was read and accepted
]


# --- inputs ------------------------------------------------------------------------------
def _database(folder: Path, board: str = PLAYED_ON["board"], physics: dict | None = None,
              rules: dict | None = None) -> Path:
    folder.mkdir(parents=True)
    write_database(folder, *kit.synthetic_games(), board=board,
                   physics=PhysicsParams(**(physics or {})), rules=RuleParams(**(rules or {})))
    return folder


def _edit_meta(folder: Path, change) -> Path:
    meta = json.loads((folder / "games.meta.json").read_text())
    change(meta)
    kit.save_json(folder / "games.meta.json", meta)
    return folder


def _model(path: Path, name: str) -> Path:
    arrays, meta = kit.model_arrays(), kit.good_meta()
    if name == "no_config":
        del meta["config"]
    elif name == "half_rays":
        arrays = kit.model_arrays(n_rays=4)
    elif name == "bad_config":
        meta["config"]["bogus"] = 1
    elif name == "learner_mismatch":
        meta["config"]["learner"]["n_components"] = 6
    elif name == "record_hz":
        meta["record_hz"] = 10.0
    elif name == "behaviour":
        meta["behaviour"] = "dance"
    elif name == "over_rays":
        meta["learner"]["n_components"] = 9
        meta["config"]["learner"]["n_components"] = 9
    path.parent.mkdir(parents=True, exist_ok=True)
    if name == "npy":
        np.save(path, arrays["ranges_m"])
    else:
        save_model(path, arrays, meta)
    return path


def _prefill(out: Path, name: str) -> None:
    """An earlier maze demos result in --out, made with another seed or config."""
    over = ["seed=1"] if name == "other_seed" else ["n_games=2"]
    _, resolved = load_config(REPO / "configs/maze/demos.yaml", DemosConfig, scale="smoke",
                              overrides=over)
    out.mkdir(parents=True)
    kit.save_json(out / "manifest.json", {"label": "maze demos", "status": "complete",
                                      "config": resolved, "config_hash": config_hash(resolved),
                                      "seed": resolved["seed"]})
    (out / "games.csv").write_text("earlier result\n")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("round2")
    out: dict[str, Path] = {"db": _database(root / "db"), "repo": REPO}
    for name, (board, physics, rules) in PLAYED.items():
        out[f"db:{name}"] = _database(root / f"db-{name}", board, physics, rules)
    copy = root / "board-copy.yaml"
    shutil.copy(REPO / PLAYED_ON["board"], copy)
    out["db:copyboard"] = _database(root / "db-copyboard", str(copy))
    copy.write_text(copy.read_text() + "# edited after the database was played\n")
    out["board:copy"] = copy
    out["db:v1"] = _edit_meta(_database(root / "db-v1"), lambda m: m.update(version=1))
    out["db:files_list"] = _edit_meta(_database(root / "db-files-list"),
                                      lambda m: m.update(files=list(m["files"])))
    out["db:no_hash"] = _edit_meta(_database(root / "db-no-hash"),
                                   lambda m: m.pop("board_sha256"))
    out["db:with_manifest"] = _database(root / "db-with-manifest")
    kit.save_json(out["db:with_manifest"] / "manifest.json",
              {"label": "maze demos", "status": "complete", "config_hash": "0" * 16, "seed": 0})
    (root / "empty").mkdir()
    out["dir:empty"] = root / "empty"
    for name, change in BOARDS.items():
        path = root / f"board-{name}.yaml"
        path.write_text(change if isinstance(change, str) else yaml.safe_dump({**EASY, **change}))
        out[f"board:{name}"] = path
    for name, text in CONFIGS.items():
        path = root / f"{name}.yaml"
        path.write_text(text)
        out[f"cfg:{name}"] = path
    for name, change in WORLDS.items():
        data = yaml.safe_load((REPO / "configs/lagr/worlds.yaml").read_text())
        for section, values in change.items():
            data[section].update(values)
        path = root / f"worlds-{name}.yaml"
        path.write_text(yaml.safe_dump(data))
        out[f"worlds:{name}"] = path
    for name, source in (("boards", "configs/mazes/easy.yaml"), ("configs", "configs/maze/"
                                                                 "demos.yaml"),
                         ("worlds", "configs/lagr/worlds.yaml")):
        folder = root / f"dir-{name}"
        folder.mkdir()
        shutil.copy(REPO / source, folder)
        out[f"dir:{name}"] = folder
    for name in ("no_config", "half_rays", "bad_config", "learner_mismatch", "record_hz",
                 "behaviour", "over_rays"):
        out[f"model:{name}"] = _model(root / f"model-{name}.npz", name)
    out["model:npy"] = _model(root / "model-npy.npy", "npy")
    for name in ("good", "half_rays", "no_config"):
        out[f"models:{name}"] = _model(root / f"models-{name}" / "model_slalom.npz",
                                       name).parent
    return out


def _write_fifo(path: Path, text: str) -> threading.Thread:
    """A named pipe with *text* waiting in it (``--config <(...)``), written by a thread."""
    os.mkfifo(path)

    def write() -> None:
        with open(path, "w") as fh:  # blocks until the command opens the pipe
            fh.write(text)

    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    return thread


def test_corpus_covers_each_class_and_command() -> None:
    assert len(CASES) >= 100
    assert len({c[1] for c in CASES}) == len(CASES)
    assert {c[0] for c in CASES} == set(CLASSES)
    assert all(sum(c[0] == k for c in CASES) >= 6 for k in CLASSES)
    commands = {tuple(c[2][:2]) for c in CASES}
    assert commands == {(E, "demos"), (E, "observe"), (E, "practice"), (E, "direct-q"),
                        (E, "sweep"), (S, "train"), (S, "eval"), (S, "inspect")}


@pytest.mark.parametrize("case", CASES, ids=[c[1] for c in CASES])
def test_bad_input(case: tuple, inputs: dict[str, Path], tmp_path: Path) -> None:
    _, name, argv, expected, kept = case
    out = tmp_path / "out"
    argv = list(argv)
    if "--prefill" in argv:  # an earlier result in --out
        at = argv.index("--prefill")
        _prefill(out, argv[at + 1])
        del argv[at:at + 2]
    found = dict(inputs)
    writers = []
    for arg in argv:
        if arg.startswith("{fifo:"):
            key = arg[1:-1]
            found[key] = tmp_path / f"{key.split(':')[1]}.yaml"
            writers.append((found[key], _write_fifo(found[key], FIFOS[key.split(":")[1]])))
    args = [kit.fill(a, found, out) for a in argv]
    cwd = sorted(os.listdir(os.getcwd()))
    folders = [Path(kit.fill(k, found, out)) for k in kept if k != "<cwd>"]
    try:
        kit.assert_refused(args, expected, out, folders)
    finally:
        for path, thread in writers:  # a pipe nobody read: unblock its writer
            if thread.is_alive():
                with open(path, "rb", buffering=0) as fh:
                    fh.read()
    assert sorted(os.listdir(os.getcwd())) == cwd  # nothing new in the current folder
    assert not (out.parent / "out-typo").exists() and not (out.parent / "out-none").exists()
