"""Field declarations of config sections: constraints, type names and strict value conversion."""

from __future__ import annotations

import dataclasses
import functools
import re
import reprlib
import types
import typing
from dataclasses import dataclass
from typing import Any

from distpatrol.config.errors import Invalid

_METADATA_KEY = "distpatrol.config"
_SCIENTIFIC = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")
_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60


@dataclass(frozen=True)
class Constraints:
    """Allowed values of one field: bounds and choices apply to every number or item, lengths to the whole value."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[Any, ...] | None = None
    min_len: int | None = None
    max_len: int | None = None

    def describe(self) -> str:
        """Human-readable summary, e.g. `in (0, 1]; one of 'a', 'b'; length >= 1`."""
        parts = []
        if self._has_bounds():
            parts.append(interval_text(self.ge, self.gt, self.le, self.lt))
        if self.choices is not None:
            parts.append(f"one of {_choices_text(self.choices)}")
        if self.min_len is not None or self.max_len is not None:
            parts.append("length " + interval_text(self.min_len, None, self.max_len, None))
        return "; ".join(parts)

    def check(self, value: Any) -> None:
        """Raise Invalid (key = item path such as `[2]`, or empty) when `value` breaks a constraint."""
        if value is None:
            return
        if self.min_len is not None or self.max_len is not None:
            size = len(value)
            if not _within(size, self.min_len, None, self.max_len, None):
                bounds = interval_text(self.min_len, None, self.max_len, None)
                raise Invalid("", f"must have length {bounds}, got {size}")
        for path, item in _leaves(value, ""):
            if self._has_bounds() and _is_number(item) and not _within(item, self.ge, self.gt, self.le, self.lt):
                raise Invalid(path, f"must be {interval_text(self.ge, self.gt, self.le, self.lt)}, got {item!r}")
            if self.choices is not None and not _is_member(item, self.choices):
                raise Invalid(path, f"must be one of {_choices_text(self.choices)}, got {item!r}")

    def _has_bounds(self) -> bool:
        return any(bound is not None for bound in (self.ge, self.gt, self.le, self.lt))


def param(
    default: Any,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: typing.Iterable[Any] | None = None,
    min_len: int | None = None,
    max_len: int | None = None,
) -> Any:
    """A dataclass field with a default and constraints checked by the loader."""
    if ge is not None and gt is not None:
        raise ValueError("param: give at most one lower bound (ge or gt)")
    if le is not None and lt is not None:
        raise ValueError("param: give at most one upper bound (le or lt)")
    limits = Constraints(ge, gt, le, lt, None if choices is None else tuple(choices), min_len, max_len)
    return dataclasses.field(default=default, metadata={_METADATA_KEY: limits})


def constraints(field: dataclasses.Field) -> Constraints:
    """The constraints declared with `param` (none for plain defaults)."""
    return field.metadata.get(_METADATA_KEY, Constraints())


def field_default(field: dataclasses.Field) -> Any:
    """The default of a dataclass field (calling its factory), or dataclasses.MISSING."""
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return field.default


def to_plain(value: Any) -> Any:
    """Plain YAML data of a value: sections become dicts in field order, tuples become lists."""
    if is_section(type(value)):
        return {field.name: to_plain(getattr(value, field.name)) for field in dataclasses.fields(value) if field.init}
    if isinstance(value, tuple):
        return [to_plain(item) for item in value]
    return value


@functools.cache
def type_hints(cls: type) -> dict[str, Any]:
    """Resolved annotations of a section class."""
    return typing.get_type_hints(cls)


def is_section(hint: Any) -> bool:
    """Whether a field annotation is a nested section dataclass."""
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def type_name(hint: Any) -> str:
    """Readable name of a supported annotation, e.g. `tuple[int, int] | None`."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None):
        return "None"
    if origin is typing.Literal:
        return " | ".join(repr(arg) for arg in args)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(arg) for arg in args)
    if origin is tuple:
        inner = f"{type_name(args[0])}, ..." if _is_variadic(args) else ", ".join(map(type_name, args))
        return f"tuple[{inner}]"
    return getattr(hint, "__name__", str(hint))


def interval_text(ge: float | None, gt: float | None, le: float | None, lt: float | None) -> str:
    """Bounds in interval notation: `in (0, 1]`, `>= 1`, `> 0`, `<= 4`."""
    low, low_bracket, low_op = (ge, "[", ">=") if ge is not None else (gt, "(", ">")
    high, high_bracket, high_op = (le, "]", "<=") if le is not None else (lt, ")", "<")
    if low is not None and high is not None:
        return f"in {low_bracket}{_number_text(low)}, {_number_text(high)}{high_bracket}"
    if low is not None:
        return f"{low_op} {_number_text(low)}"
    return f"{high_op} {_number_text(high)}"


def convert(value: Any, hint: Any, limits: Constraints = Constraints()) -> Any:
    """Strictly convert a YAML value to `hint` (floats also take YAML 1.1's string `1e-3`), then check `limits`."""
    converted = _convert(value, hint, "")
    limits.check(converted)
    return converted


def describe_value(value: Any) -> str:
    """Kind and short repr of a YAML value for error messages, e.g. `str 'four'`."""
    if value is None:
        return "null"
    kind = {list: "list", dict: "mapping"}.get(type(value), type(value).__name__)
    return f"{kind} {_REPR.repr(value)}"


def _convert(value: Any, hint: Any, path: str) -> Any:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return _convert_union(value, hint, args, path)
    if origin is typing.Literal:
        if not _is_member(value, args):
            raise Invalid(path, f"must be one of {_choices_text(args)}, got {value!r}")
        return value
    if origin is tuple:
        return _convert_tuple(value, hint, args, path)
    if hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str) and _SCIENTIFIC.fullmatch(value.strip()):
            return float(value)
    elif hint is str:
        if isinstance(value, str):
            return value
        if isinstance(value, (bool, int, float)):
            raise Invalid(path, f"expected str, got {describe_value(value)}; quote it to make it a string")
    elif hint is type(None):
        if value is None:
            return None
    else:
        raise TypeError(f"unsupported config field type: {hint!r}")
    raise Invalid(path, f"expected {type_name(hint)}, got {describe_value(value)}")


def _convert_union(value: Any, hint: Any, args: tuple[Any, ...], path: str) -> Any:
    if value is None and type(None) in args:
        return None
    arms = [arg for arg in args if arg is not type(None)]
    if len(arms) == 1:
        return _convert(value, arms[0], path)
    for arm in arms:
        try:
            return _convert(value, arm, path)
        except Invalid:
            continue
    raise Invalid(path, f"expected {type_name(hint)}, got {describe_value(value)}")


def _convert_tuple(value: Any, hint: Any, args: tuple[Any, ...], path: str) -> tuple[Any, ...]:
    if not isinstance(value, (list, tuple)):
        raise Invalid(path, f"expected {type_name(hint)} (a list), got {describe_value(value)}")
    if _is_variadic(args):
        items = args[:1] * len(value)
    elif len(args) != len(value):
        raise Invalid(path, f"expected {len(args)} items for {type_name(hint)}, got {len(value)}")
    else:
        items = args
    return tuple(_convert(item, arg, f"{path}[{index}]") for index, (item, arg) in enumerate(zip(value, items)))


def _is_variadic(args: tuple[Any, ...]) -> bool:
    return len(args) == 2 and args[1] is Ellipsis


def _leaves(value: Any, path: str) -> typing.Iterator[tuple[str, Any]]:
    if isinstance(value, tuple):
        for index, item in enumerate(value):
            yield from _leaves(item, f"{path}[{index}]")
    elif value is not None:
        yield path, value


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_member(value: Any, options: tuple[Any, ...]) -> bool:
    return any(value == option and isinstance(value, bool) == isinstance(option, bool) for option in options)


def _within(value: float, ge: float | None, gt: float | None, le: float | None, lt: float | None) -> bool:
    return (
        (ge is None or value >= ge)
        and (gt is None or value > gt)
        and (le is None or value <= le)
        and (lt is None or value < lt)
    )


def _number_text(number: float) -> str:
    return str(int(number)) if isinstance(number, float) and number.is_integer() else repr(number)


def _choices_text(options: tuple[Any, ...]) -> str:
    return ", ".join(repr(option) for option in options)
