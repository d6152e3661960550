"""Typed YAML files (``yaml_load_typed`` dataclasses) read with one-line errors, and written atomically."""

from __future__ import annotations

import os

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


def load_typed(schema, path: str, field: str):
    """Read ``path`` as ``schema``; any unreadable, non-YAML or mistyped file is a ConfigError on ``field``."""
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
    if document is None:
        document = {}
    if not isinstance(document, dict):
        raise ConfigError(field, f"{path}: expected a mapping of fields, got a {type(document).__name__}")
    try:
        return yaml_load_typed(schema=schema, data=text)
    except (RuntimeError, ValueError, TypeError, KeyError, AttributeError, yaml.YAMLError) as exc:
        message = " ".join(str(exc).split())
        raise ConfigError(field, f"{path}: {message}") from None


def dump_typed(obj) -> str:
    """The dataclass as YAML text (round-trips through :func:`load_typed`)."""
    return yaml_dump_typed(obj)


def write_text_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and a rename: the file is whole or absent."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
