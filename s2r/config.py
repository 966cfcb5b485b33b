"""Typed dataclass configuration: saved beside every run, loaded back, overridden from the CLI.

Overrides are ``dotted.key=value`` strings (``ppo.lr=1e-4``, ``env.tasks=[PickCube,PushCube]``);
values are parsed as YAML scalars/lists and coerced to the field's declared type.
"""
from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Callable, TypeVar

import yaml

from s2r.errors import S2RError
from s2r.io import write_text_atomic

C = TypeVar("C")


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        last: Exception | None = None
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except S2RError as e:
                last = e
        raise last or S2RError(f"Bad value {value!r} for {where}.")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise S2RError(f"{where} must be a mapping, got {value!r}.")
        return from_dict(tp, value, where)
    if origin in (list, tuple):
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            value = [value]
        inner = args[0] if args else Any
        out = [_coerce(v, inner, f"{where}[]") for v in value]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise S2RError(f"{where} must be a mapping, got {value!r}.")
        return dict(value)
    if origin is typing.Literal:
        if value not in args:
            raise S2RError(f"Bad value {value!r} for {where}; accepted: {', '.join(map(str, args))}.")
        return value
    if tp is Any:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        if str(value).lower() in ("1", "true", "yes", "on"):
            return True
        if str(value).lower() in ("0", "false", "no", "off"):
            return False
        raise S2RError(f"{where} must be true or false, got {value!r}.")
    if tp in (int, float, str):
        try:
            if tp is int and isinstance(value, float) and not value.is_integer():
                raise ValueError
            return tp(value)
        except (TypeError, ValueError):
            raise S2RError(f"{where} must be {tp.__name__}, got {value!r}.") from None
    return value


def from_dict(cls: type[C], data: dict[str, Any], where: str = "config") -> C:
    """Build dataclass ``cls`` from a (possibly partial) mapping; unknown keys are errors."""
    hints = _field_types(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise S2RError(
            f"Unknown key(s) {', '.join(sorted(unknown))} in {where}. "
            f"Accepted keys: {', '.join(sorted(names))}."
        )
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in data.items()}
    return cls(**kwargs)


def apply_overrides(cfg: C, overrides: list[str]) -> C:
    """Return a copy of ``cfg`` with ``a.b=value`` overrides applied."""
    data = to_dict(cfg)
    for ov in overrides:
        if "=" not in ov:
            raise S2RError(f"Override {ov!r} must look like key=value (e.g. ppo.lr=3e-4).")
        key, raw = ov.split("=", 1)
        parts = key.strip().split(".")
        node = data
        for p in parts[:-1]:
            if not isinstance(node, dict) or p not in node:
                raise S2RError(f"Override {ov!r}: no config section {p!r}.")
            node = node[p]
        if not isinstance(node, dict) or parts[-1] not in node:
            accepted = ", ".join(sorted(node)) if isinstance(node, dict) else ""
            raise S2RError(f"Override {ov!r}: no key {parts[-1]!r}. Accepted: {accepted}.")
        node[parts[-1]] = yaml.safe_load(raw) if raw != "" else ""
    return from_dict(type(cfg), data)


def save(cfg: Any, path: str | Path) -> None:
    write_text_atomic(path, yaml.safe_dump(to_dict(cfg), sort_keys=False))


def load(cls: type[C], path: str | Path, migrate: Callable[[dict[str, Any]], dict[str, Any]] | None = None) -> C:
    """``cls`` from the YAML file ``path``; ``migrate`` first rewrites the keys of an older version."""
    path = Path(path)
    if not path.is_file():
        raise S2RError(f"Config file {str(path)!r} does not exist.")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise S2RError(f"Config file {str(path)!r} is not valid YAML: {e}") from e
    return from_dict(cls, migrate(data) if migrate else data)
