"""``lagr train --scale smoke`` end to end, the model file round trip, and bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from cli.lagr import main
from experiments.lagr.model import ModelFileError, load_model, save_model
from sim.lagr.world import BEHAVIOURS

OUTPUTS = ["table1.csv", "table1.md", "fig11.png", "fig11_components.csv", "loo.csv", "loo.png",
           "trajectories.png", "report.md", "manifest.json", "consistency.csv"]


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


@pytest.fixture()
def smoke(lagr_models: Path) -> Path:
    """The session's ``lagr train --scale smoke --workers 1`` folder (conftest). Read-only."""
    return lagr_models


def test_outputs_and_table1(smoke: Path) -> None:
    for name in OUTPUTS + [f"model_{b}.npz" for b in BEHAVIOURS]:
        assert (smoke / name).is_file() and (smoke / name).stat().st_size > 0, name
    table = pd.read_csv(smoke / "table1.csv")
    assert table.behaviour.tolist() == list(BEHAVIOURS)
    assert (table.instances > 0).all()
    rates = dict(zip(table.behaviour, table.record_hz, strict=True))
    assert rates["stealth"] == 10 and rates["path"] == 3
    # Minutes in training mode follow from instances at the fixed record rate.
    assert np.allclose(table.training_mode_min, table.instances / table.record_hz / 60)
    assert (table.operator_min > table.training_mode_min).all()
    assert (table.processing_ms > 0).all() and (table.recall_ms > 0).all()
    comps = pd.read_csv(smoke / "fig11_components.csv")
    assert set(comps.component) == set(range(6))
    assert len(comps[(comps.behaviour == "slalom") & (comps.component == 0)]) == 70  # 210 deg
    loo = pd.read_csv(smoke / "loo.csv")
    assert {"behaviour", "n_components", "nmse", "rmse_v_m_s", "rmse_w_rad_s"} <= set(loo.columns)
    consist = pd.read_csv(smoke / "consistency.csv")
    assert consist.behaviour.tolist() == list(BEHAVIOURS)
    assert (consist.n_components == 6).all()
    assert ((consist.loo_nmse_w > 0) & (consist.loo_nmse_w < 3)).all()
    bins = consist[[f"bin{k}" for k in range(8)]].sum(axis=1)
    assert (bins == table.instances).all()
    report = (smoke / "report.md").read_text()
    assert "paper" in report and "Leave-one-out" in report and "consistency" in report
    sessions = pd.read_csv(smoke / "obstacles" / "sessions.csv")
    assert "corrective" in set(sessions.kind)


def test_model_round_trip(smoke: Path, tmp_path: Path) -> None:
    model, meta, arrays = load_model(smoke / "model_path.npz")
    inst = pd.read_csv(smoke / "path" / "instances.csv")
    assert meta["behaviour"] == "path" and meta["learner"]["n_components"] == 6
    assert meta["config"]["behaviours"]["path"]["record_hz"] == 3.0
    assert len(arrays["v_m_s"]) == len(inst)
    cols = [c for c in inst.columns if c.startswith("range")]
    X = np.column_stack([inst[cols].to_numpy(), inst.goal_heading_rad.to_numpy()])
    # Every training instance recalls its own command (1-NN on the training data).
    pred = model.predict(X)
    assert np.mean(np.all(np.isclose(pred, inst[["v_m_s", "w_rad_s"]].to_numpy()), axis=1)) > 0.95
    copy = tmp_path / "copy.npz"
    save_model(copy, arrays, {k: v for k, v in meta.items() if k not in ("format", "version")})
    again, meta2, _ = load_model(copy)
    assert meta2 == meta
    assert np.array_equal(again.predict(X), pred)


def test_rerun_resumes_with_identical_tables(smoke: Path, tmp_path: Path) -> None:
    out = tmp_path / "train"
    shutil.copytree(smoke, out)
    before = (out / "path" / "instances.csv").read_bytes()
    result = invoke("train", "--scale", "smoke", "--out", str(out), "--workers", "1",
                    "--behaviour", "path")
    assert result.exit_code == 0, result.output
    assert (out / "path" / "instances.csv").read_bytes() == before
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scale"] == "smoke"


def test_unknown_behaviour_is_a_one_line_error(tmp_path: Path) -> None:
    result = invoke("train", "--behaviour", "dance", "--out", str(tmp_path / "x"))
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "error: --behaviour: unknown behaviour 'dance' (expected one of slalom, stealth, path, "
        "obstacles, general or all)"]
    assert not (tmp_path / "x").exists()


def test_bad_config_key_names_file_and_key(tmp_path: Path) -> None:
    result = invoke("train", "--set", "behaviours.slalom.speed=3", "--out", str(tmp_path / "x"))
    assert result.exit_code == 2
    assert "behaviours.slalom.speed" in result.output and "unknown key" in result.output
    assert len(result.output.strip().splitlines()) == 1


@pytest.mark.parametrize("content,key", [(b"not a zip file", "not a model file"),
                                         (None, "ranges_m: missing"),
                                         ("version", "meta.version")])
def test_corrupt_model_file(smoke: Path, tmp_path: Path, content, key: str) -> None:
    bad = tmp_path / "bad.npz"
    if isinstance(content, bytes):
        bad.write_bytes(content)
    else:
        with np.load(smoke / "model_slalom.npz") as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
        if content is None:
            arrays.pop("ranges_m")
        else:
            meta["version"] = 99
        np.savez(bad, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ModelFileError, match=key):
        load_model(bad)
    result = invoke("inspect", str(bad))
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}") and key in lines[0]


def test_inspect_good_model(smoke: Path) -> None:
    result = invoke("inspect", str(smoke / "model_stealth.npz"))
    assert result.exit_code == 0
    assert "behaviour stealth" in result.output and "6 components" in result.output


def test_bad_world_file_names_config_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "worlds.yaml"
    bad.write_text("slalom:\n  n_barels: 3\n")
    result = invoke("train", "--scale", "smoke", "--set", f"worlds={bad}",
                    "--out", str(tmp_path / "x"))
    assert result.exit_code == 2
    assert result.output.strip() == (f"error: configs/lagr/train.yaml: worlds: {bad}: "
                                     "slalom.n_barels: unknown key")
    assert not (tmp_path / "x").exists()


def test_same_tables_with_two_workers(smoke: Path, tmp_path: Path) -> None:
    """Per-unit seeds: a behaviour trained in a worker process gives byte-identical tables."""
    out = tmp_path / "w2"
    result = invoke("train", "--scale", "smoke", "--out", str(out), "--workers", "2",
                    "--behaviour", "path")
    assert result.exit_code == 0, result.output
    for b in ("path",):
        for name in ("instances", "sessions", "demo_paths", "demo_runs"):
            assert (out / b / f"{name}.csv").read_bytes() == \
                (smoke / b / f"{name}.csv").read_bytes(), (b, name)
