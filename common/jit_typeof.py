"""numba's typing of our kernel state, remembered per object.

A compiled function called from Python types every argument on every call, and numba types a
tuple in Python, element by element: for the agent's state (named tuples of named tuples of
arrays) that took about 1 ms per call, four calls per step of a game stepped from Python
(pymunk's games), so most of a test game's time was numba working out the same types again.

A named tuple of ours (its class defined in this project) holds arrays, numbers and named
tuples of ours only (kernel state, built by keyword) and is immutable: its numba type cannot
change while it lives. So the type found for one is remembered for that object (by identity,
holding it, a few dozen at a time, the least recently used forgotten first). Every other
tuple is typed by numba as before.
"""

from __future__ import annotations

from collections import OrderedDict

from numba.core.typing import typeof as _typeof

PACKAGES = ("common", "learn", "sim", "experiments")
SIZE = 32  # objects remembered: a game's state is a handful, called every step
_numba_tuple = _typeof._typeof_tuple
_seen: OrderedDict[tuple[int, object], tuple[object, object]] = OrderedDict()


def _ours(val) -> bool:
    cls = type(val)
    return hasattr(cls, "_fields") and cls.__module__.partition(".")[0] in PACKAGES


def _typeof_tuple(val, c):
    if not _ours(val):
        return _numba_tuple(val, c)
    key = (id(val), c.purpose)
    hit = _seen.get(key)
    if hit is not None and hit[0] is val:
        _seen.move_to_end(key)
        return hit[1]
    ty = _numba_tuple(val, c)
    if ty is not None:
        _seen[key] = (val, ty)
        if len(_seen) > SIZE:
            _seen.popitem(last=False)
    return ty


def install() -> None:
    """Type tuples through :func:`_typeof_tuple` (idempotent)."""
    _typeof.typeof_impl.register(tuple)(_typeof_tuple)
