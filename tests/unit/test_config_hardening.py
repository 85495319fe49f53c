"""Every bad configuration or scenario file is a clean ConfigError (issue 14).

Each case goes through the three loaders (``load_config``, ``load_scenario``,
``load_planner_sets``) and the commands that read a file (``mower-ctl check-config FILE``,
``mower-ctl plan --scenario FILE``, the vehicle entry ``mower-ctl --config FILE`` and
``mower-ctl --sim --config/--scenario FILE``): the error names the file and the key or the
line, the command exits 2 and prints no traceback.
"""

from __future__ import annotations

import textwrap
import tracemalloc

import pytest

from mower_base.params import MAX_DEPTH, MAX_FILE_BYTES, MAX_SHOWN, short
from mower_base.scenario import CONFIG_DIR
from mower_ctl.cli import main
from mower_ctl.config import ConfigError, load_config, load_planner_sets, load_scenario

LOADERS = {
    "config": load_config,
    "scenario": load_scenario,
    "planner": load_planner_sets,
}


def write(tmp_path, name, text: str | bytes):
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


def refused_everywhere(p, capfd, expected: str) -> str:
    """The file is a ConfigError for every loader and exits 2 from both commands."""
    for name, load in LOADERS.items():
        with pytest.raises(ConfigError) as e:
            load(p)
        text = str(e.value)
        assert text.startswith(f"{p}: "), (name, text)
        assert expected in text, (name, text)
    assert main(["check-config", str(p)]) == 2
    out, err = capfd.readouterr()
    assert expected in out and "Traceback" not in out + err
    assert main(["plan", "--scenario", str(p)]) == 2
    out, err = capfd.readouterr()
    assert expected in err and "Traceback" not in out + err
    # the vehicle entry and the simulation read the same files before opening any device
    for argv in (
        ["--config", str(p)],
        ["--sim", "--config", str(p)],
        ["--sim", "--scenario", str(p)],
    ):
        assert main(argv) == 2, argv
        out, err = capfd.readouterr()
        assert expected in out + err and "Traceback" not in out + err, argv
    return text


@pytest.mark.parametrize(
    "value, expected",
    [
        ("!!float fast", "must be a valid !!float value (got 'fast')"),
        ("!!int 0.5x", "must be a valid !!int value (got '0.5x')"),
        ("!!float", "must be a valid !!float value (got '')"),
        ("!!timestamp 2001-13-45", "must be a valid !!timestamp value (got '2001-13-45')"),
        ("!!bool maybe", "must be a valid !!bool value (got 'maybe')"),
    ],
)
def test_tags_that_do_not_convert(tmp_path, capfd, value, expected):
    p = write(tmp_path, "tag.yaml", f"name: x\nplanner:\n  paper_sim:\n    k_att: {value}\n")
    text = refused_everywhere(p, capfd, expected)
    assert f"{p}: planner.paper_sim.k_att: {expected} (line 4)" == text


def test_an_integer_beyond_float_range(tmp_path, capfd):
    p = write(tmp_path, "big.yaml", "planner:\n  paper_sim: {k_att: 1" + "0" * 400 + "}\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value) == (
        f"{p}: planner.paper_sim.k_att: must be a finite number "
        "(got <an integer of about 401 digits>)"
    )
    assert main(["check-config", str(p)]) == 2
    # the scenario names the same file's planner inline
    s = write(tmp_path, "s.yaml", "name: t\nplanner: {k_att: 1" + "0" * 400 + "}\n")
    with pytest.raises(ConfigError, match=r"planner.k_att: must be a finite number"):
        load_scenario(s)
    assert main(["plan", "--scenario", str(s)]) == 2
    assert "Traceback" not in "".join(capfd.readouterr())


def test_integers_of_more_digits_than_python_converts(tmp_path, capfd):
    # decimal: beyond 4300 digits int() refuses; the loader refuses any scalar over 4096
    digits = "1" + "0" * 5000
    p = write(tmp_path, "digits.yaml", f"planner:\n  paper_sim: {{stall_window_steps: {digits}}}\n")
    refused_everywhere(p, capfd, "line 2, column 35: a value may have at most 4096 characters")
    # hexadecimal has no digit limit in int(), but str() of the result has: the message
    # must still print (a bounded description, not the number)
    hexa = "0x" + "f" * 4000
    h = write(tmp_path, "hex.yaml", f"planner:\n  paper_sim: {{k_att: {hexa}}}\n")
    with pytest.raises(ConfigError) as e:
        load_config(h)
    assert str(e.value) == (
        f"{h}: planner.paper_sim.k_att: must be a finite number "
        "(got <an integer of about 4817 digits>)"
    )


def test_a_file_that_is_not_utf8(tmp_path, capfd):
    raw = "name: t\nplanner: paper_sim\n# caf\xe9\n".encode("latin-1")
    p = write(tmp_path, "latin1.yaml", raw)
    at = raw.index(b"\xe9")
    assert at == 32
    refused_everywhere(p, capfd, f"line 3, byte {at}: must be UTF-8 text (got b'\\xe9\\n')")


def test_unprintable_characters(tmp_path, capfd):
    p = write(tmp_path, "nul.yaml", b"name: t\x00\n")
    refused_everywhere(p, capfd, "line 1 not valid YAML: unacceptable character #x0000")


@pytest.mark.parametrize("opening, closing", [("[", "]"), ("{a: ", "}"), ("- ", "")])
def test_lists_nested_3000_deep(tmp_path, capfd, opening, closing):
    if opening == "- ":  # block style, compact: "- - - 1" nests three lists
        text = "- " * 3000 + "1\n"
    else:
        text = "planner: " + opening * 3000 + "1" + closing * 3000 + "\n"
    p = write(tmp_path, "deep.yaml", text)
    refused_everywhere(p, capfd, f"lists and mappings may nest at most {MAX_DEPTH} deep")


def test_nesting_up_to_the_limit_is_read(tmp_path):
    # MAX_DEPTH levels are fine for the reader (the schema then says what is wrong)
    p = write(
        tmp_path, "ok.yaml", "planner: " + "[" * (MAX_DEPTH - 1) + "1" + "]" * (MAX_DEPTH - 1)
    )
    with pytest.raises(ConfigError, match="planner: must be a mapping"):
        load_config(p)


BILLION_LAUGHS = (
    "".join(
        f"{a}: &{a} [" + ",".join([f"*{b}"] * 9 if b else ['"lol"'] * 9) + "]\n"
        for a, b in zip("abcdefghi", " abcdefgh", strict=True)
    )
    + "planner: *i\nname: *i\nk_att: *i\n"
)


def test_billion_laughs_is_refused_without_expanding(tmp_path, capfd):
    p = write(tmp_path, "laughs.yaml", BILLION_LAUGHS)
    assert p.stat().st_size < 700
    tracemalloc.start()
    try:
        text = refused_everywhere(p, capfd, "anchors and aliases are not allowed in configuration")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert text == (
        f"{p}: line 1, column 4: anchors and aliases are not allowed in configuration (got '&a')"
    )
    assert peak < 20e6  # 9^9 expanded strings would be gigabytes


def test_an_alias_alone_and_merge_keys_are_refused(tmp_path):
    p = write(tmp_path, "alias.yaml", "planner: *x\n")
    with pytest.raises(ConfigError, match="anchors and aliases are not allowed"):
        load_config(p)
    m = write(tmp_path, "merge.yaml", "planner:\n  paper_sim:\n    <<: {k_att: 3}\n")
    with pytest.raises(ConfigError) as e:
        load_config(m)
    assert str(e.value) == (
        f"{m}: planner.paper_sim: merge keys (<<) are not allowed in configuration (line 3)"
    )


def test_duplicate_keys_name_both_lines(tmp_path, capfd):
    sim = (CONFIG_DIR / "sim.yaml").read_text()
    p = write(tmp_path, "sim.yaml", sim + "drives: {}\n")
    n = sim.count("\n") + 1
    assert main(["check-config", str(p)]) == 2
    out = capfd.readouterr().out.strip()
    assert out == f"{p}: drives: a key may appear once (given at lines 2 and {n})"
    nested = write(tmp_path, "n.yaml", "planner:\n  paper_sim:\n    k_att: 1\n    k_att: 2\n")
    for load in LOADERS.values():
        with pytest.raises(ConfigError) as e:
            load(nested)
        assert str(e.value) == (
            f"{nested}: planner.paper_sim.k_att: a key may appear once (given at lines 3 and 4)"
        )
    # keys equal after conversion (1 and 0x1) are duplicates too
    ints = write(tmp_path, "i.yaml", "fusion:\n  sigma_by_quality_m: {1: 2.5, 0x1: 0.1}\n")
    with pytest.raises(ConfigError, match=r"sigma_by_quality_m.1: a key may appear once"):
        load_config(ints)


def test_keys_must_be_scalars(tmp_path):
    p = write(tmp_path, "k.yaml", "planner:\n  ? [a]\n  : 1\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value) == f"{p}: planner: a key must be a scalar (got []) (line 2)"


def test_a_file_too_large_is_refused_before_parsing(tmp_path):
    p = write(tmp_path, "big.yaml", "# " + "x" * MAX_FILE_BYTES + "\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value) == f"{p}: a configuration file may have at most {MAX_FILE_BYTES} bytes"


def test_control_characters_in_strings(tmp_path):
    p = write(tmp_path, "c.yaml", 'gnss: {port: "/dev/gnss\\0"}\n')
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value) == (
        f"{p}: gnss.port: must be a string without control characters (got '/dev/gnss\\x00')"
    )


def test_error_text_is_bounded(tmp_path):
    # thousands of bad keys: every problem is kept, the text lists the first MAX_SHOWN
    keys = ", ".join(f"k{i}: 1" for i in range(5000))
    p = write(tmp_path, "many.yaml", f"control: {{{keys}}}\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert len(e.value.problems) >= 1000
    lines = str(e.value).splitlines()
    assert len(lines) == MAX_SHOWN + 1
    assert lines[-1] == f"... and {len(e.value.problems) - MAX_SHOWN} more problems"
    # a long value is quoted short
    long_name = "n" * 4000
    q = write(tmp_path, "q.yaml", f"control: {{method: {long_name}}}\n")
    with pytest.raises(ConfigError) as e:
        load_config(q)
    assert len(str(e.value)) < len(str(q)) + 200


def test_short_is_bounded_for_any_value():
    nested: list = ["lol"] * 9
    for _ in range(8):
        nested = [nested] * 9  # 9^9 leaves if expanded
    text = short(nested)  # a bounded walk: reprlib stops at depth 3 and 6 items
    assert len(text) <= 80 and text.startswith("[[[")
    assert short(10**5000) == "<an integer of about 5001 digits>"
    long = short("x" * 10_000)
    assert len(long) <= 80 and "..." in long
