"""The docs stay in their three kinds: reference pages short and current, results generated,
history in dated journal pages; and the reports never cite issue or commit numbers.

Reference pages are README.md and every docs/ page outside docs/journal/. In their prose
(outside code blocks, code spans, HTML comments and generated blocks) there are no decimal
numbers or percentages: a measured
figure belongs to a report (and reaches a page through a generated block) or to the journal, and
a parameter is written as code, next to its key. Nor are there dates or "Nth session"
mentions, which mark history. Every relative link in README.md and docs/ (journal included)
resolves.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
JOURNAL = DOCS / "journal"
REFERENCE = [ROOT / "README.md",
             *sorted(p for p in DOCS.rglob("*.md") if JOURNAL not in p.parents)]
ALL_PAGES = [*REFERENCE, *sorted(JOURNAL.glob("*.md"))]

GENERATED = re.compile(r"<!-- generated:(?P<name>[\w-]+) -->.*?<!-- /generated:(?P=name) -->",
                       re.S)
FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.S | re.M)
COMMENT = re.compile(r"<!--.*?-->", re.S)
CODE_SPAN = re.compile(r"(`+)(?!`).*?(?<!`)\1(?!`)", re.S)
LINK = re.compile(r"\[(?P<text>[^\]]*)\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
DECIMAL = re.compile(r"(?<![\w.])[+-]?\d[\d,]*\.\d+(?![\w.]*\w)")
PERCENT = re.compile(r"\d\s?%")
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
ORDINALS = ("first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|eleventh|"
            "twelfth|thirteenth|fourteenth|fifteenth|\\d+(?:st|nd|rd|th)|this|last|previous")
SESSION = re.compile(rf"\b(?:{ORDINALS})\s+session\b", re.I)
ISSUE = re.compile(r"\bissues?\s+#?\d+", re.I)
# A commit hash: 7-40 hex digits holding both a digit and a letter.
COMMIT = re.compile(r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b")
JOURNAL_NAME = re.compile(r"\d{4}-\d{2}-\d{2}-[a-z0-9]+(?:-[a-z0-9]+)*\.md")


def _indented_code(text: str) -> str:
    """Drop indented code blocks: lines indented 4+ spaces after a blank line (not list text)."""
    out, in_code, prev_blank = [], False, True
    for line in text.split("\n"):
        if line.startswith("    ") and (in_code or prev_blank):
            in_code = True
            out.append("")
            continue
        in_code = in_code and not line.strip()
        prev_blank = not line.strip()
        out.append(line)
    return "\n".join(out)


def prose(text: str) -> str:
    """The page's prose: no generated blocks, comments, code blocks, code spans, link targets."""
    text = GENERATED.sub("", text)
    text = COMMENT.sub("", text)
    text = FENCE.sub("", text)
    text = _indented_code(text)
    text = CODE_SPAN.sub("", text)
    return LINK.sub(lambda m: m.group("text"), text)


def _hits(pattern: re.Pattern, page: Path) -> list[str]:
    text = prose(page.read_text())
    return [f"{page.relative_to(ROOT)}:{text[:m.start()].count(chr(10)) + 1}: {m.group(0)!r}"
            for m in pattern.finditer(text)]


def test_prose_filter_keeps_only_prose() -> None:
    page = ("Keep 1.5 here. `drop 2.5` and ``drop `3.5` too``\n\n```\n4.5\n```\n\n"
            "    5.5 indented code\n\n- a list\n    6.5 list text\n"
            "<!-- generated:status -->\n7.5\n<!-- /generated:status -->\n"
            "[see 8.5](journal/2026-12-17-x.md)")
    kept = prose(page)
    assert DECIMAL.findall(kept) == ["1.5", "6.5", "8.5"]
    assert not DATE.search(kept)
    assert SESSION.search("the Eleventh session found") and not SESSION.search("trainer sessions")
    assert DECIMAL.findall("v1.2.3 or 3.x, but 0.79 and -1,234.5") == ["0.79", "-1,234.5"]
    assert COMMIT.search("commit c185572 ") and not COMMIT.search("deadbeef 1234567 ")


@pytest.mark.parametrize("page", REFERENCE, ids=lambda p: str(p.relative_to(ROOT)))
def test_reference_pages_hold_no_hand_typed_results(page: Path) -> None:
    hits = _hits(DECIMAL, page) + _hits(PERCENT, page)
    assert not hits, ("results belong in a generated block or the journal, parameters in code "
                      "spans:\n" + "\n".join(hits))


@pytest.mark.parametrize("page", REFERENCE, ids=lambda p: str(p.relative_to(ROOT)))
def test_reference_pages_hold_no_history_markers(page: Path) -> None:
    hits = _hits(DATE, page) + _hits(SESSION, page) + _hits(ISSUE, page) + _hits(COMMIT, page)
    assert not hits, "dated or session text belongs in docs/journal/:\n" + "\n".join(hits)


def test_generated_blocks_are_closed() -> None:
    for page in REFERENCE:
        text = page.read_text()
        opened = re.findall(r"<!-- generated:([\w-]+) -->", text)
        closed = re.findall(r"<!-- /generated:([\w-]+) -->", text)
        assert opened == closed, f"{page.relative_to(ROOT)}: unbalanced generated markers"


def test_journal_pages_are_dated() -> None:
    pages = [p.name for p in JOURNAL.glob("*.md") if p.name != "README.md"]
    assert pages, "docs/journal/ holds the investigations"
    assert all(JOURNAL_NAME.fullmatch(name) for name in pages), pages
    assert not [p for p in JOURNAL.iterdir() if p.suffix != ".md"]


def test_relative_links_resolve() -> None:
    broken = []
    for page in ALL_PAGES:
        text = COMMENT.sub("", FENCE.sub("", page.read_text()))
        for m in LINK.finditer(CODE_SPAN.sub(lambda s: " " * len(s.group(0)), text)):
            target = m.group("target")
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            path = target.split("#", 1)[0]
            if not (page.parent / path).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, ("broken links (results/reference/ is made by `make reference` and "
                        "committed):\n" + "\n".join(broken))


def _report_strings() -> list[tuple[Path, int, str]]:
    """Every string constant (f-string parts included) of the report modules."""
    found = []
    for path in sorted((ROOT / "experiments").rglob("*report*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                found.append((path, node.lineno, node.value))
    return found


def test_reports_cite_no_issue_or_commit_numbers() -> None:
    strings = _report_strings()
    assert len({p for p, _, _ in strings}) >= 5, "the report modules were not found"
    hits = [f"{p.relative_to(ROOT)}:{line}: {s[:80]!r}" for p, line, s in strings
            if ISSUE.search(s) or COMMIT.search(s)]
    assert not hits, "reports are read by users; issue and commit numbers mean nothing there:\n" \
        + "\n".join(hits)
