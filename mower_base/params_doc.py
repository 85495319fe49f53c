"""What a configuration holds, in words: every key with its value, unit, range, default, doc.

Two views of the ``param()`` declarations (mower_base/params.py), generic over any section:

- :func:`dump` writes a configuration object as YAML, each key preceded by a comment with its
  doc, unit, range and default. The output is a configuration file the loader accepts (no
  anchors, no tags) and that loads back to the same object.
- :func:`json_schema` writes a JSON Schema (draft 2020-12) of a section class, so an editor
  (VS Code's YAML extension, for one) can check a file while it is written: types, ranges,
  choices, list lengths, unknown keys.

The unit of a key is read from its name's suffix (``_m`` metres, ``_mps`` m/s, ...): units
live in names, so there is nothing else to keep in step.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

import yaml

from mower_base.params import range_text

# name suffix -> unit, longest suffix first
UNITS: tuple[tuple[str, str], ...] = (
    ("_radps", "rad/s"),
    ("_mps2", "m/s^2"),
    ("_mps", "m/s"),
    ("_rpm", "rpm"),
    ("_rad", "rad"),
    ("_deg", "degrees"),
    ("_ms", "ms"),
    ("_hz", "Hz"),
    ("_s", "s"),
    ("_m", "m"),
    ("_bytes", "bytes"),
    ("_counts", "counts"),
    ("_pct", "%"),
)


def unit_of(name: str) -> str:
    """The unit a key's name says (``""`` for a plain number, a name or a flag)."""
    for suffix, unit in UNITS:
        if name.endswith(suffix):
            return unit
    return ""


# ------------------------------------------------------------------ YAML with comments


def _scalar(value: Any) -> str:
    """One YAML scalar as the loader reads it back (quoted where it must be)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"a configuration value must be finite (got {value})")
    text = yaml.safe_dump([value], default_flow_style=True, width=10_000).strip()
    return text[1:-1]  # [value] -> value


def _is_flow(value: Any) -> bool:
    """A value written on one line: a scalar or a list of scalars."""
    if isinstance(value, list | tuple):
        return all(not _is_structured(v) for v in value)
    return not _is_structured(value)


def _is_structured(value: Any) -> bool:
    return dataclasses.is_dataclass(value) or isinstance(value, Mapping | list | tuple)


def _flow(value: Any) -> str:
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_scalar(v) for v in value) + "]"
    return _scalar(value)


def _default_of(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _comment(name: str, f: dataclasses.Field) -> str:
    meta = f.metadata
    parts = []
    if meta.get("doc"):
        parts.append(str(meta["doc"]))
    unit = unit_of(name)
    if unit:
        parts.append(unit)
    r = range_text(meta)
    if r:
        parts.append(r)
    if meta.get("choices"):
        parts.append("one of " + ", ".join(map(str, meta["choices"])))
    if meta.get("max_items") is not None:
        parts.append(f"at most {meta['max_items']} entries")
    default = _default_of(f)
    if default is dataclasses.MISSING:
        parts.append("required")
    elif _is_flow(default) and not (isinstance(default, tuple | list) and len(default) > 8):
        try:
            parts.append("default " + _flow(default))
        except ValueError:
            parts.append(f"default {default}")
    return "# " + "; ".join(parts) if parts else ""


def _lines(obj: Any, indent: int) -> list[str]:
    pad = "  " * indent
    out: list[str] = []
    for f in dataclasses.fields(obj):
        if not f.init or f.metadata is None or f.name.startswith("_"):
            continue
        if "doc" not in f.metadata and f.name == "source":
            continue  # where it was read from, not a key of the file
        value = getattr(obj, f.name)
        comment = _comment(f.name, f)
        if comment:
            out.append(pad + comment)
        out += _entry(f.name, value, indent)
    return out


def _entry(key: Any, value: Any, indent: int) -> list[str]:
    pad = "  " * indent
    head = f"{pad}{_scalar(key)}:"
    if dataclasses.is_dataclass(value):
        inner = _lines(value, indent + 1)
        return [head] + inner if inner else [head + " {}"]
    if isinstance(value, Mapping):
        if not value:
            return [head + " {}"]
        out = [head]
        for k, v in value.items():
            out += _entry(k, v, indent + 1)
        return out
    if isinstance(value, list | tuple) and not _is_flow(value):
        out = [head]
        for v in value:
            inner = _lines(v, indent + 2) if dataclasses.is_dataclass(v) else []
            if inner:
                first = inner[0].lstrip()
                while first.startswith("#"):  # the first key's comment goes above the item
                    out.append("  " * (indent + 1) + first)
                    inner = inner[1:]
                    first = inner[0].lstrip()
                out.append("  " * (indent + 1) + "- " + first)
                out += inner[1:]
            else:
                out.append("  " * (indent + 1) + "- " + _flow(v))
        return out
    return [f"{head} {_flow(value)}"]


def dump(obj: Any, title: str = "") -> str:
    """``obj`` (a configuration dataclass) as commented YAML the loader reads back."""
    head = [f"# {line}" if line else "#" for line in title.splitlines()] if title else []
    return "\n".join(head + _lines(obj, 0)) + "\n"


# ------------------------------------------------------------------ JSON Schema


def _json_default(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {
            f.name: _json_default(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if f.init and not (f.name == "source" and "doc" not in f.metadata)
        }
    if isinstance(value, Mapping):
        return {str(k): _json_default(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_default(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _ranges(meta: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, word in (
        ("ge", "minimum"),
        ("le", "maximum"),
        ("gt", "exclusiveMinimum"),
        ("lt", "exclusiveMaximum"),
    ):
        if meta.get(key) is not None:
            out[word] = meta[key]
    if meta.get("choices") is not None:
        out["enum"] = list(meta["choices"])
    return out


def _schema_of(tp: Any, meta: Mapping[str, Any], defs: dict[str, Any]) -> dict[str, Any]:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        s = _schema_of(inner[0], meta, defs)
        return {"anyOf": [s, {"type": "null"}]} if type(None) in args else s
    if origin is typing.Literal:
        return {"enum": list(args)}
    if dataclasses.is_dataclass(tp):
        name = tp.__name__
        if name not in defs:
            defs[name] = {}  # a placeholder while it is built (recursion)
            defs[name] = _object_schema(tp, defs)
        return {"$ref": f"#/$defs/{name}"}
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer", **_ranges(meta)}
    if tp is float:
        return {"type": "number", **_ranges(meta)}
    if tp is str:
        s: dict[str, Any] = {"type": "string"}
        if meta.get("choices") is not None:
            s["enum"] = list(meta["choices"])
        return s
    element = {k: v for k, v in meta.items() if k not in ("min_items", "max_items", "keys")}
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            s = {"type": "array", "items": _schema_of(args[0], element, defs)}
            if meta.get("min_items") is not None:
                s["minItems"] = meta["min_items"]
            if meta.get("max_items") is not None:
                s["maxItems"] = meta["max_items"]
            return s
        return {
            "type": "array",
            "prefixItems": [_schema_of(a, element, defs) for a in args],
            "minItems": len(args),
            "maxItems": len(args),
        }
    if origin in (dict, Mapping, typing.Mapping) or tp is dict:
        vtype = args[1] if args else Any
        s = {"type": "object", "additionalProperties": _schema_of(vtype, element, defs)}
        if meta.get("max_items") is not None:
            s["maxProperties"] = meta["max_items"]
        keys = meta.get("keys") or {}
        if keys.get("choices") is not None:
            s["propertyNames"] = {"enum": [str(c) for c in keys["choices"]]}
        return s
    if tp is Any:
        return {}
    raise TypeError(f"no JSON Schema for {tp!r}")


def _object_schema(cls: type, defs: dict[str, Any]) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {}
    required = []
    for f in dataclasses.fields(cls):
        if not f.init or (f.name == "source" and "doc" not in f.metadata):
            continue
        s = dict(_schema_of(hints[f.name], f.metadata, defs))
        words = [f.metadata.get("doc") or "", unit_of(f.name)]
        text = "; ".join(w for w in words if w)
        if text:
            s["description"] = text
        default = _default_of(f)
        if default is dataclasses.MISSING:
            required.append(f.name)
        else:
            s["default"] = _json_default(default)
        props[f.name] = s
    doc = (cls.__doc__ or "").strip().splitlines()
    out: dict[str, Any] = {"type": "object", "additionalProperties": False, "properties": props}
    if doc and not doc[0].startswith(cls.__name__ + "("):
        out["description"] = doc[0]
    if required:
        out["required"] = required
    return out


def json_schema(cls: type, title: str = "") -> dict[str, Any]:
    """A JSON Schema (draft 2020-12) of configuration files for the section class ``cls``."""
    defs: dict[str, Any] = {}
    root = _object_schema(cls, defs)
    out: dict[str, Any] = {"$schema": "https://json-schema.org/draft/2020-12/schema"}
    if title:
        out["title"] = title
    out.update(root)
    if defs:
        out["$defs"] = defs
    return out
