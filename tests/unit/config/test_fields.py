"""Field constraints, strict conversion, type names and field documentation."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal, Optional

import pytest

from distpatrol.config.docs import describe, field_docs
from distpatrol.config.errors import ConfigError, Invalid
from distpatrol.config.fields import (
    Constraints,
    constraints,
    convert,
    describe_value,
    interval_text,
    param,
    to_plain,
    type_name,
)


@dataclass(frozen=True)
class Inner:
    """An inner section."""

    radius: float = param(1.0, gt=0.0)
    """Sensing radius in cells,
    on two lines."""


@dataclass(frozen=True)
class Outer:
    """An outer section."""

    tau: float = param(0.01, gt=0.0, le=1.0)
    """Idleness forgetting factor."""
    mode: Literal["fast", "slow"] = "fast"
    undocumented: int = 3
    names: tuple[str, ...] = param(("a",), min_len=1)
    """Names."""
    path: str = param("x", choices=("x", "y"))
    """A path."""
    inner: Inner = field(default_factory=Inner)
    """The inner part."""


@dataclass(frozen=True)
class Derived(Outer):
    """A subclass adding one field."""

    extra: bool = False
    """An extra flag."""


@dataclass(frozen=True)
class Top:
    """The test schema."""

    outer: Outer = Outer(tau=0.5)
    bare: Inner = field(default_factory=Inner)


@dataclass(frozen=True)
class NoDefault:
    """A section with a required key."""

    name: str


def test_param_stores_constraints_and_plain_defaults_have_none():
    tau = next(f for f in dataclasses.fields(Outer) if f.name == "tau")
    mode = next(f for f in dataclasses.fields(Outer) if f.name == "mode")
    assert tau.default == 0.01
    assert constraints(tau) == Constraints(gt=0.0, le=1.0)
    assert constraints(mode) == Constraints()


def test_param_rejects_two_bounds_on_one_side():
    with pytest.raises(ValueError, match="lower bound"):
        param(1, ge=0, gt=0)
    with pytest.raises(ValueError, match="upper bound"):
        param(1, le=0, lt=0)


@pytest.mark.parametrize(
    ("bounds", "text"),
    [
        ((0.0, None, 1.0, None), "in [0, 1]"),
        ((None, 0.0, 1.0, None), "in (0, 1]"),
        ((0, None, None, 0.5), "in [0, 0.5)"),
        ((1, None, None, None), ">= 1"),
        ((None, 0.0, None, None), "> 0"),
        ((None, None, 4, None), "<= 4"),
        ((None, None, None, 1e-3), "< 0.001"),
    ],
)
def test_interval_text(bounds, text):
    assert interval_text(*bounds) == text


@pytest.mark.parametrize(
    ("value", "hint", "expected"),
    [
        (3, int, 3),
        (3, float, 3.0),
        ("1e-3", float, 1e-3),
        ("-2.5E+2", float, -250.0),
        (True, bool, True),
        ("s", str, "s"),
        (None, Optional[int], None),
        (2, int | None, 2),
        (2, Optional[float], 2.0),
        ("a", int | str, "a"),
        (4, int | str, 4),
        ("fast", Literal["fast", "slow"], "fast"),
        (1, Literal[1, 2], 1),
        ([1, 2], tuple[int, ...], (1, 2)),
        ((1, 2), tuple[int, ...], (1, 2)),
        ([], tuple[int, ...], ()),
        ([1, "a"], tuple[int, str], (1, "a")),
        ([[1, 2], [3, 4]], tuple[tuple[int, int], ...], ((1, 2), (3, 4))),
        ([[1], []], tuple[tuple[float, ...], ...], ((1.0,), ())),
        (None, tuple[int, int] | None, None),
    ],
)
def test_convert_accepts(value, hint, expected):
    converted = convert(value, hint)
    assert converted == expected
    assert type(converted) is type(expected)


@pytest.mark.parametrize(
    ("value", "hint", "path", "message"),
    [
        (True, int, "", "expected int, got bool True"),
        (True, float, "", "expected float, got bool True"),
        (1.5, int, "", "expected int, got float 1.5"),
        ("4", int, "", "expected int, got str '4'"),
        ("inf", float, "", "expected float, got str 'inf'"),
        (1, bool, "", "expected bool, got int 1"),
        ("yes", bool, "", "expected bool, got str 'yes'"),
        (None, str, "", "expected str, got null"),
        (1.5, str, "", "expected str, got float 1.5; quote it to make it a string"),
        ({"a": 1}, float, "", "expected float, got mapping {'a': 1}"),
        ("x", Optional[int], "", "expected int, got str 'x'"),
        (1.5, int | str, "", "expected int | str, got float 1.5"),
        (True, Literal[1, 2], "", "must be one of 1, 2, got True"),
        ("x", Literal["a", "b"], "", "must be one of 'a', 'b', got 'x'"),
        ("ab", tuple[str, ...], "", "expected tuple[str, ...] (a list), got str 'ab'"),
        ([1, 2, 3], tuple[int, int], "", "expected 2 items for tuple[int, int], got 3"),
        ([[1, 2], [3, "x"]], tuple[tuple[int, int], ...], "[1][1]", "expected int, got str 'x'"),
        ([1, 2.5], tuple[int, int] | None, "[1]", "expected int, got float 2.5"),
    ],
)
def test_convert_rejects(value, hint, path, message):
    with pytest.raises(Invalid) as caught:
        convert(value, hint)
    assert (caught.value.key, caught.value.message) == (path, message)


@pytest.mark.parametrize(
    ("value", "hint", "limits", "path", "message"),
    [
        (0, int, Constraints(ge=1), "", "must be >= 1, got 0"),
        (1.5, float, Constraints(gt=0.0, lt=1.0), "", "must be in (0, 1), got 1.5"),
        (float("nan"), float, Constraints(ge=0.0), "", "must be >= 0, got nan"),
        ([3, -1], tuple[int, ...], Constraints(ge=0), "[1]", "must be >= 0, got -1"),
        ([[0, 1], [2, 9]], tuple[tuple[int, int], ...], Constraints(le=5), "[1][1]", "must be <= 5, got 9"),
        ("c", str, Constraints(choices=("a", "b")), "", "must be one of 'a', 'b', got 'c'"),
        (["a", "c"], tuple[str, ...], Constraints(choices=("a", "b")), "[1]", "must be one of 'a', 'b', got 'c'"),
        (1.0, float, Constraints(choices=(0.5, 2)), "", "must be one of 0.5, 2, got 1.0"),
        ([], tuple[int, ...], Constraints(min_len=1), "", "must have length >= 1, got 0"),
        ("abcd", str, Constraints(max_len=3), "", "must have length <= 3, got 4"),
    ],
)
def test_constraints_reject(value, hint, limits, path, message):
    with pytest.raises(Invalid) as caught:
        convert(value, hint, limits)
    assert (caught.value.key, caught.value.message) == (path, message)


def test_constraints_accept_none_members_and_numbers_equal_to_choices():
    assert convert(None, int | None, Constraints(ge=1, choices=(1, 2), min_len=1)) is None
    assert convert(2, float, Constraints(choices=(1, 2))) == 2.0
    assert convert([1, 2], tuple[int, ...], Constraints(ge=1, le=2, max_len=2)) == (1, 2)


def test_unsupported_types_are_programming_errors():
    with pytest.raises(TypeError, match="unsupported config field type"):
        convert([1], list[int])


@pytest.mark.parametrize(
    ("hint", "name"),
    [
        (int, "int"),
        (Optional[float], "float | None"),
        (str | None, "str | None"),
        (Literal["a", 1], "'a' | 1"),
        (tuple[int, ...], "tuple[int, ...]"),
        (tuple[tuple[int, int], ...] | None, "tuple[tuple[int, int], ...] | None"),
    ],
)
def test_type_name(hint, name):
    assert type_name(hint) == name


def test_describe_value():
    assert describe_value(None) == "null"
    assert describe_value("four") == "str 'four'"
    assert describe_value([1, 2]) == "list [1, 2]"
    assert describe_value("x" * 200).startswith("str 'xxxx") and len(describe_value("x" * 200)) < 80


def test_to_plain():
    assert to_plain(Top()) == {
        "outer": {"tau": 0.5, "mode": "fast", "undocumented": 3, "names": ["a"], "path": "x", "inner": {"radius": 1.0}},
        "bare": {"radius": 1.0},
    }
    assert to_plain(((1, 2), (3,))) == [[1, 2], [3]]


def test_field_docs_reads_the_docstring_under_each_field():
    assert field_docs(Outer) == {
        "tau": "Idleness forgetting factor.",
        "names": "Names.",
        "path": "A path.",
        "inner": "The inner part.",
    }
    assert field_docs(Inner) == {"radius": "Sensing radius in cells,\non two lines."}
    assert field_docs(Derived)["extra"] == "An extra flag."
    assert field_docs(Derived)["tau"] == "Idleness forgetting factor."
    assert field_docs(Outer) is not field_docs(Outer)


def test_describe_lists_every_dotted_key():
    text = describe(Top)
    lines = text.splitlines()
    assert lines[0] == "The test schema."
    assert "outer: An outer section." in lines
    assert "  outer.tau: float = 0.5; in (0, 1]" in lines
    assert "      Idleness forgetting factor." in lines
    assert "  outer.mode: 'fast' | 'slow' = fast" in lines
    assert "  outer.undocumented: int = 3" in lines
    assert "  outer.names: tuple[str, ...] = [a]; length >= 1" in lines
    assert "  outer.path: str = x; one of 'x', 'y'" in lines
    assert "outer.inner: The inner part." in lines
    assert "  outer.inner.radius: float = 1.0; > 0" in lines
    assert "      Sensing radius in cells," in lines and "      on two lines." in lines
    assert "bare: An inner section." in lines
    assert lines.index("outer: An outer section.") < lines.index("  outer.tau: float = 0.5; in (0, 1]")
    assert "base: other.yaml" in text


def test_describe_marks_required_keys():
    assert "  name: str (required)" in describe(NoDefault).splitlines()


def test_config_error_format():
    error = ConfigError("env.tau", "must be > 0, got 0", "x.yaml, line 2")
    assert str(error) == "env.tau: must be > 0, got 0 (x.yaml, line 2)"
    assert str(ConfigError("", "config file not found: x.yaml")) == "config file not found: x.yaml"
    assert str(Invalid("d_safe", "too big")) == "d_safe: too big"
