"""YAML for every file a user hands the project (configs, boards, worlds): safe, bounded, strict.

PyYAML's ``safe_load`` takes a duplicate key silently (the last one wins, hiding a typo),
expands aliases without limit (a few lines of anchors make billions of values: an "alias
bomb") and recurses once per nesting level (a deep enough file raises RecursionError). Here a
file is refused, with a one-line :class:`YamlError`, when it is larger than ``MAX_BYTES``,
nests deeper than ``MAX_DEPTH``, has more than ``MAX_ALIASES`` aliases, expands to more than
``MAX_VALUES`` values, refers to itself, or gives a key twice in one mapping. No file of this
project comes near any limit (the largest config has a few hundred values, five levels deep).
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml

MAX_BYTES = 1 << 20
MAX_DEPTH = 32
MAX_ALIASES = 100
MAX_VALUES = 100_000

KeyPath = tuple[str, ...]

# Text of files that can be read only once (``--config <(cat file)``: a pipe), by path, so a
# second reader in the same process (a sweep reads its config twice) gets the same text.
_ONCE: dict[str, str] = {}


class YamlError(ValueError):
    """A YAML text refused; ``str()`` is one line without the file's name (the caller's)."""


def _line(node: yaml.Node | None) -> str:
    return f"line {node.start_mark.line + 1}: " if node is not None else ""


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader whose composer counts nesting depth and aliases as it goes, and which reads
    ``1e-3`` and ``1e308`` as numbers (YAML 1.2; PyYAML's 1.1 rules need a dot, so they were
    strings that pydantic then parsed as floats, past the checks on the YAML's numbers)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                mark = self.peek_event().start_mark
                raise YamlError(f"line {mark.line + 1}: more than {MAX_ALIASES} aliases")
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise YamlError(f"line {mark.line + 1}: nested deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


_BoundedLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:\.[0-9]+|[0-9][0-9_]*(?:\.[0-9_]*)?)[eE][-+]?[0-9]+$"),
    list("-+.0123456789"))


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def _check_expansion(root: yaml.Node) -> None:
    """Values and depth the node graph has once its aliases are expanded (an iterative
    post-order walk: a recursive one would itself overflow on what it is meant to catch)."""
    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    ancestors: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, finished = stack.pop()
        key = id(node)
        if finished:
            kids = _children(node)
            size[key] = 1 + sum(size[id(c)] for c in kids)
            depth[key] = 1 + max((depth[id(c)] for c in kids), default=0)
            ancestors.discard(key)
            if size[key] > MAX_VALUES:
                raise YamlError(f"{_line(node)}its aliases expand to more than {MAX_VALUES:,} "
                                "values")
            if depth[key] > MAX_DEPTH:
                raise YamlError(f"{_line(node)}its aliases nest deeper than {MAX_DEPTH} levels")
            continue
        if key in size:
            continue
        ancestors.add(key)
        stack.append((node, True))
        for child in _children(node):
            if id(child) in ancestors:
                raise YamlError(f"{_line(child)}an alias refers to a value that contains it")
            if id(child) not in size:
                stack.append((child, False))


def _collect_lines(node: yaml.Node, path: KeyPath, out: dict[KeyPath, int]) -> None:
    """The line of every mapping key and sequence item; a key given twice is an error."""
    if isinstance(node, yaml.MappingNode):
        seen: set[str] = set()
        for key_node, value_node in node.value:
            name = str(key_node.value)
            key = (*path, name)
            line = key_node.start_mark.line + 1
            if name in seen:
                raise YamlError(f"{'.'.join(key)} (line {line}): duplicate key")
            seen.add(name)
            out[key] = line
            _collect_lines(value_node, key, out)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            key = (*path, str(i))
            out[key] = item.start_mark.line + 1
            _collect_lines(item, key, out)


def parse_yaml(text: str) -> tuple[Any, dict[KeyPath, int]]:
    """Parse *text* within the limits; return the data and each key path's 1-based line.

    Raises :class:`YamlError` (one line, naming the line where it can).
    """
    if len(text.encode("utf-8", errors="surrogatepass")) > MAX_BYTES:
        raise YamlError(f"larger than {MAX_BYTES // 1024} KiB (not a config or board file?)")
    loader = _BoundedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None, {}
        _check_expansion(node)
        lines: dict[KeyPath, int] = {}
        _collect_lines(node, (), lines)
        return loader.construct_document(node), lines
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = exc.problem or exc.context or "invalid YAML"
        raise YamlError(f"{where}{' '.join(str(problem).split())}") from None
    except yaml.YAMLError as exc:
        raise YamlError(f"invalid YAML: {' '.join(str(exc).split())}") from None
    finally:
        loader.dispose()


def read_text(path: str | Path) -> str:
    """A user's text file, read at most ``MAX_BYTES`` (+1) into memory; a pipe is read once.

    Raises OSError (FileNotFoundError, IsADirectoryError, ...), UnicodeDecodeError, or
    :class:`YamlError` if the file is too large.
    """
    path = Path(path)
    key = str(path)
    if key in _ONCE:
        return _ONCE[key]
    mode = os.stat(path).st_mode
    if stat.S_ISDIR(mode):
        raise IsADirectoryError(21, "Is a directory", key)
    with open(path, "rb") as fh:
        data = fh.read(MAX_BYTES + 1)
    if len(data) > MAX_BYTES:
        raise YamlError(f"larger than {MAX_BYTES // 1024} KiB (not a config or board file?)")
    text = data.decode("utf-8")
    if not stat.S_ISREG(mode):
        _ONCE[key] = text
    return text


def load_yaml_file(path: str | Path) -> tuple[Any, dict[KeyPath, int]]:
    """:func:`read_text` then :func:`parse_yaml`."""
    return parse_yaml(read_text(path))
