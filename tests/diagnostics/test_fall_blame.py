"""diagnostics fall-blame starts, and its recording does not change the practice it watches."""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
from click.testing import CliRunner

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # diagnostics/ is not an installed package: run from the repo
    sys.path.insert(0, str(REPO))

from diagnostics.commands import main  # noqa: E402


def test_fall_blame_starts_and_records_without_changing_practice(smoke_demos: Path,
                                                                 tmp_path: Path) -> None:
    from diagnostics.fall_blame import blame_falls
    from experiments.config import load_config
    from experiments.maze.config import PracticeConfig
    from experiments.paths import resolve_path

    fast = [f"demos_dir={smoke_demos}", "policy.regressor=knn", "rules.max_game_s=20"]
    out = tmp_path / "blame"
    args = ["fall-blame", "--scale", "smoke", "--games", "2", "--observed", "1",
            *(a for kv in fast for a in ("--set", kv)), "--out", str(out)]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "falls" in res.output
    falls, log = pd.read_csv(out / "falls.csv"), pd.read_csv(out / "games.csv")
    # The same practice played without looking: recording changes nothing.
    cfg, _ = load_config(resolve_path("configs/maze/practice.yaml"), PracticeConfig,
                         scale="smoke", overrides=[*fast, "physics.engine=pymunk"])
    _, plain = blame_falls(cfg, 1, 0, "table", 2, record=False)
    pd.testing.assert_frame_equal(log, plain, check_dtype=False)
    # A fall while no primitive is pending (e.g. just after a corner) teaches nothing.
    assert 0 < len(falls) <= log.falls.sum()
    assert (falls.min_q <= falls.value + 1e-9).all() and (falls.max_weight <= 1 + 1e-12).all()
    assert (falls.warned == (falls.min_q < 0)).all()
