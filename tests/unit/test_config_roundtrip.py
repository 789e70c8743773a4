"""A unit validates its config again from the resolved dump the run gives it: every command's
config, at every scale, must come back equal (an optional field left unset included)."""

from __future__ import annotations

import pytest
import yaml

from experiments.config import load_config
from experiments.paths import resolve_path
from experiments.registry import EXPERIMENTS, config_model

CASES = [(name, scale) for name, entry in EXPERIMENTS.items()
         for scale in [None, *yaml.safe_load(resolve_path(entry.default_config).read_text())
                       .get("scales", {})]]


@pytest.mark.parametrize(("name", "scale"), CASES)
def test_the_resolved_config_validates_again(name: str, scale: str | None) -> None:
    model = config_model(name)
    cfg, _ = load_config(resolve_path(EXPERIMENTS[name].default_config), model, scale=scale)
    again = model.model_validate(cfg.model_dump(mode="json"))
    assert again == cfg
