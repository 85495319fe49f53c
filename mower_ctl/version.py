"""``mower-ctl --version``: the version and the git commit this copy was built from.

Where the commit comes from, in this order:

1. a source checkout (the package sits in the project's git work tree: an editable install,
   ``python -m mower_ctl.cli`` in the tree): ``git rev-parse HEAD`` at run time, marked when
   the tree has uncommitted changes to tracked files;
2. an installed copy: the commit ``make install`` recorded (systemd/install.sh writes
   ``BUILD_COMMIT`` into the installed package from the source tree's git);
3. neither (a copy installed from a tree that was not a git checkout, or git missing):
   ``unknown``, with the reason.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from mower_ctl import __version__

PACKAGE_DIR = Path(__file__).resolve().parent
BUILD_COMMIT_FILE = PACKAGE_DIR / "BUILD_COMMIT"  # written at make install
GIT_TIMEOUT_S = 5.0


def _git(tree: Path, *args: str) -> str | None:
    try:
        r = subprocess.run(
            ["git", "-C", str(tree), *args],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def source_tree(package_dir: Path = PACKAGE_DIR) -> Path | None:
    """The project's work tree holding this package, or None for an installed copy."""
    root = package_dir.parent
    if (root / "pyproject.toml").is_file() and (root / ".git").exists():
        return root
    return None


def build_commit(
    package_dir: Path = PACKAGE_DIR, build_file: Path = BUILD_COMMIT_FILE
) -> tuple[str, str]:
    """(commit, where it came from)."""
    tree = source_tree(package_dir)
    if tree is not None:
        head = _git(tree, "rev-parse", "HEAD")
        if head:
            dirty = _git(tree, "status", "--porcelain", "--untracked-files=no")
            return head + ("+changes" if dirty else ""), "from the git work tree"
    try:
        recorded = build_file.read_text(encoding="utf-8").strip()
    except OSError:
        recorded = ""
    if recorded:
        return recorded, "recorded at make install"
    if tree is not None:
        return "unknown", "git could not read the work tree"
    return "unknown", "not recorded at install (the source was not a git checkout)"


def version_text() -> str:
    commit, where = build_commit()
    return f"mower-ctl {__version__}, commit {commit} ({where})"
