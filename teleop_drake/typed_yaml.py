"""Typed YAML files (``yaml_load_typed`` dataclasses) read with one-line errors."""

from __future__ import annotations

import dataclasses as dc

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from .errors import ConfigError


class _AnyTagLoader(yaml.SafeLoader):
    """A safe loader that accepts the ``!Tag`` of Drake's tagged unions (for the syntax check only)."""


def _construct_tagged(loader, suffix, node):
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node)
    return loader.construct_scalar(node)


_AnyTagLoader.add_multi_constructor("!", _construct_tagged)


def load_typed(schema, path: str, field: str, empty: str = "defaults", check=None):
    """Read ``path`` as ``schema``; any unreadable, non-YAML or mistyped file is a ConfigError on ``field``.
    An empty document (no fields) means every default, or with ``empty="error"`` a ConfigError.
    ``check(document)``: called with the parsed mapping before the typed load (a ConfigError naming a field)."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(field, f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise ConfigError(field, f"cannot read {path}: {exc.strerror}") from None
    if "\x00" in text:
        raise ConfigError(field, f"{path}: not a text file (NUL bytes)")
    try:
        document = yaml.load(text, Loader=_AnyTagLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(field, f"{path}: not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    if document is None or document == {}:
        if empty == "error":
            raise ConfigError(field, f"{path}: the file is empty (no fields)")
        document, text = {}, "{}"
    if not isinstance(document, dict):
        raise ConfigError(field, f"{path}: expected a mapping of fields, got a {type(document).__name__}")
    if check is not None:
        check(document)
    try:
        loaded = yaml_load_typed(schema=schema, data=text)
    except (RuntimeError, ValueError, TypeError, KeyError, AttributeError, IndexError, OverflowError,
            AssertionError, yaml.YAMLError) as exc:   # Drake's loader asserts on e.g. a null dataclass
        message = " ".join(str(exc).split()) or f"a value does not fit the schema ({type(exc).__name__})"
        raise ConfigError(field, f"{path}: {message}") from None
    _reject_nulls(loaded, schema(), "")
    return loaded


def _reject_nulls(value, default, prefix: str) -> None:
    """A null where the schema's default is not null (``profile: null`` fills a tagged union with
    None fields): a ConfigError naming the field, before any validation trips over the None."""
    if not dc.is_dataclass(value):
        return
    same_kind = type(default) is type(value)
    for f in dc.fields(value):
        name = f"{prefix}.{f.name}" if prefix else f.name
        got = getattr(value, f.name)
        expected = getattr(default, f.name) if same_kind else _field_default(f)
        if got is None and expected is not None:
            raise ConfigError(name, "needs a value, got null")
        _reject_nulls(got, expected, name)


def _field_default(f):
    if f.default is not dc.MISSING:
        return f.default
    if f.default_factory is not dc.MISSING:
        return f.default_factory()
    return 0   # a required field: any null is an error


def dump_typed(obj) -> str:
    """The dataclass as YAML text (round-trips through :func:`load_typed`)."""
    return yaml_dump_typed(obj)
