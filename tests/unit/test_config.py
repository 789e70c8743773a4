"""experiments.config: YAML loading, presets, overrides, one-line attributed errors."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from pydantic import Field

from experiments.config import ConfigError, StrictModel, config_hash, load_config


class Teacher(StrictModel):
    delay_s: float = Field(gt=0)
    name: str = "expert"


class Toy(StrictModel):
    seed: int = 0
    n_games: int = Field(gt=0)
    teacher: Teacher
    tags: list[str] = []


BASE = """\
seed: 1
n_games: 10
teacher:
  delay_s: 0.5
scales:
  smoke:
    n_games: 2
  paper:
    n_games: 100
    teacher:
      name: paper-expert
"""


def write(tmp_path: Path, text: str, name: str = "cfg.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def error_of(path: Path, **kwargs) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(path, Toy, **kwargs)
    msg = str(info.value)
    assert "\n" not in msg, msg
    return msg


def test_loads_and_returns_resolved_dict(tmp_path: Path) -> None:
    cfg, resolved = load_config(write(tmp_path, BASE), Toy)
    assert cfg.n_games == 10 and cfg.teacher.delay_s == 0.5
    assert resolved == {"seed": 1, "n_games": 10, "tags": [],
                        "teacher": {"delay_s": 0.5, "name": "expert"}}
    assert len(config_hash(resolved)) == 16
    assert config_hash(resolved) == config_hash(dict(reversed(list(resolved.items()))))


def test_precedence_file_then_preset_then_set(tmp_path: Path) -> None:
    path = write(tmp_path, BASE)
    cfg, _ = load_config(path, Toy, scale="paper")
    assert (cfg.n_games, cfg.teacher.name, cfg.teacher.delay_s) == (100, "paper-expert", 0.5)
    cfg, _ = load_config(path, Toy, scale="paper",
                         overrides=["n_games=3", "teacher.delay_s=2", "tags=[x, y]"])
    assert (cfg.n_games, cfg.teacher.name, cfg.teacher.delay_s) == (3, "paper-expert", 2.0)
    assert cfg.tags == ["x", "y"]
    cfg, _ = load_config(path, Toy, scale="smoke", overrides=["n_games=4", "n_games=5"])
    assert cfg.n_games == 5  # later --set wins


def test_malformed_yaml_names_file_and_line(tmp_path: Path) -> None:
    path = write(tmp_path, "seed: 1\nn_games: 2\nteacher:\n  delay_s: 1\n  bad: x: y\n")
    msg = error_of(path)
    assert msg.startswith(f"{path}: line 5:"), msg
    assert "mapping values are not allowed" in msg


def test_unknown_key_names_path_and_line(tmp_path: Path) -> None:
    path = write(tmp_path, BASE.replace("  delay_s: 0.5", "  delay_s: 0.5\n  dealy: 3"))
    assert error_of(path) == \
        f"{path}: teacher.dealy (line 5): unknown key (did you mean delay_s?)"


def test_wrong_type(tmp_path: Path) -> None:
    path = write(tmp_path, BASE.replace("n_games: 10", "n_games: lots"))
    msg = error_of(path)
    assert msg.startswith(f"{path}: n_games (line 2): Input should be a valid integer"), msg


def test_out_of_range(tmp_path: Path) -> None:
    path = write(tmp_path, BASE.replace("delay_s: 0.5", "delay_s: -1"))
    assert error_of(path) == f"{path}: teacher.delay_s (line 4): Input should be greater than 0"


def test_missing_field(tmp_path: Path) -> None:
    path = write(tmp_path, "n_games: 1\n")
    assert error_of(path) == f"{path}: teacher: Field required"


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    assert error_of(path) == f"{path}: file not found"


def test_top_level_must_be_mapping(tmp_path: Path) -> None:
    path = write(tmp_path, "- 1\n- 2\n")
    assert "top level must be a mapping" in error_of(path)


def test_duplicate_key(tmp_path: Path) -> None:
    path = write(tmp_path, BASE + "seed: 2\n")
    assert error_of(path) == f"{path}: seed (line 12): duplicate key"


@pytest.mark.parametrize("override, expected", [
    ("n_games", "--set n_games: expected KEY=VALUE"),
    ("teacher.delay=1", "--set teacher.delay: unknown key"),
    ("teacher.delay_s=0", "--set teacher.delay_s: Input should be greater than 0"),
    ("n_games=[1", "--set n_games: cannot parse value"),
    ("=3", "--set =3: bad key"),
    ("seed.x=1", "--set seed.x: seed is not a mapping"),
])
def test_bad_set(tmp_path: Path, override: str, expected: str) -> None:
    msg = error_of(write(tmp_path, BASE), overrides=[override])
    assert msg.startswith(expected), msg


def test_preset_typo_caught_in_unchosen_scale(tmp_path: Path) -> None:
    path = write(tmp_path, BASE.replace("      name: paper-expert", "      nmae: paper-expert"))
    msg = error_of(path, scale="smoke")
    assert msg == f"{path}: scales.paper.teacher.nmae (line 11): unknown key (did you mean name?)"


def test_preset_bad_value_attributed_to_preset(tmp_path: Path) -> None:
    path = write(tmp_path, BASE.replace("n_games: 2", "n_games: 0"))
    expected = f"{path}: scales.smoke.n_games (line 7): Input should be greater than 0"
    assert error_of(path) == expected


def test_unknown_scale(tmp_path: Path) -> None:
    path = write(tmp_path, BASE.replace("  smoke:", "  smoek:"))
    assert "scales.smoek (line 6): unknown scale" in error_of(path)
    assert "unknown scale 'huge'" in error_of(write(tmp_path, BASE), scale="huge")


def test_set_fixes_bad_file_value(tmp_path: Path) -> None:
    path = write(tmp_path, BASE.replace("delay_s: 0.5", "delay_s: -1"))
    cfg, _ = load_config(path, Toy, overrides=["teacher.delay_s=0.25"])
    assert cfg.teacher.delay_s == 0.25


def test_relative_paths_left_alone(tmp_path: Path) -> None:
    cfg, resolved = load_config(write(tmp_path, BASE), Toy, overrides=["tags=[../maze.yaml]"])
    assert cfg.tags == ["../maze.yaml"] and resolved["tags"] == ["../maze.yaml"]


def test_set_of_unknown_nested_key_blames_the_set(tmp_path: Path) -> None:
    msg = error_of(write(tmp_path, BASE), overrides=["foo.bar=1"])
    assert msg == "--set foo: unknown key", msg


def test_override_names_its_own_option(tmp_path: Path) -> None:
    from experiments.config import Override

    msg = error_of(write(tmp_path, BASE), overrides=[Override("n_games=0", "--grid n_games")])
    assert msg == "--grid n_games: Input should be greater than 0", msg
    msg = error_of(write(tmp_path, BASE), overrides=[Override("seed=x", "--seed")])
    assert msg.startswith("--seed: "), msg


def test_scale_the_file_does_not_define(tmp_path: Path) -> None:
    assert "scales: no 'quick' preset" in error_of(write(tmp_path, BASE), scale="quick")
    bare = write(tmp_path, "n_games: 3\nteacher: {delay_s: 0.5}\n", "bare.yaml")
    msg = error_of(bare, scale="smoke")
    assert msg.startswith(f"{bare}: scales: no 'smoke' preset (the file defines: none"), msg
    cfg, _ = load_config(bare, Toy)  # no scale asked: the base values
    assert cfg.n_games == 3
    cfg, _ = load_config(bare, Toy, scale="quick")  # the CLI's default: the base values too
    assert cfg.n_games == 3


def test_bad_base_value_every_preset_overrides(tmp_path: Path) -> None:
    text = BASE.replace("n_games: 10\n", "n_games: -10\n", 1).replace(
        "  smoke:\n    n_games: 2", "  smoke:\n    n_games: 2\n  quick:\n    n_games: 3")
    path = write(tmp_path, text)
    assert error_of(path, scale="smoke") == \
        f"{path}: n_games (line 2): Input should be greater than 0"


@pytest.mark.parametrize("value", [".inf", "-.inf", ".nan"])
def test_non_finite_numbers_rejected(tmp_path: Path, value: str) -> None:
    msg = error_of(write(tmp_path, BASE), overrides=[f"teacher.delay_s={value}"])
    assert msg.startswith("--set teacher.delay_s: must be a finite number"), msg
    path = write(tmp_path, BASE.replace("delay_s: 0.5", f"delay_s: {value}"))
    assert error_of(path).startswith(f"{path}: teacher.delay_s (line 4): must be a finite"), \
        error_of(path)
