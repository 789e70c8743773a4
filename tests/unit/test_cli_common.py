"""cli.common: shared options, RunOptions, exit status 2 with a one-line error."""

from __future__ import annotations

import json
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from pydantic import Field

from cli.common import RunOptions, experiment_command, experiment_options, fail
from experiments.config import StrictModel
from experiments.engine import Unit, run_units
from experiments.paths import REPO_ROOT


class Cfg(StrictModel):
    seed: int = 0
    n: int = Field(gt=0)


def build(tmp_path: Path) -> tuple[click.Group, list[RunOptions]]:
    seen: list[RunOptions] = []

    @click.group()
    def main() -> None:
        pass

    @experiment_command(main, "toy", "configs/toy.yaml", help="A toy experiment.")
    @click.option("--shout", is_flag=True)
    def toy(opts: RunOptions, shout: bool) -> None:
        seen.append(opts)
        cfg, resolved = opts.load(Cfg)
        if cfg.n == 13:
            fail("unlucky n")
        from engine_toy import toy_unit

        run_units([Unit(("u", 0), {"n": cfg.n})], toy_unit, opts.out, seed=cfg.seed,
                  config_hash="h", manifest_extra=opts.manifest_extra(resolved),
                  **{**opts.engine_kwargs(), "workers": 1})
        click.echo(f"n={cfg.n} seed={cfg.seed} shout={shout}")

    return main, seen


@pytest.fixture()
def runner(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> CliRunner:
    monkeypatch.chdir(tmp_path)
    return CliRunner()


def test_good_run_and_options(tmp_path: Path, runner: CliRunner) -> None:
    main, seen = build(tmp_path)
    (tmp_path / "cfg.yaml").write_text("seed: 1\nn: 3\nscales:\n  smoke:\n    n: 2\n")
    result = runner.invoke(main, ["toy", "--config", "cfg.yaml", "--scale", "smoke",
                                  "--set", "n=5", "--seed", "9", "--shout", "--workers", "2"])
    assert result.exit_code == 0, result.output + result.stderr
    assert "n=5 seed=9 shout=True" in result.stdout
    opts = seen[0]
    assert opts.out == Path("results/toy/") and opts.workers == 2 and opts.scheduler is None
    assert opts.all_overrides == ("n=5", "seed=9") and opts.scale == "smoke"
    assert (tmp_path / "results" / "toy" / "manifest.json").exists()


@pytest.mark.parametrize("args, expected", [
    (["--config", "missing.yaml"], "error: missing.yaml: file not found"),
    (["--config", "bad.yaml"], "error: bad.yaml: line 2:"),
    (["--config", "cfg.yaml", "--set", "m=1"], "error: --set m: unknown key"),
    (["--config", "cfg.yaml", "--set", "n=0"], "error: --set n: Input should be greater"),
    (["--config", "cfg.yaml", "--set", "n"], "error: --set n: expected KEY=VALUE"),
    (["--config", "cfg.yaml", "--set", "n=13"], "error: unlucky n"),
])
def test_bad_input_exits_2_with_one_line(tmp_path: Path, runner: CliRunner, args: list[str],
                                         expected: str) -> None:
    main, _ = build(tmp_path)
    (tmp_path / "cfg.yaml").write_text("n: 3\n")
    (tmp_path / "bad.yaml").write_text("n: 3\nm: x: y\n")
    out = tmp_path / "out"
    result = runner.invoke(main, ["toy", *args, "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith(expected), result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert not out.exists()


def test_usage_errors_exit_2(tmp_path: Path, runner: CliRunner) -> None:
    main, _ = build(tmp_path)  # a plain click.Group: experiment_command still gives one line
    for args in (["--workers", "0"], ["--scale", "huge"], ["--seed", "x"], ["--scheduler", "x"],
                 ["--worker-wait", "0"]):
        result = runner.invoke(main, ["toy", *args])
        assert result.exit_code == 2
        lines = result.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and args[0] in lines[0], lines
        assert lines[0].endswith("(see: main toy --help)")


def test_engine_kwargs_carry_the_executor_options(tmp_path: Path, runner: CliRunner) -> None:
    main, seen = build(tmp_path)
    (tmp_path / "cfg.yaml").write_text("n: 3\n")
    result = runner.invoke(main, ["toy", "--config", "cfg.yaml", "--connect-timeout", "2.5",
                                  "--worker-wait", "7", "--worker-restarts", "0", "--debug"])
    assert result.exit_code == 0, result.stderr
    assert seen[0].engine_kwargs() == {"workers": None, "scheduler": None, "force": False,
                                       "connect_timeout_s": 2.5, "worker_wait_s": 7.0,
                                       "worker_restarts": 0}
    assert seen[0].debug


def test_default_config_falls_back_to_repo_root(tmp_path: Path, runner: CliRunner) -> None:
    seen: list[RunOptions] = []

    @click.command()
    @experiment_options("pyproject.toml")
    def cmd(opts: RunOptions) -> None:
        seen.append(opts)

    assert runner.invoke(cmd, []).exit_code == 0
    assert seen[0].config == REPO_ROOT / "pyproject.toml"
    assert seen[0].out == Path("results/cmd/")
    (tmp_path / "pyproject.toml").write_text("")
    assert runner.invoke(cmd, ["--out", "x"]).exit_code == 0
    assert seen[1].config == Path("pyproject.toml") and seen[1].out == Path("x")


def test_ctx_exit_0_is_a_complete_run(tmp_path: Path, runner: CliRunner) -> None:
    from engine_toy import toy_unit

    @click.command()
    @experiment_options("pyproject.toml")
    def cmd(opts: RunOptions) -> None:
        run_units([Unit(("u", 0), {})], toy_unit, opts.out, seed=0, config_hash="h", workers=1)
        click.get_current_context().exit(0)

    result = runner.invoke(cmd, ["--out", "out"])
    assert result.exit_code == 0, result.stderr
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["status"] == "complete"


@pytest.mark.parametrize("out, expected", [
    ("", "is the current folder"),
    (".", "is the current folder"),
    ("{repo}", "is the repository itself"),
    ("{repo}/configs", "is inside configs/"),
    ("{repo}/configs/mazes/new", "is inside configs/"),
    ("inputs", "is the folder of --config"),
])
def test_out_that_is_no_place_for_results(tmp_path: Path, runner: CliRunner, out: str,
                                          expected: str) -> None:
    main, _ = build(tmp_path)
    (tmp_path / "inputs").mkdir()
    (tmp_path / "inputs" / "cfg.yaml").write_text("n: 3\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    result = runner.invoke(main, ["toy", "--config", "inputs/cfg.yaml",
                                  "--out", out.replace("{repo}", str(REPO_ROOT))])
    assert result.exit_code == 2, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --out ") and expected in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert not (REPO_ROOT / "configs" / "mazes" / "new").exists()


def test_another_seed_into_an_out_needs_force(tmp_path: Path, runner: CliRunner) -> None:
    main, _ = build(tmp_path)
    (tmp_path / "cfg.yaml").write_text("n: 3\n")
    args = ["toy", "--config", "cfg.yaml", "--out", "out"]
    assert runner.invoke(main, [*args, "--seed", "1"]).exit_code == 0
    before = {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir() if p.is_file()}
    refused = runner.invoke(main, [*args, "--seed", "2"])
    assert refused.exit_code == 2
    assert refused.stderr.strip() == ("error: --out out: holds results made with seed 1 (this "
                                      "run: 2); rerun with --force to replace them, or use "
                                      "another --out")
    assert {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir() if p.is_file()} == before
    assert runner.invoke(main, [*args, "--seed", "2", "--force"]).exit_code == 0
    assert runner.invoke(main, [*args, "--seed", "2"]).exit_code == 0  # its own results now


@pytest.mark.parametrize("args", [["--connect-timeout", "nan"], ["--connect-timeout", "inf"],
                                  ["--worker-wait", "nan"], ["--worker-wait", "1e9"],
                                  ["--scheduler", "inproc://10.1.2.3/4/5"],
                                  ["--workers", "100000"]])
def test_executor_options_bounded(tmp_path: Path, runner: CliRunner, args: list[str]) -> None:
    main, _ = build(tmp_path)
    result = runner.invoke(main, ["toy", *args, "--out", "out"])
    assert result.exit_code == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and args[0] in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_grid_conflicts() -> None:
    from cli.common import CliError, refuse_grid_conflicts
    from experiments.config import Override

    grids = [{"learn.weights.position": [1, 10]}, {"learn.n_neighbours": [1, 4]}]
    refuse_grid_conflicts(["n_trials=3", "learn.weights.velocity=2"], grids, from_grid=True)
    for over, expected in [
        ("learn.n_neighbours=3", "--set learn.n_neighbours: also swept by --grid"),
        ("learn.weights={position: 3}", "--set learn.weights: also swept by --grid "
                                        "learn.weights.position"),
        ("learn.weights.position.x=1", "--set learn.weights.position.x: also swept"),
        (Override("seed=1", "--seed"), None),
    ]:
        if expected is None:
            refuse_grid_conflicts([over], grids, from_grid=True)
            continue
        with pytest.raises(CliError, match=expected.replace(".", r"\.")):
            refuse_grid_conflicts([over], grids, from_grid=True)
    with pytest.raises(CliError, match="--seed: also swept by the sweep config's grids"):
        refuse_grid_conflicts([Override("seed=1", "--seed")], [{"seed": [1, 2]}],
                              from_grid=False)
    with pytest.raises(CliError, match="--grid learn.n_neighbours: 4 given twice"):
        refuse_grid_conflicts([], [{"learn.n_neighbours": [1, 4, 4]}], from_grid=True)


def test_config_show_and_keys() -> None:
    import yaml

    from cli.lagr import main as lagr_main
    from cli.maze import main as maze_main

    runner = CliRunner()
    shown = runner.invoke(maze_main, ["config", "show", "observe", "--scale", "smoke",
                                      "--set", "n_trials=3", "--seed", "7"], prog_name="maze")
    assert shown.exit_code == 0, shown.output
    header, _, body = shown.stdout.partition("\n")
    assert header == "# maze observe: configs/maze/observe.yaml, scale smoke"
    resolved = yaml.safe_load(body)
    assert resolved["n_trials"] == 3 and resolved["seed"] == 7
    assert resolved["n_observed"] == [1, 2]  # the smoke preset
    assert resolved["physics"]["substeps"] == 4  # a default filled in
    bad = runner.invoke(maze_main, ["config", "show", "demos", "--set", "physics.substep=3"])
    assert bad.exit_code == 2
    assert bad.stderr.strip() == ("error: --set physics.substep: unknown key (did you mean "
                                  "substeps?)")
    keys = runner.invoke(lagr_main, ["config", "keys", "train", "learner.n_"])
    assert keys.exit_code == 0, keys.output
    lines = keys.stdout.splitlines()
    assert [line.split()[0] for line in lines] == ["learner.n_components", "learner.n_bins",
                                                   "learner.n_neighbors"]
    assert lines[0].split()[1:] == ["int", "default", "6", "(>=", "1,", "<=", "1,000)"]
    every = runner.invoke(maze_main, ["config", "keys", "demos"]).stdout.splitlines()
    assert len(every) > 40 and any(line.startswith("teacher.delay_s ") for line in every)
    none = runner.invoke(maze_main, ["config", "keys", "demos", "nope"])
    assert none.exit_code == 2 and none.stderr.startswith("error: nope: no key")
