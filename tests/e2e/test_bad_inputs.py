"""A corpus of bad inputs, one per line, across every command.

Each must be rejected before any unit runs: exit status 2, exactly one line on stderr starting
with ``error:`` (naming the file, key or option), no traceback, and ``--out`` not created (or,
for the cases marked ``existing``, an earlier result left byte for byte as it was). Every case
runs in-process through click's CliRunner, so the whole file takes seconds.

Inputs: ``{out}`` is the case's --out; ``{db}`` a valid teacher database (tiny, synthetic:
nothing here plays a game); ``{db:NAME}`` a damaged copy of it; ``{board:NAME}`` a bad board
file; ``{cfg:NAME}`` a bad config; ``{models:NAME}`` a folder holding a bad
``model_slalom.npz``, ``{model:NAME}`` that file.
"""

from __future__ import annotations

import json
from pathlib import Path

import bad_input_kit as kit
import numpy as np
import pytest
import yaml
from bad_input_kit import assert_refused, fill, good_meta, model_arrays, synthetic_games

from experiments.lagr.model import save_model
from experiments.maze.data import GAME_COLUMNS, write_database

# The commands at smoke scale, the valid database's provenance (tests/bad_input_kit.py).
E, S, SMOKE, REPO, PLAYED_ON = kit.E, kit.S, kit.SMOKE, kit.REPO, kit.PLAYED_ON
DEMOS, OBSERVE, PRACTICE, DIRECT = kit.DEMOS, kit.OBSERVE, kit.PRACTICE, kit.DIRECT
SWEEP, TRAIN, INSPECT = kit.SWEEP, kit.TRAIN, kit.INSPECT
EASY = yaml.safe_load((REPO / "configs/mazes/easy.yaml").read_text())

# Boards: the easy board with one thing wrong.
BOARDS: dict[str, dict] = {
    "start_in_wall": {"start": [2.0, 11.75]},
    "start_in_hole": {"start": [8.0, 22.0]},
    "goal_in_hole": {"goal": {"center": [8.0, 9.0], "radius": 1.0}},
    "goal_outside": {"goal": {"center": [40.0, 1.0], "radius": 1.0}},
    "wall_outside": {"walls": [[0.0, 11.75, 30.0, 11.75]]},
    "holes_overlap": {"holes": [[8.0, 22.0], [8.5, 22.0]]},
    "unreachable": {"walls": [[0.0, 11.75, 28.0, 11.75]]},
    "nan": {"start": [float("nan"), 20.0]},
    "inf_hole": {"holes": [[float("inf"), 3.0]]},
    "unknown_key": {"colour": "red"},
    "window_reversed": {"teacher_window_s": [26.0, 20.0]},
    "zero_size": {"size_cm": [0.0, 23.5]},
}

# Configs (text): what a user might write.
CONFIGS: dict[str, str] = {
    "no_scales": "seed: 0\nboard: configs/mazes/labyrinth.yaml\nn_games: 3\n",
    # Every preset overrides the bad base value, so only the base check finds it.
    "bad_base": "seed: 0\nn_games: -3\nscales: {smoke: {n_games: 3}, quick: {n_games: 3},"
                " paper: {n_games: 3}}\n",
    "bad_yaml": "seed: 0\nn_games: [3\n",
    "not_mapping": "- 1\n- 2\n",
    "sweep_no_scales": "experiment: practice\nbase: configs/maze/practice.yaml\n"
                       "grids: [{learn.weights.position: [1.0, 10.0]}]\n",
    "sweep_bad_grid": "experiment: practice\nbase: configs/maze/practice.yaml\n"
                      "grids: [{learn.weights.position: [-1.0]}]\n"
                      "scales: {smoke: {}, quick: {}, paper: {}}\n",
}

EVAL = [S, "eval", *SMOKE, "--behaviour", "slalom"]

# (id, argv, what the error line must contain[, "existing"]): one bad input per line.
CASES: list[tuple] = [
    # --- maze demos: physics and rules bounds, finite numbers, blame ---------------------
    ("demos-control-hz-0", [*DEMOS, "--set", "physics.control_hz=0"], "--set physics.control_hz"),
    ("demos-substeps-0", [*DEMOS, "--set", "physics.substeps=0"], "--set physics.substeps"),
    ("demos-tilt-negative", [*DEMOS, "--set", "physics.max_tilt_rad=-0.14"], "max_tilt_rad"),
    ("demos-restitution-2", [*DEMOS, "--set", "physics.wall_restitution=2"], "wall_restitution"),
    ("demos-iterations-0", [*DEMOS, "--set", "physics.iterations=0"], "physics.iterations"),
    ("demos-engine-bogus", [*DEMOS, "--set", "physics.engine=warp"], "physics.engine"),
    ("demos-max-game-0", [*DEMOS, "--set", "rules.max_game_s=0"], "--set rules.max_game_s"),
    ("demos-no-progress-neg", [*DEMOS, "--set", "rules.no_progress_s=-1"], "no_progress_s"),
    ("demos-control-hz-inf", [*DEMOS, "--set", "physics.control_hz=.inf"],
     "error: --set physics.control_hz: must be a finite number, got inf"),
    ("demos-n-games-nan", [*DEMOS, "--set", "n_games=.nan"], "--set n_games"),
    ("demos-n-games-0", [*DEMOS, "--set", "n_games=0"], "--set n_games"),
    ("demos-attempts-0", [*DEMOS, "--set", "max_attempts=0"], "max_attempts"),
    ("demos-unknown-nested", [*DEMOS, "--set", "foo.bar=1"], "error: --set foo: unknown key"),
    ("demos-unknown-key", [*DEMOS, "--set", "nope=1"], "--set nope: unknown key"),
    ("demos-seed-negative", [*DEMOS, "--seed", "-1"], "error: --seed: "),
    ("demos-set-malformed", [*DEMOS, "--set", "n_games"], "expected KEY=VALUE"),
    ("demos-window-empty", [*DEMOS, "--set", "accept.min_time_s=30"],
     "accept.min_time_s: the window 30-26 s is empty"),
    ("demos-window-reversed", [*DEMOS, "--set", "accept.min_time_s=30",
                               "--set", "accept.max_time_s=20"], "not below"),
    ("demos-relative-reversed", [*DEMOS, "--set", "accept.relative=[1.2,0.9]"], "relative"),
    ("demos-teacher-range", [*DEMOS, "--set", "teacher.delay_s=[0.3,0.1]"], "teacher.delay_s"),
    ("demos-teacher-negative", [*DEMOS, "--set", "teacher.brake_cm_s2=-1"], "brake_cm_s2"),
    # --- maze demos: boards and config files -----------------------------------------------
    ("demos-board-folder", [*DEMOS, "--set", "board=configs/mazes"], "is a directory"),
    ("demos-board-missing", [*DEMOS, "--set", "board=/nonexistent.yaml"], "not found"),
    ("demos-board-start-wall", [*DEMOS, "--set", "board={board:start_in_wall}"], "start:"),
    ("demos-board-start-hole", [*DEMOS, "--set", "board={board:start_in_hole}"], "in holes.0"),
    ("demos-board-goal-hole", [*DEMOS, "--set", "board={board:goal_in_hole}"], "goal.center"),
    ("demos-board-goal-out", [*DEMOS, "--set", "board={board:goal_outside}"], "outside"),
    ("demos-board-wall-out", [*DEMOS, "--set", "board={board:wall_outside}"], "walls.0"),
    ("demos-board-overlap", [*DEMOS, "--set", "board={board:holes_overlap}"], "overlaps"),
    ("demos-board-unreachable", [*DEMOS, "--set", "board={board:unreachable}"], "reachable"),
    ("demos-board-nan", [*DEMOS, "--set", "board={board:nan}"], "finite"),
    ("demos-board-inf", [*DEMOS, "--set", "board={board:inf_hole}"], "finite"),
    ("demos-board-unknown", [*DEMOS, "--set", "board={board:unknown_key}"], "colour"),
    ("demos-board-window", [*DEMOS, "--set", "board={board:window_reversed}"], "window"),
    ("demos-board-size-0", [*DEMOS, "--set", "board={board:zero_size}"], "size_cm"),
    ("demos-no-scales", [E, "demos", "--config", "{cfg:no_scales}", "--scale", "smoke",
                         "--workers", "1", "--out", "{out}"], "no 'smoke' preset"),
    ("demos-bad-base", [E, "demos", "--config", "{cfg:bad_base}", *SMOKE], "n_games (line 2)"),
    ("demos-bad-yaml", [E, "demos", "--config", "{cfg:bad_yaml}", *SMOKE], "line "),
    ("demos-not-mapping", [E, "demos", "--config", "{cfg:not_mapping}", *SMOKE], "mapping"),
    ("demos-config-missing", [E, "demos", "--config", "/nonexistent.yaml", *SMOKE], "not found"),
    ("demos-existing-untouched", [*DEMOS, "--set", "physics.substeps=0"], "substeps",
     "existing"),
    # --- maze observe ----------------------------------------------------------------------
    ("observe-lwpr-unknown", [*OBSERVE, "--set", "policy.lwpr.bogus=1"], "policy.lwpr.bogus"),
    ("observe-lwpr-init-d", [*OBSERVE, "--set", "policy.lwpr.init_D=-1"], "policy.lwpr.init_D"),
    ("observe-lwpr-norm-in", [*OBSERVE, "--set", "policy.lwpr.norm_in=[1,2]"], "norm_in"),
    ("observe-lwpr-matrix", [*OBSERVE, "--set", "policy.lwpr.init_D=[[1,2],[2,1]]"], "init_D"),
    ("observe-weight-inf", [*OBSERVE, "--set", "learn.weights.position=.inf"], "finite"),
    ("observe-weight-negative", [*OBSERVE, "--set", "learn.weights.angle=-1"], "angle"),
    ("observe-n-observed-empty", [*OBSERVE, "--set", "n_observed=[]"], "n_observed"),
    ("observe-n-observed-0", [*OBSERVE, "--set", "n_observed=[0]"], "n_observed"),
    ("observe-n-observed-many", [*OBSERVE, "--set", "n_observed=[9]"], "teacher database"),
    ("observe-fig5-negative", [*OBSERVE, "--set", "fig5.n_train=[-1]"], "fig5.n_train"),
    ("observe-exec-duration-0", [*OBSERVE, "--set", "execution.max_duration_s=0"], "execution"),
    ("observe-db-cut", [*OBSERVE, "--set", "demos_dir={db:cut}"], "games.csv: 75 rows"),
    ("observe-db-random", [*OBSERVE, "--set", "demos_dir={db:random}"], "not a CSV"),
    ("observe-db-column", [*OBSERVE, "--set", "demos_dir={db:no_column}"], "missing column"),
    ("observe-db-nan", [*OBSERVE, "--set", "demos_dir={db:nan}"], "x_cm"),
    ("observe-db-no-meta", [*OBSERVE, "--set", "demos_dir={db:no_meta}"], "games.meta.json"),
    ("observe-db-bad-meta", [*OBSERVE, "--set", "demos_dir={db:bad_meta}"], "games.meta.json"),
    ("observe-db-edited", [*OBSERVE, "--set", "demos_dir={db:edited}"], "sha256"),
    ("observe-db-summary", [*OBSERVE, "--set", "demos_dir={db:summary}"], "games_summary"),
    ("observe-board-hole", [*OBSERVE, "--set", "board={board:start_in_hole}"], "board"),
    ("observe-existing-untouched", [*OBSERVE, "--set", "demos_dir={db:cut}"], "games.csv",
     "existing"),
    # --- maze practice ---------------------------------------------------------------------
    ("practice-lanes-0", [*PRACTICE, "--set", "practice.lanes=0"], "practice.lanes"),
    ("practice-discount-2", [*PRACTICE, "--set", "practice.q.discount=2"], "discount"),
    ("practice-methods-empty", [*PRACTICE, "--set", "methods=[]"], "methods"),
    ("practice-method-bogus", [*PRACTICE, "--set", "methods=[guess]"], "methods"),
    ("practice-lwpr-w-gen", [*PRACTICE, "--set", "policy.lwpr.w_gen=1.5"], "w_gen"),
    ("practice-max-game-neg", [*PRACTICE, "--set", "rules.max_game_s=-5"], "max_game_s"),
    ("practice-observed-many", [*PRACTICE, "--set", "n_observed=[6]"], "teacher database"),
    ("practice-curves-many", [*PRACTICE, "--set", "curves.n_observed=99"], "curves.n_observed"),
    ("practice-q-lwpr-unknown", [*PRACTICE, "--set", "practice.q.lwpr.bogus=1"],
     "--set practice.q.lwpr.bogus: unknown key"),
    ("practice-q-lwpr-unsupported", [*PRACTICE, "--set", "practice.q.lwpr={diag_only: false}"],
     "LWPR-encoded Q needs diag_only"),
    ("practice-db-cut", [*PRACTICE, "--set", "demos_dir={db:cut}"], "cut short"),
    ("practice-db-nan", [*PRACTICE, "--set", "demos_dir={db:nan}"], "not finite"),
    # --- maze direct-q ---------------------------------------------------------------------
    ("direct-temperature-0", [*DIRECT, "--set", "learner.temperature=0"], "temperature"),
    ("direct-variants-empty", [*DIRECT, "--set", "variants=[]"], "variants"),
    ("direct-demo-games-many", [*DIRECT, "--set", "demo_games=99"], "demo_games"),
    ("direct-substeps-0", [*DIRECT, "--set", "physics.substeps=0"], "substeps"),
    ("direct-db-random", [*DIRECT, "--set", "demos_dir={db:random}"], "games.csv"),
    ("direct-db-column", [*DIRECT, "--set", "demos_dir={db:no_column}"], "missing column"),
    ("direct-board-unreachable", [*DIRECT, "--set", "board={board:unreachable}"], "reachable"),
    # --- maze sweep ------------------------------------------------------------------------
    ("sweep-grid-negative", [*SWEEP, "--grid", "learn.weights.position=-1,1"],
     "error: --grid learn.weights.position: "),
    ("sweep-grid-unknown", [*SWEEP, "--grid", "foo.bar=1,2"], "error: --grid foo.bar: "),
    ("sweep-grid-lwpr", [*SWEEP, "--grid", "policy.lwpr.init_D=-1,0.5"], "--grid policy.lwpr"),
    ("sweep-grid-malformed", [*SWEEP, "--grid", "nokey"], "--grid"),
    ("sweep-shard", [*SWEEP, "--shard", "3/2"], "--shard"),
    ("sweep-seed-negative", [*SWEEP, "--seed", "-1"], "error: --seed: "),
    ("sweep-set-unknown", [*SWEEP, "--set", "foo.bar=1"], "error: --set foo: unknown key"),
    ("sweep-grid-observed", [*SWEEP, "--grid", "n_observed=[1],[9]"], "n_observed: 9"),
    ("sweep-db-cut", [*SWEEP], "cut short"),  # {db} replaced by a damaged copy below
    ("sweep-board-overlap", [*SWEEP, "--set", "board={board:holes_overlap}"], "overlaps"),
    ("sweep-no-scales", [E, "sweep", "--config", "{cfg:sweep_no_scales}", *SMOKE],
     "no 'smoke' preset"),
    ("sweep-file-grid", [E, "sweep", "--config", "{cfg:sweep_bad_grid}", *SMOKE],
     "sweep_bad_grid.yaml: grids: learn.weights.position"),
    # --- lagr train ------------------------------------------------------------------------
    ("train-behaviour", [*TRAIN, "--behaviour", "nope"], "--behaviour"),
    ("train-components-0", [*TRAIN, "--set", "learner.n_components=0"], "n_components"),
    ("train-unknown-nested", [*TRAIN, "--set", "foo.bar=1"], "error: --set foo: unknown key"),
    ("train-seed-negative", [*TRAIN, "--seed", "-1"], "error: --seed: "),
    ("train-boost", [*TRAIN, "--set", "learner.kind=boost"], "learner.kind: 'boost'"),
    ("train-inf", [*TRAIN, "--set", "demo_run_s=.inf"], "finite"),
    ("train-worlds-folder", [*TRAIN, "--set", "worlds=configs/mazes"], "worlds"),
    # --- lagr eval -------------------------------------------------------------------------
    ("eval-model-strings", [*EVAL, "--models", "{models:strings}"], "v_m_s: dtype"),
    ("eval-model-components", [*EVAL, "--models", "{models:components}"], "n_components"),
    ("eval-model-nan", [*EVAL, "--models", "{models:nan}"], "non-finite"),
    ("eval-model-missing", [*EVAL, "--models", "{out}-none"], "file not found"),
    ("eval-behaviour", [*EVAL, "--behaviour", "nope"], "--behaviour"),
    ("eval-set-unknown", [*EVAL, "--set", "foo.bar=1"], "error: --set foo: unknown key"),
    ("eval-seeds-twice", [*EVAL, "--set", "more_seeds=[1, 1]"], "--set more_seeds: each entry"),
    ("eval-seeds-negative", [*EVAL, "--set", "more_seeds=[-1]"], "--set more_seeds.0: "),
    ("eval-drivers-unknown", [*EVAL, "--set", "drivers=[nope]"], "--set drivers.0: "),
    ("eval-boost-requests", [*EVAL, "--set",
                             "variants.boost={learner: {kind: boost}, request_quantile: 0.9}"],
     "request_quantile: needs the 1-NN"),
    ("eval-drivers-twice", [*EVAL, "--set", "drivers=[boost, boost]"],
     "--set drivers: each entry"),
    # --- lagr inspect ----------------------------------------------------------------------
    ("inspect-strings", [*INSPECT, "{model:strings}"], "v_m_s: dtype"),
    ("inspect-components-1e6", [*INSPECT, "{model:components}"], "n_components"),
    ("inspect-components-float", [*INSPECT, "{model:components_float}"], "n_components"),
    ("inspect-nan", [*INSPECT, "{model:nan}"], "ranges_m: non-finite"),
    ("inspect-3d", [*INSPECT, "{model:ranges_3d}"], "ranges_m: 3-D"),
    ("inspect-session-float", [*INSPECT, "{model:session_float}"], "session: dtype"),
    ("inspect-shapes", [*INSPECT, "{model:short_heading}"], "goal_heading_rad: shape"),
    ("inspect-neighbours", [*INSPECT, "{model:neighbours}"], "n_neighbors"),
    ("inspect-use-speed", [*INSPECT, "{model:use_speed}"], "use_speed"),
    ("inspect-not-zip", [*INSPECT, "{model:not_zip}"], "not a model file"),
    ("inspect-missing", [*INSPECT, "{out}.npz"], "file not found"),
]


# --- fixtures: a tiny valid database, damaged copies, boards, configs, models --------------
def _damaged_db(root: Path, name: str) -> Path:
    folder = root / f"db-{name}"
    folder.mkdir()
    games, summary = synthetic_games()
    if name == "nan":  # a producer that wrote NaN and recorded it faithfully
        games.loc[3, "x_cm"] = np.nan
    write_database(folder, games, summary, **PLAYED_ON)
    csv = folder / "games.csv"
    data = csv.read_bytes()
    if name == "cut":
        csv.write_bytes(data[: len(data) // 2])
    elif name == "random":
        csv.write_bytes(np.random.default_rng(1).bytes(4000))
    elif name == "no_column":
        games.drop(columns=["x_cm"]).to_csv(csv, index=False)
    elif name == "edited":  # same rows and columns, one row's values changed
        lines = data.decode().splitlines()
        lines[5] = ",".join(["0"] * len(GAME_COLUMNS))
        csv.write_text("\n".join(lines) + "\n")
    elif name == "no_meta":
        (folder / "games.meta.json").unlink()
    elif name == "bad_meta":
        (folder / "games.meta.json").write_text("{not json")
    elif name == "summary":
        summary.assign(game=summary.game + 100).to_csv(folder / "games_summary.csv",
                                                         index=False)
        meta = json.loads((folder / "games.meta.json").read_text())
        from experiments.maze.data import _sha256

        meta["files"]["games_summary.csv"]["sha256"] = _sha256(
            (folder / "games_summary.csv").read_bytes())
        (folder / "games.meta.json").write_text(json.dumps(meta))
    return folder


def _bad_model(path: Path, name: str) -> Path:
    arrays, meta = model_arrays(), good_meta()
    if name == "strings":
        arrays["v_m_s"] = np.array(["fast"] * 12)
    elif name == "components":
        meta["learner"]["n_components"] = 1_000_000
    elif name == "components_float":
        meta["learner"]["n_components"] = 2.5
    elif name == "nan":
        arrays["ranges_m"][2, 3] = np.nan
    elif name == "ranges_3d":
        arrays["ranges_m"] = arrays["ranges_m"][:, :, None]
    elif name == "session_float":
        arrays["session"] = np.full(12, 0.5)
    elif name == "short_heading":
        arrays["goal_heading_rad"] = arrays["goal_heading_rad"][:5]
    elif name == "neighbours":
        meta["learner"]["n_neighbors"] = 50
    elif name == "use_speed":
        meta["learner"]["use_speed"] = "yes"
    path.parent.mkdir(parents=True, exist_ok=True)
    if name == "not_zip":
        path.write_bytes(b"PK not really a zip")
    else:
        save_model(path, arrays, meta)
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("inputs")
    db = root / "db"
    db.mkdir()
    write_database(db, *synthetic_games(), **PLAYED_ON)
    out: dict[str, Path] = {"db": db}
    for name in ("cut", "random", "no_column", "nan", "no_meta", "bad_meta", "edited",
                 "summary"):
        out[f"db:{name}"] = _damaged_db(root, name)
    for name, change in BOARDS.items():
        path = root / f"board-{name}.yaml"
        path.write_text(yaml.safe_dump({**EASY, **change}))
        out[f"board:{name}"] = path
    for name, text in CONFIGS.items():
        path = root / f"{name}.yaml"
        path.write_text(text)
        out[f"cfg:{name}"] = path
    for name in ("strings", "components", "components_float", "nan", "ranges_3d",
                 "session_float", "short_heading", "neighbours", "use_speed", "not_zip"):
        out[f"model:{name}"] = _bad_model(root / f"model-{name}.npz", name)
        out[f"models:{name}"] = _bad_model(root / f"models-{name}" / "model_slalom.npz",
                                           name).parent
    return out


def test_corpus_is_large_and_covers_every_command() -> None:
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)
    commands = {tuple(c[1][:2]) for c in CASES}
    assert commands == {(E, "demos"), (E, "observe"), (E, "practice"), (E, "direct-q"),
                        (E, "sweep"), (S, "train"), (S, "eval"), (S, "inspect")}


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input(case: tuple, inputs: dict[str, Path], tmp_path: Path) -> None:
    name, argv, expected, *flags = case
    out = tmp_path / "out"
    # The sweep's damaged-database case: the sweep reads the database its points name.
    inputs_for = dict(inputs, db=inputs["db:cut"]) if name == "sweep-db-cut" else inputs
    args = [fill(a, inputs_for, out) for a in argv]
    if "existing" in flags:  # an earlier result in --out: must come through untouched
        out.mkdir()
        (out / "manifest.json").write_text('{"status": "done"}\n')
        (out / "games.csv").write_text("earlier result\n")
    assert_refused(args, [expected], out)


def test_fig5_without_the_primitive_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    """A board where the teacher never rolls along a wall: the Fig 5 unit returns no rows
    (it crashed: "need at least one array to stack") and the report says why."""
    from types import SimpleNamespace

    from experiments.maze import observe

    guides = {g: [SimpleNamespace(kind="guide")] for g in range(3)}
    monkeypatch.setattr(observe, "segmented_database", lambda *_: (None, guides))
    cfg = observe.ObserveConfig(board="configs/mazes/easy.yaml")
    params = {"config": cfg.model_dump(mode="json"), "trial": 0}
    f5 = observe.run_unit(params, np.random.SeedSequence(0))["fig5"]
    assert f5.empty and list(f5.columns) == observe.FIG5_COLUMNS
    text = observe.fig5_report(f5, cfg.fig5.kind, cfg)
    assert "Not drawn" in text and "easy.yaml" in text and "roll_off_wall" in text
