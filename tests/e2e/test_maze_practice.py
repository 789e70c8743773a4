"""maze practice and maze sweep end to end at smoke scale, and the sweep's grid/shard parsing."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from cli.maze import main
from experiments.config import ConfigError
from experiments.sweep import grid_points, parse_grid, parse_shard


@pytest.fixture()
def demos(smoke_demos: Path) -> Path:
    """The session's 3-game teacher database (conftest), so tests need not play all 50."""
    return smoke_demos


FAST = ["--set", "rules.max_game_s=20", "--workers", "1"]


def test_practice_smoke_writes_fig7_and_curves(tmp_path: Path, demos: Path) -> None:
    out = tmp_path / "practice"
    res = CliRunner().invoke(main, ["practice", "--scale", "smoke", "--out", str(out),
                                    "--set", f"demos_dir={demos}", *FAST],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    fig7 = pd.read_csv(out / "fig7.csv")
    assert list(fig7.columns) == ["n_games", "variant", "method", "trial", "test_game",
                                  "time_s", "falls", "finished"]
    assert set(fig7.method) == {"observe", "practice_table", "practice_lwpr"}
    # every method on the paper's learner, `variant_methods` on each variant of the Guide's
    # learning
    assert fig7.groupby(["variant", "method"]).size().to_dict() == {
        ("paper", m): 2 for m in ("observe", "practice_table", "practice_lwpr")} | {
        (v, m): 2 for v in ("dagger", "dart", "servo", "servo_dagger")
        for m in ("observe", "practice_table")}
    assert (fig7.time_s > 0).all()
    log = pd.read_csv(out / "practice.csv")
    assert list(log.columns) == ["n_games", "variant", "method", "trial", "game", "time_s",
                                 "falls"]
    table = log[log.method == "practice_table"]
    assert sorted(table[table.variant == "paper"].game) == [1, 2]
    assert sorted(table[table.variant == "servo"].game) == [1, 2]
    summary = pd.read_csv(out / "variants.csv")
    assert len(summary) == 3 + 4 * 2 and {"fall_free_lo", "time_s_hi"} <= set(summary.columns)
    assert (out / "fig7_variants.png").exists() and (out / "variant_info.csv").exists()
    claims = pd.read_csv(out / "claims.csv")
    assert any(c.startswith("beyond the paper, DAgger:") for c in claims.claim)
    # the paper's learner's rows are a run's without variants (its units do not read them)
    from experiments.config import load_config
    from experiments.engine import seed_sequence
    from experiments.maze.config import PracticeConfig
    from experiments.maze.practice import fig7_key, run_fig7
    from experiments.paths import resolve_path

    cfg, _ = load_config(resolve_path("configs/maze/practice.yaml"), PracticeConfig,
                         scale="smoke", overrides=[f"demos_dir={demos}", "rules.max_game_s=20",
                                                   "variants=[]"])
    alone = run_fig7({"config": cfg.model_dump(mode="json"), "n_games": 1,
                      "method": "practice_table", "trial": 0},
                     seed_sequence(0, fig7_key(1, "practice_table", 0)))["fig7"]
    paper = fig7[(fig7.variant == "paper") & (fig7.method == "practice_table")]
    pd.testing.assert_frame_equal(alone.reset_index(drop=True), paper.reset_index(drop=True),
                                  check_dtype=False)
    curves = pd.read_csv(out / "curves.csv")
    assert list(curves.columns) == ["method", "trial", "game", "time_s", "falls"]
    assert set(curves.method) == {"primitives", "primitives2"}
    for f in ("fig7.png", "fig6_practice.png", "report.md", "manifest.json"):
        assert (out / f).exists()
    report = (out / "report.md").read_text()
    assert "Paper:" in report and "| 1 | practice_table |" in report
    assert "## Variants of the Guide's learning, then practice" in report


def test_grid_parsing() -> None:
    assert parse_grid(["a.b=1,2.5", "c=[1,2],x"]) == [{"a.b": [1, 2.5], "c": [[1, 2], "x"]}]
    for bad in (["a.b"], ["=1,2"], ["a=1", "a=2"], ["a=1,,2"]):
        with pytest.raises(ConfigError):
            parse_grid(bad)
    assert parse_shard("2/3") == (2, 3)
    for bad in ("0/3", "4/3", "x", "1/0"):
        with pytest.raises(ConfigError):
            parse_shard(bad)
    points = grid_points([{"a": [1, 2]}, {"b": [3]}, {"a": [1]}])
    assert points == [{"a": 1}, {"a": 2}, {"b": 3}]  # union, duplicates dropped
    assert grid_points([{"a": [1, 2], "b": [3, 4]}]) == [
        {"a": 1, "b": 3}, {"a": 1, "b": 4}, {"a": 2, "b": 3}, {"a": 2, "b": 4}]


def test_sweep_shards_then_aggregates_without_rerunning(tmp_path: Path, demos: Path) -> None:
    out = tmp_path / "sweep"
    common = ["sweep", "--config", "configs/maze/practice.yaml", "--scale", "smoke",
              "--out", str(out), "--grid", "learn.weights.position=10,1000",
              "--grid", "learn.n_neighbours=1,4", "--set", "methods=[observe]",
              "--set", f"demos_dir={demos}", *FAST]
    for k in ("1/2", "2/2"):
        res = CliRunner().invoke(main, [*common, "--shard", k], catch_exceptions=False)
        assert res.exit_code == 0, res.output
        assert f"shard {k}: 2 units done" in res.output
    assert not (out / "sweep.csv").exists()  # shards only run units
    res = CliRunner().invoke(main, common, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "4 units already done" in res.output  # resumed: nothing recomputed
    df = pd.read_csv(out / "sweep.csv")
    assert {"learn.weights.position", "learn.n_neighbours"} <= set(df.columns)
    assert len(df.groupby(["learn.weights.position", "learn.n_neighbours"])) == 4
    assert (out / "report.md").exists()


@pytest.mark.parametrize("args, key", [
    (["--grid", "learn.weights.bogus=1,2"], "learn.weights.bogus"),
    (["--grid", "learn.weights.position=1,x"], "learn.weights.position"),
    (["--grid", "learn.weights.position"], "KEY=V1,V2"),
    (["--shard", "3/2"], "--shard"),
])
def test_sweep_bad_input_exits_2(tmp_path: Path, args: list[str], key: str) -> None:
    out = tmp_path / "bad"
    res = CliRunner().invoke(main, ["sweep", "--scale", "smoke", "--out", str(out), *args])
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error:") and key in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not out.exists()


def test_practice_is_byte_identical_across_worker_counts(tmp_path: Path, demos: Path) -> None:
    # The compiled practice loop: the agent's conformance tests compile it first, and the
    # spawned workers load it from numba's disk cache (on pymunk, the Python-stepped kernels
    # would be compiled here a second time, beside the conformance tests' copy).
    outs = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        res = CliRunner().invoke(main, [
            "practice", "--scale", "smoke", "--out", str(out), "--workers", workers,
            "--set", f"demos_dir={demos}", "--set", "rules.max_game_s=10",
            "--set", "methods=[observe,practice_table]", "--set", "curves.n_trials=0",
            "--set", "variants=[servo_dagger]"],  # its own seeds, the teacher's labels
            catch_exceptions=False)
        assert res.exit_code == 0, res.output
        outs.append(out)
    for name in ("fig7.csv", "practice.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes()


@pytest.mark.parametrize("text, key", [("experiment: [\n", "line 2"), (None, "not found"),
                                       ("experiment: practice\nbogus: 1\n", "bogus")])
def test_sweep_bad_config_file_exits_2(tmp_path: Path, text: str | None, key: str) -> None:
    cfg = tmp_path / "sweep.yaml"
    if text is not None:
        cfg.write_text(text)
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["sweep", "--config", str(cfg), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error:") and key in res.output and str(cfg) in res.output
    assert len(res.output.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize("command", ["practice", "sweep"])
def test_knn_policies_on_the_compiled_engine_exit_2(tmp_path: Path, command: str) -> None:
    out = tmp_path / "out"
    res = CliRunner().invoke(main, [command, "--scale", "smoke", "--out", str(out),
                                    "--set", "policy.regressor=knn"])
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error:") and "policy.regressor" in res.output
    assert len(res.output.strip().splitlines()) == 1 and not out.exists()


def test_sweep_points_with_the_same_config_share_their_units(tmp_path: Path, demos: Path
                                                              ) -> None:
    # Fig 9's default weights appear in each of its grids: one config, run once.
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("experiment: practice\nbase: configs/maze/practice.yaml\n"
                     "set: {n_observed: [1], methods: [observe]}\n"
                     "grids: [{learn.weights.position: [10.0, 100.0]},\n"
                     "        {learn.weights.velocity: [10.0]}]\nscales: {smoke: {}}\n")
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["sweep", "--config", str(sweep), "--scale", "smoke",
                                    "--out", str(out), "--set", f"demos_dir={demos}", *FAST],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    df = pd.read_csv(out / "sweep.csv")
    pos = df[df["learn.weights.position"] == 100.0].drop(columns=["learn.weights.position",
                                                                  "learn.weights.velocity"])
    vel = df[df["learn.weights.velocity"] == 10.0].drop(columns=["learn.weights.position",
                                                                 "learn.weights.velocity"])
    assert len(pos) > 0
    pd.testing.assert_frame_equal(pos.reset_index(drop=True), vel.reset_index(drop=True))
    per_point = len(df[df["learn.weights.position"] == 10.0])
    assert per_point == len(pos)
    assert "3 points (1 of them the same config as an earlier point" in \
        (out / "report.md").read_text()


def test_sweep_of_the_fig9_config_over_other_keys_skips_fig9(tmp_path: Path, demos: Path) -> None:
    # The Fig 9 config's --grid may sweep anything; without a weight there is no Fig 9 to draw.
    out = tmp_path / "sweep"
    res = CliRunner().invoke(main, ["sweep", "--scale", "smoke", "--out", str(out),
                                    "--grid", "learn.n_neighbours=1,4", "--set", "n_observed=[1]",
                                    "--set", "methods=[observe]", "--set", f"demos_dir={demos}",
                                    *FAST], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    df = pd.read_csv(out / "sweep.csv")
    assert sorted(df["learn.n_neighbours"].unique()) == [1, 4]
    assert not (out / "fig9.csv").exists() and (out / "report.md").exists()
