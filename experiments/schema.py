"""What a config value may be beyond its pydantic type: bounds, no silent coercion, and the
schema walked for "did you mean" and for ``config keys``.

**Bounds.** Every number in a config is bounded before anything runs. A field's own pydantic
constraints come first; models this package does not define (the physics, the rules, the
learners' constants, in ``sim/`` and ``learn/``) get theirs from :func:`limit` and
:func:`cross_check`, registered by the config schemas (``experiments/maze/config.py``,
``experiments/lagr/train_config.py``). Any other number has the catch-all bound: a count at most
``MAX_COUNT``, a quantity at most ``MAX_MAGNITUDE`` in size (the units are cm, m, s, Hz, rad and
reward points: nothing in these worlds is a million of anything), so an absurd value
(``1e308``, ``10**30``) is refused instead of overflowing, hanging or filling the memory.

**No coercion.** pydantic's lax mode takes ``true`` for the integer 1, ``1`` for ``true`` and
the string ``"3"`` for 3; a config value must have the type its key has.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

import annotated_types
import pydantic
from pydantic.fields import FieldInfo

from common.suggest import did_you_mean

MAX_COUNT = 10**6
MAX_MAGNITUDE = 1e6

Limits = tuple[float | None, float | None]  # (lowest, highest), inclusive; None: no bound
Check = Callable[[Any], "tuple[str, str] | None"]  # instance -> (field, what is wrong)
Error = dict[str, Any]  # pydantic-style: loc, msg, type

_LIMITS: dict[type, dict[str, Limits]] = {}
_CHECKS: dict[type, list[Check]] = {}


def limit(cls: type, **fields: Limits) -> None:
    """Bound fields of a model this package does not define (each number of a list field)."""
    missing = [f for f in fields if f not in cls.model_fields]  # type: ignore[attr-defined]
    if missing:  # a stale bound must fail loudly, not bound nothing
        raise TypeError(f"{cls.__name__} has no field {', '.join(missing)}")
    _LIMITS.setdefault(cls, {}).update(fields)


def cross_check(cls: type, check: Check) -> None:
    """A check across the fields of *cls* (e.g. the physics steps per simulated second)."""
    _CHECKS.setdefault(cls, []).append(check)


def _registered(cls: type) -> tuple[dict[str, Limits], list[Check]]:
    limits: dict[str, Limits] = {}
    checks: list[Check] = []
    for klass in reversed(cls.__mro__):
        limits.update(_LIMITS.get(klass, {}))
        checks += _CHECKS.get(klass, [])
    return limits, checks


def _fmt(x: float) -> str:
    return f"{x:,}" if isinstance(x, int) else f"{x:g}"


def _range_text(limits: Limits) -> str:
    lo, hi = limits
    if lo is not None and hi is not None:
        return f"between {_fmt(lo)} and {_fmt(hi)}"
    return f"at least {_fmt(lo)}" if lo is not None else f"at most {_fmt(hi)}"  # type: ignore


def _numbers(value: Any, path: tuple[str, ...]) -> list[tuple[tuple[str, ...], float]]:
    """Every number in *value* (a scalar, or nested lists and tuples of them), with its path."""
    if isinstance(value, bool):
        return []
    if isinstance(value, int | float):
        return [(path, value)]
    if isinstance(value, list | tuple):
        return [n for i, v in enumerate(value) for n in _numbers(v, (*path, str(i)))]
    return []


def _has_upper(info: FieldInfo | Any) -> bool:
    """Whether a field (or an element type of it) carries its own upper bound."""
    metadata = getattr(info, "metadata", [])
    if any(isinstance(m, annotated_types.Le | annotated_types.Lt) for m in metadata):
        return True
    if any(isinstance(m, FieldInfo) and _has_upper(m) for m in metadata):
        return True
    annotation = getattr(info, "annotation", info)
    extra = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Annotated:
        return any(_has_upper(m) for m in extra[1:]) or _has_upper(extra[0])
    return any(_has_upper(a) for a in extra if a is not type(None))


def _catch_all(value: Any, path: tuple[str, ...]) -> list[Error]:
    out = []
    for where, x in _numbers(value, path):
        if isinstance(x, int) and abs(x) > MAX_COUNT:
            out.append({"loc": where, "type": "too_large",
                        "msg": f"{x:,} is more than any count here may be ({MAX_COUNT:,})"})
        elif isinstance(x, float) and abs(x) > MAX_MAGNITUDE:
            out.append({"loc": where, "type": "too_large",
                        "msg": f"{x:g} is larger than any quantity here may be "
                               f"({MAX_MAGNITUDE:g} in size)"})
    return out


def bound_errors(value: Any, path: tuple[str, ...] = ()) -> list[Error]:
    """Every number of a validated config outside its bound (see the module docstring)."""
    if isinstance(value, pydantic.BaseModel):
        cls = type(value)
        limits, checks = _registered(cls)
        out: list[Error] = []
        for name, info in cls.model_fields.items():
            item, where = getattr(value, name), (*path, name)
            if name in limits:
                lo, hi = limits[name]
                for at, x in _numbers(item, where):
                    if (lo is not None and x < lo) or (hi is not None and x > hi):
                        out.append({"loc": at, "type": "out_of_bounds",
                                    "msg": f"must be {_range_text(limits[name])}, got {_fmt(x)}"})
            elif _has_upper(info):
                continue  # a number (or list of numbers) with its own upper bound
            else:
                out += bound_errors(item, where)
        if not out:
            for check in checks:
                found = check(value)
                if found is not None:
                    out.append({"loc": (*path, found[0]), "type": "out_of_bounds",
                                "msg": found[1]})
                    break
        return out
    if isinstance(value, Mapping):
        return [e for k, v in value.items() for e in bound_errors(v, (*path, str(k)))]
    if isinstance(value, list | tuple):
        if all(not isinstance(v, pydantic.BaseModel | Mapping) for v in value):
            return _catch_all(value, path)
        return [e for i, v in enumerate(value) for e in bound_errors(v, (*path, str(i)))]
    return _catch_all(value, path)


def _kind(x: Any) -> str:
    if isinstance(x, bool):
        return "true or false"
    return "a number" if isinstance(x, int | float) else "text"


def coercion_errors(raw: Any, value: Any, path: tuple[str, ...] = ()) -> list[Error]:
    """Where pydantic's lax mode changed a value's kind (bool <-> number, text -> number)."""
    if isinstance(value, pydantic.BaseModel) and isinstance(raw, Mapping):
        fields = type(value).model_fields
        return [e for k, r in raw.items() if k in fields
                for e in coercion_errors(r, getattr(value, k), (*path, str(k)))]
    if isinstance(raw, Mapping) and isinstance(value, Mapping):
        return [e for k, r in raw.items() if k in value
                for e in coercion_errors(r, value[k], (*path, str(k)))]
    if isinstance(raw, list | tuple) and isinstance(value, list | tuple):
        if len(raw) != len(value):
            return []
        return [e for i, (r, v) in enumerate(zip(raw, value, strict=True))
                for e in coercion_errors(r, v, (*path, str(i)))]
    leaf = (bool, int, float, str)
    if isinstance(raw, leaf) and isinstance(value, leaf) and _kind(raw) != _kind(value):
        shown = str(raw).lower() if isinstance(raw, bool) else repr(raw)
        return [{"loc": path, "type": "coerced",
                 "msg": f"expected {_kind(value)}, got {shown}"}]
    return []


# --------------------------------------------------------------------------- the schema walked
def _unwrap(annotation: Any) -> list[Any]:
    """The member types of an annotation (Optional, unions and Annotated taken apart)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _unwrap(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return [t for a in typing.get_args(annotation) for t in _unwrap(a)]
    return [annotation]


def _is_model(t: Any) -> bool:
    return isinstance(t, type) and issubclass(t, pydantic.BaseModel)


def model_at(model: type, path: tuple[str, ...]) -> type | None:
    """The model class that holds the keys at *path* below *model*, if the schema says so."""
    current: Any = model
    parts = list(path)
    while parts:
        if not _is_model(current):
            return None
        part = parts.pop(0)
        info = current.model_fields.get(part)
        if info is None:
            return None
        nxt = None
        for t in _unwrap(info.annotation):
            if _is_model(t):
                nxt = t
            elif typing.get_origin(t) in (dict, list) and parts:
                inner = [a for a in _unwrap(typing.get_args(t)[-1]) if _is_model(a)]
                if inner:
                    parts.pop(0)  # the dict key or list index
                    nxt = inner[0]
        if nxt is None:
            return None
        current = nxt
    return current if _is_model(current) else None


def unknown_key_hint(model: type, loc: tuple[str, ...]) -> str:
    """`` (did you mean X?)`` for an unknown key at *loc* (its last part) below *model*."""
    holder = model_at(model, loc[:-1]) if loc else None
    return did_you_mean(loc[-1], holder.model_fields) if holder is not None else ""


def _type_text(annotation: Any) -> str:
    members = _unwrap(annotation)
    names = []
    for t in members:
        origin, args = typing.get_origin(t), typing.get_args(t)
        if t is type(None):
            names.append("null")
        elif origin is typing.Literal:
            names.append(" | ".join(str(a) for a in args))
        elif origin is list:
            names.append(f"list of {_type_text(args[0])}" if args else "list")
        elif origin is tuple:
            inner = (f"{_type_text(args[0])}, ..." if len(args) == 2 and args[1] is Ellipsis
                     else ", ".join(_type_text(a) for a in args))
            names.append(f"[{inner}]")
        elif origin is dict:
            names.append(f"mapping to {_type_text(args[1])}" if args else "mapping")
        elif _is_model(t):
            names.append("section")
        else:
            names.append(getattr(t, "__name__", str(t)))
    return " or ".join(dict.fromkeys(names))


def _bounds_text(info: FieldInfo, registered: Limits | None) -> str:
    if registered is not None:
        return _range_text(registered)
    parts = []
    for m in info.metadata:
        for attr, sign in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"),
                           ("min_length", "entries >="), ("max_length", "entries <=")):
            if getattr(m, attr, None) is not None:
                parts.append(f"{sign} {_fmt(getattr(m, attr))}")
    return ", ".join(parts)


def _default(info: FieldInfo) -> Any:
    if info.default_factory is not None:
        value = info.default_factory()  # type: ignore[call-arg]
    else:
        value = info.default
    if value is pydantic_core_undefined():
        return "(required)"
    return value.model_dump(mode="json") if isinstance(value, pydantic.BaseModel) else value


def pydantic_core_undefined() -> Any:
    from pydantic_core import PydanticUndefined

    return PydanticUndefined


def describe(model: type, prefix: str = "") -> list[dict[str, Any]]:
    """Every key of *model*, depth first: key, type, default and bounds (``config keys``)."""
    rows: list[dict[str, Any]] = []
    limits, _ = _registered(model)
    for name, info in model.model_fields.items():  # type: ignore[attr-defined]
        key = f"{prefix}{name}"
        sub = [t for t in _unwrap(info.annotation) if _is_model(t)]
        if sub and len(_unwrap(info.annotation)) <= 2:  # a section (or an optional one)
            optional = type(None) in _unwrap(info.annotation)
            rows.append({"key": key, "type": "section" + (" or null" if optional else ""),
                         "default": None if optional and info.default is None else "",
                         "bounds": ""})
            rows += describe(sub[0], f"{key}.")
            continue
        bounds = _bounds_text(info, limits.get(name))
        if name not in limits and not _has_upper(info):
            kinds = {t for a in _unwrap(info.annotation) for t in [a, *typing.get_args(a)]}
            catch = ("size <= 1e+06" if float in kinds else
                     f"size <= {MAX_COUNT:,}" if int in kinds else "")
            bounds = ", ".join(b for b in (bounds, catch) if b)
        rows.append({"key": key, "type": _type_text(info.annotation), "default": _default(info),
                     "bounds": bounds})
    return rows
