"""The loop never waits on stderr (mower_base/journal.py): log records go through a bounded
queue to a writer thread; when stderr does not keep up they are dropped, counted, and the count
is logged once there is room again."""

from __future__ import annotations

import re
import subprocess
import sys
import threading

LINES = 5000
CHILD = f"""
import logging, sys, time
from mower_base.journal import configure_logging
configure_logging()
log = logging.getLogger("loop")
for i in range({LINES}):
    log.info("line %d %s", i, "x" * 200)
print("done", flush=True)  # reached with stderr never read: no log call waited on it
if sys.stdin.readline() == "drain\\n":  # the test now reads stderr
    while not logging.getLogger().handlers[0].queue.empty():
        time.sleep(0.01)  # room again: the next record carries the count before it
    log.warning("final")
"""


def _run(command: str) -> list[str]:
    """The child's stderr, read only once it has logged every line and said so."""
    p = subprocess.Popen(
        [sys.executable, "-c", CHILD],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # stderr is a pipe of 64 KiB that nobody reads: about 280 of these lines fill it
        done = [None]
        t = threading.Thread(target=lambda: done.__setitem__(0, p.stdout.readline()))
        t.start()
        t.join(120)
        assert done[0] == "done\n", "a log call waited on stderr"
        err: list[str] = []
        reader = threading.Thread(target=lambda: err.extend(p.stderr))
        reader.start()
        p.stdin.write(command)
        p.stdin.flush()
        assert p.wait(120) == 0
        reader.join(30)
    finally:
        p.kill()
    return err


def _count(err: list[str]) -> tuple[list[str], int]:
    lines = [x for x in err if x.startswith("INFO loop: line ")]
    notes = [re.search(r"(\d+) log lines dropped", x) for x in err]
    dropped = sum(int(m.group(1)) for m in notes if m)
    return lines, dropped


def test_a_stderr_nobody_reads_does_not_stop_the_logger_and_drops_are_counted():
    err = _run("drain\n")
    lines, dropped = _count(err)
    assert dropped > 0 and len(lines) < LINES
    assert len(lines) + dropped == LINES  # each record written or counted, none lost silently
    numbers = [int(x.split()[3]) for x in lines]
    assert numbers == sorted(numbers) and numbers[0] == 0  # in order, the first ones kept
    assert err[-1].strip() == "WARNING loop: final"


def test_drops_with_no_later_record_are_counted_at_exit():
    """The process ends while the queue is still full: the count is the last line written."""
    err = _run("exit\n")
    lines, dropped = _count(err)
    assert dropped > 0 and len(lines) + dropped == LINES
    assert "log lines dropped" in err[-1]
