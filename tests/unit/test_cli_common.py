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
