"""Log lines for the systemd journal: each line carries its syslog priority as ``<N>``.

Under systemd, a service's stderr is a stream to journald (``StandardError=journal``) and the
environment names it: ``JOURNAL_STREAM=<device>:<inode>`` (systemd.exec(5)). journald reads
a ``<N>`` at the start of a line as that line's priority (sd-daemon(3)), so
``journalctl -p warning -u mower-ctl`` shows warnings and errors and nothing else. The prefix
is written only when stderr *is* that stream (device and inode match: a child whose stderr
was redirected inherits the variable but not the stream); otherwise the format is unchanged.
A record of several lines (a traceback) has the prefix on each. Standard library only.

The loop never waits on stderr: a log call puts the record in a bounded queue and a writer
thread writes it (a journald that stalls, a terminal paused with Ctrl-S or a pipe nobody reads
would otherwise stop the loop in the middle of a tick). When the queue is full the record is
dropped and counted, and the count is logged once there is room again.
"""

from __future__ import annotations

import atexit
import logging
import logging.handlers
import os
import queue
import sys
from collections.abc import Mapping

LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"
# syslog priorities (sd-daemon(3)): crit 2, err 3, warning 4, notice 5, info 6, debug 7
PRIORITY_BY_LEVEL = (
    (logging.CRITICAL, 2),
    (logging.ERROR, 3),
    (logging.WARNING, 4),
    (logging.INFO, 6),
)
PRIORITY_DEBUG = 7
PRIORITY_ERR = 3
LOG_QUEUE_RECORDS = 1000  # records waiting for the writer thread before they are dropped


def syslog_priority(levelno: int) -> int:
    """The syslog priority of a logging level (a level between two takes the lower one's)."""
    for level, priority in PRIORITY_BY_LEVEL:
        if levelno >= level:
            return priority
    return PRIORITY_DEBUG


def stderr_is_journal(env: Mapping[str, str] = os.environ, fd: int = 2) -> bool:
    """True when ``fd`` is the journal stream that ``JOURNAL_STREAM`` names."""
    dev, sep, ino = env.get("JOURNAL_STREAM", "").partition(":")
    if not sep:
        return False
    try:
        st = os.fstat(fd)
        return (st.st_dev, st.st_ino) == (int(dev), int(ino))
    except (OSError, ValueError):
        return False


def prefixed(text: str, priority: int) -> str:
    """``text`` with ``<priority>`` at the start of each of its lines."""
    return "\n".join(f"<{priority}>{line}" for line in text.split("\n"))


class JournalFormatter(logging.Formatter):
    """The usual format, each line prefixed with the record's syslog priority."""

    def format(self, record: logging.LogRecord) -> str:
        return prefixed(super().format(record), syslog_priority(record.levelno))


class DroppingQueueHandler(logging.handlers.QueueHandler):
    """Hands a record to the writer thread without waiting: a full queue drops it and counts."""

    def __init__(self, q: queue.Queue) -> None:
        super().__init__(q)
        self.dropped = 0
        self._told = 0

    def untold_note(self) -> logging.LogRecord | None:
        """The record saying how many lines were dropped since the last one said so, if any."""
        lost = self.dropped - self._told
        if lost <= 0:
            return None
        return logging.makeLogRecord(
            {
                "name": __name__,
                "levelno": logging.WARNING,
                "levelname": "WARNING",
                "msg": f"{lost} log lines dropped: stderr did not keep up",
            }
        )

    def enqueue(self, record: logging.LogRecord) -> None:
        try:
            note = self.untold_note()
            if note is not None:
                self.queue.put_nowait(note)
                self._told = self.dropped
            self.queue.put_nowait(record)
        except queue.Full:
            self.dropped += 1

    def told(self) -> None:
        """The untold count has been written by someone else (at exit)."""
        self._told = self.dropped


EXIT_DRAIN_S = 5.0  # at exit, how long the queued lines may take to reach a stalled stderr


def configure_logging(level: int = logging.INFO) -> bool:
    """The command lines' logging on stderr, written by a thread behind a bounded queue; True if
    it writes journal priorities. Does nothing where logging is configured already (as
    ``logging.basicConfig``)."""
    journal = stderr_is_journal()
    root = logging.getLogger()
    if root.handlers:
        return journal
    writer = logging.StreamHandler(sys.stderr)
    writer.setFormatter(JournalFormatter(LOG_FORMAT) if journal else logging.Formatter(LOG_FORMAT))
    q: queue.Queue = queue.Queue(LOG_QUEUE_RECORDS)
    listener = logging.handlers.QueueListener(q, writer)
    listener.start()
    handoff = DroppingQueueHandler(q)
    handoff.setFormatter(logging.Formatter("%(message)s"))  # the message and its traceback
    logging.basicConfig(level=level, handlers=[handoff])

    def write_directly() -> None:
        """At exit: what is queued is written (for at most EXIT_DRAIN_S: a stderr that never
        drains must not keep the process from ending), the count of lines dropped since the
        last note is written after them, and what comes later (objects' finalizers while the
        interpreter shuts down) goes straight to stderr."""
        root.removeHandler(handoff)
        thread = listener._thread
        try:
            q.put(listener._sentinel, timeout=EXIT_DRAIN_S)
            if thread is not None:
                thread.join(EXIT_DRAIN_S)
        except queue.Full:
            pass
        if thread is not None and thread.is_alive():
            return  # stderr is stuck: the daemon writer dies with the process
        listener._thread = None
        note = handoff.untold_note()
        if note is not None:
            writer.handle(note)
            handoff.told()
        root.addHandler(writer)

    atexit.register(write_directly)
    return journal


def print_error(text: str) -> None:
    """An error a command prints itself (not a log record) on stderr: plain in a terminal,
    at priority err in the journal."""
    out = prefixed(text, PRIORITY_ERR) if stderr_is_journal() else text
    print(out, file=sys.stderr, flush=True)
