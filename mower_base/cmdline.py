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
import re
import signal
import sys
import time
from collections.abc import Callable
from typing import TextIO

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


def add_command(parent, name: str, **kw) -> argparse.ArgumentParser:
    """A subcommand of ``parent`` (an ``add_subparsers()`` result) whose epilog (examples,
    exit codes) is printed as written; ``kw``: help, description, epilog, ..."""
    return parent.add_parser(name, formatter_class=argparse.RawDescriptionHelpFormatter, **kw)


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


class ProgressLine:
    """A long run's progress on a stream that is not its result (stderr): ``label: k/n``,
    at most once per ``period_s`` and once at the end. On a terminal one line rewritten in
    place; elsewhere (a log, a pipe) a line per report."""

    def __init__(
        self,
        label: str,
        stream: TextIO,
        period_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label, self.stream, self.period_s, self.clock = label, stream, period_s, clock
        self.t0 = clock()
        self._next_s = self.t0 + period_s
        self._last = ""
        self._tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, done: int, total: int) -> None:
        now = self.clock()
        if now < self._next_s and done < total:
            return
        self._next_s = now + self.period_s
        pct = 100.0 * done / total if total else 100.0
        self._last = f"{self.label}: {done}/{total} ({pct:.0f} %), {now - self.t0:.0f} s"
        self.stream.write(("\r" + self._last) if self._tty else self._last + "\n")
        self.stream.flush()

    def done(self) -> None:
        """End the rewritten line of a terminal."""
        if self._tty and self._last:
            self.stream.write("\n")
            self.stream.flush()


_RST_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")
_RST_LITERAL = re.compile(r"``([^`]+)``")


def plain_text(rst: str) -> str:
    """A docstring's reStructuredText as plain help text: ``x`` and :role:`x` become x."""
    return _RST_LITERAL.sub(r"\1", _RST_ROLE.sub(r"\1", rst))
