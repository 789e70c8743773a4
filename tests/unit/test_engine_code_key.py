"""Units keyed on the code that made them; the manifest kept up to date unit by unit."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from engine_toy import peek_unit, toy_unit

from experiments.engine import Unit, current_code_key, run_units, source_hash

REPO = Path(__file__).resolve().parents[2]
HASH = "cafe0123cafe0123"


def make_units(n: int = 3) -> list[Unit]:
    return [Unit(("game", i), {"i": i, "n": 4 + i}) for i in range(n)]


def manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())


def by_name(out: Path) -> dict[str, dict]:
    return {u["name"]: u for u in manifest(out)["units"]}


def head_commit() -> str | None:
    proc = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True,
                          text=True, check=False)
    return proc.stdout.strip() if proc.returncode == 0 else None


def test_units_made_by_other_code_are_recomputed(tmp_path: Path) -> None:
    units = make_units()
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1, code_key="old")
    record = json.loads((tmp_path / ".units" / "game-0000" / "done.json").read_text())
    assert record["code_key"] == "old" and record["commit"] == head_commit()

    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1, code_key="new")
    entries = by_name(tmp_path)
    assert {e["status"] for e in entries.values()} == {"done"}
    assert {e["recomputed"] for e in entries.values()} == {"other code"}
    assert manifest(tmp_path)["code_key"] == "new"

    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1, code_key="new")
    m = manifest(tmp_path)
    assert {e["status"] for e in m["units"]} == {"resumed"}
    assert m["units"][0]["made_by"] == {"code_key": "new", "commit": head_commit(),
                                        "dirty": m["git"]["dirty"]}
    assert m["reused"] == {"units": 3, "commits": [str(head_commit())]}


def test_old_records_without_a_code_key_are_recomputed(tmp_path: Path) -> None:
    units = make_units(2)
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    done = tmp_path / ".units" / "game-0001" / "done.json"
    record = json.loads(done.read_text())
    assert record["code_key"] == current_code_key()
    for name in ("code_key", "commit", "dirty"):  # what done.json held before code keys
        del record[name]
    done.write_text(json.dumps(record))
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    entries = by_name(tmp_path)
    assert entries["game-0000"]["status"] == "resumed"
    assert entries["game-0001"]["status"] == "done"
    assert entries["game-0001"]["recomputed"] == "other code"


def test_source_hash_follows_python_sources_only(tmp_path: Path) -> None:
    for pkg in ("cli", "sim", "learn", "experiments"):
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text(f"# {pkg}\n")
    (tmp_path / "experiments" / "run.py").write_text("X = 1\n")
    base = source_hash(tmp_path)
    (tmp_path / "experiments" / "notes.md").write_text("not code\n")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_x.py").write_text("assert True\n")
    assert source_hash(tmp_path) == base
    (tmp_path / "experiments" / "run.py").write_text("X = 2\n")
    edited = source_hash(tmp_path)
    assert edited != base
    (tmp_path / "experiments" / "run.py").rename(tmp_path / "sim" / "run.py")
    assert source_hash(tmp_path) not in (base, edited)
    assert current_code_key() == source_hash(REPO)


def test_manifest_updated_as_each_unit_finishes(tmp_path: Path) -> None:
    units = [Unit(("peek", i), {"i": i, "out": str(tmp_path)}) for i in range(4)]
    results = run_units(units, peek_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    seen = [results[u.key]["seen"].iloc[0] for u in units]
    assert [s["status"] for s in seen] == ["running"] * 4
    # Unit i started after units 0..i-1 had finished and been recorded.
    assert [str(s["done"]) if isinstance(s["done"], str) else "" for s in seen] == [
        "", "peek-0000", "peek-0000 peek-0001", "peek-0000 peek-0001 peek-0002"]


def test_hand_damaged_unit_entries_are_recomputed(tmp_path: Path) -> None:
    units = make_units(4)
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    reference = {p.relative_to(tmp_path): p.read_bytes()
                 for p in (tmp_path / ".units").rglob("*.csv")}
    units_dir = tmp_path / ".units"
    outside = tmp_path.parent / f"{tmp_path.name}-outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("not ours\n")
    for name in ("game-0000", "game-0001", "game-0002"):
        for f in (units_dir / name).iterdir():
            f.unlink()
        (units_dir / name).rmdir()
    (units_dir / "game-0000").write_text("a file where a folder was\n")
    (units_dir / "game-0001").symlink_to(outside, target_is_directory=True)
    (units_dir / "game-0002").mkdir()
    (units_dir / "game-0002" / "done.json").write_text("[1, 2]\n")  # JSON, wrong shape
    run_units(units, toy_unit, tmp_path, seed=1, config_hash=HASH, workers=1)
    assert [u["status"] for u in manifest(tmp_path)["units"]] == ["done"] * 3 + ["resumed"]
    assert {p.relative_to(tmp_path): p.read_bytes()
            for p in (tmp_path / ".units").rglob("*.csv")} == reference
    assert (outside / "keep.txt").read_text() == "not ours\n"  # the link was not followed
