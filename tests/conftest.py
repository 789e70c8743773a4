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

