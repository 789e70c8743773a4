"""Saving figures: every plot goes through :func:`save_figure`, which writes the PNG the
reports link to and, with ``--format``, the same figure in the other formats beside it.

A PNG is always written (reports and ``REPORT.md`` embed it); ``--format png,svg,pdf`` adds
``name.svg`` and ``name.pdf`` for papers and slides. The formats are a process-wide setting:
figures are drawn in the command's own process when its units are done.
"""

from __future__ import annotations

import os
from pathlib import Path

from experiments.engine import atomic_path

FORMATS = ("png", "svg", "pdf")
ENV = "LFO_LAB_FIGURE_FORMATS"  # comma-separated; set by the CLI's --format


def parse_formats(text: str) -> tuple[str, ...]:
    """``"png,svg"`` -> ``("png", "svg")``; ValueError naming what is not a known format."""
    names = tuple(dict.fromkeys(s.strip().lower() for s in text.split(",") if s.strip()))
    bad = [n for n in names if n not in FORMATS]
    if bad or not names:
        raise ValueError(f"unknown figure format {', '.join(bad) or repr(text)} (expected a "
                         f"comma-separated list of {', '.join(FORMATS)})")
    return names


def formats() -> tuple[str, ...]:
    """The formats this process writes: PNG and those of ``--format``."""
    extra = parse_formats(os.environ[ENV]) if os.environ.get(ENV) else ()
    return tuple(dict.fromkeys(("png", *extra)))


def save_figure(fig, out_png: str | Path, dpi: int = 110) -> None:
    """Write *fig* to *out_png* (atomically) and beside it in every other chosen format."""
    out_png = Path(out_png)
    for fmt in formats():
        with atomic_path(out_png.with_suffix(f".{fmt}")) as tmp:
            fig.savefig(tmp, dpi=dpi, format=fmt)
