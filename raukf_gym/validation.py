"""Typed, range-checked configuration dataclasses built from plain mappings (YAML).

A config class is a frozen dataclass whose fields are declared with :func:`param`. Building it
with :func:`from_mapping` checks every key and value *before* anything runs, and an error names
the dotted key and what is allowed::

    ConfigError: filter.gamma = 2.0 is out of range: allowed 0 < gamma <= 1

Supported field types: ``float``, ``int``, ``bool``, ``str`` (with ``choices``), fixed-length
``tuple[float, ...]`` (``length``), nested config dataclasses, ``tuple[<dataclass>, ...]`` (a
YAML list), and ``dict[str, <dataclass>]`` (a YAML mapping of named entries).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any


class ConfigError(ValueError):
    """An invalid configuration: the message names the key and the allowed values."""


def param(
    default: Any = dataclasses.MISSING,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple | None = None,
    length: int | None = None,
    doc: str = "",
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """Declare a config field with its allowed range (``lo``/``hi``, open or closed) or ``choices``."""
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices, length=length, doc=doc)
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def describe_range(name: str, meta: Mapping[str, Any]) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    if meta.get("choices") is not None:
        return f"one of {list(meta['choices'])}"
    left = "" if lo is None else f"{lo:g} {'<' if meta.get('lo_open') else '<='} "
    right = "" if hi is None else f" {'<' if meta.get('hi_open') else '<='} {hi:g}"
    if not left and not right:
        return "any finite value"
    return f"{left}{name}{right}"


def _check_number(key: str, name: str, value: Any, meta: Mapping[str, Any], kind: type) -> float | int:
    if isinstance(value, str):
        # YAML 1.1 reads '1e-18' (no dot) as a string: accept numeric strings
        try:
            value = float(value)
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} = {value!r} must be a number ({describe_range(name, meta)})")
    if kind is int:
        if isinstance(value, float) and not value.is_integer():
            raise ConfigError(f"{key} = {value!r} must be an integer ({describe_range(name, meta)})")
        value = int(value)
    else:
        value = float(value)
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{key} = {value!r} must be finite ({describe_range(name, meta)})")
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (
        (lo is not None and (value < lo or (meta.get("lo_open") and value == lo)))
        or (hi is not None and (value > hi or (meta.get("hi_open") and value == hi)))
    )
    if bad:
        raise ConfigError(f"{key} = {value!r} is out of range: allowed {describe_range(name, meta)}")
    return value


def _convert(key: str, name: str, tp: Any, value: Any, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None and len(non_none) < len(args):
            return None
        return _convert(key, name, non_none[0], value, meta)
    if dataclasses.is_dataclass(tp):
        if value is None:
            value = {}
        return from_mapping(tp, value, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} = {value!r} must be a list")
        elem = args[0]
        if dataclasses.is_dataclass(elem):
            return tuple(from_mapping(elem, v, f"{key}[{i}]") for i, v in enumerate(value))
        n = meta.get("length")
        if n is not None and len(value) != n:
            raise ConfigError(f"{key} must have {n} entries, got {len(value)}")
        return tuple(_convert(f"{key}[{i}]", name, elem, v, meta) for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a mapping of named entries")
        elem = args[1]
        return {str(k): _convert(f"{key}.{k}", str(k), elem, v, {}) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r} must be true or false")
        return value
    if tp in (int, float):
        return _check_number(key, name, value, meta, tp)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r} must be a string")
        choices = meta.get("choices")
        if choices is not None and value not in choices:
            raise ConfigError(f"{key} = {value!r} is not allowed: allowed {describe_range(name, meta)}")
        return value
    raise TypeError(f"unsupported config type {tp!r} for {key}")


def from_mapping(cls: type, data: Mapping[str, Any] | None, prefix: str = "") -> Any:
    """Build config dataclass ``cls`` from ``data``, checking every key and value."""
    if data is None:
        data = {}
    if dataclasses.is_dataclass(data) and isinstance(data, cls):
        return data
    where = prefix or cls.__name__
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where} must be a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        k = unknown[0]
        key = f"{prefix}.{k}" if prefix else str(k)
        raise ConfigError(f"{key}: unknown key; allowed keys here: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(key, name, hints[name], data[name], f.metadata)
        elif dataclasses.is_dataclass(hints[name]) and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            kwargs[name] = from_mapping(hints[name], {}, key)
    try:
        obj = cls(**kwargs)
    except TypeError as exc:  # a required field missing
        raise ConfigError(f"{where}: {exc}") from None
    check = getattr(obj, "check", None)
    if check is not None:
        check(where)
    return obj


def to_mapping(obj: Any) -> Any:
    """Plain (YAML-ready) form of a config dataclass."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_mapping(v) for k, v in obj.items()}
    return obj


def set_path(data: dict, dotted: str, value: Any) -> None:
    """Set ``data[a][b][c] = value`` for ``dotted = 'a.b.c'``, creating missing levels.

    Unknown keys are not checked here: the validation that follows names them.
    """
    node = data
    parts = dotted.split(".")
    for p in parts[:-1]:
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            nxt = {}
            node[p] = nxt
        node = nxt
    node[parts[-1]] = value


def with_overrides(obj: Any, overrides: Mapping[str, Any]) -> Any:
    """Copy of config ``obj`` with the dotted-key ``overrides`` applied, validated once."""
    data = to_mapping(obj)
    for k, v in overrides.items():
        set_path(data, k, v)
    return from_mapping(type(obj), data)
