"""Typed, validated configuration: YAML mappings -> frozen dataclasses.

One generic mechanism serves every section. A section is a frozen dataclass whose fields
carry their allowed range in metadata (``param(default, gt=0, ...)``). ``build(cls, data)``
walks the mapping, rejects unknown keys, wrong types and out-of-range values, and collects
*every* problem as ``<file>: <key.path>: <what is allowed> (got <value>)`` before raising one
:class:`ConfigError`. Nothing here opens a device; only :func:`load_yaml` reads a file.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """Every problem found in one configuration source, one per line."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


def param(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[Any, ...] | None = None,
    doc: str = "",
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with its allowed range (checked by :func:`build`)."""
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str | None:
    parts = []
    if meta.get("gt") is not None:
        parts.append(f"> {meta['gt']}")
    if meta.get("ge") is not None:
        parts.append(f">= {meta['ge']}")
    if meta.get("lt") is not None:
        parts.append(f"< {meta['lt']}")
    if meta.get("le") is not None:
        parts.append(f"<= {meta['le']}")
    return " and ".join(parts) if parts else None


def _check_range(value: float, meta: Mapping[str, Any]) -> bool:
    if meta.get("gt") is not None and not value > meta["gt"]:
        return False
    if meta.get("ge") is not None and not value >= meta["ge"]:
        return False
    if meta.get("lt") is not None and not value < meta["lt"]:
        return False
    if meta.get("le") is not None and not value <= meta["le"]:
        return False
    return True


class _Ctx:
    def __init__(self, source: str):
        self.source = source
        self.problems: list[str] = []

    def fail(self, path: str, text: str, got: Any) -> None:
        where = path if path else "(top level)"
        shown = got if isinstance(got, int | float) and not isinstance(got, bool) else repr(got)
        self.problems.append(f"{self.source}: {where}: {text} (got {shown})")


_BAD = object()  # marks a value that failed validation (the problem is already recorded)


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def _convert(tp: Any, value: Any, path: str, ctx: _Ctx, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return _convert(inner[0], value, path, ctx, meta)
        raise TypeError(f"unsupported union {tp}")
    if origin is typing.Literal:
        if value not in args:
            ctx.fail(path, "must be one of " + ", ".join(repr(a) for a in args), value)
            return _BAD
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            ctx.fail(path, "must be a mapping", value)
            return _BAD
        return _build(tp, value, path, ctx)
    if tp is bool:
        if not isinstance(value, bool):
            ctx.fail(path, "must be true or false", value)
            return _BAD
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            ctx.fail(path, "must be an integer" + _suffix(meta), value)
            return _BAD
        return _ranged(value, path, ctx, meta)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            ctx.fail(path, "must be a number" + _suffix(meta), value)
            return _BAD
        v = float(value)
        if not math.isfinite(v):
            ctx.fail(path, "must be a finite number", value)
            return _BAD
        return _ranged(v, path, ctx, meta, shown=value)
    if tp is str:
        if not isinstance(value, str):
            ctx.fail(path, "must be a string", value)
            return _BAD
        choices = meta.get("choices")
        if choices is not None and value not in choices:
            ctx.fail(path, "must be one of " + ", ".join(map(str, choices)), value)
            return _BAD
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            ctx.fail(path, "must be a list", value)
            return _BAD
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_convert(args[0], v, f"{path}[{i}]", ctx, meta) for i, v in enumerate(value)]
        else:
            if len(value) != len(args):
                ctx.fail(path, f"must be a list of {len(args)} values", value)
                return _BAD
            items = [
                _convert(a, v, f"{path}[{i}]", ctx, meta)
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            ]
        return _BAD if any(i is _BAD for i in items) else tuple(items)
    if origin in (dict, Mapping, typing.Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            ctx.fail(path, "must be a mapping", value)
            return _BAD
        ktype, vtype = args if args else (str, Any)
        out = {}
        for k, v in value.items():
            kk = _convert(ktype, k, _join(path, k), ctx, {})
            vv = _convert(vtype, v, _join(path, k), ctx, meta)
            if kk is not _BAD and vv is not _BAD:
                out[kk] = vv
        return types.MappingProxyType(out)
    if tp is Any:
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")


def _suffix(meta: Mapping[str, Any]) -> str:
    r = _range_text(meta)
    return f" {r}" if r else ""


def _ranged(value: float, path: str, ctx: _Ctx, meta: Mapping[str, Any], shown: Any = None) -> Any:
    shown = value if shown is None else shown
    if not _check_range(value, meta):
        ctx.fail(path, "must be " + (_range_text(meta) or "in range"), shown)
        return _BAD
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        ctx.fail(path, "must be one of " + ", ".join(map(str, choices)), shown)
        return _BAD
    return value


def _build(cls: type[T], data: Mapping[str, Any], path: str, ctx: _Ctx) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            ctx.fail(_join(path, key), "unknown key; allowed: " + ", ".join(sorted(fields)), key)
    kwargs: dict[str, Any] = {}
    bad = False
    for name, f in fields.items():
        sub = _join(path, name)
        if name in data:
            v = _convert(hints[name], data[name], sub, ctx, f.metadata)
            if v is _BAD:
                bad = True
            else:
                kwargs[name] = v
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            ctx.fail(sub, "is required", None)
            bad = True
    if bad:
        return _BAD
    try:
        obj = cls(**kwargs)
    except ValueError as exc:  # cross-field checks in __post_init__, one problem per line
        prefix = f"{path}." if path else ""
        ctx.problems += [f"{ctx.source}: {prefix}{line}" for line in str(exc).splitlines()]
        return _BAD
    return obj


def build(cls: type[T], data: Any, source: str = "<config>", path: str = "") -> T:
    """Validate ``data`` against the dataclass ``cls``; raise ConfigError with every problem."""
    ctx = _Ctx(source)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        ctx.fail(path, "must be a mapping", data)
        raise ConfigError(ctx.problems)
    obj = _build(cls, data, path, ctx)
    if ctx.problems or obj is _BAD:
        raise ConfigError(ctx.problems or [f"{source}: invalid"])
    return obj


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file with ``yaml.safe_load``; errors name the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([f"{p}: cannot read: {exc.strerror or exc}"]) from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError([f"{p}:{where} not valid YAML: {getattr(exc, 'problem', exc)}"]) from exc
