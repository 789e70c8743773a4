"""The paper's claims beside ours, as data: each report's claims table and ``claims.csv``.

An experiment's report states each of the paper's claims it can test as a :class:`Claim`; the
same list becomes the report's claims table and ``claims.csv`` in its folder, and
``experiments.report`` gathers every folder's ``claims.csv`` into the summary at the top of
``REPORT.md``. A verdict rests on a sample (``n`` of ``unit``); below the paper's scale it is
marked as such, so a smoke run's "agrees" on one trial does not read as a finding.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from experiments.engine import write_text_atomic

VERDICTS = ("agrees", "disagrees", "unclear", "n/a")
CLAIMS_CSV = "claims.csv"


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims and what our data say of it."""

    claim: str  # a short name: "practice reaches human level"
    paper: str  # the paper's finding, in a few words or numbers
    ours: str  # our numbers, in a few words
    verdict: str  # one of VERDICTS
    n: int  # the sample the verdict rests on ...
    unit: str  # ... counted in these (trials, runs, pairs)

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict {self.verdict!r} not one of {VERDICTS}")


def verdict_label(verdict: str, scale: str, n: int, unit: str) -> str:
    """The verdict as a reader should take it: below paper scale, marked with its scale and
    sample size."""
    if verdict == "n/a" or scale == "paper":
        return verdict
    return f"{verdict} ({scale} scale, n = {n} {unit})"


def fmt(x: float, digits: int = 1, unit: str = "") -> str:
    """A number for a report, ``n/a`` where it cannot be computed (no data, one sample)."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:.{digits}f}{unit}"


def claims_table(claims: list[Claim], scale: str) -> list[str]:
    """Markdown lines: the claims table of one report."""
    lines = ["| claim | paper | ours | verdict |", "|---|---|---|---|"]
    for c in claims:
        lines.append(f"| {c.claim} | {c.paper} | {c.ours} | "
                     f"{verdict_label(c.verdict, scale, c.n, c.unit)} |")
    return lines


def write_claims(out: Path, claims: list[Claim], scale: str) -> None:
    """``claims.csv`` (one row per claim, with the scale) written atomically."""
    buf = io.StringIO()
    names = [f.name for f in fields(Claim)]
    w = csv.DictWriter(buf, fieldnames=[*names, "scale"], lineterminator="\n")
    w.writeheader()
    for c in claims:
        w.writerow({**asdict(c), "scale": scale})
    write_text_atomic(Path(out) / CLAIMS_CSV, buf.getvalue())


def read_claims(path: Path) -> list[tuple[Claim, str]]:
    """The claims of a ``claims.csv``, each with its scale."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return [(Claim(r["claim"], r["paper"], r["ours"], r["verdict"], int(r["n"]), r["unit"]),
             r["scale"]) for r in rows]


def closing_lines(out: Path) -> list[str]:
    """The headline a command prints when it ends: each claim of *out*'s ``claims.csv``, ours
    beside the paper's, with the verdict as the report gives it (none if the run states none)."""
    path = Path(out) / CLAIMS_CSV
    if not path.is_file():
        return []
    return [f"  {c.claim}: ours {c.ours}, paper {c.paper} -> "
            f"{verdict_label(c.verdict, scale, c.n, c.unit)}" for c, scale in read_claims(path)]
