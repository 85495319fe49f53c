"""The repository stands on its own: every relative Markdown link in README.md and docs/*.md
leads to a file of the repository (and to a heading there, when it names one), and no file
of the repository points at the shared folder outside it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
# Spelled in two parts so that this file does not name the folder itself.
SHARED = "../" + "shared"
# What a clone has: the project's own folders and top-level files. Generated places (the
# virtual environment, caches, build output, out/) are not part of the repository.
SCANNED = (
    "README.md", "Makefile", "pyproject.toml", ".ci", "bench", "config", "docs", "drivers",
    "hil", "mower_base", "mower_ctl", "sim_hw", "systemd", "tests",
)  # fmt: skip
GENERATED = {".venv", "out", "build", ".pytest_cache", ".ruff_cache", ".hypothesis", ".git"}

_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,}).*?^ {0,3}\1[`~]*[ \t]*$", re.M | re.S)
_CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1", re.S)
_INLINE = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]*)>?(?:\s+(?:\"[^\"]*\"|'[^']*'))?\s*\)")
_REFDEF = re.compile(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.M)
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
_HEADING = re.compile(r"^ {0,3}#{1,6}[ \t]+(.*?)[ \t#]*$", re.M)


def _prose(text: str) -> str:
    """The Markdown without its code blocks and code spans (links there are not links)."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def relative_links(text: str) -> list[str]:
    """Every link target of the Markdown that is not a URL (http:, mailto: ...)."""
    prose = _prose(text)
    targets = _INLINE.findall(prose) + _REFDEF.findall(prose)
    return [t for t in targets if not _SCHEME.match(t)]


def heading_anchors(text: str) -> set[str]:
    """The anchors GitHub gives the headings: lower case, punctuation dropped, spaces to
    hyphens; a repeated heading gets -1, -2, ..."""
    seen: dict[str, int] = {}
    out = set()
    for title in _HEADING.findall(_FENCE.sub("", text)):
        title = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", title).replace("`", "")
        slug = re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def broken_links(md: Path, root: Path) -> list[str]:
    """The relative links of ``md`` that do not resolve to a file of ``root`` (or to a heading
    of it), each as ``file: target: why``."""
    problems = []
    for target in relative_links(md.read_text(encoding="utf-8")):
        path_part, _, fragment = target.partition("#")
        dest = (md.parent / path_part).resolve() if path_part else md.resolve()
        where = f"{md.relative_to(root)}: {target}"
        try:
            rel = dest.relative_to(root.resolve())
        except ValueError:
            problems.append(f"{where}: outside the repository")
            continue
        if not dest.exists():
            problems.append(f"{where}: no such file")
        elif rel.parts and (rel.parts[0] in GENERATED or "__pycache__" in rel.parts):
            problems.append(f"{where}: a generated file, not in a clone")
        elif fragment and dest.suffix == ".md":
            if fragment not in heading_anchors(dest.read_text(encoding="utf-8")):
                problems.append(f"{where}: no heading #{fragment} in {rel}")
    return problems


def files_of(root: Path, scanned=SCANNED) -> list[Path]:
    out = []
    for name in scanned:
        top = root / name
        if top.is_file():
            out.append(top)
        elif top.is_dir():
            out += [
                p
                for p in sorted(top.rglob("*"))
                if p.is_file() and "__pycache__" not in p.relative_to(root).parts
            ]
    return out


def shared_mentions(root: Path, scanned=SCANNED) -> list[tuple[str, str]]:
    """(file, stripped line) of every line that names the shared folder."""
    needle = SHARED.encode()
    hits = []
    for path in files_of(root, scanned):
        data = path.read_bytes()
        if needle not in data:
            continue
        for line in data.decode("utf-8", errors="replace").splitlines():
            if SHARED in line:
                hits.append((path.relative_to(root).as_posix(), line.strip()))
    return hits


def markdown_files() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


# ------------------------------------------------------------------ the repository


def test_the_planner_design_is_in_the_repository_and_linked():
    assert (REPO / "docs" / "planner.md").is_file()
    links = relative_links((REPO / "README.md").read_text(encoding="utf-8"))
    assert any(t.partition("#")[0] == "docs/planner.md" for t in links), links


@pytest.mark.parametrize("md", markdown_files(), ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_relative_link_resolves_inside_the_repository(md):
    assert broken_links(md, REPO) == []


def test_nothing_points_at_the_shared_folder():
    hits = shared_mentions(REPO)
    assert hits == [], f"these lines point outside the repository: {hits}"


# ------------------------------------------------------------------ the checkers themselves


def test_the_link_checker_finds_what_is_broken(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "sim.png").write_bytes(b"")
    (tmp_path / "docs" / "a.md").write_text("# A title, eq. (1)-(2)\n\n## Twice\n\n## Twice\n")
    md = tmp_path / "README.md"
    md.write_text(
        "[ok](docs/a.md) [ok](docs/a.md#a-title-eq-1-2) [ok](docs/a.md#twice-1 'title')\n"
        "[web](https://example.org/x) [mail](mailto:a@b.c) `[code](missing.md)`\n"
        "```\n[fenced](missing.md)\n```\n"
        "[gone](docs/b.md) ![img](out/sim.png) [far](../elsewhere.md)\n"
        "[anchor](docs/a.md#twice-2) [self](#nowhere)\n"
        "[ref]: docs/c.md\n"
    )
    assert broken_links(md, tmp_path) == [
        "README.md: docs/b.md: no such file",
        "README.md: out/sim.png: a generated file, not in a clone",
        "README.md: ../elsewhere.md: outside the repository",
        "README.md: docs/a.md#twice-2: no heading #twice-2 in docs/a.md",
        "README.md: #nowhere: no heading #nowhere in README.md",
        "README.md: docs/c.md: no such file",
    ]


def test_the_shared_scanner_finds_a_mention_anywhere_scanned(tmp_path):
    (tmp_path / "tests" / "__pycache__").mkdir(parents=True)
    (tmp_path / "tests" / "t.py").write_text(f"x = 1\nDATA = '{SHARED}/data'\n")
    (tmp_path / "tests" / "__pycache__" / "t.pyc").write_bytes(SHARED.encode())
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "log.txt").write_text(SHARED)
    (tmp_path / "README.md").write_text("no mention here\n")
    assert shared_mentions(tmp_path) == [("tests/t.py", f"DATA = '{SHARED}/data'")]
