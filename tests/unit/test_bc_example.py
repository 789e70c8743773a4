"""docs/examples/bc_teacher.py runs (at a few hundred steps): the example in docs/envs.md."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "bc_teacher.py"


def test_behaviour_cloning_example_runs(capsys: pytest.CaptureFixture[str]) -> None:
    spec = importlib.util.spec_from_file_location("bc_teacher", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scores = module.main(["--games", "2", "--test-games", "1", "--max-steps", "60"])
    out = capsys.readouterr().out
    assert "learned from 120 steps of 2 teacher games" in out
    assert out.count("games finished") == 3
    assert [len(scores[k]) for k in ("teacher", "teacher_test", "cloned")] == [2, 1, 1]
    # 60 steps each (no game finishes that soon); the clone played its whole game
    assert scores["cloned"][0]["game_time_s"] >= 1.0 - 1e-9
    assert not any(s["is_success"] for s in scores["teacher"])
