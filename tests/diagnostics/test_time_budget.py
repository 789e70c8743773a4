"""diagnostics time-budget: the split of a game's time is arithmetic on its trace, checked by
hand here, and the learner's traced test games are ``maze practice``'s own (same seeds, the
trace changes nothing)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # diagnostics/ is not an installed package: run from the repo
    sys.path.insert(0, str(REPO))

from diagnostics.commands import main  # noqa: E402
from diagnostics.time_budget import game_budget  # noqa: E402
from learn.maze.execution import PRIMITIVES  # noqa: E402


def test_game_budget_by_hand() -> None:
    dt = 0.5
    guide, corner = 4, 1
    kinds = np.array([guide, guide, corner, guide])
    # x positions 0, 1, 3.5 (a 2.5 cm jump: a penalty's move), 4; speeds 2, 1, 0, 3 cm/s
    states = np.array([[0, 0, 2, 0, 0.03, 0.04], [1, 0, 0, 1, 0.0, 0.0],
                       [3.5, 0, 0, 0, 0, 0], [4, 0, 0, 3, 0.0, 0.01]], dtype=float)
    row = game_budget(kinds, states, dt)
    assert row["played_s"] == pytest.approx(2.0)
    assert row["slow_s"] == pytest.approx(1.0)  # speeds 1 and 0 are below 1.5 cm/s
    assert row["path_cm"] == pytest.approx(1.5)  # the jump is not rolling
    assert row["guide_speed_cm_s"] == pytest.approx(2.0)  # (2 + 1 + 3) / 3
    assert row["guide_tilt_rad"] == pytest.approx((0.05 + 0.0 + 0.01) / 3)
    assert row["guide_s"] == pytest.approx(1.5) and row["corner_s"] == pytest.approx(0.5)
    assert row["roll_off_wall_s"] == 0.0


def test_time_budget_replays_practice_test_games(smoke_demos: Path, tmp_path: Path) -> None:
    from experiments.config import load_config
    from experiments.maze.config import PracticeConfig
    from experiments.maze.practice import run_fig7
    from experiments.paths import resolve_path

    sets = [f"demos_dir={smoke_demos}", "n_test_games=2"]
    out = tmp_path / "budget"
    args = ["time-budget", "--scale", "smoke", "--observed", "1", "--trials", "1",
            "--variant", "paper", "--method", "observe",
            *(a for kv in sets for a in ("--set", kv)), "--out", str(out)]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "Guide speed" in res.output
    df = pd.read_csv(out / "budget.csv")
    teacher, learner = df[df.source == "teacher"], df[df.source == "paper/observe"]
    assert len(teacher) == 3 and len(learner) == 2
    prim = [f"{name}_s" for name in PRIMITIVES]
    assert (df[prim].sum(axis=1) <= df.played_s + 1e-9).all()
    assert (learner.played_s <= learner.time_s + 1e-9).all()  # penalties come on top
    # maze practice's own unit for (n = 1, observe, trial 0) plays the same test games
    cfg, resolved = load_config(resolve_path("configs/maze/practice.yaml"), PracticeConfig,
                                scale="smoke", overrides=sets)
    from experiments.engine.seeds import seed_sequence
    from experiments.maze.practice import fig7_key

    unit = run_fig7({"config": resolved, "n_games": 1, "method": "observe", "trial": 0},
                    seed_sequence(cfg.seed, fig7_key(1, "observe", 0)))["fig7"]
    np.testing.assert_allclose(learner.time_s.to_numpy(), unit.time_s.to_numpy(), rtol=1e-9)
    np.testing.assert_array_equal(learner.falls.to_numpy(), unit.falls.to_numpy())


def test_time_budget_bad_input() -> None:
    res = CliRunner().invoke(main, ["time-budget", "--scale", "smoke", "--set",
                                    "n_test_games=0"])
    assert res.exit_code == 2
    assert "n_test_games" in res.output and "Traceback" not in res.output
