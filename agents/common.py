"""Small helpers shared by the agent scripts: typed args from YAML + ``--set`` overrides."""

from __future__ import annotations

import dataclasses
import os
import typing
from typing import Any

import yaml

from raukf_gym.config import read_yaml
from raukf_gym.validation import ConfigError

REPO_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def repo_path(path: str) -> str:
    """``path`` as given if it exists, else relative to the repository."""
    return path if os.path.isabs(path) or os.path.exists(path) else os.path.join(REPO_DIR, path)


def load_args(cls: type, source: str | dict | None, overrides: list[str]) -> Any:
    """Build the args dataclass ``cls`` from a YAML file (or a mapping) and ``key=value`` overrides.

    Unknown keys raise :class:`ConfigError` naming them; values are converted to the field types.
    """
    if isinstance(source, dict):
        data = dict(source)
    else:
        data = dict(read_yaml(repo_path(source))) if source else {}
    for o in overrides:
        if "=" not in o:
            raise ConfigError(f"override {o!r} must look like key=value")
        k, v = o.split("=", 1)
        data[k.strip()] = yaml.safe_load(v)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown key; allowed keys: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for k, v in data.items():
        tp = hints[k]
        try:
            if tp in (int, float) and not isinstance(v, bool):
                v = tp(v)
            elif tp is bool and not isinstance(v, bool):
                raise TypeError
        except (TypeError, ValueError):
            raise ConfigError(f"{k} = {v!r} must be of type {getattr(tp, '__name__', tp)}") from None
        kwargs[k] = v
    args = cls(**kwargs)
    check = getattr(args, "check", None)
    if check is not None:
        check()
    return args
