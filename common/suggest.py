""""Did you mean ...?" for a misspelt key (configs, boards, worlds)."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """`` (did you mean X?)`` for the closest of *candidates* to *name*, else ``""``."""
    pool = [str(c) for c in candidates]
    close = difflib.get_close_matches(str(name), pool, n=1, cutoff=0.6)
    if not close:  # a prefix or a word of it: "substep" -> "substeps", "hz" -> "control_hz"
        close = [c for c in pool if len(str(name)) >= 3 and str(name) in c][:1]
    return f" (did you mean {close[0]}?)" if close else ""
