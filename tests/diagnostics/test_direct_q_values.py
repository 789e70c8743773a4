"""diagnostics direct-q-values starts, and its measuring does not change the games it watches."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # diagnostics/ is not an installed package: run from the repo
    sys.path.insert(0, str(REPO))

from diagnostics.commands import main  # noqa: E402


def test_direct_q_values_starts_and_measures_the_trials_own_games(tmp_path: Path) -> None:
    from experiments.maze.config import DirectQConfig
    from experiments.maze.direct_q import play_trials_compiled

    args = ["direct-q-values", "--games", "2", "--trials", "1", "--seed", "3",
            "--eval-every", "1", "--eval-games", "1", "--set", "rules.max_game_s=20",
            "--set", "fall=bootstrap", "--out", str(tmp_path)]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "greedy policy" in res.output and "fall: bootstrap" in res.output
    games = pd.read_csv(tmp_path / "games.csv")
    greedy = pd.read_csv(tmp_path / "greedy.csv")
    assert len(games) == 2 and list(greedy.after_games) == [1, 2]
    cfg = DirectQConfig(seed=3, n_trials=1, n_games=2, variants=["direct"], fall="bootstrap",
                        rules={"max_game_s": 20.0})
    ref = play_trials_compiled(cfg, "direct", [0]).games
    np.testing.assert_array_equal(games.time_s, ref.time_s)  # greedy games in between too
    np.testing.assert_array_equal(games.falls, ref.falls)
    assert games.falls.sum() > 0 and (games.p_greedy > 1 / 9).all()
    assert games.v_mean.between(-1500, 0).all() and (games.novel_frac > 0).all()


def test_direct_q_values_bad_input_is_one_line_exit_2(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["direct-q-values", "--set", "fall=sometimes",
                                    "--out", str(tmp_path / "never")])
    assert res.exit_code == 2 and res.output.startswith("error:") and "fall" in res.output
    assert len(res.output.strip().splitlines()) == 1 and not (tmp_path / "never").exists()
