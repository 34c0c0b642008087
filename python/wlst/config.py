"""Typed configuration helpers: dataclass <-> JSON and ``--set key=value`` overrides.

Configs in wlst are (frozen or plain) dataclasses, possibly nested. This module offers:

* :func:`to_dict` / :func:`from_dict` — a JSON-safe round trip (tuples become lists and
  back, nested dataclasses recurse, enums by value);
* :func:`apply_overrides` — ``["detector.lr=3e-4", "rounds=2"]`` applied to a config,
  converting each value to the annotated field type and rejecting unknown keys with a
  :class:`~wlst.errors.ConfigError` that names the key.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from wlst.errors import ConfigError

__all__ = ["to_dict", "from_dict", "apply_overrides", "save_json_atomic", "parse_value"]

T = TypeVar("T")


def to_dict(cfg: Any) -> Any:
    """JSON-safe nested representation of a dataclass config (recursively)."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, Mapping):
        return {str(k): to_dict(v) for k, v in cfg.items()}
    if isinstance(cfg, Path):
        return str(cfg)
    if hasattr(cfg, "value") and hasattr(type(cfg), "__members__"):  # Enum
        return cfg.value
    return cfg


def _hints(cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # pragma: no cover - forward refs that cannot resolve
        return {f.name: f.type for f in dataclasses.fields(cls)}


def _convert(value: Any, tp: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin is typing.Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, key)
            except (ConfigError, TypeError, ValueError) as e:
                errors.append(str(e))
        raise ConfigError(f"config key '{key}': {value!r} does not fit {tp}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"config key '{key}': {value!r} is not one of {list(args)}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key '{key}': expected a sequence, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"config key '{key}': expected {len(args)} values, got {len(value)}")
            return tuple(_convert(v, a, key) for v, a in zip(value, args))
        inner = args[0] if args else Any
        seq = [_convert(v, inner, key) for v in value]
        return tuple(seq) if origin is tuple else seq
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"config key '{key}': expected a mapping for {tp.__name__}")
        return from_dict(tp, value, prefix=key + ".")
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        raise ConfigError(f"config key '{key}': expected a boolean, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ConfigError(f"config key '{key}': expected an integer, got {value!r}")
        try:
            return int(value)
        except (TypeError, ValueError):
            raise ConfigError(f"config key '{key}': expected an integer, got {value!r}") from None
    if tp is float:
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"config key '{key}': expected a number, got {value!r}") from None
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{key}': expected a string, got {value!r}")
        return value
    if isinstance(tp, type) and hasattr(tp, "__members__"):  # Enum
        try:
            return tp(value)
        except ValueError:
            raise ConfigError(f"config key '{key}': {value!r} is not a valid {tp.__name__}") from None
    return value


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build dataclass ``cls`` from a nested mapping (inverse of :func:`to_dict`).

    Unknown keys raise :class:`ConfigError`; missing keys take the field defaults.
    """
    if not dataclasses.is_dataclass(cls):
        raise ConfigError(f"{cls!r} is not a dataclass")
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"unknown config key(s): {', '.join(prefix + k for k in sorted(unknown))}")
    kwargs = {k: _convert(v, hints.get(k, Any), prefix + k) for k, v in data.items()}
    return cls(**kwargs)  # type: ignore[return-value]


def parse_value(text: str) -> Any:
    """Parse an override value: JSON when it parses (numbers, lists, true/false/null), else
    the raw string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def apply_overrides(cfg: T, overrides: Iterable[str]) -> T:
    """Return a copy of ``cfg`` with ``key.sub=value`` overrides applied.

    Values are parsed by :func:`parse_value` and converted to the field's annotated type.
    """
    out: Any = cfg
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"override {item!r}: empty key")
        out = _set_path(out, key.split("."), parse_value(raw.strip()), key)
    return out  # type: ignore[no-any-return]


def _set_path(obj: Any, path: list[str], value: Any, full: str) -> Any:
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        raise ConfigError(f"config key '{full}': '{path[0]}' is not inside a config section")
    names = {f.name for f in dataclasses.fields(obj)}
    head = path[0]
    if head not in names:
        raise ConfigError(f"unknown config key '{full}' (valid here: {', '.join(sorted(names))})")
    if len(path) == 1:
        new = _convert(value, _hints(type(obj)).get(head, Any), full)
    else:
        new = _set_path(getattr(obj, head), path[1:], value, full)
    return dataclasses.replace(obj, **{head: new})


def save_json_atomic(path: str | Path, data: Any) -> None:
    """Write JSON to ``path`` atomically (see :mod:`wlst.atomic`)."""
    from wlst.atomic import atomic_write_json

    atomic_write_json(path, data)
