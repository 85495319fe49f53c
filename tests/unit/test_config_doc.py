"""``mower-ctl config --dump`` and ``--schema`` (issue 15, item 2): every key of the
effective configuration in words, as YAML the loader reads back, and a JSON Schema that agrees
with the loader (checked with ``jsonschema``, the reference validator)."""

from __future__ import annotations

import dataclasses
import json
import random
import subprocess
import sys

import jsonschema
import pytest
import yaml

from mower_base.params import ConfigError, load_yaml
from mower_base.params_doc import dump, json_schema, unit_of
from mower_base.scenario import CONFIG_DIR
from mower_ctl.config import Config, load_config
from tests.unit import config_mutations as cm
from tests.vehicle_file import filled_vehicle_file

# the shipped files; the vehicle's as a site fills in its placeholders (tests/vehicle_file.py)
SHIPPED = {
    "sim.yaml": CONFIG_DIR / "sim.yaml",
    "mower.yaml": filled_vehicle_file(),
    "hil.yaml": CONFIG_DIR / "hil.yaml",
}


@pytest.mark.parametrize("name", SHIPPED)
def test_the_dump_loads_back_to_the_same_configuration(name, tmp_path):
    cfg = load_config(SHIPPED[name])
    p = tmp_path / "dump.yaml"
    p.write_text(dump(cfg, f"from {name}"), encoding="utf-8")
    assert load_config(p) == cfg
    assert dataclasses.replace(cfg) == cfg  # compared by value, not identity


def leaf_fields(obj, prefix: str = "") -> list[tuple[str, dataclasses.Field]]:
    """Every key of a configuration object that holds a value (a section left out, None,
    is one key; the entries of a list of sections count once)."""
    out = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
            value = value[0]
        if dataclasses.is_dataclass(value):
            out += leaf_fields(value, f"{prefix}{f.name}.")
        else:
            out.append((prefix + f.name, f))
    return out


def dumped_keys(text: str) -> dict[str, list[str]]:
    """Each key's dotted path (list items collapsed) -> the comment lines just above it."""
    out: dict[str, list[str]] = {}
    stack: list[tuple[int, str]] = []  # (column of the key, key)
    comment = ""
    for line in text.splitlines():
        body = line.lstrip(" ")
        column = len(line) - len(body)
        if body.startswith("#"):
            comment = body
            continue
        if body.startswith("- "):
            body, column = body[2:], column + 2
        while stack and stack[-1][0] >= column:
            stack.pop()
        stack.append((column, body.split(":", 1)[0]))
        out.setdefault(".".join(k for _, k in stack), []).append(comment)
        comment = ""
    return out


def test_every_key_is_dumped_with_its_doc_unit_range_and_default():
    text = dump(Config())
    keys = dumped_keys(text)
    fields = leaf_fields(Config())
    assert len(fields) > 150  # the whole controller, not a part of it
    for path, f in fields:
        assert path in keys, f"{path} is not in the dump"
        name, meta = path.rsplit(".", 1)[-1], f.metadata
        for c in keys[path]:
            assert c.startswith("# "), (path, c)
            if meta.get("doc"):
                assert meta["doc"] in c, (path, c)
            if unit_of(name):
                assert f"; {unit_of(name)};" in c or c.startswith(f"# {unit_of(name)};"), (path, c)
            for bound in ("ge", "le", "gt", "lt"):
                if meta.get(bound) is not None:
                    assert f" {meta[bound]}" in c, (path, bound, c)
    assert "rcvbuf_bytes: 262144" in text
    assert "# SO_RCVBUF request" in text and "bytes; >= 65536 and <= 268435456" in text


def test_the_command_line_dumps_what_check_config_accepts():
    run = [sys.executable, "-m", "mower_ctl.cli"]
    dumped = subprocess.run(
        [*run, "config", "--dump", str(CONFIG_DIR / "sim.yaml")],
        capture_output=True,
        check=True,
    )
    checked = subprocess.run([*run, "check-config", "-"], input=dumped.stdout, capture_output=True)
    assert checked.returncode == 0 and checked.stdout.strip() == b"OK", checked
    broken = dumped.stdout.replace(b"rcvbuf_bytes: 262144", b"rcvbuf_bytes: 12")
    refused = subprocess.run([*run, "check-config", "-"], input=broken, capture_output=True)
    assert refused.returncode == 2
    assert b"<stdin>: lidar.rcvbuf_bytes: must be >= 65536" in refused.stdout, refused.stdout
    bad = subprocess.run([*run, "config", "--dump", "/nonexistent.yaml"], capture_output=True)
    assert bad.returncode == 2 and b"/nonexistent.yaml: cannot read" in bad.stderr


SCHEMA = json_schema(Config, "mower-ctl configuration")
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def as_json(tree):
    """YAML's tree as a JSON document (mapping keys are strings in JSON)."""
    if isinstance(tree, dict):
        return {str(k): as_json(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [as_json(v) for v in tree]
    return tree


def test_the_schema_is_valid_and_accepts_the_shipped_files():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    json.dumps(SCHEMA)  # plain JSON
    for name, path in SHIPPED.items():
        errors = list(VALIDATOR.iter_errors(as_json(load_yaml(path) or {})))
        assert errors == [], (name, [e.message for e in errors])
    assert VALIDATOR.is_valid(as_json(yaml.safe_load(dump(Config()))))


@pytest.mark.parametrize(
    "doc",
    [
        {"lidar": {"rcvbuf_bytes": 12}},  # below the range
        {"lidar": {"model": "HDL64"}},  # not a choice
        {"lidar": {"rcvbuf_bytes": "big"}},  # wrong type
        {"lidar": {"not_a_key": 1}},  # unknown key
        {"control": {"cruise_mps": True}},  # a flag is not a number
        {"lidar": {"mount": {"z_m": [1, 2]}}},
    ],
)
def test_the_schema_refuses_what_the_loader_refuses(doc, tmp_path):
    assert not VALIDATOR.is_valid(doc)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(doc), encoding="utf-8")
    with pytest.raises(ConfigError):
        load_config(p)


def test_schema_and_loader_agree_on_mutations_of_the_shipped_files(tmp_path):
    """Whatever the loader accepts the schema accepts, and whatever the schema refuses the
    loader refuses (the loader knows more: the rules across sections, __post_init__)."""
    rnd = random.Random(20261217)
    sources = tuple(s for s in cm.SOURCES if s[0] == "config")
    seen = {"both_ok": 0, "both_refuse": 0, "loader_only_refuses": 0}
    for _ in range(250):
        m = cm.mutate(rnd, sources)
        p = tmp_path / "m.yaml"
        p.write_bytes(m.data)
        try:
            tree = load_yaml(p)
        except ConfigError:
            continue  # not YAML the schema could see (bytes, tags, aliases, nesting)
        try:
            load_config(p)
            loader_ok = True
        except ConfigError:
            loader_ok = False
        schema_ok = VALIDATOR.is_valid(as_json(tree if tree is not None else {}))
        assert not (loader_ok and not schema_ok), (m.ops, list(VALIDATOR.iter_errors(tree))[:3])
        key = "both_ok" if loader_ok else ("loader_only_refuses" if schema_ok else "both_refuse")
        seen[key] += 1
    # both kinds of outcome occur, and the schema catches most of what the loader refuses
    assert seen["both_ok"] >= 20 and seen["both_refuse"] >= 60, seen
    assert seen["both_refuse"] >= 2 * seen["loader_only_refuses"], seen
