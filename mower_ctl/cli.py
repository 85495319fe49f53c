"""mower-ctl command line (the planner commands for now)."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    print("mower-ctl: not yet wired", file=sys.stderr)
    return 2
