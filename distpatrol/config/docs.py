"""Documentation of config sections: the docstring under each field and a listing of every key."""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import textwrap
from typing import Any

import yaml

from distpatrol.config.fields import constraints, field_default, is_section, to_plain, type_hints, type_name

_WIDTH = 88
_DOC_INDENT = " " * 6
_FOOTER = (
    "Set any key with a KEY=VALUE override, VALUE in YAML syntax (env.seed=null, env.start_positions=[[1, 2]]); "
    "a config file may start with 'base: other.yaml' to inherit every value of another file."
)


def field_docs(cls: type) -> dict[str, str]:
    """The docstring written under each field of a dataclass, inherited fields included."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if dataclasses.is_dataclass(klass):
            docs.update(_parse(klass)[1])
    return docs


def describe(schema: type) -> str:
    """A readable listing of every dotted key with its type, default, allowed values and doc."""
    lines = [_parse(schema)[0]]
    _describe_section(schema, "", dataclasses.MISSING, lines)
    lines += [""] + textwrap.wrap(_FOOTER, _WIDTH)
    return "\n".join(lines).lstrip("\n")


@functools.cache
def _parse(cls: type) -> tuple[str, dict[str, str]]:
    """(class docstring, field docstrings) read from the source of `cls` alone."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return "", {}
    node = ast.parse(textwrap.dedent(source)).body[0]
    assert isinstance(node, ast.ClassDef)
    docs = {}
    for statement, following in zip(node.body, node.body[1:]):
        if (
            isinstance(statement, ast.AnnAssign)
            and isinstance(statement.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[statement.target.id] = inspect.cleandoc(following.value.value)
    return ast.get_docstring(node) or "", docs


def _describe_section(cls: type, prefix: str, defaults: Any, lines: list[str]) -> None:
    docs, hints = field_docs(cls), type_hints(cls)
    fields = [field for field in dataclasses.fields(cls) if field.init]
    for field in fields:
        if is_section(hints[field.name]):
            continue
        default = _default(field, defaults)
        summary = f"  {prefix}{field.name}: {type_name(hints[field.name])}"
        summary += " (required)" if default is dataclasses.MISSING else f" = {_yaml_text(default)}"
        limits = constraints(field).describe()
        lines.append(f"{summary}; {limits}" if limits else summary)
        for line in docs.get(field.name, "").splitlines():
            lines.extend(textwrap.wrap(line, _WIDTH, initial_indent=_DOC_INDENT, subsequent_indent=_DOC_INDENT))
    for field in fields:
        hint = hints[field.name]
        if not is_section(hint):
            continue
        doc = docs.get(field.name) or _parse(hint)[0]
        lines += ["", f"{prefix}{field.name}: {doc}" if doc else f"{prefix}{field.name}:"]
        _describe_section(hint, f"{prefix}{field.name}.", _default(field, defaults), lines)


def _default(field: dataclasses.Field, section_default: Any) -> Any:
    """The field's value in the enclosing section's default instance, else its own default."""
    if section_default is dataclasses.MISSING:
        return field_default(field)
    return getattr(section_default, field.name)


def _yaml_text(value: Any) -> str:
    text = yaml.safe_dump(to_plain(value), default_flow_style=True, width=float("inf"), allow_unicode=True)
    return text.removesuffix("\n").removesuffix("\n...")
