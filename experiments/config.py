"""YAML experiment configs: scale presets, ``--set`` overrides, pydantic validation.

Every error is a :class:`ConfigError` whose message is one line naming where the bad value
came from (the file and key path, the preset, or the ``--set`` override).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import pydantic

from common.params import Params
from common.yaml_safe import YamlError, parse_yaml, read_text
from experiments.schema import bound_errors, coercion_errors, unknown_key_hint

SCALES: tuple[str, ...] = ("smoke", "quick", "paper")
# The CLI's default scale: a config without a ``scales:`` section runs its base values under
# it (a small hand-written config need not define presets); any other scale must be defined.
DEFAULT_SCALE = "quick"

Path_ = tuple[str, ...]
M = TypeVar("M", bound=pydantic.BaseModel)

# Where a value came from: ("file", None), ("scale", "<name>") or ("set", "<override text>").
_Source = tuple[str, str | None]


class ConfigError(Exception):
    """A bad config; ``str()`` is a single line naming the file/override and key path."""

    def __init__(self, message: str) -> None:
        # Collapse any multi-line text (YAML snippets, pydantic details) to one line.
        super().__init__(" ".join(part.strip() for part in str(message).splitlines()).strip())


# The base for experiment configs is the project's one strict base: unknown keys are errors,
# instances are immutable, and numbers are finite (an inf weight or NaN time would run and give
# nonsense).
StrictModel = Params


def distinct(cls: type, items: list | None) -> list | None:
    """A field validator (``field_validator("key")(distinct)``): each entry of a list once.
    A repeated entry would run the same units twice under one name, or label two sweep points
    alike. ``None`` (an optional list left unset) passes."""
    if items is None:
        return items
    seen: list[Any] = []
    for item in items:
        if item in seen:
            raise ValueError(f"each entry once ({json.dumps(item, default=str)} is given twice)")
        seen.append(item)
    return items


class Override(str):
    """A ``KEY=VALUE`` override that knows which option or file to blame for a bad value.

    A plain ``str`` override is blamed on ``--set <key>``; ``Override("seed=-1", "--seed")``
    on ``--seed``, ``Override("a.b=2", "--grid a.b")`` on ``--grid a.b``. Being a ``str``, it
    goes wherever override texts go (tuples of them are concatenated by callers).
    """

    blame: str | None

    def __new__(cls, text: str, blame: str | None = None) -> Override:
        obj = super().__new__(cls, text)
        obj.blame = blame
        return obj


def _dotted(path: Iterable[Any]) -> str:
    return ".".join(str(p) for p in path)


def _read_yaml(path: Path) -> tuple[Any, dict[Path_, int]]:
    """Parse *path* within the YAML limits (``common.yaml_safe``: size, depth, aliases,
    duplicate keys); return the data and a map from key path to 1-based line number."""
    label = str(path)
    try:
        text = read_text(path)
    except FileNotFoundError:
        raise ConfigError(f"{label}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{label}: is a directory, not a config file") from None
    except YamlError as exc:
        raise ConfigError(f"{label}: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{label}: cannot read: {exc}") from None
    try:
        return parse_yaml(text)
    except YamlError as exc:
        raise ConfigError(f"{label}: {exc}") from None


def read_config_data(path: str | Path) -> Any:
    """A config file's data as :func:`load_config` reads it (ConfigError naming the file):
    for code that must look at a file before knowing its schema (``maze sweep``)."""
    return _read_yaml(Path(path))[0]


def _merge(base: dict, over: Mapping, source: _Source, prov: dict[Path_, _Source],
           path: Path_ = ()) -> dict:
    """Deep-merge *over* into a copy of *base*, recording the source of each set path."""
    out = dict(base)
    for key, value in over.items():
        sub = (*path, str(key))
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(dict(out[key]), value, source, prov, sub)
        else:
            out[key] = copy.deepcopy(value)
            _mark(value, source, prov, sub)
    prov.setdefault(path, source)
    return out


def _mark(value: Any, source: _Source, prov: dict[Path_, _Source], path: Path_) -> None:
    """Attribute *path* and everything below it to *source* (replacing older attributions)."""
    for old in [p for p in prov if p[: len(path)] == path]:
        del prov[old]
    prov[path] = source
    if isinstance(value, Mapping):
        for key, item in value.items():
            _mark(item, source, prov, (*path, str(key)))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _mark(item, source, prov, (*path, str(i)))


def _blame(text: str, key: str) -> str:
    """Who supplied an override: its own blame, else ``--set <key>``."""
    blame = getattr(text, "blame", None)
    return blame if blame is not None else f"--set {key}"


def _parse_override(text: str) -> tuple[list[str], Any]:
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep:
        raise ConfigError(f"{_blame(text, text)}: expected KEY=VALUE")
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ConfigError(f"{_blame(text, text)}: bad key {key!r}")
    try:
        value, _ = parse_yaml(raw)
    except YamlError as exc:
        raise ConfigError(f"{_blame(text, key)}: cannot parse value {raw!r}: {exc}") from None
    return parts, value


def _apply_override(data: dict, text: str, prov: dict[Path_, _Source]) -> dict:
    parts, value = _parse_override(text)
    blame = _blame(text, ".".join(parts))
    source: _Source = ("set", blame)
    data = copy.deepcopy(data)
    node = data
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
            # A mapping the override created is the override's: an unknown key there
            # (``--set foo.bar=1``: "foo" unknown) must blame it, not the config file.
            _mark({}, source, prov, tuple(parts[: i + 1]))
        elif not isinstance(child, dict):
            raise ConfigError(f"{blame}: {'.'.join(parts[: i + 1])} is not a mapping")
        node = child
    node[parts[-1]] = copy.deepcopy(value)
    _mark(value, source, prov, tuple(parts))
    return data


def _non_finite(data: Any, path: Path_ = ()) -> list[dict[str, Any]]:
    """pydantic-style errors for every inf/NaN number in *data* (e.g. YAML ``.inf``), so
    also models this package does not define (learner constants) get only finite values."""
    if isinstance(data, float) and not math.isfinite(data):
        return [{"loc": path, "msg": f"must be a finite number, got {data}",
                 "type": "finite_number"}]
    if isinstance(data, Mapping):
        return [e for k, v in data.items() for e in _non_finite(v, (*path, str(k)))]
    if isinstance(data, list | tuple):
        return [e for i, v in enumerate(data) for e in _non_finite(v, (*path, str(i)))]
    return []


def _error_message(err: Mapping[str, Any], label: str, prov: dict[Path_, _Source],
                   lines: dict[Path_, int]) -> str:
    """One line for one pydantic error, attributed to the file body, a preset or ``--set``."""
    loc: Path_ = tuple(str(p) for p in err.get("loc", ()))
    msg = str(err.get("msg", "invalid"))
    msg = msg.removeprefix("Value error, ")  # pydantic's wrapping of a validator's message
    # The longest recorded prefix of the error location says who supplied the value.
    source: _Source = ("file", None)
    exact = False
    for n in range(len(loc), -1, -1):
        if loc[:n] in prov:
            source, exact = prov[loc[:n]], n == len(loc)
            break
    dotted = _dotted(loc) or "(top level)"
    kind, name = source
    if kind != "set" and loc:
        # A check of a whole section (both ends of a window) failing after an override
        # inside it: the override made it fail, so it is the one to name.
        below = [s for p, s in prov.items() if p[: len(loc)] == loc and s[0] == "set"]
        if below:
            return f"{below[-1][1]}: {msg}"
    if kind == "set":
        # A plain --set names the failing key itself (it may lie below the one set).
        if name is None or name.startswith("--set "):
            return f"--set {dotted}: {msg}"
        return f"{name}: {msg}"
    full = ("scales", name, *loc) if kind == "scale" else loc
    shown = _dotted(full) or "(top level)"
    line = lines.get(full) if exact else None
    where = f" (line {line})" if line is not None else ""
    return f"{label}: {shown}{where}: {msg}"


def _data_loc(data: Any, loc: Iterable[Any]) -> Path_:
    """*loc* without pydantic's union-member tags (``init_D.constrained-float``): only the
    keys and indices that exist in *data*, plus a final key that does not (a missing one)."""
    out: list[str] = []
    node = data
    parts = [str(p) for p in loc]
    for i, part in enumerate(parts):
        if isinstance(node, Mapping):
            if part in node:
                node = node[part]
            elif i == len(parts) - 1 or not any(p in node for p in parts[i + 1:]):
                out.append(part)  # a missing key (or an unknown one): name it and stop
                break
            else:
                continue  # a tag between two keys
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            if isinstance(node, list | Mapping):
                continue
            break  # below a scalar: only tags
        out.append(part)
    return tuple(out)


_KEYED = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z0-9_-]+)*): (.+)$")


def _relocate(err: Mapping[str, Any], data: Any) -> dict[str, Any]:
    """A model validator's ``"key.path: what"`` message moved to the key it names, so it is
    attributed like a field error (``--set run_variants: ...``, not the file's top level)."""
    err = dict(err)
    msg = str(err.get("msg", "")).removeprefix("Value error, ")
    match = _KEYED.match(msg)
    if match is None:
        return err
    node: Any = data
    loc = tuple(str(p) for p in err.get("loc", ()))
    for part in loc:
        node = node.get(part) if isinstance(node, Mapping) else None
    parts = match.group(1).split(".")
    taken: list[str] = []
    for part in parts:
        if not isinstance(node, Mapping) or part not in node:
            break
        node = node[part]
        taken.append(part)
    if not taken:
        return err
    rest = ".".join(parts[len(taken):])
    err.update(loc=(*loc, *taken), msg=f"{rest}: {match.group(2)}" if rest else match.group(2))
    return err


def _validate(model: type[M], data: dict, label: str, prov: dict[Path_, _Source],
              lines: dict[Path_, int]) -> M:
    errors: list[Mapping[str, Any]] = list(_non_finite(data))
    instance = None
    try:
        instance = model.model_validate(data)
    except pydantic.ValidationError as exc:
        for e in exc.errors():
            e = _relocate({**e, "loc": _data_loc(data, e["loc"])}, data)
            if e.get("type") == "extra_forbidden":
                e["msg"] = "unknown key" + unknown_key_hint(model, tuple(e["loc"]))
            errors.append(e)
    if not errors and instance is not None:
        # What pydantic accepted may still be the wrong kind (true for 1) or out of bounds.
        errors = coercion_errors(data, instance) or bound_errors(instance)
    if errors:
        # For a value that matches no member of a union (a number or a list), the error
        # deepest inside it says most ("norm_in.1: greater than 0", not "a valid number").
        head = tuple(errors[0]["loc"])
        same = [e for e in errors if tuple(e["loc"])[: len(head)] == head]
        first = _error_message(max(same, key=lambda e: len(e["loc"])), label, prov, lines)
        # Count the other places with errors, not each union member's complaint about one.
        others = {tuple(e["loc"]) for e in errors} - {tuple(e["loc"]) for e in same}
        more = f" (+{len(others)} more)" if others else ""
        raise ConfigError(first + more) from None
    assert instance is not None
    return instance


def load_config(
    path: str | Path,
    model: type[M],
    *,
    scale: str | None = None,
    overrides: Iterable[str] = (),
) -> tuple[M, dict]:
    """Load *path*, merge the *scale* preset and ``KEY=VALUE`` overrides, validate with *model*.

    Returns the validated model and its resolved JSON-able dict. *scale* must be a preset the
    file defines (``None``: the file's base values, no preset; a file without ``scales:``
    also runs them under DEFAULT_SCALE). The base values alone and
    every preset in the file are validated too (not only *scale*), so a typo in an unused
    preset, or a bad base value every preset overrides, is still caught. An override may be
    an :class:`Override` naming the option to blame.
    """
    path = Path(path)
    label = str(path)
    if scale is not None and scale not in SCALES:
        raise ConfigError(f"unknown scale {scale!r} (expected one of {', '.join(SCALES)})")
    overrides = tuple(overrides)
    for text in overrides:  # Fail on malformed --set before reading anything.
        _parse_override(text)

    data, lines = _read_yaml(path)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{label}: top level must be a mapping, got {type(data).__name__}")
    base = dict(data)
    presets = base.pop("scales", None) or {}
    if not isinstance(presets, dict):
        raise ConfigError(f"{label}: scales (line {lines.get(('scales',))}): must be a mapping")
    for name, preset in presets.items():
        where = f"scales.{name} (line {lines.get(('scales', str(name)))})"
        if name not in SCALES:
            raise ConfigError(f"{label}: {where}: unknown scale (expected {', '.join(SCALES)})")
        if preset is not None and not isinstance(preset, dict):
            raise ConfigError(f"{label}: {where}: must be a mapping")
    def resolve(name: str | None) -> tuple[dict, dict[Path_, _Source]]:
        prov: dict[Path_, _Source] = {}
        merged = _merge({}, base, ("file", None), prov)
        if name is not None:
            merged = _merge(merged, presets.get(name) or {}, ("scale", name), prov)
        for text in overrides:
            merged = _apply_override(merged, text, prov)
        return merged, prov

    if scale is not None and scale not in presets and (presets or scale != DEFAULT_SCALE):
        # Running the base values under the name of a preset would mislabel every result.
        # A wrong key in the file is the more basic error: reported first.
        merged, prov = resolve(None)
        _validate(model, merged, label, prov, lines)
        defined = ", ".join(str(n) for n in presets) or "none"
        raise ConfigError(f"{label}: scales: no {scale!r} preset (the file defines: {defined}; "
                          f"add scales: {{{scale}: {{}}}} to run its base values as {scale})")

    # The chosen scale first, so the error most relevant to this run is the one reported;
    # then the other presets and the base values alone (None).
    chosen: M | None = None
    others = [s for s in SCALES if s in presets and s != scale]
    # (a scale the file does not define runs the base values: validated once, as the scale)
    for name in (scale, *others, *([None] if scale in presets else [])):
        merged, prov = resolve(name if name in presets else None)
        instance = _validate(model, merged, label, prov, lines)
        if name == scale:
            chosen = instance
    assert chosen is not None
    return chosen, chosen.model_dump(mode="json")


def config_hash(resolved: dict) -> str:
    """Short stable hash of a resolved config: sha256 of sorted-key JSON, first 16 hex chars."""
    text = json.dumps(resolved, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
