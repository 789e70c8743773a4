"""``maze demos``: outputs, reproducibility across executors, resume, bad input, help."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from cli.maze import main

REPO = Path(__file__).resolve().parents[2]
SMOKE = ["demos", "--scale", "smoke"]
# the learnability report is off at smoke scale; test_outputs checks it too (the boosting fits
# take ~7 s a run, so only that run asks for it)
LEARNABILITY = ["--set", "learnability_rows=400"]
OUTPUTS = ["games.csv", "games_summary.csv", "games.meta.json", "attempts.csv", "games.png",
           "game.gif", "report.md", "manifest.json"]
DETERMINISTIC = ["games.csv", "games_summary.csv", "attempts.csv", "report.md"]
GAME_COLUMNS = ["game", "t_s", "x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "bx_rad", "by_rad",
                "dbx_rad_s", "dby_rad_s", "contact"]


def invoke(*args: str):
    result = CliRunner().invoke(main, list(args))
    return result


def demos(out: Path, *extra: str) -> None:
    result = invoke(*SMOKE, "--out", str(out), *extra)
    assert result.exit_code == 0, (result.output, result.exception)


def manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())


def same_bytes(a: Path, b: Path, names=("games.csv", "games_summary.csv")) -> None:
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.fixture(scope="module")
def with_learnability(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demos") / "learnability"
    demos(out, "--workers", "1", *LEARNABILITY)
    return out


@pytest.fixture()
def serial(smoke_demos: Path) -> Path:
    """The session's smoke database (conftest): ``maze demos --scale smoke --workers 1``."""
    return smoke_demos


def test_outputs(with_learnability: Path, serial: Path) -> None:
    out = with_learnability
    # the report's fits do not change the games
    same_bytes(serial, out, ["games.csv", "games_summary.csv", "attempts.csv"])
    for name in OUTPUTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    games = pd.read_csv(out / "games.csv")
    assert list(games.columns) == GAME_COLUMNS
    summary = pd.read_csv(out / "games_summary.csv")
    assert list(summary.columns[:3]) == ["game", "time_s", "falls"]
    assert summary.game.tolist() == [0, 1, 2]  # smoke: 3 games
    assert (summary.falls == 0).all()
    assert summary.time_s.between(20.0, 26.0).all()
    assert set(games.game) == {0, 1, 2} and set(games.contact) <= {0, 1}
    attempts = pd.read_csv(out / "attempts.csv")
    assert {"game", "attempt", "time_s", "falls", "accepted"} <= set(attempts.columns)
    assert attempts.groupby("game").accepted.sum().tolist() == [1, 1, 1]
    assert len(attempts) == summary.attempts.sum()
    m = manifest(out)
    assert m["status"] == "complete" and m["executor"]["kind"] == "serial"
    assert [u["status"] for u in m["units"]] == ["done"] * 3
    report = (out / "report.md").read_text()
    assert "games.png" in report and "20-26" in report
    fit = pd.read_csv(out / "learnability.csv").set_index("primitive")
    assert {"guide", "corner", "roll_off_wall"} <= set(fit.index)
    assert np.isfinite(fit.loc["guide", ["r2_linear", "r2_boosting"]]).all()
    assert "## Learnability" in report and len(pd.read_csv(out / "learnability_gains.csv")) == 2
    assert (out / "games.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "game.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_workers_2_byte_identical(serial: Path, tmp_path: Path) -> None:
    demos(tmp_path / "w2", "--workers", "2")
    assert manifest(tmp_path / "w2")["executor"]["kind"] == "processes"
    same_bytes(serial, tmp_path / "w2", DETERMINISTIC)


@pytest.mark.slow  # the executor: test_engine.py (dask: test_engine_processes.py); units: above
def test_dask_scheduler_byte_identical(serial: Path, tmp_path: Path) -> None:
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        demos(tmp_path / "dask", "--scheduler", cluster.scheduler_address)
    m = manifest(tmp_path / "dask")
    assert m["executor"]["kind"] == "distributed" and m["executor"]["workers"] == 2
    same_bytes(serial, tmp_path / "dask", DETERMINISTIC)


def test_resume_and_force(serial: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    shutil.copytree(serial, out)
    before = {n: (out / n).read_bytes() for n in DETERMINISTIC}
    demos(out, "--workers", "1")
    m = manifest(out)
    assert [u["status"] for u in m["units"]] == ["resumed"] * 3 and m["status"] == "complete"
    assert {n: (out / n).read_bytes() for n in DETERMINISTIC} == before
    demos(out, "--workers", "1", "--force")
    m = manifest(out)
    assert [u["status"] for u in m["units"]] == ["done"] * 3 and m["force"] is True
    assert {n: (out / n).read_bytes() for n in DETERMINISTIC} == before


@pytest.mark.parametrize("args, expected", [
    (["--set", "nope=1"], "nope"),
    (["--set", "n_games=abc"], "n_games"),
    (["--set", "n_games=0"], "n_games"),
    (["--set", "board=/nonexistent.yaml"], "nonexistent.yaml"),
    (["--set", "accept.max_falls=-1"], "accept.max_falls"),
    (["--set", "teacher.bogus=1"], "teacher.bogus"),
])
def test_bad_input_exits_2_one_line(tmp_path: Path, args: list[str], expected: str) -> None:
    out = tmp_path / "out"
    result = invoke(*SMOKE, "--out", str(out), "--workers", "1", *args)
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], lines
    assert "Traceback" not in result.output
    assert not out.exists()


def test_bad_board_file_contents(tmp_path: Path) -> None:
    bad = tmp_path / "board.yaml"
    bad.write_text("name: x\nstart: [2.0, 21.5]\ngoal: {center: [40.0, 1.0], radius: 1.0}\n")
    out = tmp_path / "out"
    result = invoke(*SMOKE, "--out", str(out), "--workers", "1", "--set", f"board={bad}")
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "board" in lines[0]
    assert not out.exists()


def test_malformed_yaml_config_names_line(tmp_path: Path) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("seed: 0\nn_games: 3\nboard: [unclosed\nmax_attempts: 2\n")
    out = tmp_path / "out"
    result = invoke("demos", "--config", str(cfg), "--out", str(out), "--workers", "1")
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert str(cfg) in lines[0] and "line " in lines[0]
    assert not out.exists()


def test_help() -> None:
    result = invoke("--help")
    assert result.exit_code == 0 and "demos" in result.output
    result = invoke("demos", "--help")
    assert result.exit_code == 0
    for opt in ("--scale", "--set", "--out", "--workers", "--scheduler", "--force", "--seed"):
        assert opt in result.output
    exe = Path(sys.executable).with_name("maze")
    proc = subprocess.run([str(exe), "demos", "--help"], capture_output=True, text=True,
                          cwd=REPO, timeout=60, check=False)
    assert proc.returncode == 0 and "--scale" in proc.stdout


def test_load_or_play_generates_when_missing(serial: Path, tmp_path: Path) -> None:
    """Diagnostics call load_or_play; it plays the database first if it is missing."""
    from experiments.maze.demos import load_or_play

    folder = tmp_path / "maze-demos"
    games, summary = load_or_play(folder, scale="smoke", workers=1)
    assert (folder / "games.csv").exists() and (folder / "manifest.json").exists()
    assert len(summary) == 3 and set(games.game) == {0, 1, 2}
    same_bytes(serial, folder)  # the games `maze demos --scale smoke` plays
    again, _ = load_or_play(folder, scale="smoke", workers=1)  # now read from disk
    assert again.equals(games)


def test_database_record_and_check(serial: Path, tmp_path: Path) -> None:
    """maze demos records each file's rows and sha256; readers refuse a damaged copy."""
    import hashlib

    from experiments.maze.data import DatabaseError, check_database

    meta = json.loads((serial / "games.meta.json").read_text())
    data = (serial / "games.csv").read_bytes()
    assert meta["files"]["games.csv"]["sha256"] == hashlib.sha256(data).hexdigest()
    assert meta["files"]["games.csv"]["rows"] == len(pd.read_csv(serial / "games.csv"))
    games, summary = check_database(serial)
    assert list(games.columns) == GAME_COLUMNS and len(summary) == 3
    cut = tmp_path / "cut"
    shutil.copytree(serial, cut)
    (cut / "games.csv").write_bytes(data[: len(data) // 2])  # the "cut in half"
    with pytest.raises(DatabaseError, match="games.csv: .* rows, but games.meta.json records"):
        check_database(cut)


def test_acceptance_window_scales_with_the_board(tmp_path: Path) -> None:
    """The labyrinth keeps the paper's 20-26 s; a smaller board gets a window around the
    teacher's own median time there, so its games qualify (an absolute 20-26 s took none)."""
    from experiments.config import load_config
    from experiments.maze.config import DemosConfig
    from experiments.maze.data import load_board
    from experiments.maze.demos import acceptance_window

    cfg_path = REPO / "configs/maze/demos.yaml"
    cfg, _ = load_config(cfg_path, DemosConfig, scale="smoke")
    lo, hi, source = acceptance_window(cfg, load_board(cfg.board, cfg_path), cfg_path)
    assert (lo, hi) == (20.0, 26.0) and "teacher_window_s" in source
    out = tmp_path / "easy"
    demos(out, "--workers", "1", "--set", "board=configs/mazes/easy.yaml",
          "--set", "accept.pilot_games=3")
    summary = pd.read_csv(out / "games_summary.csv")
    assert len(summary) == 3 and summary.time_s.max() < 20  # shorter than the labyrinth's
    assert "pilot games" in (out / "report.md").read_text()


def test_each_unit_plays_on_fresh_physics() -> None:
    """A demos unit must not inherit the physics of the game its process played before (a
    reused pymunk scene made games depend on which worker played what first): every call
    builds new physics, and only the board's distance field is shared."""
    from experiments.maze.demos import _games
    from experiments.paths import resolve_path
    from sim.maze.game import RuleParams
    from sim.maze.physics import PhysicsParams

    args = (str(resolve_path("configs/mazes/labyrinth.yaml")),
            PhysicsParams().model_dump_json(), RuleParams().model_dump_json())
    a, b = _games(*args), _games(*args)
    assert a.physics is not b.physics and a.physics.space is not b.physics.space
    assert a.field is b.field
