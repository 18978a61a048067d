"""Field validation of the config sections: each field's type and bounds, checked on construction.

A field declares its default and bounds with :func:`_f` (``_f(0.5, gt=0.0, lt=1.0)``); a section
(:class:`_Section`) converts every field to its annotated type and checks it in ``__post_init__``,
raising :class:`FieldError` whose message starts with the dotted key (``accum.window_s: ...``).
Every float must be finite. The sections themselves live in :mod:`core.config`.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from core.errors import DataError

__all__ = ["FieldError"]


class FieldError(DataError):
    """A config field out of its bounds or of the wrong type; ``key`` is ``section.field``."""

    def __init__(self, key: str, reason: str) -> None:
        self.key, self.reason = key, reason
        super().__init__(f"{key}: {reason}")


@dataclass(frozen=True)
class _Rule:
    """Bounds of one field (of each element for a tuple field). Floats must always be finite."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    multiple: int | None = None  # int: a multiple of this
    choices: tuple[int, ...] | None = None  # int: one of these
    min_len: int = 0  # tuple / str: at least this many elements / characters
    order: str | None = None  # tuple: "<" strictly increasing, "<=" non-decreasing
    why: str = ""  # appended to the message

    def _lower(self) -> str:
        return f"> {_num(self.gt)}" if self.gt is not None else f">= {_num(self.ge)}" if self.ge is not None else ""

    def _upper(self) -> str:
        return f"< {_num(self.lt)}" if self.lt is not None else f"<= {_num(self.le)}" if self.le is not None else ""

    def interval(self) -> str:
        """Both bounds, e.g. ``in (0, 1)``, or the one there is (``> 0``)."""
        lo, hi = self._lower(), self._upper()
        if lo and hi:
            return (f"in {'(' if lo[1] == ' ' else '['}{lo.split()[-1]}, "
                    f"{hi.split()[-1]}{')' if hi[1] == ' ' else ']'}")
        return lo or hi

    def violated(self, v: float) -> str:
        """The bound ``v`` breaks: the lower or the upper one, both when ``v`` is not finite."""
        if not math.isfinite(v):
            return self.interval()
        if (self.gt is not None and not v > self.gt) or (self.ge is not None and not v >= self.ge):
            return self._lower()
        return self._upper()

    def ok(self, v: float) -> bool:
        return ((self.gt is None or v > self.gt) and (self.ge is None or v >= self.ge)
                and (self.lt is None or v < self.lt) and (self.le is None or v <= self.le))


def _num(v: float) -> str:
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e16:
        return str(int(v))
    return repr(v)


def _f(default: Any, **rule: Any) -> Any:
    """A field with its default and its bounds (see :class:`_Rule`)."""
    return field(default=default, metadata={"rule": _Rule(**rule)})


_NO_RULE = _Rule()


def _show(v: Any) -> str:
    return repr(tuple(v)) if isinstance(v, list) else repr(v)


def _typed(tp: Any, value: Any, key: str) -> Any:
    """``value`` as an instance of annotation ``tp`` (int / float / bool / str / Literal / tuple), or
    FieldError. Integral and real numbers of other types (numpy scalars) become int / float."""
    if type(value) is tp and tp in (int, float, bool, str):  # the common case, without ABC checks
        return value
    if tp is float and type(value) is int:
        return float(value)
    origin = typing.get_origin(tp)
    if origin is Literal:
        if not isinstance(value, str) or value not in typing.get_args(tp):
            raise FieldError(key, f"must be one of {list(typing.get_args(tp))} (got {value!r})")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise FieldError(key, f"expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_typed(args[0], v, key) for v in value)
        if len(value) != len(args):
            raise FieldError(key, f"expected {len(args)} values, got {len(value)} ({_show(value)})")
        return tuple(_typed(a, v, key) for a, v in zip(args, value))
    if tp is bool:
        if isinstance(value, bool):
            return value
        if type(value).__name__ == "bool_":  # numpy bool
            return bool(value)
        raise FieldError(key, f"expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, numbers.Integral) and not isinstance(value, bool) and type(value).__name__ != "bool_":
            return int(value)
        raise FieldError(key, f"expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, numbers.Real) and not isinstance(value, bool) and type(value).__name__ != "bool_":
            return float(value)
        raise FieldError(key, f"expected a number, got {value!r}")
    if tp is str:
        if not isinstance(value, str):
            raise FieldError(key, f"expected a string, got {value!r}")
        return value
    return value


def _check_scalar(v: Any, rule: _Rule, key: str, whole: Any, each: bool) -> None:
    if isinstance(v, float):
        bad = not math.isfinite(v) or not rule.ok(v)
    elif isinstance(v, int) and not isinstance(v, bool):
        bad = ((rule.choices is not None and v not in rule.choices)
               or (rule.multiple is not None and v % rule.multiple != 0) or not rule.ok(v))
    elif isinstance(v, str):
        bad = len(v) < rule.min_len
    else:
        bad = False
    if not bad:
        return
    what = "each value must be" if each else "must be"
    got = f"(got {_show(whole)})"
    why = f"; {rule.why}" if rule.why else ""
    if isinstance(v, float):
        iv = rule.violated(v)
        raise FieldError(key, f"{what} finite{' and ' + iv if iv else ''} {got}{why}")
    if isinstance(v, str):
        raise FieldError(key, f"{what} a non-empty string {got}{why}")
    if rule.choices is not None and v not in rule.choices:
        opts = " or ".join(str(c) for c in rule.choices)
        raise FieldError(key, f"{what} {opts} {got}{why}")
    if rule.multiple is not None:
        iv = rule.interval()
        tail = f", not divisible by {rule.multiple}" if v % rule.multiple else ""
        raise FieldError(key, f"{what} a multiple of {rule.multiple}{' ' + iv if iv else ''} "
                              f"(got {_show(whole)}{tail}){why}")
    raise FieldError(key, f"{what} an integer {rule.violated(v)} {got}{why}")


def _check_value(v: Any, rule: _Rule, key: str) -> None:
    if isinstance(v, tuple):
        if len(v) < rule.min_len:
            n = rule.min_len
            raise FieldError(key, f"needs at least {n} value{'s' if n > 1 else ''} (got {_show(v)})")
        for x in v:
            _check_scalar(x, rule, key, v, each=True)
        if rule.order is not None:
            bad = any(not (a < b if rule.order == "<" else a <= b) for a, b in zip(v, v[1:]))
            if bad:
                word = "strictly increasing" if rule.order == "<" else "in increasing order"
                why = f"; {rule.why}" if rule.why else ""
                raise FieldError(key, f"values must be {word} (got {_show(v)}){why}")
    else:
        _check_scalar(v, rule, key, v, each=False)


_SPECS: dict[type, list[tuple[str, str, Any, _Rule | None]]] = {}


def _spec(cls: type) -> list[tuple[str, str, Any, _Rule | None]]:
    """(name, dotted key, annotation, rule or None for a nested section) per field, computed once."""
    spec = _SPECS.get(cls)
    if spec is None:
        hints = typing.get_type_hints(cls)
        section = getattr(cls, "SECTION", "")
        spec = [(f.name, f"{section}.{f.name}" if section else f.name, hints[f.name],
                 None if dataclasses.is_dataclass(hints[f.name]) else f.metadata.get("rule", _NO_RULE))
                for f in dataclasses.fields(cls)]
        _SPECS[cls] = spec
    return spec


class _Section:
    """Mixin: ``__post_init__`` converts and checks every field against its declared type and rule."""

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for name, key, tp, rule in _spec(type(self)):
            v = getattr(self, name)
            if rule is None:  # a section of Config
                if not isinstance(v, tp):
                    raise FieldError(key, f"expected a {tp.__name__} section, got {type(v).__name__}")
                continue
            v = _typed(tp, v, key)
            _check_value(v, rule, key)
            object.__setattr__(self, name, v)
        self._check_fields()

    def _check_fields(self) -> None:
        """Checks between fields of the section (after each field passed its own)."""
