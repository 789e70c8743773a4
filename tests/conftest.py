"""Shared test setup: helper modules in tests/ importable (also in spawned workers), and the
expensive artefacts that several test files read, built once per session.

The session fixtures return folders that many tests read: a test that changes files copies the
folder first (``shutil.copytree``).
"""

import sys
from pathlib import Path

import pytest

TESTS_DIR = Path(__file__).resolve().parent
REPO = TESTS_DIR.parent
if str(TESTS_DIR) not in sys.path:
    # Spawned worker processes inherit sys.path, so they can import engine_toy too.
    sys.path.insert(0, str(TESTS_DIR))


def _invoke(main, args: list[str]) -> None:
    from click.testing import CliRunner

    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, (result.output, result.exception)


@pytest.fixture(scope="session")
def smoke_demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``maze demos --scale smoke --workers 1``: the 3-game teacher database (no learnability
    report), so tests need not play all 50. Read-only."""
    from cli.maze import main

    out = tmp_path_factory.mktemp("smoke-demos") / "demos"
    _invoke(main, ["demos", "--scale", "smoke", "--out", str(out), "--workers", "1"])
    return out


@pytest.fixture(scope="session")
def lagr_models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``lagr train --scale smoke --workers 1``: all five behaviours, their models, Table I.
    Read-only."""
    from cli.lagr import main

    out = tmp_path_factory.mktemp("lagr-train") / "train"
    _invoke(main, ["train", "--scale", "smoke", "--out", str(out), "--workers", "1"])
    return out


# --------------------------------------------------------------------------- xdist grouping
# `pytest -n 2 --dist loadgroup` sends each group to one worker: a file's tests stay together
# (module fixtures are built once), and so do files that share a session fixture. The agent's
# conformance tests compile the compiled practice loop (play._run, ~60 CPU-s cold) and go
# first; the maze files that run that loop too come after enough other work that the other
# worker finds it in numba's disk cache instead of compiling it a second time beside the first.
GROUPS = {
    "test_maze_demos_cli": "maze",  # smoke_demos
    "test_maze_practice": "maze",  # smoke_demos, the compiled practice loop
    "test_observe": "maze",  # smoke_demos, the compiled practice loop
    "test_fall_blame": "maze",  # smoke_demos, the compiled practice loop
    "test_time_budget": "maze",  # smoke_demos, the compiled practice loop
    "test_lagr_cli": "lagr",  # lagr_models
    "test_lagr_eval": "lagr",  # lagr_models
}
FIRST = ["test_agent", "lagr", "test_compiled", "test_lwpr", "test_maze_teacher", "maze"]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    def group(item: pytest.Item) -> str:
        stem = item.path.stem
        return GROUPS.get(stem, stem)

    for item in items:
        item.add_marker(pytest.mark.xdist_group(group(item)))
    rank = {g: k for k, g in enumerate(FIRST)}
    items.sort(key=lambda item: rank.get(group(item), len(FIRST)))  # stable: files keep order
