"""maze direct-q's fixes (beyond the paper) and the borrowed views its compiled loop steps on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from numba import njit

from cli.maze import main
from common.jit_borrow import borrowed
from experiments.maze.config import DirectQConfig
from experiments.maze.direct_q import run_block
from experiments.maze.direct_q_fixes import closed_fraction, fix_claims, fix_units, fixed


@njit
def _scaled_sum(a: np.ndarray, k: float) -> float:
    """Writes a * k through a borrowed view, returns the sum read through another."""
    v = borrowed(a)
    for i in range(v.shape[0]):
        v[i] *= k
    w = borrowed(a)
    s = 0.0
    for i in range(w.shape[0]):
        s += w[i]
    return s


def test_borrowed_views_are_the_same_memory() -> None:
    a = np.arange(5.0)
    assert _scaled_sum(a, 2.0) == pytest.approx(20.0)
    np.testing.assert_array_equal(a, 2.0 * np.arange(5.0))


def test_a_fix_changes_only_its_mechanism() -> None:
    cfg = DirectQConfig()
    f = fixed(cfg, "q_scale_temperature")
    assert f.learner.temperature == cfg.fix.q_scale_temperature.temperature != \
        cfg.learner.temperature
    assert f.model_dump(exclude={"learner"}) == cfg.model_dump(exclude={"learner"})
    assert f.learner.model_dump(exclude={"temperature"}) == \
        cfg.learner.model_dump(exclude={"temperature"})
    with pytest.raises(ValueError, match="unknown fix"):
        fixed(cfg, "nothing")


def test_a_fix_plays_directs_trials() -> None:
    """A fix's unit runs direct's trials with direct's draws: with the fix's temperature set to
    the paper's, its games are direct's to the bit; with the fix's own, they differ."""
    cfg = DirectQConfig(n_trials=2, n_games=2, variants=["direct"], rules={"max_game_s": 40.0},
                        trials_per_unit=2)
    ss = np.random.default_rng(0)  # unused by the unit: its trials seed themselves

    def games(c: DirectQConfig, fix: str | None) -> pd.DataFrame:
        resolved = c.model_dump(mode="json")
        unit = next(u for u in fix_units(c, resolved)) if fix else None
        params = unit.params if unit else {"config": resolved, "variant": "direct",
                                           "trials": [0, 1]}
        out = run_block(params, ss)
        return (out["fixes"] if fix else out["fig10"])[["trial", "game", "time_s", "falls"]]

    direct = games(cfg, None)
    same = cfg.model_copy(update={"fix": cfg.fix.model_copy(update={
        "q_scale_temperature": cfg.fix.q_scale_temperature.model_copy(
            update={"temperature": cfg.learner.temperature})})})
    pd.testing.assert_frame_equal(games(same, "q_scale_temperature"), direct)
    assert not games(cfg, "q_scale_temperature").equals(direct)


def _games(rng: np.random.Generator, trials: int, n: int, level: float,
           method: str = "direct") -> pd.DataFrame:
    """Games at a constant level, trials differing by 10 s, games by 5 s."""
    trial = np.repeat(np.arange(trials), n)
    time_s = level + rng.normal(0, 10, trials)[trial] + rng.normal(0, 5, len(trial))
    return pd.DataFrame({"method": method, "trial": trial, "game": np.tile(np.arange(n), trials),
                         "time_s": time_s, "falls": 0})


def test_the_closed_share_of_the_gap_and_its_verdict() -> None:
    """From the games: a fix ending at the primitives' level closes all the gap (agrees), one
    ending halfway is unclear, one that stays flat closes none (disagrees)."""
    rng = np.random.default_rng(1)
    cfg = DirectQConfig(n_trials=30, n_games=1000)
    direct = _games(rng, 30, 1000, 180.0)
    prim = _games(rng, 30, 300, 80.0, "primitives")
    est, lo, hi = closed_fraction(direct, _games(rng, 30, 1000, 130.0),
                                  prim.groupby("trial").time_s.mean().to_numpy(), 1000)
    assert est == pytest.approx(0.5, abs=0.1) and lo < est < hi and hi - lo < 0.4
    verdicts = {}
    for name, level in (("full", 80.0), ("half", 130.0), ("flat", 180.0)):
        fix = _games(rng, 30, 1000, level).assign(fix="q_scale_temperature")
        (c,) = fix_claims(cfg, direct, fix, prim)
        verdicts[name] = c.verdict
    assert verdicts == {"full": "agrees", "half": "unclear", "flat": "disagrees"}
    (c,) = fix_claims(cfg, direct, fix, None)
    assert c.verdict == "n/a"


def test_cli_writes_the_fixes_beside_fig10(tmp_path: Path) -> None:
    base = ["direct-q", "--scale", "smoke", "--workers", "1", "--set", "rules.max_game_s=30",
            "--set", "variants=[direct]", "--set", f"practice_curves={tmp_path / 'none.csv'}"]
    res = CliRunner().invoke(main, [*base, "--out", str(tmp_path / "a")],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    rows = pd.read_csv(tmp_path / "a" / "fig10_fixes.csv")
    assert list(rows.columns) == ["fix", "method", "trial", "game", "time_s", "falls"]
    assert set(rows.fix) == {"q_scale_temperature"} and len(rows) == 4
    summary = pd.read_csv(tmp_path / "a" / "fixes_summary.csv")
    assert len(summary) == 2 and (summary.trials == 2).all()
    assert (tmp_path / "a" / "fig10_fixes.png").exists()
    claims = pd.read_csv(tmp_path / "a" / "claims.csv", keep_default_na=False)
    assert claims.claim.str.contains("closes at least half the gap").sum() == 1
    assert "DIRECT's fixes" in (tmp_path / "a" / "report.md").read_text()
    res = CliRunner().invoke(main, [*base, "--set", "fixes=[]", "--out", str(tmp_path / "b")],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "b" / "fig10_fixes.csv").exists()
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "a" / "fig10.csv"),
                                  pd.read_csv(tmp_path / "b" / "fig10.csv"))


@pytest.mark.parametrize(("key", "value"), [("fixes", "[nothing]"),
                                            ("fixes", "[q_scale_temperature, q_scale_temperature]"),
                                            ("fix.q_scale_temperature.temperature", "0")])
def test_cli_refuses_a_bad_fix(tmp_path: Path, key: str, value: str) -> None:
    res = CliRunner().invoke(main, ["direct-q", "--scale", "smoke", "--out", str(tmp_path / "x"),
                                    "--set", f"{key}={value}"])
    assert res.exit_code == 2 and key.split(".")[0] in res.output
    assert len(res.output.strip().splitlines()) == 1 and not (tmp_path / "x").exists()
