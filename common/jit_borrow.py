"""Borrowed array views for compiled hot loops: the same memory without reference counting.

numba counts references to every array it passes, unpacks from a named tuple or returns, with
an atomic increment and decrement each time; inside a loop that inlines kernels taking named
tuples of arrays (DIRECT's step: the table, the learner, the board, the contacts, the game
record) those atomics were about 40% of the step (``docs/journal/2026-12-25-direct-fix.md``).
numba skips the count for an array whose meminfo is null, as it is for memory it does not own.
``borrowed(a)`` is ``a`` with a null meminfo: the caller must keep ``a`` itself alive for as
long as the view is used (a function's own arguments are, for the whole call).
"""

from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)


@intrinsic
def borrowed(typingctx, arr):
    """A view of the array *arr* (the same data, shape and strides) that numba does not
    reference-count; valid while *arr* is alive."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        return _borrow(context, builder, arr, args[0])

    return arr(arr), codegen


def _borrow(context, builder, ty, value):
    """*value* of numba type *ty* with every array in it a borrowed view (see ``borrowed``):
    through tuples and named tuples; anything else (typed Lists, scalars) is shared, with a
    reference of its own for the result."""
    if isinstance(ty, types.Array):
        src = context.make_array(ty)(context, builder, value=value)
        out = context.make_array(ty)(context, builder)
        cgutils.copy_struct(out, src)
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        return out._getvalue()
    if isinstance(ty, types.BaseTuple):
        return context.make_tuple(builder, ty, [
            _borrow(context, builder, t, builder.extract_value(value, i))
            for i, t in enumerate(ty)])
    context.nrt.incref(builder, ty, value)
    return value


@intrinsic
def borrowed_all(typingctx, obj):
    """*obj* (a named tuple of kernel state, nested or not) with every array in it a
    borrowed view: valid while *obj*'s arrays are alive. Every field is covered, whatever the
    tuple holds; arrays inside typed Lists are not (the Lists themselves are shared)."""
    def codegen(context, builder, sig, args):
        return _borrow(context, builder, sig.args[0], args[0])

    return obj(obj), codegen
