"""Every diagnostic starts: each runs at a small size through ``python -m diagnostics``'s click
group (in-process; fall-blame in test_fall_blame.py, beside the maze tests that share its
teacher database), and bad input is one line with exit status 2."""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # diagnostics/ is not an installed package: run from the repo
    sys.path.insert(0, str(REPO))

from diagnostics.commands import main  # noqa: E402


def _run(args: list[str]):
    return CliRunner().invoke(main, args, catch_exceptions=False)


def test_every_diagnostic_is_a_command() -> None:
    res = _run(["--help"])
    assert res.exit_code == 0
    assert {"lagr-loops", "lagr-protocol", "fall-blame"} <= set(main.commands)


def test_lagr_loops_starts() -> None:
    res = _run(["lagr-loops", "--scale", "smoke"])
    assert res.exit_code == 0, res.output
    assert "the first second after a shift" in res.output and "per run" in res.output


def test_lagr_protocol_starts(tmp_path: Path) -> None:
    out = tmp_path / "rows.csv"
    res = _run(["lagr-protocol", "--behaviour", "path", "--seeds", "1", "--courses", "1",
                "--scale", "smoke", "--learner", "boost", "--out", str(out)])
    assert res.exit_code == 0, res.output
    rows = pd.read_csv(out)
    assert list(rows.seed) == [1] and rows.learned_runs.iloc[0] >= 1
    assert out.with_suffix(".runs.csv").exists()


@pytest.mark.parametrize("args, key", [
    (["lagr-loops", "--scale", "smoke", "--set", "bogus=1"], "bogus"),
    (["lagr-loops", "--scale", "smoke", "--variant", "nope"], "--variant"),
    (["lagr-protocol", "--behaviour", "path", "--seeds", "x"], "--seeds"),
    (["fall-blame", "--set", "learn.bogus=1", "--out", "/nonexistent/never-written"],
     "learn.bogus"),
])
def test_bad_input_is_one_line_exit_2(args: list[str], key: str) -> None:
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    err = res.output.strip()
    assert err.startswith("error:") and key in err and len(err.splitlines()) == 1
    assert not Path("/nonexistent/never-written").exists()
