"""What the bad-input corpora (tests/e2e/test_bad_inputs*.py) share: synthetic teacher
databases and model files (nothing here plays a game or trains), placeholders in argv, and
the contract every case asserts.

The contract: exit status 2, exactly one line on stderr starting with ``error:`` that holds
every expected text (the key, the file or the option), no traceback, ``--out`` not created,
and every folder the case names as *kept* byte for byte as it was.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

from cli.lagr import main as lagr_main
from cli.maze import main as maze_main
from experiments.maze.data import GAME_COLUMNS
from sim.maze.game import RuleParams
from sim.maze.physics import PhysicsParams

REPO = Path(__file__).resolve().parents[1]
E, S = "maze", "lagr"  # which CLI group a case runs in
SMOKE = ["--scale", "smoke", "--workers", "1", "--out", "{out}"]
# Each command at smoke scale into the case's --out (the LfO commands on the valid database).
DEMOS = [E, "demos", *SMOKE]
OBSERVE = [E, "observe", *SMOKE, "--set", "demos_dir={db}"]
PRACTICE = [E, "practice", *SMOKE, "--set", "demos_dir={db}"]
DIRECT = [E, "direct-q", *SMOKE, "--set", "demos_dir={db}"]
SWEEP = [E, "sweep", *SMOKE, "--set", "demos_dir={db}"]
TRAIN = [S, "train", *SMOKE]
INSPECT = [S, "inspect"]
# What the synthetic databases record as their provenance: the default board and physics.
PLAYED_ON = {"board": "configs/mazes/labyrinth.yaml", "physics": PhysicsParams(),
             "rules": RuleParams()}


def synthetic_games(n_games: int = 5, steps: int = 30) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A database in games.csv form (nothing here reads the values as games)."""
    rng = np.random.default_rng(0)
    rows = []
    for g in range(n_games):
        t = np.arange(steps) / 60
        data = {"game": g, "t_s": t, **{c: rng.normal(size=steps) for c in GAME_COLUMNS[2:-1]},
                "contact": rng.integers(0, 2, steps)}
        rows.append(pd.DataFrame(data)[GAME_COLUMNS])
    games = pd.concat(rows, ignore_index=True)
    summary = pd.DataFrame({"game": range(n_games), "time_s": 21.0, "falls": 0, "attempts": 1})
    return games, summary


def model_arrays(n: int = 12, n_rays: int = 8) -> dict[str, np.ndarray]:
    """A model file's arrays: *n* instances of *n_rays* rays (the rays' own angles)."""
    from sim.lagr.perception import RayParams

    rng = np.random.default_rng(0)
    return {"ranges_m": rng.uniform(0.5, 5, (n, n_rays)), "goal_heading_rad": rng.uniform(-3, 3, n),
            "v_m_s": rng.uniform(0, 1, n), "w_rad_s": rng.uniform(-1, 1, n),
            "speed_m_s": rng.uniform(0, 1, n), "session": np.zeros(n, dtype=int),
            "ray_angles_rad": RayParams(n_rays=n_rays).angles()}


def good_meta(n_rays: int = 8) -> dict:
    """What lagr train writes beside the arrays: the learner, the rays, the whole config."""
    from experiments.lagr.train_config import TrainConfig

    cfg = TrainConfig(learner={"n_components": 3}, loo_components=[1, 2],
                      behaviours={"slalom": {"sim": {"rays": {"n_rays": n_rays}}}})
    bcfg = cfg.behaviours.slalom
    return {"behaviour": "slalom", "record_hz": bcfg.record_hz,
            "learner": {"n_components": 3, "n_bins": 8, "n_neighbors": 1, "use_speed": False,
                        "speed_scale": 1.0},
            "rays": bcfg.sim.rays.model_dump(), "config": cfg.model_dump(mode="json")}


def fill(arg: str, inputs: dict[str, Path], out: Path) -> str:
    """*arg* with ``{out}`` and every ``{name}`` of *inputs* replaced by its path."""
    arg = arg.replace("{out}", str(out))
    for key, path in inputs.items():
        arg = arg.replace("{" + key + "}", str(path))
    assert not re.search(r"\{(out|db|board|cfg|models?|worlds|fifo|dir)\b", arg), arg
    return arg


def snapshot(folder: Path) -> dict[str, bytes] | None:
    """Every file below *folder* (hidden ones too) and its bytes; None if it does not exist."""
    if not folder.exists():
        return None
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else b"<dir>"
            for p in sorted(folder.rglob("*"))}


def assert_refused(argv: list[str], expected: list[str], out: Path,
                   kept: list[Path] = ()) -> str:
    """Run *argv* in-process and assert the bad-input contract; returns the error line."""
    before = {p: snapshot(p) for p in kept}
    out_before = snapshot(out)
    group = maze_main if argv[0] == E else lagr_main
    result = CliRunner().invoke(group, argv[1:])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert "Traceback" not in result.output
    assert snapshot(out) == out_before, "--out was created or changed"
    for path, snap in before.items():
        assert snapshot(path) == snap, f"{path} changed"
    return lines[0]


def save_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data))
