"""What the command lines share (mower-ctl, mower-sim): exit codes, the quiet end when stdout
is closed early, and number arguments that name their range.

Exit codes: 0 success, 1 the run failed, 2 bad usage or configuration (argparse's own errors
are 2 as well). A reader that closes the pipe early (``mower-ctl plan --json | head``) ends
the process as a Unix tool killed by SIGPIPE appears to the shell: no traceback, status 141.
Standard library only.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
from collections.abc import Callable

EXIT_OK = 0
EXIT_RUN_FAILED = 1
EXIT_BAD_USAGE = 2
EXIT_STDOUT_CLOSED = 128 + signal.SIGPIPE  # 141, what a shell reports for `yes | head`


def run_command(command: Callable[[], int]) -> int:
    """Run a command's main; its exit code, or EXIT_STDOUT_CLOSED once a write to stdout
    found the reader gone. Then stdout points at /dev/null, so that the flush at interpreter
    exit cannot fail again (the Python documentation's recipe, "Note on SIGPIPE")."""
    try:
        code = command()
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_STDOUT_CLOSED
    return code


def number_in(
    low: float,
    high: float = math.inf,
    *,
    low_open: bool = False,
    kind: type = float,
) -> Callable[[str], float]:
    """An argparse ``type``: a finite number in [low, high] ((low, high] with ``low_open``);
    argparse prints the error with the flag's name: ``argument --duration: must be ...``."""
    name = "an integer" if kind is int else "a finite number"
    lo = f"> {low:g}" if low_open else f">= {low:g}"
    want = f"{name} {lo}" + (f" and <= {high:g}" if high < math.inf else "")

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be {want} (got {text!r})")
        if not (value > low if low_open else value >= low) or value > high:
            raise argparse.ArgumentTypeError(f"must be {want} (got {text!r})")
        return value

    return parse
