"""numba's type for our kernel-state named tuples, remembered per object (common.jit_typeof)."""

from typing import NamedTuple

import numpy as np
from numba import njit
from numba.core.typing.typeof import Purpose, typeof

from common import jit_typeof

jit_typeof.install()  # as importing common.jit_cache does


class Inner(NamedTuple):
    a: np.ndarray
    n: int


class Outer(NamedTuple):
    inner: Inner
    b: np.ndarray


Inner.__module__ = Outer.__module__ = "learn.test_state"  # as if defined in the project


@njit
def _total(o):
    return o.inner.a.sum() + o.b.sum() + o.inner.n


def _numba_type(val):
    return jit_typeof._numba_tuple(val, type("C", (), {"purpose": Purpose.argument})())


def test_a_remembered_type_is_numbas_own_and_follows_the_object(monkeypatch):
    o = Outer(Inner(np.zeros(3), 2), np.ones((2, 2)))
    assert typeof(o) == _numba_type(o)
    calls = []
    numba_tuple = jit_typeof._numba_tuple
    monkeypatch.setattr(jit_typeof, "_numba_tuple",
                        lambda val, c: calls.append(val) or numba_tuple(val, c))
    jit_typeof._seen.clear()
    first = typeof(o)
    assert typeof(o) == first == _numba_type(o)
    # typed by numba once (the outer tuple, then its inner one), then remembered; the last
    # call is the reference's own (its inner tuple remembered)
    assert calls == [o, o.inner, o]
    # another object of the same class with other element types gets its own type
    p = Outer(Inner(np.zeros(3, dtype=np.int32), 2), np.ones(2))
    assert typeof(p) == _numba_type(p) != typeof(o)
    assert _total(o) == 6.0 and _total(p) == 4.0


def test_other_tuples_are_typed_by_numba_as_before():
    class Foreign(NamedTuple):
        x: list

    f = Foreign([1, 2])
    assert not jit_typeof._ours(f) and not jit_typeof._ours((1, 2.0))
    assert jit_typeof._ours(Outer(Inner(np.zeros(1), 0), np.zeros(1)))
    assert typeof((1, 2.0)) == _numba_type((1, 2.0))


def test_the_memory_is_bounded_and_keeps_the_most_recently_used():
    keep = Outer(Inner(np.zeros(1), 0), np.zeros(1))
    typeof(keep)
    for _ in range(3 * jit_typeof.SIZE):
        typeof(Outer(Inner(np.zeros(1), 0), np.zeros(1)))
        typeof(keep)
    assert len(jit_typeof._seen) <= jit_typeof.SIZE
    assert any(v[0] is keep for v in jit_typeof._seen.values())
