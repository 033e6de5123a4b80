"""Small checks that turn bad input into a ValueError naming the field and the value.

``check_fields(obj)`` checks every field of a config dataclass against its type hint, recursively (items of
tuples, values of mappings): reals must be finite, within ``+-MAX_MAGNITUDE`` and 0 or at least
``MIN_MAGNITUDE`` in size; integers within ``+-MAX_INT``; booleans real booleans; strings at most
``MAX_TEXT`` characters; sequences at most ``MAX_ITEMS`` long; free-form tables (``Mapping[str, Any]``)
plain data at most ``MAX_DEPTH`` deep. Config classes call it first in ``__post_init__``, so files,
keywords and overrides are checked alike.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

#: Bound on every real value of a config (lengths in m, speeds in m/s, gains, weights): keeps every product
#: the step forms (squares, rewards, the speed cap) finite in float64 and observations finite in float32.
MAX_MAGNITUDE = 1e6
#: Smallest non-zero magnitude: quotients by a config value (speeds over the speed cap, steps over dt) stay
#: within float32 range.
MIN_MAGNITUDE = 1e-9
MAX_INT = 2**62
MAX_TEXT = 100_000
MAX_ITEMS = 100_000
MAX_DEPTH = 8


def short_repr(value: Any, limit: int = 120) -> str:
    """``repr(value)`` cut to ``limit`` characters (error messages stay readable for huge values)."""
    try:
        text = repr(value)
    except Exception:  # a hostile object's repr
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def require_finite(name: str, value: float) -> None:
    """Raise unless ``value`` is a finite real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {short_repr(value)}")
    try:
        finite = math.isfinite(float(value))
    except OverflowError:  # an int beyond float range
        finite = False
    if not finite:
        raise ValueError(f"{name} must be finite, got {short_repr(value)}")


def require_real(name: str, value: Any, bound: float = MAX_MAGNITUDE) -> None:
    """Raise unless ``value`` is a finite real number within ``+-bound``, and 0 or at least ``MIN_MAGNITUDE``
    in magnitude."""
    require_finite(name, value)
    size = abs(float(value))
    if size > bound:
        raise ValueError(f"{name} must be within +-{bound:g}, got {short_repr(value)}")
    if 0 < size < MIN_MAGNITUDE:
        raise ValueError(f"{name} must be 0 or at least {MIN_MAGNITUDE:g} in magnitude, got {short_repr(value)}")


def require_cosine(name: str, value: Any) -> None:
    """Raise unless ``value`` is a real number (not a bool) in [-1, 1]."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not -1.0 <= value <= 1.0:
        raise ValueError(f"{name} must be a cosine in [-1, 1], got {short_repr(value)}")


def require_fraction(name: str, value: Any) -> None:
    """Raise unless ``value`` is a real number (not a bool) in [0, 1]."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be a fraction in [0, 1], got {short_repr(value)}")


def require_at_most(name: str, value: Any, maximum: int) -> None:
    """Raise unless the integer ``value`` is at most ``maximum`` (a bound on a size that memory grows with)."""
    if value > maximum:
        raise ValueError(f"{name} must be at most {maximum}, got {short_repr(value)}")


def require_positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    """Raise unless ``value`` is finite and > 0 (or >= 0 with ``allow_zero``)."""
    require_finite(name, value)
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {bound}, got {value!r}")


def require_int(name: str, value: Any, minimum: int = 1) -> None:
    """Raise unless ``value`` is an integer (not a bool) of at least ``minimum``."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
        what = {0: "a non-negative integer", 1: "a positive integer"}.get(minimum, f"an integer >= {minimum}")
        raise ValueError(f"{name} must be {what}, got {value!r}")


def require_choice(name: str, value: str, choices: typing.Iterable[str]) -> None:
    """Raise unless ``value`` is one of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")


def _type_ok(value: Any, hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is bool:
        return isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin is tuple or hint is tuple:
        return isinstance(value, (tuple, list))
    if origin is typing.Literal:
        return value in typing.get_args(hint)
    return True


def _describe(hint: Any) -> str:
    if hint is float:
        return "a number"
    if hint is int:
        return "an integer"
    if hint is bool:
        return "a boolean (true or false)"
    if hint is str:
        return "a string"
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return "a table"
    origin = typing.get_origin(hint)
    if origin is tuple or hint is tuple:
        return "a list"
    if origin is Mapping or hint is Mapping or origin is dict:
        return "a table"
    return str(hint)


def _check_plain(name: str, value: Any, depth: int) -> None:
    """Free-form table values: numbers, booleans, strings, lists and tables of them, within the bounds."""
    if depth > MAX_DEPTH:
        raise ValueError(f"{name} is nested deeper than {MAX_DEPTH} levels")
    if isinstance(value, bool) or value is None:
        return
    if isinstance(value, (int, np.integer)):
        if abs(int(value)) > MAX_INT:
            raise ValueError(f"{name} must be within +-{MAX_INT}, got {short_repr(value)}")
    elif isinstance(value, (float, np.floating)):
        require_real(name, value)
    elif isinstance(value, str):
        if len(value) > MAX_TEXT:
            raise ValueError(f"{name} must be at most {MAX_TEXT} characters, got {len(value)}")
    elif isinstance(value, (list, tuple)):
        if len(value) > MAX_ITEMS:
            raise ValueError(f"{name} must have at most {MAX_ITEMS} items, got {len(value)}")
        for i, v in enumerate(value):
            _check_plain(f"{name}[{i}]", v, depth + 1)
    elif isinstance(value, Mapping):
        if len(value) > MAX_ITEMS:
            raise ValueError(f"{name} must have at most {MAX_ITEMS} keys, got {len(value)}")
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{name} keys must be strings, got {short_repr(k)}")
            _check_plain(f"{name}.{k}", v, depth + 1)
    else:
        raise ValueError(f"{name} must be plain data (numbers, booleans, text, lists, tables), got {short_repr(value)}")


def check_value(name: str, value: Any, hint: Any) -> None:
    """Raise ValueError naming ``name`` unless ``value`` fits ``hint`` (module doc: types and bounds)."""
    origin = typing.get_origin(hint)
    if hint is Any:
        _check_plain(name, value, 0)
        return
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return
        real = [h for h in options if h is not type(None)]
        if len(real) == 1:
            check_value(name, value, real[0])
            return
        if not any(_type_ok(value, h) for h in real):
            raise ValueError(f"{name} must be one of {[_describe(h) for h in real]}, got {short_repr(value)}")
        return
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name} must be a number, got {short_repr(value)}")
        require_real(name, value)
    elif hint is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an integer, got {short_repr(value)}")
        if abs(int(value)) > MAX_INT:
            raise ValueError(f"{name} must be within +-{MAX_INT}, got {short_repr(value)}")
    elif hint is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{name} must be a boolean (true or false), got {short_repr(value)}")
    elif hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{name} must be a string, got {short_repr(value)}")
        if len(value) > MAX_TEXT:
            raise ValueError(f"{name} must be at most {MAX_TEXT} characters, got {len(value)}")
    elif origin is tuple or hint is tuple:
        if not isinstance(value, (tuple, list)):
            raise ValueError(f"{name} must be a list, got {short_repr(value)}")
        if len(value) > MAX_ITEMS:
            raise ValueError(f"{name} must have at most {MAX_ITEMS} items, got {len(value)}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            for i, v in enumerate(value):
                check_value(f"{name}[{i}]", v, args[0])
        elif args and len(args) == len(value):
            for i, (v, h) in enumerate(zip(value, args, strict=True)):
                check_value(f"{name}[{i}]", v, h)
        elif args:
            raise ValueError(f"{name} must be a list of {len(args)} items, got {short_repr(value)}")
    elif origin is Mapping or hint is Mapping or origin is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{name} must be a table, got {short_repr(value)}")
        _check_plain(name, value, 0)
    elif origin is typing.Literal:
        if value not in typing.get_args(hint):
            raise ValueError(f"{name} must be one of {list(typing.get_args(hint))}, got {short_repr(value)}")
    elif isinstance(hint, type):
        if not isinstance(value, hint):
            raise ValueError(f"{name} must be {_describe(hint)}, got {short_repr(value)}")


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def check_fields(obj: Any, prefix: str = "") -> None:
    """Check every field of dataclass instance ``obj`` against its type hint (``check_value``)."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        check_value(f"{prefix}{f.name}", getattr(obj, f.name), hints[f.name])


def dataclass_from_mapping(cls: type[T], data: Mapping[str, Any], where: str) -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and wrong types raise ValueError naming ``where``."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a table of parameters, got {short_repr(data)}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known keys are {sorted(fields)}")
    hints = _hints(cls)
    for key, value in data.items():
        if not _type_ok(value, hints[key]):
            raise ValueError(f"{where}: key {key!r} must be of type {hints[key]}, got {short_repr(value)}")
        try:
            check_value(key, value, hints[key])
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None
    try:
        return cls(**data)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    except TypeError as err:
        raise ValueError(f"{where}: {err}") from None
