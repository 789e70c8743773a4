"""maze observe end to end at smoke scale (k-NN policies, short game cap to stay fast)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

from cli.maze import main
from experiments.engine import seed_sequence


def test_observe_smoke_writes_fig7_files(smoke_demos: Path, tmp_path: Path) -> None:
    demos = smoke_demos  # the session's 3-game database, so CI need not play all 50
    out = tmp_path / "obs"
    args = ["observe", "--scale", "smoke", "--out", str(out), "--workers", "1",
            "--set", "rules.max_game_s=20", "--set", "n_observed=[1]",
            "--set", f"demos_dir={demos}"]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    df = pd.read_csv(out / "fig7_observe.csv")
    assert list(df.columns) == ["n_games", "variant", "trial", "test_game", "time_s", "falls",
                                "finished"]
    # the paper's learner and each variant of the config, on the same 2 test games
    assert df.groupby("variant").size().to_dict() == {"paper": 2, "dagger": 2, "dart": 2,
                                                      "servo": 2, "servo_dagger": 2}
    assert (df.time_s > 0).all()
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
    trial0 = fig7[(fig7.trial == 0) & (fig7.variant == "paper")]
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
    report = (out / "report.md").read_text()
    assert "## Variants of the Guide's learning" in report and "fig7_variants.png" in report
    assert (out / "fig7_variants.png").exists()
    summary = pd.read_csv(out / "variants.csv")
    assert list(summary.variant) == ["paper", "dagger", "dart", "servo", "servo_dagger"]
    assert {"falls_lo", "fall_free_hi", "time_s"} <= set(summary.columns)
    info = pd.read_csv(out / "variant_info.csv").set_index(["variant", "measure"]).value
    assert info["dagger", "round1_rows"] > 0 and info["servo", "rows"] > 0
    assert info["servo_dagger", "round1_rows"] > 0
    assert info["dart", "noise_x_rad_s"] > 0  # the paper's Guide errs, so DART's noise is not 0
    claims = pd.read_csv(out / "claims.csv")
    assert {"segmentation finds the primitives",
            "LfO: 3 observed games, fall-free as the hardware's"} <= set(claims.claim)
    assert set(claims.scale) == {"smoke"}
    assert "| claim | paper | ours | verdict |" in report
    # the paper's learner's rows are those of a run without variants (its units ignore them)
    from experiments.config import load_config
    from experiments.maze.config import ObserveConfig
    from experiments.maze.observe import paper_key, run_trial
    from experiments.paths import resolve_path

    cfg, _ = load_config(resolve_path("configs/maze/observe.yaml"), ObserveConfig,
                         scale="smoke", overrides=[a for a in args[7:] if a != "--set"]
                         + ["variants=[]"])
    alone = run_trial({"config": cfg.model_dump(mode="json"), "n_games": 1, "trial": 0},
                      seed_sequence(0, paper_key(1, 0)))["fig7_observe"]
    pd.testing.assert_frame_equal(alone.reset_index(drop=True),
                                  df[df.variant == "paper"].reset_index(drop=True))


def test_dagger_and_dart_need_the_databases_teacher(smoke_demos: Path, tmp_path: Path) -> None:
    """A database without a simulated teacher (no maze demos manifest, e.g. a person's):
    DAgger and DART are refused in one line, exit 2, nothing written; the servo runs."""
    import shutil

    demos = tmp_path / "demos"
    shutil.copytree(smoke_demos, demos)
    (demos / "manifest.json").unlink()
    out = tmp_path / "obs"
    res = CliRunner().invoke(main, ["observe", "--scale", "smoke", "--out", str(out),
                                    "--set", f"demos_dir={demos}", "--set", "n_observed=[1]"])
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error:") and "variants: dagger, dart, servo_dagger" in \
        res.output
    assert len(res.output.strip().splitlines()) == 1 and not out.exists()


def test_dagger_refuses_a_teacher_this_code_does_not_play(smoke_demos: Path,
                                                          tmp_path: Path) -> None:
    """A database whose maze demos config holds a teacher key since removed (an older maze
    demos'): DAgger and DART are refused in one line naming the key, exit 2, nothing written."""
    import json
    import shutil

    demos = tmp_path / "demos"
    shutil.copytree(smoke_demos, demos)
    manifest = json.loads((demos / "manifest.json").read_text())
    manifest["config"]["teacher"]["hand_error"] = "target"
    (demos / "manifest.json").write_text(json.dumps(manifest))
    out = tmp_path / "obs"
    res = CliRunner().invoke(main, ["observe", "--scale", "smoke", "--out", str(out),
                                    "--set", f"demos_dir={demos}", "--set", "n_observed=[1]"])
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error:") and "teacher.hand_error" in res.output
    assert "remake the database" in res.output
    assert len(res.output.strip().splitlines()) == 1 and not out.exists()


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


def test_dart_plays_the_observed_games_again(smoke_demos: Path) -> None:
    """DART's teacher plays the picked database slots again (their generators: the same
    traits, start and route): without noise it plays them exactly, with noise it plays them
    otherwise and records the rates its hand gave."""
    from types import SimpleNamespace

    from experiments.maze.variants import dart_games

    games = pd.read_csv(smoke_demos / "games.csv")
    cfg = SimpleNamespace(demos_dir=str(smoke_demos))
    picks = np.array([2, 0])
    frame, info = dart_games(cfg, picks, np.zeros((2, 2)), np.random.default_rng(0))
    for g in picks:
        want = games[games.game == g][["x_cm", "y_cm", "bx_rad", "by_rad"]].to_numpy()
        got = frame[frame.game == g][["x_cm", "y_cm", "bx_rad", "by_rad"]].to_numpy()
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert info["games_falls_per_game"] == 0
    noisy, _ = dart_games(cfg, picks[:1], np.diag([0.1, 0.1]) ** 2, np.random.default_rng(0))
    want = games[games.game == 2][["x_cm", "y_cm"]].to_numpy()
    got = noisy[["x_cm", "y_cm"]].to_numpy()
    assert len(got) != len(want) or np.abs(got - want).max() > 0.1
    assert np.abs(noisy[["dbx_rad_s", "dby_rad_s"]].to_numpy()).max() < 2.0


def test_guide_probe_starts(smoke_demos: Path) -> None:
    """``python -m diagnostics guide-probe`` at a small size (the diagnostic that traced the
    cloned Guide's falls; the variants are the user-facing answer)."""
    import sys

    repo = Path(__file__).resolve().parents[2]
    if str(repo) not in sys.path:  # diagnostics/ is not an installed package
        sys.path.insert(0, str(repo))
    from diagnostics.commands import main as diagnostics

    res = CliRunner().invoke(diagnostics, ["guide-probe", "--demos", str(smoke_demos),
                                           "--n-observed", "1", "--trials", "1", "--games", "1",
                                           "--max-game-s", "5"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert {"learned", "law", "relabelled"} <= set(res.output.split())
