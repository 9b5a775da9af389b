"""Load YAML config files onto a tree of frozen section dataclasses, strictly.

Values are layered: the schema defaults, then the file, then dotted `KEY=VALUE`
overrides whose VALUE is YAML (`env.seed=null`, `env.start_positions=[[1, 2], [3, 4]]`).
A file may start with `base: other.yaml` (a path relative to that file) to inherit
every value of another file, recursively; its own keys win. Every value is then
converted strictly, range-checked, and each section's `check()` runs; any failure
raises a ConfigError naming the dotted key and where its value came from.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml
from yaml.constructor import SafeConstructor

from distpatrol.config.errors import ConfigError, Invalid
from distpatrol.config.fields import (
    constraints,
    convert,
    describe_value,
    field_default,
    is_section,
    to_plain,
    type_hints,
    type_name,
)

BASE_KEY = "base"
"""Top-level file key naming the preset file a file inherits from."""

_DEFAULT_SOURCE = "default"
_NULL_TAG = "tag:yaml.org,2002:null"

Layer = dict[str, tuple[Any, str]]
"""Dotted leaf key -> (raw value, where it came from)."""

Where = Callable[[yaml.Node], str]
T = TypeVar("T")


def load_config(schema: type[T], path: str | Path | None = None, overrides: Sequence[str] = ()) -> T:
    """Build a validated `schema` instance from its defaults, an optional YAML file and dotted overrides."""
    layer = _defaults(schema, "")
    if path is not None:
        layer.update(_read_file(schema, Path(path), (), ""))
    layer.update(_parse_overrides(schema, overrides))
    return _build(schema, layer)


def parse_config(schema: type[T], text: str, source: str = "<config text>") -> T:
    """Build a validated `schema` instance from YAML text without `base:` (what dump_config writes)."""
    layer = _defaults(schema, "")
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as error:
        raise ConfigError("", _yaml_problem(error), source) from None
    if root is not None:
        if not isinstance(root, yaml.MappingNode):
            raise ConfigError("", "top level must be a mapping of sections", source)
        _walk(schema, root, "", lambda node: f"{source}, line {node.start_mark.line + 1}", layer, allow_base=False)
    return _build(schema, layer)


def with_overrides(cfg: T, overrides: Sequence[str]) -> T:
    """A validated copy of a config instance with dotted overrides applied."""
    layer = _flatten_instance(cfg, "", "given config")
    layer.update(_parse_overrides(type(cfg), overrides))
    return _build(type(cfg), layer)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """Nested plain dict of a config instance, sections in schema order and tuples as lists."""
    return to_plain(cfg)


def dump_config(cfg: Any) -> str:
    """YAML text of a config instance that `load_config` reads back to an equal instance."""
    return yaml.dump(config_to_dict(cfg), Dumper=_Dumper, sort_keys=False, default_flow_style=False, allow_unicode=True)


class _Dumper(yaml.SafeDumper):
    """Safe YAML dumper writing sections as block mappings and lists in flow style."""

    def represent_list(self, data: list[Any]) -> yaml.Node:
        """A flow sequence: `[[1, 2], [3, 4]]`."""
        return self.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)

    def represent_str(self, data: str) -> yaml.Node:
        """A string, double-quoted when it holds a character YAML would read as a line break."""
        style = '"' if any(char in _LINE_BREAKS for char in data) else None
        return self.represent_scalar("tag:yaml.org,2002:str", data, style=style)


_LINE_BREAKS = "\x85\u2028\u2029"
_Dumper.add_representer(list, _Dumper.represent_list)
_Dumper.add_representer(str, _Dumper.represent_str)


def _init_fields(cls: type) -> list[dataclasses.Field]:
    return [field for field in dataclasses.fields(cls) if field.init]


def _field_hints(cls: type) -> dict[str, Any]:
    return {field.name: type_hints(cls)[field.name] for field in _init_fields(cls)}


def _defaults(cls: type, prefix: str) -> Layer:
    layer: Layer = {}
    for field in _init_fields(cls):
        key, hint = prefix + field.name, type_hints(cls)[field.name]
        default = field_default(field)
        if is_section(hint):
            if default is dataclasses.MISSING:
                layer.update(_defaults(hint, key + "."))
            else:
                layer.update(_flatten_instance(default, key + ".", _DEFAULT_SOURCE))
        elif default is not dataclasses.MISSING:
            layer[key] = (default, _DEFAULT_SOURCE)
    return layer


def _flatten_instance(section: Any, prefix: str, source: str) -> Layer:
    layer: Layer = {}
    for field in _init_fields(type(section)):
        key, value = prefix + field.name, getattr(section, field.name)
        if is_section(type_hints(type(section))[field.name]):
            layer.update(_flatten_instance(value, key + ".", source))
        else:
            layer[key] = (value, source)
    return layer


def _read_file(schema: type, path: Path, chain: tuple[tuple[Path, str], ...], included_at: str) -> Layer:
    if not path.is_file():
        raise ConfigError(BASE_KEY if included_at else "", f"config file not found: {path}", included_at)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError("", f"cannot read config file: {error}", str(path)) from None
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        raise ConfigError("", _yaml_problem(error), f"{path}, line {mark.line + 1}" if mark else str(path)) from None
    if root is None:
        return {}

    def where(node: yaml.Node) -> str:
        return f"{path}, line {node.start_mark.line + 1}"

    if not isinstance(root, yaml.MappingNode):
        kind = "sequence" if isinstance(root, yaml.SequenceNode) else "scalar"
        raise ConfigError("", f"top level must be a mapping of sections, got a {kind}", where(root))
    layer: Layer = {}
    base = _walk(schema, root, "", where, layer, allow_base=True)
    if base is None:
        return layer
    key_node, value_node = base
    name = _construct(value_node, BASE_KEY, where(key_node))
    if not isinstance(name, str) or not name:
        raise ConfigError(BASE_KEY, f"expected a file path, got {describe_value(name)}", where(key_node))
    base_path = path.parent / name
    chain = (*chain, (path.resolve(), str(path)))
    if base_path.resolve() in {resolved for resolved, _ in chain}:
        cycle = " -> ".join([shown for _, shown in chain] + [str(base_path)])
        raise ConfigError(BASE_KEY, f"inheritance cycle: {cycle}", where(key_node))
    return _read_file(schema, base_path, chain, where(key_node)) | layer


def _walk(
    cls: type, node: yaml.MappingNode, prefix: str, where: Where, layer: Layer, allow_base: bool = False
) -> tuple[yaml.Node, yaml.Node] | None:
    """Flatten a YAML mapping of `cls` keys into `layer`; return the (key, value) nodes of `base:` if allowed."""
    hints = _field_hints(cls)
    known = list(hints) + ([BASE_KEY] if allow_base else [])
    seen: dict[str, yaml.Node] = {}
    base = None
    for key_node, value_node in node.value:
        if not isinstance(key_node, yaml.ScalarNode):
            raise ConfigError(prefix.rstrip("."), "keys must be plain names", where(key_node))
        name = key_node.value
        key = prefix + name
        if name in seen:
            first_line = seen[name].start_mark.line + 1
            raise ConfigError(key, f"duplicate key; first set at line {first_line}", where(key_node))
        seen[name] = key_node
        if allow_base and name == BASE_KEY:
            base = (key_node, value_node)
        elif name not in hints:
            raise ConfigError(key, _unknown(name, known, hints), where(key_node))
        else:
            _put(layer, hints[name], key, value_node, where(key_node), where)
    return base


def _put(layer: Layer, hint: Any, key: str, node: yaml.Node, source: str, where: Where) -> None:
    """Store the value of `node` under `key`, flattening a section mapping into its leaf keys."""
    if not is_section(hint):
        layer[key] = (_construct(node, key, source), source)
    elif isinstance(node, yaml.MappingNode):
        _walk(hint, node, key + ".", where, layer)
    elif node.tag != _NULL_TAG:
        got = describe_value(_construct(node, key, source))
        raise ConfigError(key, f"expected a mapping of {hint.__name__} keys, got {got}", source)


def _unknown(name: str, known: list[str], hints: dict[str, Any]) -> str:
    noun = "section" if hints and all(is_section(hint) for hint in hints.values()) else "key"
    close = difflib.get_close_matches(name, known, n=1)
    if close:
        return f"unknown {noun}; did you mean {close[0]!r}?"
    return f"unknown {noun}; known {noun}s: {', '.join(known)}"


def _construct(node: yaml.Node, key: str, source: str) -> Any:
    try:
        return SafeConstructor().construct_object(node, deep=True)
    except yaml.YAMLError as error:
        raise ConfigError(key, _yaml_problem(error), source) from None


def _yaml_problem(error: yaml.YAMLError) -> str:
    return f"invalid YAML: {getattr(error, 'problem', None) or error}"


def _parse_overrides(schema: type, overrides: Sequence[str]) -> Layer:
    layer: Layer = {}
    for text in overrides:
        source = f"override {text!r}"
        key, equals, value_text = text.partition("=")
        key = key.strip()
        if not equals or not key:
            raise ConfigError(key, "override must look like KEY=VALUE", source)
        hint = _resolve(schema, key, source)
        try:
            node = yaml.compose(value_text, Loader=yaml.SafeLoader)
        except yaml.YAMLError as error:
            raise ConfigError(key, _yaml_problem(error), source) from None
        _put(layer, hint, key, node or yaml.ScalarNode(_NULL_TAG, ""), source, lambda _: source)
    return layer


def _resolve(schema: type, key: str, source: str) -> Any:
    """The annotation of a dotted key, or a ConfigError for an unknown one."""
    hint = schema
    parts = key.split(".")
    for depth, name in enumerate(parts):
        dotted = ".".join(parts[: depth + 1])
        if not is_section(hint):
            raise ConfigError(key, f"unknown key; {parts[depth - 1]!r} is a {type_name(hint)}, not a section", source)
        hints = _field_hints(hint)
        if name not in hints:
            raise ConfigError(dotted, _unknown(name, list(hints), hints), source)
        hint = hints[name]
    return hint


def _build(schema: type, layer: Layer) -> Any:
    sections: list[tuple[Any, str]] = []
    cfg = _instantiate(schema, "", layer, sections)
    for section, prefix in sections:
        check = getattr(section, "check", None)
        if check is None:
            continue
        try:
            check()
        except Invalid as error:
            key = prefix + error.key
            raise ConfigError(key, error.message, layer.get(key, (None, ""))[1]) from None
    return cfg


def _instantiate(cls: type, prefix: str, layer: Layer, sections: list[tuple[Any, str]]) -> Any:
    """Convert and range-check every leaf, then construct the sections bottom-up (checks run later)."""
    kwargs = {}
    for field in _init_fields(cls):
        key, hint = prefix + field.name, type_hints(cls)[field.name]
        if is_section(hint):
            kwargs[field.name] = _instantiate(hint, key + ".", layer, sections)
            continue
        if key not in layer:
            raise ConfigError(key, "required key is missing (it has no default)")
        value, source = layer[key]
        try:
            kwargs[field.name] = convert(value, hint, constraints(field))
        except Invalid as error:
            raise ConfigError(key + error.key, error.message, source) from None
    section = cls(**kwargs)
    sections.append((section, prefix))
    return section
