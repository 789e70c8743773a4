"""The engine through a CLI: one-line errors, exit statuses, logs, finished results kept."""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner, Result
from engine_toy import toy_cli

from cli.lagr import main as lagr_main
from cli.maze import main as maze_main


def run(tmp_path: Path, *args: str, config: str = "n_units: 4\n") -> Result:
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(config)
    return CliRunner().invoke(toy_cli, ["run", "--config", str(cfg), *args])


def error_lines(result: Result) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("error:")]


def assert_one_error_line(result: Result, status: int, *expected: str) -> str:
    assert result.exit_code == status, (result.output, result.stderr, result.exception)
    assert "Traceback" not in result.stderr
    lines = error_lines(result)
    assert len(lines) == 1, result.stderr
    assert result.stderr.rstrip("\n").splitlines()[-1] == lines[0]  # the last thing said
    for text in expected:
        assert text in lines[0], lines[0]
    return lines[0]


def manifest(out: Path, name: str = "manifest.json") -> dict:
    return json.loads((out / name).read_text())


# ---------------------------------------------------------------------------- failed units


def test_failed_unit_one_line_exit_1_traceback_in_log(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = run(tmp_path, "--out", str(out), "--workers", "1", config="fail: [2]\n")
    line = assert_one_error_line(result, 1, "1 of 4 units failed", "game-0002",
                                 "ValueError: boom in unit 2", str(out / "error.log"))
    assert line.startswith("error: ")
    log = (out / "error.log").read_text()
    assert "Traceback" in log and "UnitFailed" in log
    assert "--- unit game-0002 ---" in log and "raise ValueError" in log
    m = manifest(out)  # a fresh folder: this run owns the manifest and says it failed
    assert m["status"] == "failed" and m["counts"] == {"done": 3, "failed": 1}

    debug = run(tmp_path, "--out", str(out), "--workers", "1", "--debug", config="fail: [2]\n")
    assert debug.exit_code == 1 and "raise ValueError" in debug.stderr
    assert error_lines(debug) and "Traceback" in debug.stderr


def test_failed_rerun_leaves_a_finished_result_untouched(tmp_path: Path) -> None:
    out = tmp_path / "out"
    good = run(tmp_path, "--out", str(out), "--workers", "1")
    assert good.exit_code == 0, good.stderr
    before = {p.name: p.read_bytes() for p in (out / "manifest.json", out / "summary.csv")}
    assert manifest(out)["status"] == "complete"

    # Another config into a finished folder needs --force (else refused before anything runs).
    bad = run(tmp_path, "--out", str(out), "--workers", "1", "--force",
              config="n_units: 4\nfail: [1]\n")
    assert_one_error_line(bad, 1, "game-0001", "run.json")
    assert {p.name: p.read_bytes() for p in (out / "manifest.json", out / "summary.csv")} \
        == before
    failed = manifest(out, "run.json")
    assert failed["status"] == "failed" and failed["pid"] > 0
    assert (out / "error.log").exists()

    again = run(tmp_path, "--out", str(out), "--workers", "1")
    assert again.exit_code == 0, again.stderr
    assert manifest(out)["status"] == "complete"
    assert not (out / "run.json").exists() and not (out / "error.log").exists()


def test_runtime_error_after_the_units(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = run(tmp_path, "--out", str(out), "--workers", "1", config="crash: true\n")
    assert_one_error_line(result, 1, "ZeroDivisionError: division by zero", "error.log")
    assert "ZeroDivisionError" in (out / "error.log").read_text()
    m = manifest(out)
    # The units finished, the command did not: the session records the failure.
    assert m["status"] == "failed" and m["phase"] == "outputs"
    assert "ZeroDivisionError" in m["error"]


def test_complete_only_when_the_command_finished(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run(tmp_path, "--out", str(out), "--workers", "1").exit_code == 0
    m = manifest(out)
    assert m["status"] == "complete" and m["phase"] == "done" and m["ended"]


# ---------------------------------------------------------------------------- scheduler


def test_malformed_scheduler_exit_2_nothing_created(tmp_path: Path) -> None:
    out = tmp_path / "out"
    for address in ("notanaddress", "tcp://host", "tcp://127.0.0.1:99999", "bogus://x:1"):
        result = run(tmp_path, "--out", str(out), "--scheduler", address)
        assert_one_error_line(result, 2, "--scheduler", address)
        assert not out.exists()


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_nothing_listening_fails_quickly_nothing_created(tmp_path: Path) -> None:
    out = tmp_path / "out"
    start = time.monotonic()
    result = run(tmp_path, "--out", str(out), "--scheduler", f"tcp://127.0.0.1:{_free_port()}",
                 "--connect-timeout", "0.5")
    assert_one_error_line(result, 1, "cannot reach the dask scheduler", "0.5 s")
    assert time.monotonic() - start < 20  # not distributed's 30 s default
    assert not out.exists()


def test_scheduler_without_workers_times_out(tmp_path: Path) -> None:
    from distributed import LocalCluster

    out = tmp_path / "out"
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        result = run(tmp_path, "--out", str(out), "--scheduler", cluster.scheduler_address,
                     "--worker-wait", "0.5")
    assert_one_error_line(result, 1, "has had no workers for 0.5 s", "--worker-wait")
    assert not out.exists()


# ---------------------------------------------------------------------------- --out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /proc")
def test_unwritable_out_exit_2_one_line(tmp_path: Path) -> None:
    result = run(tmp_path, "--out", "/proc/x", "--workers", "1")
    assert_one_error_line(result, 2, "--out /proc/x: cannot create it")
    assert not Path("/proc/x").exists()


def test_out_is_a_file_exit_2_one_line(tmp_path: Path) -> None:
    target = tmp_path / "file"
    target.write_text("keep\n")
    result = run(tmp_path, "--out", str(target), "--workers", "1")
    assert_one_error_line(result, 2, "--out")
    assert target.read_text() == "keep\n"


# ---------------------------------------------------------------------------- usage errors


@pytest.mark.parametrize("main, args, expected", [
    (maze_main, ["demos", "--bogus"], "--bogus"),
    (maze_main, ["nosuch"], "nosuch"),
    (maze_main, ["demos", "--workers", "0"], "--workers"),
    (maze_main, ["demos", "--scale", "huge"], "--scale"),
    (maze_main, ["demos", "--connect-timeout", "-1"], "--connect-timeout"),
    (maze_main, ["sweep", "--grid"], "--grid"),
    (lagr_main, ["inspect"], "MODEL"),
    (lagr_main, ["train", "--worker-restarts", "x"], "--worker-restarts"),
    (lagr_main, ["--nope"], "--nope"),
])
def test_usage_error_is_one_line_exit_2(main, args: list[str], expected: str) -> None:
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2, (result.output, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], lines
    assert "--help" in lines[0]  # where to look next


def test_bare_group_still_shows_help() -> None:
    result = CliRunner().invoke(maze_main, [])
    assert "demos" in result.output and "Usage" in result.output


# ---------------------------------------------------------------------------- sessions


def test_session_finalizes_only_its_own_folder(tmp_path: Path) -> None:
    from engine_toy import toy_unit

    from experiments.engine import Unit, run_session, run_units
    from experiments.engine.session import holds

    units = [Unit(("game", i), {"i": i}) for i in range(2)]
    own, other = tmp_path / "own", tmp_path / "database"
    with pytest.raises(ZeroDivisionError), run_session(own):
        run_units(units, toy_unit, other, seed=1, config_hash="h", workers=1)
        run_units(units, toy_unit, own, seed=1, config_hash="h", workers=1)
        assert holds(own) and holds(other)  # both stay locked until the command ends
        assert manifest(other)["status"] == "complete"  # a finished sub-run is finished
        assert manifest(own)["status"] == "running" and manifest(own)["phase"] == "outputs"
        print(1 / 0)
    assert not holds(own) and not holds(other)
    assert manifest(other)["status"] == "complete"
    assert manifest(own)["status"] == "failed" and "ZeroDivisionError" in manifest(own)["error"]


def test_inspect_unexpected_error_is_one_line_exit_1(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    import experiments.lagr.model as model

    def broken(path: str):
        raise ZeroDivisionError("a check the loader missed")

    monkeypatch.setattr(model, "load_model", broken)
    target = tmp_path / "m.npz"
    target.write_bytes(b"")
    result = CliRunner().invoke(lagr_main, ["inspect", str(target)])
    assert_one_error_line(result, 1, str(target), "ZeroDivisionError: a check the loader missed",
                          "--debug")
    debug = CliRunner().invoke(lagr_main, ["inspect", str(target), "--debug"])
    assert debug.exit_code == 1 and "Traceback" in debug.stderr and error_lines(debug)
