"""The layers hold: checked on the source with ``ast``, nothing is imported.

Rules, over every ``.py`` file under the product (cli/ common/ sim/ learn/ experiments/), the
tools beside it (bench/: speed measurements; diagnostics/) and tests/, and every import in it
(also those inside functions, and relative imports resolved; the tests' helper modules, on their
path as ``oracles``, ``engine_toy``, are named ``tests.*`` here):

* ``sim`` and ``learn`` never import each other; ``common`` imports no other layer;
* nothing imports ``cli`` (except ``cli`` itself and the tests);
* the product imports no tool and no test; bench/ and diagnostics/ import neither each other
  nor the tests;
* no import cycles between modules (a function-level import is an edge like any other);
* no private names (leading underscore) imported from another module (the tests may: they
  exercise private helpers directly);
* one strict pydantic config base: ``extra="forbid"`` is set in the listed base classes only;
* every folder of a package (product and tools) has an ``__init__.py``.

Each failing rule prints its offending edges as ``importer -> imported``.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PRODUCT = ("cli", "common", "sim", "learn", "experiments")
TOOLS = ("bench", "diagnostics")
TESTS = "tests"
PACKAGES = (*PRODUCT, *TOOLS)
# What tests/conftest.py puts on the path: the top-level names of the modules and packages in
# tests/ (``import oracles.lwpr_numpy`` is tests/oracles/lwpr_numpy.py).
TEST_TOPS = {p.stem for p in (ROOT / TESTS).glob("*.py")} | {
    p.name for p in (ROOT / TESTS).iterdir() if (p / "__init__.py").exists()}

# Known violations not fixed yet, as (importer, imported) module pairs. Each is a debt: remove the
# entry when the code is fixed (test_allow_list_is_current fails on a stale entry). A violation
# not listed here fails the test.
ALLOWED_EDGES: set[tuple[str, str]] = set()

# The class that may set ``extra="forbid"``: the strict config base.
STRICT_BASES = {"common.params.Params"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def _sources() -> dict[str, tuple[Path, ast.Module]]:
    out = {}
    for pkg in (*PACKAGES, TESTS):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[_module_name(path)] = (path, ast.parse(path.read_text(), filename=str(path)))
    return out


def _is_package(name: str) -> bool:
    return _sources()[name][0].name == "__init__.py"


def _resolve(importer: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = importer.split(".")
    if not _is_package(importer):
        base.pop()
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _project(name: str) -> bool:
    return name.split(".")[0] in PACKAGES or name.split(".")[0] in TEST_TOPS


def _canonical(importer: str, name: str) -> str:
    """*name* as this test names modules: a test helper imported by its path name gets the
    ``tests.`` prefix (only the tests import them so)."""
    if _top(importer) == TESTS and name.split(".")[0] in TEST_TOPS:
        return f"{TESTS}.{name}"
    return name


@cache
def _imports() -> list[tuple[str, str, str | None, int]]:
    """(importer, imported module, imported name or None, line) for every project import."""
    mods = _sources()
    out = []
    for importer, (_path, tree) in mods.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if _project(alias.name):
                        out.append((importer, _canonical(importer, alias.name), None,
                                    node.lineno))
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(importer, node)
                if not _project(target):
                    continue
                target = _canonical(importer, target)
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    if sub in mods:  # ``from pkg import module``
                        out.append((importer, sub, None, node.lineno))
                    else:
                        out.append((importer, target, alias.name, node.lineno))
    return out


def _edges() -> set[tuple[str, str]]:
    return {(a, b) for a, b, _name, _line in _imports() if a != b}


def _top(name: str) -> str:
    return name.split(".")[0]


def _report(bad: set[tuple[str, str]], what: str) -> str:
    bad -= ALLOWED_EDGES
    return f"{what}:\n" + "\n".join(f"  {a} -> {b}" for a, b in sorted(bad))


def test_allow_list_is_current():
    """Every allowed violation still exists: a fixed one leaves the list."""
    known = _edges() | {(a, f"{b}.{n}") for a, b, n, _l in _imports() if n is not None}
    stale = ALLOWED_EDGES - known
    assert not stale, f"fixed, remove from ALLOWED_EDGES: {sorted(stale)}"


def test_every_import_resolves_to_a_module():
    mods = _sources()
    missing = {(a, b) for a, b, _n, _l in _imports() if b not in mods}
    assert not missing, _report(missing, "imports of modules that do not exist")


def test_sim_and_learn_never_import_each_other():
    bad = {(a, b) for a, b in _edges() if {_top(a), _top(b)} == {"sim", "learn"}}
    assert not bad - ALLOWED_EDGES, _report(bad, "sim <-> learn imports")


def test_common_imports_no_layer():
    bad = {(a, b) for a, b in _edges() if _top(a) == "common" and _top(b) != "common"}
    assert not bad - ALLOWED_EDGES, _report(bad, "common/ importing a layer")


def test_nothing_imports_cli():
    bad = {(a, b) for a, b in _edges() if _top(b) == "cli" and _top(a) not in ("cli", TESTS)}
    assert not bad - ALLOWED_EDGES, _report(bad, "imports of cli/")


def test_the_product_imports_no_tool_and_no_test():
    bad = {(a, b) for a, b in _edges() if _top(a) in PRODUCT and _top(b) not in PRODUCT}
    assert not bad - ALLOWED_EDGES, _report(bad, "the product importing bench/diagnostics/tests")


def test_tools_import_neither_each_other_nor_the_tests():
    bad = {(a, b) for a, b in _edges()
           if _top(a) in TOOLS and _top(b) != _top(a) and _top(b) in (*TOOLS, TESTS)}
    assert not bad - ALLOWED_EDGES, _report(bad, "bench/diagnostics importing each other or tests")


def test_sim_and_learn_import_no_experiments():
    bad = {(a, b) for a, b in _edges()
           if _top(a) in ("sim", "learn") and _top(b) in ("experiments", "cli")}
    assert not bad - ALLOWED_EDGES, _report(bad, "sim/learn importing experiments/cli")


def test_no_private_names_from_another_module():
    bad = {(a, f"{b}.{name}") for a, b, name, _line in _imports()
           if a != b and name is not None and name.startswith("_") and _top(a) != TESTS}
    bad |= {(a, b) for a, b in _edges()
            if any(p.startswith("_") for p in b.split(".")) and _top(a) != TESTS}
    assert not bad - ALLOWED_EDGES, _report(bad, "private names imported from another module")


def _cycles(edges: set[tuple[str, str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    graph: dict[str, list[str]] = {}
    for a, b in edges:
        graph.setdefault(a, []).append(b)
        graph.setdefault(b, [])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return comps


def test_no_import_cycles():
    edges = _edges() - ALLOWED_EDGES
    # An edge to a package means its ``__init__`` runs; a package importing its own submodules
    # (a re-export) is not a cycle with a submodule that imports a sibling through the package.
    comps = _cycles(edges)
    lines = []
    for comp in comps:
        members = set(comp)
        lines += [f"  {a} -> {b}" for a, b in sorted(edges) if a in members and b in members]
        lines.append("  --")
    assert not comps, "import cycles (edges inside each cycle):\n" + "\n".join(lines)


def _sets_extra_forbid(cls: ast.ClassDef) -> bool:
    for node in ast.walk(cls):
        if isinstance(node, ast.keyword) and node.arg == "extra":
            if isinstance(node.value, ast.Constant) and node.value.value == "forbid":
                return True
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values, strict=True):
                if (isinstance(k, ast.Constant) and k.value == "extra"
                        and isinstance(v, ast.Constant) and v.value == "forbid"):
                    return True
    return False


def _strict_classes() -> dict[str, ast.ClassDef]:
    out = {}
    for mod, (_path, tree) in _sources().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and _sets_extra_forbid(node):
                out[f"{mod}.{node.name}"] = node
    return out


def test_one_strict_config_base():
    found = _strict_classes()
    extra = set(found) - STRICT_BASES
    assert not extra, "classes that set extra='forbid' instead of deriving from the base:\n" + (
        "\n".join(f"  {c}" for c in sorted(extra)))
    assert STRICT_BASES <= set(found), f"the strict base is gone: {sorted(STRICT_BASES)}"


def test_every_package_folder_has_an_init():
    missing = []
    for pkg in PACKAGES:
        for folder in [ROOT / pkg, *(p for p in (ROOT / pkg).rglob("*") if p.is_dir())]:
            if folder.name == "__pycache__" or not any(folder.glob("*.py")):
                continue
            if not (folder / "__init__.py").exists():
                missing.append(str(folder.relative_to(ROOT)))
    assert not missing, f"package folders without __init__.py: {missing}"
