"""Progress inside a long unit: a throttled stderr line from wherever the unit runs.

The engine's own lines say when a unit finishes; a unit that plays for minutes (DIRECT's
thousands of games) also says how far it is, at most every ``every_s`` seconds, from the
process running it (the command's own with ``--workers 1``, a pool worker's, which shares the
command's stderr, or a Dask worker's log).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

LABEL_ENV = "LFO_LAB_RUN_LABEL"  # the command's label, set by run_units, inherited by workers
EVERY_S = 30.0


def unit_progress(unit: str, every_s: float = EVERY_S,
                  clock: Callable[[], float] = time.monotonic) -> Callable[[str], bool]:
    """A function ``tick(text)`` that prints ``[label] unit: text`` to stderr if *every_s*
    have passed since the unit started or last printed; returns whether it printed."""
    label = os.environ.get(LABEL_ENV) or "run"
    last = [clock()]

    def tick(text: str) -> bool:
        now = clock()
        if now - last[0] < every_s:
            return False
        last[0] = now
        print(f"[{label}] {unit}: {text}", file=sys.stderr, flush=True)
        return True

    return tick
