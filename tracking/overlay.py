"""Config is data: frozen dataclasses with defaults, overridden by TOML, overridden by CLI flags.

:func:`override` checks every value against its field's annotation before the dataclass is rebuilt:
``Literal[...]`` and :class:`~enum.Enum` fields take one of their allowed values, ``int`` fields an
integer (``float`` fields an integer or a float), ``tuple[...]`` fields a list of the right length and
element type, nested dataclasses a table. Range checks live in each dataclass's ``__post_init__``; their
``ValueError`` comes back as a :class:`ConfigError` naming the key. Every error is one line::

    cfg.toml: tracker.association.matching: got 'best', expected one of 'most', 'gain'
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import os
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from tracking.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

T = TypeVar("T")
MAX_CONFIG_BYTES = 1 << 20  # a config is a few kB; more is not a config (and is never read whole)


class _Mismatch(Exception):
    """A value does not fit a type; ``expected`` says what would."""

    def __init__(self, expected: str) -> None:
        super().__init__(expected)
        self.expected = expected


def load_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The TOML document at ``path``; unreadable or invalid files are a one-line :class:`ConfigError`."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            text = fh.read(MAX_CONFIG_BYTES + 1)
        if len(text) > MAX_CONFIG_BYTES:
            raise ConfigError(f"{path}: config file larger than {MAX_CONFIG_BYTES} bytes; not read")
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: config is not UTF-8 text ({e.reason} at byte {e.start})") from e
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config: {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from e


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _describe(tp: Any) -> str:
    """What a value of type ``tp`` looks like, in words."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join("none" if a is type(None) else _describe(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list (each {_describe(args[0])})"
        parts = [_describe(a) for a in args]
        if len(set(parts)) == 1:
            return f"a list of {len(args)} (each {parts[0]})"
        return f"a list of {len(args)}: " + ", ".join(parts)
    if dataclasses.is_dataclass(tp):
        return "a table"
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string", Path: "a path"}
    return names.get(tp, getattr(tp, "__name__", str(tp)))


def _check(value: Any, tp: Any) -> Any:
    """``value`` converted to ``tp`` (ints to floats, lists to tuples, strings to enums); :class:`_Mismatch`
    when it does not fit."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin is typing.Literal:
        for a in args:  # True == 1 in Python: the type must agree too
            if value == a and type(value) is type(a):
                return a
        raise _Mismatch(_describe(tp))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        if isinstance(value, tp):
            return value
        for m in tp:
            if value == m.value or (isinstance(value, str) and value == m.name):
                return m
        raise _Mismatch(_describe(tp))
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _check(value, a)
            except _Mismatch:
                pass
        raise _Mismatch(_describe(tp))
    if tp is bool or tp is str:
        if isinstance(value, tp):
            return value
        raise _Mismatch(_describe(tp))
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _Mismatch(_describe(tp))
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise _Mismatch(_describe(tp))
    if tp is Path:
        if isinstance(value, (str, os.PathLike)):
            return Path(value)
        raise _Mismatch(_describe(tp))
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise _Mismatch(_describe(tp))
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif not args:
            return tuple(value)
        if len(value) != len(args):
            raise _Mismatch(_describe(tp))
        try:
            return tuple(_check(v, a) for v, a in zip(value, args, strict=True))
        except _Mismatch:
            raise _Mismatch(_describe(tp)) from None
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise _Mismatch(_describe(tp))
    if origin is not None:  # list[...], dict[...], ...: the container type only
        if isinstance(value, origin):
            return value
        raise _Mismatch(_describe(origin))
    if isinstance(tp, type) and not isinstance(value, tp):
        raise _Mismatch(_describe(tp))
    return value


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _replace(cfg: T, changes: dict[str, Any], where: str, path: str) -> T:
    try:
        return dataclasses.replace(cfg, **changes)  # type: ignore[type-var]
    except (TypeError, ValueError) as e:  # __post_init__ range checks
        culprit, message = path, str(e)
        for key, value in changes.items():  # name the one key that fails on its own, if there is one
            try:
                dataclasses.replace(cfg, **{key: value})  # type: ignore[type-var]
            except (TypeError, ValueError):
                culprit = _join(path, key)
                message = message.removeprefix(f"{key} ").removeprefix(f"{key}: ")
                break
        raise ConfigError(f"{where}: {culprit or type(cfg).__name__}: {message}") from e


def override(cfg: T, values: Mapping[str, Any], where: str = "config", path: str = "") -> T:
    """A copy of dataclass ``cfg`` with ``values`` (nested mappings for nested dataclasses) applied.

    ``where`` names the source (a file, ``options``) and ``path`` the key path of ``cfg`` in it
    (``tracker.association``). Unknown keys, values that do not fit their field's type, and values that fail
    the dataclass's own checks are a one-line :class:`ConfigError` naming the key, the value and what is
    allowed.
    """
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"override needs a dataclass instance, got {type(cfg).__name__}")
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where}: {path or type(cfg).__name__}: got {values!r}, expected a table")
    hints = _hints(type(cfg))
    fields = [f.name for f in dataclasses.fields(cfg) if f.init]
    changes: dict[str, Any] = {}
    for key, value in values.items():
        key_path = _join(path, str(key))
        if key not in fields:
            raise ConfigError(f"{where}: {key_path}: unknown key {key!r} (known: {', '.join(sorted(fields))})")
        current = getattr(cfg, key)
        if dataclasses.is_dataclass(current) and not isinstance(current, type) and isinstance(value, Mapping):
            changes[key] = override(current, value, where, key_path)
            continue
        try:
            changes[key] = _check(value, hints[key])
        except _Mismatch as m:
            raise ConfigError(f"{where}: {key_path}: got {value!r}, expected {m.expected}") from None
    return _replace(cfg, changes, where, path)


def check_choices(cfg: Any) -> None:
    """``ValueError`` unless every ``Literal``/``Enum`` field of dataclass ``cfg`` holds an allowed value.

    For ``__post_init__``: a config built directly (not through :func:`override`) is checked too.
    """
    cls: type = type(cfg)
    for name, tp in _hints(cls).items():
        choice = typing.get_origin(tp) is typing.Literal or (isinstance(tp, type) and issubclass(tp, enum.Enum))
        if not choice:
            continue
        value = getattr(cfg, name)
        try:
            _check(value, tp)
        except _Mismatch as m:
            raise ValueError(f"{name}: got {value!r}, expected {m.expected}") from None


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as plain data, for summary.json."""
    return dataclasses.asdict(cfg)
