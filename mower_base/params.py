"""Typed, validated configuration: YAML mappings -> frozen dataclasses.

One generic mechanism serves every section. A section is a frozen dataclass whose fields
carry their allowed range in metadata (``param(default, gt=0, ...)``). ``build(cls, data)``
walks the mapping, rejects unknown keys, wrong types and out-of-range values, and collects
*every* problem as ``<file>: <key.path>: <what is allowed> (got <value>)`` before raising one
:class:`ConfigError`. Nothing here opens a device; only :func:`load_yaml` reads a file.

Whatever a file holds, reading and validating it ends in a value or a ConfigError, in bounded
time and memory: :func:`load_yaml` refuses files over ``MAX_FILE_BYTES``, text that is not
UTF-8, lists and mappings nested deeper than ``MAX_DEPTH``, more than ``MAX_NODES`` values,
scalars over ``MAX_SCALAR_CHARS``, duplicate keys (naming both lines), anchors and aliases,
and tagged scalars that do not convert (``!!float fast``). Every value an error quotes goes
through :func:`short` (a bounded repr) and a ConfigError shows at most ``MAX_SHOWN`` problems.
Sequences and mappings may carry ``min_items``/``max_items`` and their keys a range of their
own (``keys=dict(ge=1, le=8)`` or ``keys=dict(choices=...)``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import reprlib
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


MAX_SHOWN = 40  # problems a ConfigError's text lists (all stay in ``problems``)


class ConfigError(ValueError):
    """Every problem found in one configuration source, one per line (the first MAX_SHOWN)."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        shown = self.problems[:MAX_SHOWN]
        if len(self.problems) > MAX_SHOWN:
            shown.append(f"... and {len(self.problems) - MAX_SHOWN} more problems")
        super().__init__("\n".join(shown))


class _ShortRepr(reprlib.Repr):
    """reprlib's bounded repr; an integer too long for ``repr`` gives its digit count."""

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 128:
            digits = int(x.bit_length() * math.log10(2)) + 1
            return f"<an integer of about {digits} digits>"
        return repr(x)


_SHORT = _ShortRepr()
_SHORT.maxlevel = 3
_SHORT.maxstring = 60
_SHORT.maxother = 60
_SHORT.maxlist = _SHORT.maxtuple = _SHORT.maxset = _SHORT.maxdict = 6


def short(value: Any, limit: int = 80) -> str:
    """A repr of ``value`` bounded in length and in the work it takes (any value, any size)."""
    text = _SHORT.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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
    min_items: int | None = None,
    max_items: int | None = None,
    keys: Mapping[str, Any] | None = None,
) -> Any:
    """A dataclass field with its allowed range (checked by :func:`build`).

    ``gt``/``ge``/``lt``/``le``/``choices`` apply to a scalar or to every element of a list or
    value of a mapping; ``min_items``/``max_items`` to the length of a variable-length list or
    a mapping; ``keys`` is the range of a mapping's keys, as a dict of the same names.
    """
    meta = {
        "gt": gt,
        "ge": ge,
        "lt": lt,
        "le": le,
        "choices": choices,
        "doc": doc,
        "min_items": min_items,
        "max_items": max_items,
        "keys": keys,
    }
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def read_secret(secret_file: str, env: str) -> str:
    """A password kept out of every configuration file: the text of ``secret_file``, or of
    the file the environment variable ``env`` names when that is empty ("" when neither is
    given), its line end stripped; OSError when the named file cannot be read."""
    path = secret_file or os.environ.get(env, "")
    if not path:
        return ""
    return Path(path).read_text(encoding="utf-8").strip("\r\n")


@dataclasses.dataclass(frozen=True, slots=True)
class AccountUrl:
    """A service URL with an account and no password: ``SCHEME://USER@HOST:PORT/PATH``."""

    scheme: str
    host: str
    port: int
    username: str
    path: str
    extra: bool  # a query or a fragment was given


def account_url(url: str, schemes: Mapping[str, int], form: str, password_key: str) -> AccountUrl:
    """Split ``url`` of one of ``schemes`` (scheme -> default port); ValueError naming what is
    wrong (``form`` shows the expected shape). A password in the URL is refused: it would sit in
    a file, a command line, a process list; ``password_key`` names where it belongs."""
    from urllib.parse import unquote, urlsplit

    try:
        u = urlsplit(url)
        port = u.port
    except ValueError as exc:
        raise ValueError(f"not a {form} URL {url!r}: {exc}") from None
    if u.scheme not in schemes:
        names = " or ".join(f"{s}://" for s in schemes)
        raise ValueError(f"the scheme must be {names} (got {url!r})")
    if u.password is not None:
        raise ValueError(f"no password in the URL: name a password file ({password_key})")
    if not u.hostname:
        raise ValueError(f"no host in {url!r} ({form})")
    return AccountUrl(
        u.scheme,
        u.hostname,
        port or schemes[u.scheme],
        unquote(u.username or ""),
        u.path,
        bool(u.query or u.fragment),
    )


def param_like(owner: type, name: str, default: Any = dataclasses.MISSING, doc: str = "") -> Any:
    """A field declared like ``owner``'s field ``name`` (its range, choices and doc), with
    another default: a section whose value defaults to a description's (the nominal robot)
    states the range once, where the description declares it."""
    f = next(f for f in dataclasses.fields(owner) if f.name == name)
    meta = {k: v for k, v in f.metadata.items() if v is not None}
    if doc:
        meta["doc"] = doc
    return param(default, **meta)


def range_text(meta: Mapping[str, Any]) -> str | None:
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
        self.problems.append(f"{self.source}: {where}: {text} (got {short(got)})")


_BAD = object()  # marks a value that failed validation (the problem is already recorded)


def join_key(path: str, key: Any) -> str:
    """``path.key``, with a long or odd key quoted short."""
    name = key if isinstance(key, str) and len(key) <= 60 else short(key, 60)
    return f"{path}.{name}" if path else name


_ELEMENT = {"min_items": None, "max_items": None, "keys": None}  # not passed to elements


def _items_ok(value: Any, path: str, ctx: _Ctx, meta: Mapping[str, Any]) -> bool:
    lo, hi = meta.get("min_items"), meta.get("max_items")
    if (lo is not None and len(value) < lo) or (hi is not None and len(value) > hi):
        bounds = [f">= {lo}" if lo is not None else "", f"<= {hi}" if hi is not None else ""]
        ctx.fail(path, f"must have {' and '.join(t for t in bounds if t)} entries", len(value))
        return False
    return True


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
        try:
            v = float(value)
        except OverflowError:  # an integer beyond the float range
            v = math.inf
        if not math.isfinite(v):
            ctx.fail(path, "must be a finite number", value)
            return _BAD
        return _ranged(v, path, ctx, meta, shown=value)
    if tp is str:
        if not isinstance(value, str):
            ctx.fail(path, "must be a string", value)
            return _BAD
        if any(c < " " or c == "\x7f" for c in value):
            ctx.fail(path, "must be a string without control characters", value)
            return _BAD
        return _chosen(value, path, ctx, meta, value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            ctx.fail(path, "must be a list", value)
            return _BAD
        element = {**meta, **_ELEMENT}
        if len(args) == 2 and args[1] is Ellipsis:
            if not _items_ok(value, path, ctx, meta):
                return _BAD
            items = [
                _convert(args[0], v, f"{path}[{i}]", ctx, element) for i, v in enumerate(value)
            ]
        else:
            if len(value) != len(args):
                ctx.fail(path, f"must be a list of {len(args)} values", value)
                return _BAD
            items = [
                _convert(a, v, f"{path}[{i}]", ctx, element)
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            ]
        return _BAD if any(i is _BAD for i in items) else tuple(items)
    if origin in (dict, Mapping, typing.Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            ctx.fail(path, "must be a mapping", value)
            return _BAD
        if not _items_ok(value, path, ctx, meta):
            return _BAD
        ktype, vtype = args if args else (str, Any)
        kmeta = meta.get("keys") or {}
        element = {**meta, **_ELEMENT}
        out = {}
        for k, v in value.items():
            kk = _convert(ktype, k, join_key(path, k) + " (key)", ctx, kmeta)
            vv = _convert(vtype, v, join_key(path, k), ctx, element)
            if kk is not _BAD and vv is not _BAD:
                out[kk] = vv
        return types.MappingProxyType(out)
    if tp is Any:
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")


def _suffix(meta: Mapping[str, Any]) -> str:
    r = range_text(meta)
    return f" {r}" if r else ""


def _ranged(value: float, path: str, ctx: _Ctx, meta: Mapping[str, Any], shown: Any = None) -> Any:
    shown = value if shown is None else shown
    if not _check_range(value, meta):
        ctx.fail(path, "must be " + (range_text(meta) or "in range"), shown)
        return _BAD
    return _chosen(value, path, ctx, meta, shown)


def _chosen(value: Any, path: str, ctx: _Ctx, meta: Mapping[str, Any], shown: Any) -> Any:
    """``value`` if the field has no ``choices`` or it is one of them, else a problem."""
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
            ctx.fail(join_key(path, key), "unknown key; allowed: " + ", ".join(sorted(fields)), key)
    kwargs: dict[str, Any] = {}
    bad = False
    for name, f in fields.items():
        sub = join_key(path, name)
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


# ------------------------------------------------------------------ reading a file
#
# A configuration file is a few kilobytes of plain mappings, lists and scalars. Anchors and
# aliases are refused altogether, not limited: no shipped file uses them, a value then reads
# where it is written, and 632 bytes of aliases nested 9 deep no longer expand to 9^9 values
# in the checks or in an error message (a "billion laughs").

MAX_FILE_BYTES = 256 * 1024
MAX_DEPTH = 32  # mappings and lists inside one another
MAX_NODES = 50_000  # values (scalars, lists, mappings) in one file
MAX_SCALAR_CHARS = 4096


class _Refused(yaml.YAMLError):
    """A file the loader will not read: ``text`` says why, at ``mark`` or at ``path``."""

    def __init__(self, text: str, mark: Any = None, path: str | None = None, line: bool = True):
        super().__init__(text)
        self.text, self.mark, self.path, self.line = text, mark, path, line


def _where(mark: Any) -> str:
    return f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "?"


_TAG_PREFIX = "tag:yaml.org,2002:"


def _tag(tag: str) -> str:
    return "!!" + tag[len(_TAG_PREFIX) :] if tag.startswith(_TAG_PREFIX) else tag


class _Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with the limits above: each refusal is a :class:`_Refused`."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0
        self._paths: dict[int, str] = {}

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            kind = f"*{event.anchor}" if isinstance(event, yaml.AliasEvent) else f"&{event.anchor}"
            raise _Refused(
                f"anchors and aliases are not allowed in configuration (got {short(kind)})",
                event.start_mark,
            )
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise _Refused(f"at most {MAX_NODES} values in a file", event.start_mark)
        if isinstance(event, yaml.ScalarEvent) and len(event.value) > MAX_SCALAR_CHARS:
            raise _Refused(
                f"a value may have at most {MAX_SCALAR_CHARS} characters (got {len(event.value)})",
                event.start_mark,
            )
        nested = isinstance(event, yaml.SequenceStartEvent | yaml.MappingStartEvent)
        if nested:
            self._depth += 1
            if self._depth > MAX_DEPTH:
                raise _Refused(
                    f"lists and mappings may nest at most {MAX_DEPTH} deep", event.start_mark
                )
        try:
            return super().compose_node(parent, index)
        finally:
            if nested:
                self._depth -= 1

    def construct_document(self, node: Any) -> Any:
        self._paths = {}
        self._record_paths(node, "")
        return super().construct_document(node)

    def _record_paths(self, node: Any, path: str) -> None:
        """The key path of every node (for the messages); nesting is bounded by MAX_DEPTH."""
        self._paths[id(node)] = path
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                name = k.value if isinstance(k, yaml.ScalarNode) else "?"
                self._paths[id(k)] = path
                self._record_paths(v, join_key(path, name))
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                self._record_paths(v, f"{path}[{i}]")

    def construct_object(self, node: Any, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep)
        except (ValueError, TypeError, KeyError, IndexError, AttributeError, OverflowError) as e:
            # a tagged or implicit scalar that its constructor cannot convert:
            # `!!float fast`, `!!int 0.5x`, an empty `!!float`, `!!timestamp 2001-13-45`,
            # an integer of more than 4300 digits
            got = node.value if isinstance(node, yaml.ScalarNode) else node.id
            raise _Refused(
                f"must be a valid {_tag(node.tag)} value (got {short(got)})",
                node.start_mark,
                self._paths.get(id(node)),
            ) from e

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if not isinstance(node, yaml.MappingNode):
            return super().construct_mapping(node, deep)
        for key_node, _ in node.value:
            if key_node.tag == _TAG_PREFIX + "merge":
                raise _Refused(
                    "merge keys (<<) are not allowed in configuration",
                    key_node.start_mark,
                    self._paths.get(id(node)),
                )
        self.flatten_mapping(node)
        path = self._paths.get(id(node), "")
        out: dict[Any, Any] = {}
        lines: dict[Any, int] = {}
        for key_node, value_node in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                hash(key)
            except TypeError:
                raise _Refused(
                    f"a key must be a scalar (got {short(key)})", key_node.start_mark, path
                ) from None
            line = key_node.start_mark.line + 1
            if key in lines:
                raise _Refused(
                    f"a key may appear once (given at lines {lines[key]} and {line})",
                    key_node.start_mark,
                    join_key(path, key),
                    line=False,
                )
            lines[key] = line
            out[key] = self.construct_object(value_node, deep=deep)
        return out


def _decode_utf8(raw: bytes, p: Path) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        bad = raw[exc.start : exc.start + 4]
        raise ConfigError(
            [f"{p}: line {line}, byte {exc.start}: must be UTF-8 text (got {short(bad)})"]
        ) from None


STDIN = "-"  # a path that means standard input (``mower-ctl check-config -``)


def read_bounded(path: str | Path, max_bytes: int, what: str) -> bytes:
    """The bytes of a file (``-``: standard input) of at most ``max_bytes``; ConfigError
    naming the file when it cannot be read or is longer (``what`` it is, in the message)."""
    p = Path(path)
    try:
        if str(path) == STDIN:
            p = Path("<stdin>")
            raw = sys.stdin.buffer.read(max_bytes + 1)
        else:
            with p.open("rb") as f:
                raw = f.read(max_bytes + 1)
    except OSError as exc:
        raise ConfigError([f"{p}: cannot read: {exc.strerror or exc}"]) from exc
    if len(raw) > max_bytes:
        raise ConfigError([f"{p}: {what} may have at most {max_bytes} bytes"])
    return raw


def load_yaml(path: str | Path) -> Any:
    """Read a YAML configuration file within the limits above; every refusal names the file.
    The path ``-`` reads standard input (named ``<stdin>`` in errors)."""
    p = Path("<stdin>") if str(path) == STDIN else Path(path)
    raw = read_bounded(path, MAX_FILE_BYTES, "a configuration file")
    text = _decode_utf8(raw, p)
    loader = None
    try:
        loader = _Loader(text)  # the reader refuses unprintable characters here
        return loader.get_single_data()
    except _Refused as exc:
        where = exc.path if exc.path else _where(exc.mark)
        show = exc.path and exc.line and exc.mark is not None
        at = f" (line {exc.mark.line + 1})" if show else ""
        raise ConfigError([f"{p}: {where}: {exc.text}{at}"]) from None
    except yaml.reader.ReaderError as exc:  # a control character: say where, not the stream
        line = text.count("\n", 0, exc.position) + 1
        raise ConfigError(
            [f"{p}: line {line} not valid YAML: unacceptable character #x{exc.character:04x}"]
        ) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
        if len(problem) > 200:
            problem = problem[:197] + "..."
        raise ConfigError([f"{p}:{where} not valid YAML: {problem}"]) from None
    finally:
        if loader is not None:
            loader.dispose()
