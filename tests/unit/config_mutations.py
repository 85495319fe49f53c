"""Mutations of the shipped configuration and scenario files, and what one must end in.

Shared by the property test (``test_config_property.py``, hypothesis draws the choices) and
the long run (``bench/bench_config_fuzz.py``, ``random.Random(seed)``): :func:`mutate`
takes any ``random.Random``, so a failure of either is replayed from its draws.

A mutation starts from one shipped file (``config/sim.yaml``, ``mower.yaml`` filled in,
``hil.yaml``, ``planner.yaml`` or a paper scenario) and applies one to three operators: a
value replaced by an extreme or boundary number, a wrong type or a YAML tag; a key deleted,
duplicated or added (any parameter of the schema, at any depth, also one the file does not
give); a value nested deep; aliases (a billion laughs); a list grown long; bytes flipped, cut or
made non-UTF-8. :func:`outcome` loads the result as the command line does and, when it
validates, plans it and optionally runs a 5 s lockstep simulation, each stage under a
SIGALRM time bound. The result is ``error`` (a clean ConfigError that names the file, of
bounded length), ``ok``, ``traceback`` or ``hang``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import random
import signal
import tempfile
import traceback
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml

from mower_base.params import MAX_SHOWN
from mower_base.scenario import CONFIG_DIR, PAPER_SCENARIOS, Scenario
from mower_ctl.config import Config, ConfigError, load_config, load_planner_sets, load_scenario
from mower_ctl.config.planner import ApfParams
from mower_ctl.config.scenario import scenario_from_mapping
from tests.vehicle_file import filled_vehicle_file

SOURCES = (
    ("config", CONFIG_DIR / "sim.yaml"),
    ("config", filled_vehicle_file()),  # config/mower.yaml as a site fills it in
    ("config", CONFIG_DIR / "hil.yaml"),
    ("planner", CONFIG_DIR / "planner.yaml"),
    *(("scenario", CONFIG_DIR / "scenarios" / f"{n}.yaml") for n in PAPER_SCENARIOS),
)
SIM_SCENARIO = CONFIG_DIR / "scenarios" / "paper_field_1.yaml"
SIM_CONFIG = CONFIG_DIR / "sim.yaml"
MAX_ERROR_CHARS = 60_000  # a ConfigError's text: MAX_SHOWN lines of bounded length
LOAD_TIMEOUT_S = 20
PLAN_TIMEOUT_S = 120
SIM_TIMEOUT_S = 180
SIM_DURATION_S = 5.0

EXTREME_NUMBERS = (
    0,
    -1,
    1,
    2,
    3,
    -0.0,
    0.5,
    -0.5,
    1e-300,
    1e-12,
    1e-6,
    1e-3,
    0.01,
    0.1,
    10,
    100,
    255,
    1000,
    65535,
    65536,
    1e6,
    1e8,
    1e9,
    2**31,
    2**63,
    1e20,
    1e100,
    1e308,
    -1e308,
    10**400,  # an integer beyond float range
    -(10**400),
    math.nan,
    math.inf,
    -math.inf,
)
WRONG_TYPES = ("fast", "", [], [1, 2, 3], [[1, 2], [3, 4]], {}, {"a": 1}, None, True, False)
TAGS = (
    "!!float fast",
    "!!int 0.5x",
    "!!float",
    "!!int",
    "!!timestamp 2001-13-45",
    "!!timestamp 2001-12-14",
    "!!bool maybe",
    "!!null x",
    "!!binary ###",
    "!!binary aGVsbG8=",
    "!!set {a, b}",
    "!!omap [a, b]",
    "!!str 5",
    "!!python/object/apply:os.system [true]",
    "!foo bar",
    "0x" + "f" * 3000,
    "1" + "0" * 5000,
    "1:2:3:4:5:6:7:8:9",
    "0b101",
    "0o17",
    "-.inf",
    ".NaN",
    "*undefined",
    "&a 1",
    "~",
    '"\\0"',
    '"\\x7f"',
    "'\t'",
)
SENTINEL = "zzmutationzz"


# ------------------------------------------------------------------ the schema's keys


def _is_section(tp: Any) -> bool:
    return dataclasses.is_dataclass(tp)


def _unwrap(tp: Any) -> Any:
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return tp


MAPPING_KEY_STAND_INS = ("paper_field", "x")  # keys of a mapping in a schema path


def schema_paths(cls: type, prefix: tuple = (), depth: int = 0) -> Iterator[tuple]:
    """(key path, field metadata, type) of every parameter below ``cls`` (lists at [0])."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init or f.name == "source":
            continue
        tp = _unwrap(hints[f.name])
        path = (*prefix, f.name)
        yield path, f.metadata, tp
        if depth > 4:
            continue
        if _is_section(tp):
            yield from schema_paths(tp, path, depth + 1)
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis and _is_section(args[0]):
            yield from schema_paths(args[0], (*path, 0), depth + 1)
        if origin is not None and issubclass(origin, Mapping) and _is_section(args[1]):
            key = MAPPING_KEY_STAND_INS[0] if args[1] is ApfParams else "x"
            key = 1 if args[0] is int else key
            yield from schema_paths(args[1], (*path, key), depth + 1)


SCHEMA = {
    "config": tuple(schema_paths(Config)),
    "scenario": tuple(schema_paths(Scenario)),
    "planner": tuple((("paper_sim", *p), m, t) for p, m, t in schema_paths(ApfParams)),
}


def _range(meta: Mapping[str, Any]) -> tuple[Any, Any, bool, bool] | None:
    lo = meta.get("ge") if meta.get("ge") is not None else meta.get("gt")
    hi = meta.get("le") if meta.get("le") is not None else meta.get("lt")
    if lo is None or hi is None:
        return None
    return lo, hi, meta.get("ge") is not None, meta.get("le") is not None


def _inside(rnd: random.Random, meta: Mapping[str, Any]) -> Any:
    """A value the schema accepts: an end, just inside an open end, or drawn between."""
    lo, hi, lo_in, hi_in = _range(meta)  # type: ignore[misc]
    integer = all(isinstance(v, int) for v in (lo, hi))
    r = rnd.random()
    if r < 0.4:
        v = rnd.choice((lo, hi))
        if (v == lo and not lo_in) or (v == hi and not hi_in):
            v = v + (1 if integer else max(abs(v) * 1e-9, 1e-12)) * (1 if v == lo else -1)
    elif r < 0.7 and lo > 0:
        v = math.exp(rnd.uniform(math.log(lo), math.log(hi)))
    else:
        v = rnd.uniform(lo, hi)
    v = min(max(v, lo), hi)
    if integer:
        v = int(round(v))
        v = min(max(v, lo + (0 if lo_in else 1)), hi - (0 if hi_in else 1))
    return v


def _outside(rnd: random.Random, meta: Mapping[str, Any]) -> Any:
    lo, hi, lo_in, hi_in = _range(meta)  # type: ignore[misc]
    v = rnd.choice((lo, hi))
    step = max(abs(v) * 1e-9, 1e-12) if not isinstance(v, int) else 1
    if v == lo:
        return v if not lo_in else v - step
    return v if not hi_in else v + step


def draw_value(rnd: random.Random, meta: Mapping[str, Any] | None = None) -> Any:
    """A value for a parameter: mostly one its range accepts (what validates must run),
    else just outside, an extreme number, a wrong type or a tag."""
    meta = meta or {}
    r = rnd.random()
    if meta.get("choices") and r < 0.5:
        return rnd.choice(meta["choices"])
    if _range(meta) is not None:
        if r < 0.55:
            return _inside(rnd, meta)
        if r < 0.65:
            return _outside(rnd, meta)
    if r < 0.8:
        return rnd.choice(EXTREME_NUMBERS)
    if r < 0.93:
        return copy.deepcopy(rnd.choice(WRONG_TYPES))
    return _Raw(rnd.choice(TAGS))


@dataclasses.dataclass(frozen=True)
class _Raw:
    """YAML text put in place of a value after dumping (tags, aliases, huge literals)."""

    text: str


# ------------------------------------------------------------------ operators on the tree


def _containers(tree: Any, path: tuple = ()) -> Iterator[tuple[tuple, Any]]:
    yield path, tree
    if isinstance(tree, dict):
        for k, v in tree.items():
            if isinstance(v, dict | list):
                yield from _containers(v, (*path, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            if isinstance(v, dict | list):
                yield from _containers(v, (*path, i))


def _leaves(tree: Any, path: tuple = ()) -> Iterator[tuple]:
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield (*path, k)
            yield from _leaves(v, (*path, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield (*path, i)
            yield from _leaves(v, (*path, i))


def _get(tree: Any, path: tuple) -> Any:
    for k in path:
        tree = tree[k]
    return tree


def _set_path(tree: Any, path: tuple, value: Any) -> Any:
    """Replace the value at an existing ``path`` (from :func:`_leaves`); returns the tree."""
    if not path:
        return value
    _get(tree, path[:-1])[path[-1]] = value
    return tree


def _schema_set(tree: Any, path: tuple, value: Any) -> Any:
    """Set a schema path, where an int step is the index in a list (created if need be)."""
    if not path:
        return value
    k, rest = path[0], path[1:]
    if isinstance(k, int) and not isinstance(tree, list | dict):
        tree = []
    if not isinstance(tree, dict | list):
        tree = {}
    if isinstance(tree, list):
        if not isinstance(k, int):
            return tree
        if not tree:
            tree.append({})
        i = min(k, len(tree) - 1)
        tree[i] = _schema_set(tree[i], rest, value)
        return tree
    tree[k] = _schema_set(tree.get(k), rest, value)
    return tree


def op_replace(rnd: random.Random, tree: Any, kind: str) -> Any:
    leaves = list(_leaves(tree))
    if not leaves:
        return draw_value(rnd)
    path = rnd.choice(leaves)
    meta = next((m for p, m, _ in SCHEMA[kind] if _matches(p, path)), None)
    return _set_path(tree, path, draw_value(rnd, meta))


def _matches(schema_path: tuple, path: tuple) -> bool:
    """Does a file's key path name this schema path? (Any list index matches, and any key
    matches the stand-ins :func:`schema_paths` uses for a mapping's keys.)"""
    if len(schema_path) != len(path):
        return False
    return all(
        a == b or (isinstance(a, int) and isinstance(b, int)) or a in MAPPING_KEY_STAND_INS
        for a, b in zip(schema_path, path, strict=True)
    )


def op_insert(rnd: random.Random, tree: Any, kind: str) -> Any:
    """Any parameter of the schema, given the file or not, at a drawn value."""
    path, meta, tp = rnd.choice(SCHEMA[kind])
    if rnd.random() < 0.1:  # a whole section replaced by a wrong type
        return _schema_set(tree, path, draw_value(rnd))
    value = draw_value(rnd, meta)
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple and Ellipsis not in args and isinstance(value, int | float):
        at = rnd.randrange(len(args))  # one coordinate of a point (s, d), the other plain
        value = [value if i == at else rnd.choice((0.0, 0.1, 1.0)) for i in range(len(args))]
    return _schema_set(tree, path, value)


def op_delete(rnd: random.Random, tree: Any, kind: str) -> Any:
    leaves = [p for p in _leaves(tree) if p]
    if not leaves:
        return tree
    path = rnd.choice(leaves)
    parent = _get(tree, path[:-1])
    del parent[path[-1]]
    return tree


def op_duplicate(rnd: random.Random, tree: Any, kind: str) -> Any:
    maps = [(p, c) for p, c in _containers(tree) if isinstance(c, dict) and c]
    if not maps:
        return tree
    _, m = rnd.choice(maps)
    key = rnd.choice(list(m))
    if not isinstance(key, str):
        return tree
    m[SENTINEL + "dup" + key] = copy.deepcopy(m[key]) if rnd.random() < 0.5 else draw_value(rnd)
    return tree


def op_nest(rnd: random.Random, tree: Any, kind: str) -> Any:
    leaves = list(_leaves(tree))
    depth = rnd.choice((2, 5, 31, 33, 100, 3000))
    style = rnd.randrange(3)
    if style == 0:
        raw = _Raw("[" * depth + "1" + "]" * depth)
    elif style == 1:
        raw = _Raw("{a: " * depth + "1" + "}" * depth)
    else:
        raw = _Raw("[" * depth + "]" * depth)
    if not leaves:
        return raw
    return _set_path(tree, rnd.choice(leaves), raw)


LAUGHS = "[" + ",".join(['"lol"'] * 9) + "]"


def op_aliases(rnd: random.Random, tree: Any, kind: str) -> Any:
    levels = rnd.choice((1, 3, 9))
    leaves = list(_leaves(tree))
    if not leaves:
        return tree
    text = f"&a0 {LAUGHS}"
    raw = _Raw(text) if levels == 1 else _Raw("*a0")
    tree = _set_path(tree, rnd.choice(leaves), raw)
    if levels > 1 and isinstance(tree, dict):
        tree[SENTINEL + "laughs"] = _Raw(
            "["
            + ", ".join(
                f"&a{i} [" + ",".join([f"*a{i - 1}" if i else '"lol"'] * 9) + "]"
                for i in range(levels)
            )
            + "]"
        )
    return tree


MAX_GROWN = 6000  # entries of a grown list (beyond every max_items of the schema)


def op_grow(rnd: random.Random, tree: Any, kind: str) -> Any:
    """A list made longer by copies of its entries (at most MAX_GROWN, and not again a list
    grown before: three growths of nested lists were 5000^3 values)."""
    lists = [(p, c) for p, c in _containers(tree) if isinstance(c, list) and 0 < len(c) <= 100]
    if not lists:
        return tree
    _, lst = rnd.choice(lists)
    n = min(rnd.choice((2, 10, 501, 1001, 5000)), MAX_GROWN - len(lst))
    if sum(1 for _ in _leaves(lst)) > 100 * len(lst):
        return tree
    lst.extend(copy.deepcopy(lst[i % len(lst)]) for i in range(n))
    return tree


# the schema-aware operators most often: what validates is what must then run
TREE_OPS: tuple[Callable[[random.Random, Any, str], Any], ...] = (
    *(op_insert,) * 6,
    *(op_replace,) * 3,
    op_delete,
    op_delete,
    op_duplicate,
    op_nest,
    op_aliases,
    op_grow,
)


# ------------------------------------------------------------------ text and bytes


def dump(tree: Any) -> str:
    """YAML text of a mutated tree; _Raw values and duplicate keys put in as text."""
    raws: dict[str, str] = {}

    def sub(v: Any) -> Any:
        if isinstance(v, _Raw):
            key = f"{SENTINEL}raw{len(raws)}"
            raws[key] = v.text
            return key
        if isinstance(v, dict):
            return {sub(k) if isinstance(k, _Raw) else k: sub(x) for k, x in v.items()}
        if isinstance(v, list):
            return [sub(x) for x in v]
        return v

    text = yaml.safe_dump(sub(tree), sort_keys=False, default_flow_style=None, width=1 << 20)
    for key, raw in raws.items():
        text = text.replace(f"'{key}'", raw).replace(key, raw)
    return text.replace(SENTINEL + "laughs", "laughs").replace(SENTINEL + "dup", "")


def corrupt_bytes(rnd: random.Random, raw: bytes) -> bytes:
    if not raw:
        return b"\xff"
    i = rnd.randrange(len(raw))
    r = rnd.randrange(5)
    if r == 0:
        return raw[:i] + bytes([rnd.randrange(256)]) + raw[i + 1 :]
    if r == 1:
        return raw[:i]
    if r == 2:
        return raw[:i] + rnd.choice((b"\xff", b"\xc3", b"\xe9", b"\x00", b"\x1b", b"\t")) + raw[i:]
    if r == 3:
        return (
            raw[:i]
            + rnd.choice((b"{", b"[", b":", b"- ", b"\n  ", b"'", b'"', b"&", b"*"))
            + raw[i:]
        )
    return raw + raw[i:]


@dataclasses.dataclass(frozen=True)
class Mutation:
    kind: str  # config | planner | scenario
    source: Path
    data: bytes
    ops: tuple[str, ...]


def mutate(rnd: random.Random, sources: tuple[tuple[str, Path], ...] = SOURCES) -> Mutation:
    kind, source = rnd.choice(sources)
    text = source.read_text(encoding="utf-8")
    ops: list[str] = []
    if rnd.random() < 0.08:
        ops.append("bytes")
        return Mutation(kind, source, corrupt_bytes(rnd, text.encode()), tuple(ops))
    tree = yaml.safe_load(text)
    for _ in range(rnd.choice((1, 1, 1, 1, 2, 3))):
        op = rnd.choice(TREE_OPS)
        ops.append(op.__name__)
        tree = op(rnd, tree, kind)
    data = dump(tree).encode("utf-8")
    if rnd.random() < 0.03:
        ops.append("bytes")
        data = corrupt_bytes(rnd, data)
    return Mutation(kind, source, data, tuple(ops))


# ------------------------------------------------------------------ what it must end in


class Hang(Exception):
    """A stage ran past its time bound."""


@contextmanager
def time_bound(seconds: int, stage: str):
    def on_alarm(signum, frame):
        raise Hang(f"{stage} still running after {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@dataclasses.dataclass
class Outcome:
    result: str  # error | ok | traceback | hang
    stage: str  # load | plan | sim
    detail: str = ""
    simulated: bool = False


def check_error_text(exc: ConfigError, path: Path) -> str | None:
    """Why a ConfigError's text is not clean, or None."""
    text = str(exc)
    lines = text.splitlines()
    if not lines:
        return "empty error"
    if len(text) > MAX_ERROR_CHARS or len(lines) > MAX_SHOWN + 1:
        return f"error text too long: {len(text)} characters, {len(lines)} lines"
    for line in lines:
        if not (line.startswith(f"{path}:") or line.startswith("... and ")):
            return f"an error line does not name the file: {line[:200]!r}"
    return None


def _plan_and_sim(kind: str, path: Path, loaded: Any, simulate: bool) -> bool:
    from mower_ctl.cli import plan_scenario
    from mower_ctl.planning.apf import METHODS
    from mower_ctl.sim import SimRun, reference_plan

    if kind == "config":
        sc = load_scenario(SIM_SCENARIO)
        reference_plan(loaded, sc)
        # the drives of mower.yaml and hil.yaml are on SocketCAN: a machine without it
        # cannot open them (an environment's limit, reported by the command line)
        simulate = simulate and loaded.drives.can.interface == "virtual"
        if simulate:
            SimRun(sc, loaded, duration_s=SIM_DURATION_S).run()
    elif kind == "planner":
        for name in PAPER_SCENARIOS:
            data = yaml.safe_load((CONFIG_DIR / "scenarios" / f"{name}.yaml").read_text())
            try:
                sc = scenario_from_mapping(data, str(path), planner_sets=loaded)
            except ConfigError:
                continue  # the scenario names a set the mutated file no longer has
            plan_scenario(sc, METHODS)
            break
    else:
        plan_scenario(loaded, METHODS)
        if simulate:
            SimRun(loaded, load_config(SIM_CONFIG), duration_s=SIM_DURATION_S).run()
    return simulate and kind != "planner"


def outcome(m: Mutation, simulate: bool = False, workdir: Path | None = None) -> Outcome:
    """Load the mutated file as the command line does; plan (and simulate) what validates."""
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        path = Path(tmp) / m.source.name
        path.write_bytes(m.data)
        load = {"config": load_config, "planner": load_planner_sets, "scenario": load_scenario}
        stage = "load"
        try:
            with time_bound(LOAD_TIMEOUT_S, "load"):
                loaded = load[m.kind](path)
        except ConfigError as exc:
            why = check_error_text(exc, path)
            if why:
                return Outcome("traceback", stage, why)
            return Outcome("error", stage, str(exc).splitlines()[0][len(str(path)) + 2 :])
        except Hang as exc:
            return Outcome("hang", stage, str(exc))
        except BaseException as exc:  # noqa: BLE001 - every other exception is the finding
            if isinstance(exc, KeyboardInterrupt):
                raise
            return Outcome("traceback", stage, _describe(exc))
        stage = "plan"
        try:
            with time_bound(PLAN_TIMEOUT_S + (SIM_TIMEOUT_S if simulate else 0), "plan/sim"):
                sim = _plan_and_sim(m.kind, path, loaded, simulate)
        except Hang as exc:
            return Outcome("hang", stage, str(exc))
        except BaseException as exc:  # noqa: BLE001
            if isinstance(exc, KeyboardInterrupt):
                raise
            return Outcome("traceback", stage, _describe(exc))
        return Outcome("ok", stage, simulated=sim)


def _describe(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?"
    return f"{type(exc).__name__} at {where}: {str(exc)[:300]}"


SIMULATED_SOURCES = tuple((k, p) for k, p in SOURCES if k == "scenario" or p == SIM_CONFIG)


def validating_mutation(rnd: random.Random, tries: int = 60) -> Mutation:
    """The first of up to ``tries`` mutations of sim.yaml or a scenario (the files a 5 s
    simulation runs) that loads without a ConfigError and can be simulated here (a mutation
    that deletes ``drives`` leaves the vehicle's SocketCAN, which this machine may lack);
    the last one drawn if none does."""
    load = {"config": load_config, "scenario": load_scenario}
    for _ in range(tries):
        m = mutate(rnd, SIMULATED_SOURCES)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / m.source.name
            path.write_bytes(m.data)
            try:
                with time_bound(LOAD_TIMEOUT_S, "load"):
                    loaded = load[m.kind](path)
            except ConfigError:
                continue
            except Exception:  # noqa: BLE001 - outcome() reports it
                return m
        if m.kind == "config" and loaded.drives.can.interface != "virtual":
            continue
        return m
    return m
