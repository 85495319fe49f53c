"""Start ``mower-ctl`` with its imports done first (``python -m tests.hil.ctl_launcher``).

Under software emulation importing the controller takes minutes. This process imports it,
waits for mower-sim's device file, creates the go file (mower-sim starts its clock then,
``--wait-for``) and runs the unchanged entry point ``mower_ctl.cli.main`` with the remaining
arguments, so fault times and timeouts count from a controller that is ready.

    python -m tests.hil.ctl_launcher DEVICE_FILE GO_FILE -- --config hil.yaml
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import mower_ctl.app  # noqa: F401  (the slow imports, before the clock starts)
import mower_ctl.vehicle  # noqa: F401
from mower_ctl.cli import main


def launch(argv: list[str]) -> int:
    device_file, go_file, sep, *rest = argv
    assert sep == "--", "usage: ctl_launcher DEVICE_FILE GO_FILE -- MOWER_CTL_ARGS"
    while not Path(device_file).exists():
        time.sleep(0.05)
    Path(go_file).touch()
    return main(rest)


if __name__ == "__main__":
    sys.exit(launch(sys.argv[1:]))
