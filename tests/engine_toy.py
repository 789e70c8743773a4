"""Module-level unit functions for the engine tests (importable by workers)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd


def toy_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """Random tables whose content depends only on params and the seed sequence."""
    rng = np.random.default_rng(seedseq)
    if params.get("sleep"):
        time.sleep(params["sleep"])
    if params.get("fail"):
        raise ValueError(f"boom in unit {params.get('i')}")
    if params.get("die_always"):
        os._exit(3)  # like a segfault: the worker process is gone, no exception
    marker = params.get("die_once")
    if marker and not Path(marker).exists():
        Path(marker).write_text("died\n")
        os._exit(3)
    n = int(params.get("n", 5))
    steps = pd.DataFrame({
        "i": np.full(n, params.get("i", 0)),
        "t": np.arange(n),
        "x": rng.normal(size=n),
        "y": rng.random(n) * 1e-7,
        "label": rng.choice(["a", "b", "c"], size=n),
    })
    summary = pd.DataFrame({"i": [params.get("i", 0)], "mean_x": [steps["x"].mean()],
                            "third": [1 / 3]})
    return {"steps": steps, "summary": summary}


def peek_unit(params: dict, seedseq: np.random.SeedSequence) -> dict[str, pd.DataFrame]:
    """What the run's manifest said about finished units when this unit started."""
    manifest = json.loads((Path(params["out"]) / "manifest.json").read_text())
    done = sorted(u["name"] for u in manifest["units"] if u["status"] == "done")
    return {"seen": pd.DataFrame({"i": [params["i"]], "done": [" ".join(done)],
                                  "status": [manifest["status"]]})}
