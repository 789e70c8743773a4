"""The engine across processes: the folder lock, workers dying with the main, pool restarts."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest
from engine_toy import toy_unit

from experiments.engine import Unit, UnitFailed, run_units

TESTS_DIR = Path(__file__).resolve().parents[1]  # engine_toy.py
REPO = TESTS_DIR.parent
HASH = "cafe0123cafe0123"
TOY_CLI = [sys.executable, "-c",
           f"import sys; sys.path.insert(0, {str(TESTS_DIR)!r}); "
           "from engine_toy import toy_cli; toy_cli()"]


def wait_for(condition, what: str, proc: subprocess.Popen | None = None,
              timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert proc is None or proc.poll() is None, f"process ended before {what}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def unit_files(out: Path) -> dict[str, bytes]:
    return {k: v for k, v in snapshot(out).items() if k.startswith(".units")}


# ---------------------------------------------------------------------------- the lock


def test_second_run_refused_before_touching_anything(tmp_path: Path) -> None:
    out = tmp_path / "out"
    hold = tmp_path / "go"
    (tmp_path / "first.yaml").write_text(f"n_units: 3\nhold: {str(hold)!r}\n")
    (tmp_path / "second.yaml").write_text("n_units: 3\n")
    first = subprocess.Popen([*TOY_CLI, "run", "--config", str(tmp_path / "first.yaml"),
                              "--out", str(out), "--workers", "1"], cwd=REPO,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # The first run is past its units, writing summary.csv through a temp file.
        wait_for(lambda: Path(f"{hold}.ready").exists(), "the first run's outputs", first)
        before = snapshot(out)
        assert any(".summary.csv." in name for name in before)  # the first run's temp file
        second = subprocess.run([*TOY_CLI, "run", "--config", str(tmp_path / "second.yaml"),
                                 "--out", str(out), "--workers", "1"], cwd=REPO,
                                capture_output=True, text=True, timeout=120, check=False)
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: --out {out}: in use by "
                                                       f"another run (pid {first.pid})"), lines
        assert snapshot(out) == before  # no temp file removed, no manifest written
        hold.touch()
        stdout, stderr = first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(10)
    assert first.returncode == 0, stderr
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "complete" and m["pid"] == first.pid
    assert (out / "summary.csv").exists()
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


# ---------------------------------------------------------------------------- SIGKILL


KILL_POOL_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from engine_toy import toy_unit
    from experiments.engine import Unit, run_units
    units = [Unit(("game", i), {{"i": i, "n": 5, "sleep": 0.3 if i < 2 else 60}})
             for i in range(6)]
    run_units(units, toy_unit, sys.argv[1], seed=9, config_hash={hash!r}, workers=2)
""")


def manifest_done(out: Path) -> int:
    try:
        m = json.loads((out / "manifest.json").read_text())
    except (OSError, ValueError):
        return 0
    return m["counts"].get("done", 0)


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def test_sigkill_of_main_leaves_no_process_and_a_correct_manifest(tmp_path: Path) -> None:
    out = tmp_path / "out"
    script = KILL_POOL_SCRIPT.format(tests=str(TESTS_DIR), hash=HASH)
    main = subprocess.Popen([sys.executable, "-c", script, str(out)], cwd=REPO,
                            stderr=subprocess.DEVNULL)
    children: list[psutil.Process] = []
    try:
        # Two quick units stored means both workers are up and busy with the 60 s ones.
        wait_for(lambda: len(list(out.glob(".units/*/done.json"))) >= 2, "two units", main)
        # The manifest follows each unit (a kill between done.json and it would lose one).
        with contextlib.suppress(AssertionError):
            wait_for(lambda: manifest_done(out) >= 2, "the manifest", main, timeout=10)
        children = psutil.Process(main.pid).children(recursive=True)
        workers = [p for p in children if "resource_tracker" not in " ".join(p.cmdline())]
        assert len(workers) >= 2, [p.cmdline() for p in children]
        os.kill(main.pid, signal.SIGKILL)
        main.wait(10)
        deadline = time.monotonic() + 20
        while _alive(children) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _alive(children)
        assert not left, [p.cmdline() for p in left]
    finally:
        if main.poll() is None:
            main.kill()
            main.wait(10)
        for p in _alive(children):
            p.kill()
    m = json.loads((out / "manifest.json").read_text())
    done = sorted(p.parent.name for p in out.glob(".units/*/done.json"))
    assert m["status"] == "running"
    assert sorted(u["name"] for u in m["units"] if u["status"] == "done") == done
    assert m["counts"] == {"done": len(done), "pending": 6 - len(done)}


# ---------------------------------------------------------------------------- worker death


def test_dead_worker_is_replaced_and_results_unchanged(tmp_path: Path) -> None:
    marker = tmp_path / "died-once"
    units = [Unit(("game", i), {"i": i, "n": 4 + i}) for i in range(5)]
    dying = [Unit(u.key, {**u.params, "die_once": str(marker)} if u.key[1] == 1 else u.params)
             for u in units]
    serial = run_units(units, toy_unit, tmp_path / "serial", seed=3, config_hash=HASH,
                       workers=1, code_key="k")
    pooled = run_units(dying, toy_unit, tmp_path / "pool", seed=3, config_hash=HASH,
                       workers=2, code_key="k")
    assert marker.exists()  # the worker really died once
    m = json.loads((tmp_path / "pool" / "manifest.json").read_text())
    assert m["status"] == "complete" and m["worker_restarts"] == 1
    assert {u["status"] for u in m["units"]} == {"done"}
    for key in serial:
        pd.testing.assert_frame_equal(serial[key]["steps"], pooled[key]["steps"])
    # Same tables; only unit 1's params (its die_once marker) differ, so compare the CSVs.
    csvs = {k: v for k, v in unit_files(tmp_path / "serial").items() if k.endswith(".csv")}
    assert {k: v for k, v in unit_files(tmp_path / "pool").items() if k.endswith(".csv")} == csvs


def test_worker_that_keeps_dying_fails_with_one_line(tmp_path: Path) -> None:
    units = [Unit(("game", i), {"i": i, "n": 4, "die_always": i == 1}) for i in range(3)]
    with pytest.raises(UnitFailed) as info:
        run_units(units, toy_unit, tmp_path, seed=3, config_hash=HASH, workers=2,
                  worker_restarts=1, code_key="k")
    msg = str(info.value)
    assert "\n" not in msg and "game-0001" in msg and "worker process died 2 time(s)" in msg
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["status"] == "failed" and m["worker_restarts"] == 1
    by_name = {u["name"]: u for u in m["units"]}
    assert by_name["game-0001"]["status"] == "failed"


def test_dask_workers_gone_mid_run_fails_after_the_wait(tmp_path: Path) -> None:
    import threading

    from distributed import LocalCluster

    from experiments.engine import EngineError

    units = [Unit(("game", i), {"i": i, "sleep": 0.2 if i == 0 else 2}) for i in range(3)]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        def remove_workers() -> None:
            wait_for(lambda: (tmp_path / ".units" / "game-0000" / "done.json").exists(),
                     "the first unit")
            cluster.scale(0)

        threading.Thread(target=remove_workers, daemon=True).start()
        with pytest.raises(EngineError, match="has had no workers for 0.5 s"):
            run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH,
                      scheduler=cluster.scheduler_address, worker_wait_s=0.5)
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["status"] == "failed" and m["counts"] == {"done": 1, "pending": 2}


def test_lost_scheduler_is_one_run_error_not_unit_failures(tmp_path: Path) -> None:
    import threading

    from distributed import LocalCluster

    from experiments.engine import EngineError

    units = [Unit(("game", i), {"i": i, "sleep": 0.2 if i == 0 else 2}) for i in range(3)]
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                           dashboard_address=None)
    try:
        def lose_scheduler() -> None:
            wait_for(lambda: (tmp_path / ".units" / "game-0000" / "done.json").exists(),
                     "the first unit")
            cluster.close()

        threading.Thread(target=lose_scheduler, daemon=True).start()
        with pytest.raises(EngineError, match="lost the connection to the dask scheduler"):
            run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH,
                      scheduler=cluster.scheduler_address, worker_wait_s=30)
    finally:
        cluster.close()
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["status"] == "failed" and m["counts"] == {"done": 1, "pending": 2}
