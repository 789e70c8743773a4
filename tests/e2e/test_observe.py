"""maze observe end to end at smoke scale (k-NN policies, short game cap to stay fast)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

from cli.maze import main


def test_observe_smoke_writes_fig7_files(smoke_demos: Path, tmp_path: Path) -> None:
    demos = smoke_demos  # the session's 3-game database, so CI need not play all 50
    out = tmp_path / "obs"
    args = ["observe", "--scale", "smoke", "--out", str(out), "--workers", "1",
            "--set", "rules.max_game_s=20", "--set", "n_observed=[1]",
            "--set", f"demos_dir={demos}"]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    df = pd.read_csv(out / "fig7_observe.csv")
    assert list(df.columns) == ["n_games", "trial", "test_game", "time_s", "falls", "finished"]
    assert len(df) == 2 and (df.time_s > 0).all()
    picks = pd.read_csv(out / "picks.csv")
    assert len(picks) == 1 and 0 <= picks.game.iloc[0] < 3
    for f in ("fig7_observe.png", "report.md", "manifest.json", "fig3.png", "segmentation.csv",
              "fig5.png", "fig6_observe.png", "test_paths.csv"):
        assert (out / f).exists()
    seg = pd.read_csv(out / "segmentation.csv").set_index("measure").value
    assert seg["precision"] >= 0.9 and seg["recall"] >= 0.9  # the 3 smoke games
    assert "Segmentation of the teacher games" in (out / "report.md").read_text()
    paths = pd.read_csv(out / "test_paths.csv")
    first = paths[paths.t_s < 1.0].groupby("test_game")[["x_cm", "y_cm"]].mean()
    assert len(first) == 2 and np.abs(first.diff().iloc[1]).max() > 1e-3  # start noise
    fig7 = pd.read_csv(out / "fig7_observe.csv")
    trial0 = fig7[fig7.trial == 0]
    assert paths.fell.sum() == trial0.falls.sum()  # every fall is marked for the picture
    f5 = pd.read_csv(out / "fig5.csv")
    assert list(f5.columns) == ["n_train", "trial", "test", "velocity_error_cm_s"]
    assert set(f5.n_train) == {0, 2} and len(f5) == 6 and f5.velocity_error_cm_s.notna().all()
    tr = pd.read_csv(out / "tracking.csv")
    assert set(tr.n_train) == {0, 10} and len(tr) == 6 and (tr.position_error_cm >= 0).all()
    assert (out / "tracking.png").exists()
    assert "## Guide tracking" in (out / "report.md").read_text()
    fit = pd.read_csv(out / "policy_fit.csv").set_index("primitive")
    assert {"r2_policy", "r2_linear", "r2_boosting"} <= set(fit.columns)
    assert "guide" in fit.index and np.isfinite(fit.loc["guide", "r2_policy"])
    assert "## Policy fit" in (out / "report.md").read_text()


def test_lwpr_policies_are_reproducible(smoke_demos: Path) -> None:
    """LWPR shuffles its data: the shuffle must come from the trial's seed."""
    import numpy as np

    from experiments.maze.config import ObserveConfig
    from experiments.maze.observe import run_unit

    cfg = ObserveConfig(demos_dir=str(smoke_demos), policy={"regressor": "lwpr"},
                        fig5={"n_trials": 1, "n_test": 2, "n_train": [3]})
    params = {"config": cfg.model_dump(mode="json"), "trial": 0}
    a = run_unit(params, np.random.SeedSequence(5))["fig5"]
    b = run_unit(params, np.random.SeedSequence(5))["fig5"]
    pd.testing.assert_frame_equal(a, b)


def test_tracking_section_keeps_its_own_defaults_under_a_preset() -> None:
    """A preset that sets only tracking.n_trials still tracks Guides (not Fig 5's primitive)."""
    from experiments.maze.config import ObserveConfig

    cfg = ObserveConfig.model_validate({"tracking": {"n_trials": 3}})
    assert cfg.tracking.kind == "guide" and cfg.tracking.n_train[-1] == 640
    assert cfg.fig5.kind == "roll_off_wall"
