"""experiments.engine: seeds, storage, resume, executors, failures, crash safety."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from engine_toy import toy_unit

from experiments.engine import (
    Unit,
    UnitFailed,
    atomic_path,
    concat_tables,
    rng,
    run_units,
    seed_sequence,
    unit_name,
    write_csv_atomic,
)

TESTS_DIR = Path(__file__).resolve().parents[1]  # engine_toy.py
REPO = TESTS_DIR.parent
HASH = "cafe0123cafe0123"


def make_units(n: int = 6, **params) -> list[Unit]:
    return [Unit(("game", i), {"i": i, "n": 4 + i, **params}) for i in range(n)]


def unit_files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes()
            for p in sorted((out / ".units").rglob("*")) if p.is_file()}


def manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())


def statuses(out: Path) -> dict[str, str]:
    return {u["name"]: u["status"] for u in manifest(out)["units"]}


def temp_files(out: Path) -> list[Path]:
    return [p for p in out.rglob("*") if ".tmp" in p.name]


# ---------------------------------------------------------------------------- seeds


def test_seeds_differ_per_key_and_are_stable_across_processes() -> None:
    keys = [("game", 0), ("game", 1), ("demo", 0), ("game", 0, "practice")]
    draws = [rng(7, k).integers(2**62) for k in keys]
    assert len(set(draws)) == len(draws)
    assert rng(8, keys[0]).integers(2**62) != draws[0]
    assert rng(7, keys[0]).integers(2**62) == draws[0]
    code = ("from experiments.engine import rng; "
            f"print([int(rng(7, k).integers(2**62)) for k in {keys!r}])")
    # A different hash salt proves str parts do not go through hash().
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=env, cwd=REPO).stdout
    assert json.loads(out) == [int(d) for d in draws]
    assert seed_sequence(7, ("game", 3)).entropy == seed_sequence(7, ("game", 3)).entropy


def test_unit_name() -> None:
    assert unit_name(("game", 3)) == "game-0003"
    assert unit_name(("maze 1/a", 12345, "x")) == "maze_1_a-12345-x"
    assert unit_name(("..",)) == "_.."
    with pytest.raises(ValueError):
        unit_name(())


# ---------------------------------------------------------------------------- running


def test_fresh_and_resumed_results_identical_and_force(tmp_path: Path) -> None:
    units = make_units()
    fresh = run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1,
                      manifest_extra={"config": {"a": 1}, "scale": "smoke", "command": "t"})
    assert list(fresh) == [u.key for u in units]
    m = manifest(tmp_path)
    assert m["status"] == "complete" and m["config"] == {"a": 1} and m["scale"] == "smoke"
    assert m["executor"] == {"kind": "serial", "workers": 1, "scheduler": None}
    assert set(statuses(tmp_path).values()) == {"done"}
    assert {"numpy", "pandas", "lfo-lab"} <= set(m["versions"]) and "commit" in m["git"]
    files = unit_files(tmp_path)

    resumed = run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    assert set(statuses(tmp_path).values()) == {"resumed"}
    for key in fresh:
        for name in fresh[key]:
            pd.testing.assert_frame_equal(fresh[key][name], resumed[key][name])
    assert unit_files(tmp_path) == files

    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1, force=True)
    assert set(statuses(tmp_path).values()) == {"done"}
    assert unit_files(tmp_path) == files

    # A different config hash or seed invalidates the stored units.
    run_units(units, toy_unit, tmp_path, seed=1, config_hash="other", workers=1)
    assert set(statuses(tmp_path).values()) == {"done"}


def test_floats_round_trip_exactly(tmp_path: Path) -> None:
    units = make_units(2)
    results = run_units(units, toy_unit, tmp_path, seed=3, config_hash=HASH, workers=1)
    direct = toy_unit(units[1].params, seed_sequence(3, units[1].key))
    got = results[units[1].key]["steps"]
    assert np.array_equal(got["x"].to_numpy(), direct["steps"]["x"].to_numpy())
    assert np.array_equal(got["y"].to_numpy(), direct["steps"]["y"].to_numpy())
    assert results[units[1].key]["summary"]["third"][0] == 1 / 3


def test_concat_tables_in_unit_order(tmp_path: Path) -> None:
    units = make_units(4)
    results = run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    summary = concat_tables(results, "summary")
    assert summary["i"].tolist() == [0, 1, 2, 3]
    assert concat_tables(results, "summary", units[::-1])["i"].tolist() == [3, 2, 1, 0]
    assert len(concat_tables(results, "steps")) == sum(4 + i for i in range(4))


def test_workers_and_dask_give_byte_identical_files(tmp_path: Path) -> None:
    from distributed import LocalCluster

    units = make_units(6)
    serial = run_units(units, toy_unit, tmp_path / "serial", seed=5, config_hash=HASH,
                       workers=1)
    procs = run_units(units, toy_unit, tmp_path / "procs", seed=5, config_hash=HASH,
                      workers=2)
    assert manifest(tmp_path / "procs")["executor"]["kind"] == "processes"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        dask = run_units(units, toy_unit, tmp_path / "dask", seed=5, config_hash=HASH,
                         scheduler=cluster.scheduler_address)
    m = manifest(tmp_path / "dask")["executor"]
    assert m["kind"] == "distributed" and m["workers"] == 2
    reference = unit_files(tmp_path / "serial")
    assert len(reference) == 6 * 3
    assert unit_files(tmp_path / "procs") == reference
    assert unit_files(tmp_path / "dask") == reference
    for other in (procs, dask):
        assert list(other) == list(serial)  # units order, not completion order
        for key in serial:
            pd.testing.assert_frame_equal(serial[key]["steps"], other[key]["steps"])


def test_corrupted_unit_is_recomputed(tmp_path: Path) -> None:
    units = make_units(3)
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    files = unit_files(tmp_path)
    victim = tmp_path / ".units" / "game-0001" / "steps.csv"
    data = bytearray(victim.read_bytes())
    data[-5] = ord("9") if data[-5] != ord("9") else ord("8")
    victim.write_bytes(bytes(data))
    (tmp_path / ".units" / "game-0002" / "done.json").write_text("{not json")
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    assert statuses(tmp_path) == {"game-0000": "resumed", "game-0001": "done",
                                  "game-0002": "done"}
    assert unit_files(tmp_path) == files


def test_failing_unit_raises_after_storing_the_others(tmp_path: Path) -> None:
    units = make_units(4)
    units[2] = Unit(units[2].key, {**units[2].params, "fail": True})
    with pytest.raises(UnitFailed) as info:
        run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1, label="toy")
    msg = str(info.value)
    assert "\n" not in msg and "1 of 4 units failed" in msg and "boom in unit 2" in msg
    assert set(info.value.results) == {u.key for u in units} - {units[2].key}
    m = manifest(tmp_path)
    assert m["status"] == "failed"
    by_name = {u["name"]: u for u in m["units"]}
    assert by_name["game-0002"]["status"] == "failed"
    assert "ValueError: boom in unit 2" in by_name["game-0002"]["error"]
    for name in ("game-0000", "game-0001", "game-0003"):
        assert (tmp_path / ".units" / name / "done.json").exists()
    assert not (tmp_path / ".units" / "game-0002" / "done.json").exists()

    fixed = make_units(4)
    run_units(fixed, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    assert statuses(tmp_path)["game-0002"] == "done"
    assert sorted(statuses(tmp_path).values()).count("resumed") == 3


def test_progress_lines_when_not_a_tty(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    units = make_units(3)
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1, label="toy")
    err = capsys.readouterr().err
    assert "[toy] game-0002 done in" in err and "(3/3)" in err
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1, label="toy")
    assert capsys.readouterr().err.strip() == "[toy] 3 units already done, skipped"


def test_atomic_path_leaves_nothing_on_error(tmp_path: Path) -> None:
    target = tmp_path / "fig.png"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png"
        tmp.write_bytes(b"one")
    assert target.read_bytes() == b"one"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise RuntimeError("crash")
    assert target.read_bytes() == b"one"
    write_csv_atomic(tmp_path / "t.csv", pd.DataFrame({"a": [0.1, 1 / 3]}))
    assert (tmp_path / "t.csv").read_text() == "a\n0.1\n0.3333333333333333\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png", "t.csv"]


# ---------------------------------------------------------------------------- crash safety

KILL_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from engine_toy import toy_unit
    from experiments.engine import Unit, run_units
    units = [Unit(("game", i), {{"i": i, "n": 50, "sleep": 0.1}}) for i in range(12)]
    run_units(units, toy_unit, sys.argv[1], seed=9, config_hash={hash!r}, workers=1)
""")


def test_sigkill_midway_then_rerun_completes(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    script = KILL_SCRIPT.format(tests=str(TESTS_DIR), hash=HASH)
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)], cwd=REPO,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while len(list(out.glob(".units/*/done.json"))) < 3:
            assert proc.poll() is None, "run ended before it could be killed"
            assert time.monotonic() < deadline, "run made no progress"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert manifest(out)["status"] == "running"  # killed: never got to write the end
    done_before = len(list(out.glob(".units/*/done.json")))
    assert 3 <= done_before < 12
    # Simulate a temp file caught mid-write by the kill.
    (out / ".units" / "game-0011").mkdir(exist_ok=True)
    (out / ".units" / "game-0011" / ".steps.csv.0badf00d.tmp.csv").write_text("i,t\n1,")

    units = [Unit(("game", i), {"i": i, "n": 50, "sleep": 0.1}) for i in range(12)]
    rerun = run_units(units, toy_unit, out, seed=9, config_hash=HASH, workers=1)
    counts = manifest(out)["counts"]
    assert counts["resumed"] >= done_before and counts["resumed"] + counts["done"] == 12
    assert temp_files(out) == []

    clean = run_units(units, toy_unit, tmp_path / "clean", seed=9, config_hash=HASH,
                      workers=1)
    assert unit_files(out) == unit_files(tmp_path / "clean")
    for key in clean:
        for name in clean[key]:
            pd.testing.assert_frame_equal(clean[key][name], rerun[key][name])


def test_many_failures_one_line_first_error_then_names(tmp_path: Path) -> None:
    units = [Unit(("game", i), {"i": i, "fail": i != 3}) for i in range(9)]
    with pytest.raises(UnitFailed) as info:
        run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("8 of 9 units failed: game-0000: ValueError: boom in unit 0; also "
                          "game-0001, game-0002, game-0004, game-0005, game-0006 and 2 more; "
                          "see ")
    assert set(info.value.tracebacks) == set(info.value.failures)
    assert "raise ValueError" in info.value.tracebacks["game-0008"]


def test_unit_progress_prints_at_most_every_interval(capsys, monkeypatch) -> None:
    from experiments.engine.progress import LABEL_ENV, unit_progress

    monkeypatch.setenv(LABEL_ENV, "maze direct-q")
    now = [0.0]
    tick = unit_progress("direct-0000", every_s=30, clock=lambda: now[0])
    assert not tick("10 games")  # not before the first interval
    now[0] = 31.0
    assert tick("200 games")
    now[0] = 50.0
    assert not tick("300 games")
    now[0] = 62.0
    assert tick("400 games")
    assert capsys.readouterr().err.splitlines() == ["[maze direct-q] direct-0000: 200 games",
                                                    "[maze direct-q] direct-0000: 400 games"]
