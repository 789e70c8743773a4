"""experiments.config: YAML loading, presets, overrides, one-line attributed errors."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pydantic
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


# --- YAML limits, kinds, bounds, messages ---------------------------------------------------
@pytest.mark.parametrize("text, expected", [
    ("seed: 1\nseed: 2\n", "seed (line 2): duplicate key"),
    ("teacher: {delay_s: 1, delay_s: 2}\n", "teacher.delay_s (line 1): duplicate key"),
    ("n_games: " + "[" * 40 + "]" * 40 + "\n", "nested deeper than 32 levels"),
    ("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"a{i}: &a{i} [{', '.join(['*a' + (str(i - 1) if i > 1 else '')] * 10)}]\n"
        for i in range(1, 6)), "aliases expand to more than 100,000 values"),
    ("tags: &t [x, *t]\n", "refers to a value that contains it"),
    ("a: " + ", ".join(["*x"] * 101) + "\n", "line 1: "),  # an undefined alias: YAML's error
])
def test_yaml_limits(tmp_path: Path, text: str, expected: str) -> None:
    msg = error_of(write(tmp_path, text))
    assert expected in msg, msg


def test_yaml_limits_aliases_and_size(tmp_path: Path) -> None:
    many = "x: &x 1\ntags: [" + ", ".join(["*x"] * 101) + "]\n"
    assert "more than 100 aliases" in error_of(write(tmp_path, many))
    huge = write(tmp_path, "seed: 1\n# " + "x" * (1 << 20) + "\n")
    assert error_of(huge) == f"{huge}: larger than 1024 KiB (not a config or board file?)"


def test_exponent_floats_are_numbers(tmp_path: Path) -> None:
    """1e-3 is a number (YAML 1.2), as a user means it, in files and --set alike."""
    cfg, _ = load_config(write(tmp_path, BASE.replace("delay_s: 0.5", "delay_s: 5e-1")), Toy)
    assert cfg.teacher.delay_s == 0.5
    cfg, _ = load_config(write(tmp_path, BASE), Toy, overrides=["teacher.delay_s=2.5E+0"])
    assert cfg.teacher.delay_s == 2.5


@pytest.mark.parametrize("override, expected", [
    ("n_games=true", "--set n_games: expected a number, got true"),
    ('n_games="3"', "--set n_games: expected a number, got '3'"),
    ("teacher.name=3", "--set teacher.name: Input should be a valid string"),
])
def test_no_silent_coercion(tmp_path: Path, override: str, expected: str) -> None:
    assert error_of(write(tmp_path, BASE), overrides=[override]).startswith(expected)


class Flags(StrictModel):
    enabled: bool = False
    count: int = 1


def test_bool_from_number_refused(tmp_path: Path) -> None:
    path = write(tmp_path, "enabled: 1\n")
    with pytest.raises(ConfigError, match=r"enabled \(line 1\): expected true or false, got 1"):
        load_config(path, Flags)


def test_catch_all_bounds(tmp_path: Path) -> None:
    msg = error_of(write(tmp_path, BASE), overrides=["n_games=10000000"])
    assert msg == "--set n_games: 10,000,000 is more than any count here may be (1,000,000)"
    msg = error_of(write(tmp_path, BASE), overrides=["teacher.delay_s=1e300"])
    assert msg.startswith("--set teacher.delay_s: 1e+300 is larger than any quantity")


class Gear(StrictModel):
    teeth: int = 10
    ratio: float = 1.0
    limited: int = Field(5, le=10**9)  # its own bound replaces the catch-all


class Machine(StrictModel):
    gears: list[Gear] = []
    gear: Gear = Gear()


def test_registered_limits_and_cross_checks(tmp_path: Path) -> None:
    from experiments.schema import cross_check, limit

    limit(Gear, teeth=(3, 100))
    cross_check(Gear, lambda g: None if g.teeth * g.ratio <= 200 else ("ratio", "too fast"))
    with pytest.raises(TypeError, match="no field nope"):
        limit(Gear, nope=(0, 1))
    path = write(tmp_path, "gears: [{teeth: 50}, {teeth: 500}]\n")
    with pytest.raises(ConfigError, match=r"gears.1.teeth \(line 1\): must be between 3 and 100"):
        load_config(path, Machine)
    with pytest.raises(ConfigError, match=r"--set gear.ratio: too fast"):
        load_config(write(tmp_path, "{}\n"), Machine, overrides=["gear.ratio=30"])
    cfg, _ = load_config(write(tmp_path, "{}\n"), Machine, overrides=["gear.limited=100000000"])
    assert cfg.gear.limited == 10**8


class Window(StrictModel):
    lo: float = 0.0
    hi: float = 1.0

    @pydantic.model_validator(mode="after")
    def _order(self) -> Window:
        if self.lo >= self.hi:
            raise ValueError(f"hi: {self.hi:g} is not above lo {self.lo:g}")
        return self


class Outer(StrictModel):
    window: Window = Window()


def test_validator_message_goes_to_the_key_it_names(tmp_path: Path) -> None:
    path = write(tmp_path, "window:\n  lo: 0.5\n  hi: 0.2\n")
    assert error_of_model(path, Outer) == f"{path}: window.hi (line 3): 0.2 is not above lo 0.5"
    msg = error_of_model(write(tmp_path, "{}\n"), Outer, overrides=["window.hi=-1"])
    assert msg == "--set window.hi: -1 is not above lo 0"


def test_did_you_mean(tmp_path: Path) -> None:
    msg = error_of(write(tmp_path, BASE), overrides=["teacher.nmae=x"])
    assert msg == "--set teacher.nmae: unknown key (did you mean name?)"
    assert error_of(write(tmp_path, BASE), overrides=["zzz=1"]) == "--set zzz: unknown key"
    msg = error_of_model(write(tmp_path, "gears: [{teth: 3}]\n"), Machine)
    assert msg.endswith("gears.0.teth (line 1): unknown key (did you mean teeth?)")


def test_repeated_entries_refused() -> None:
    from experiments.config import distinct

    class Lists(StrictModel):
        xs: list[int] = []
        check = pydantic.field_validator("xs")(distinct)

    assert Lists(xs=[1, 2]).xs == [1, 2]
    with pytest.raises(pydantic.ValidationError, match=r"each entry once \(2 is given twice\)"):
        Lists(xs=[1, 2, 2])


def test_read_config_data_reads_a_pipe_once(tmp_path: Path) -> None:
    """``--config <(...)``: a pipe can be read once; every later reader gets the same text."""
    import os
    import threading

    from experiments.config import read_config_data

    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    writer = threading.Thread(target=lambda: fifo.write_text(BASE), daemon=True)
    writer.start()
    assert read_config_data(fifo)["n_games"] == 10
    writer.join(5)
    cfg, _ = load_config(fifo, Toy)  # the second read: from what the first one kept
    assert cfg.n_games == 10


def test_describe_lists_keys_types_defaults_and_bounds() -> None:
    from experiments.maze.config import DemosConfig
    from experiments.schema import describe

    rows = {r["key"]: r for r in describe(DemosConfig)}
    assert rows["physics"]["type"] == "section"
    assert rows["physics.substeps"] == {"key": "physics.substeps", "type": "int", "default": 4,
                                        "bounds": "between 1 and 100"}
    assert rows["n_games"]["bounds"] == ">= 1, <= 10,000"
    assert rows["accept.min_time_s"]["type"] == "float or null"
    assert rows["physics.engine"]["type"] == "pymunk | compiled"
    assert "size <= 1e+06" in rows["teacher.brake_cm_s2"]["bounds"]


def error_of_model(path: Path, model: type, **kwargs) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(path, model, **kwargs)
    return str(info.value)
