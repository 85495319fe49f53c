"""A block's progress on disk: written atomically, off the loop's thread, read at the start.

The record (JSON, ``mission-progress.json`` in ``mission.state_dir``): the plan's digest (the
map file's SHA-256 and every parameter the plan depends on), the leg (a pass or the turn
before one), the pass's index, the metres along it (its drive frame), how far into the turn,
the passes done in order, and the fused pose. Each write is a temporary file in the same
directory, written, fsync'ed, renamed over the record and the directory fsync'ed: after a
power loss the record is the old one or the new one, never a mix.

The loop never waits on the disk: :class:`ProgressWriter` holds at most one record waiting
(a newer one replaces it) for its own thread. :func:`load_progress` refuses a record of
another plan with the reason (the map or the parameters changed); the operator's abort and a
completed block remove it.
"""

from __future__ import annotations

import json
import logging
import math
import os
import queue
import threading
from pathlib import Path

from mower_base.params import ConfigError

log = logging.getLogger(__name__)
FILE_NAME = "mission-progress.json"
_CLEAR = object()
_STOP = object()


def progress_path(state_dir: str | Path) -> Path:
    return Path(state_dir) / FILE_NAME


def write_atomic(path: Path, record: dict) -> None:
    """Write, fsync, rename, fsync the directory."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    data = (json.dumps(record, sort_keys=True) + "\n").encode()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def load_progress(path: Path, digest: str, passes: int | None = None) -> dict | None:
    """The interrupted block's record, None without one; ConfigError (exit 2) when it is of
    another plan or cannot be read. ``passes``: the plan's number of passes, which every
    pass index of the record must lie below."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise ConfigError([f"{path}: cannot read the block's progress: {exc}"]) from None
    return parse_progress(text, path, digest, passes)


def parse_progress(text: str, path: Path | str, digest: str, passes: int | None = None) -> dict:
    """A progress record's text (a file's, or a recording's copy named ``path``), checked:
    ConfigError when it is not one (its keys, and each value's type and range), or of
    another plan."""
    try:
        rec = json.loads(text)
        ok = isinstance(rec, dict) and {"digest", "leg", "pass", "passes_done"} <= set(rec)
    except json.JSONDecodeError:
        ok = False
    if ok:  # a touch-up's discs: [x, y, r] numbers each
        for key in ("touch_up", "touch_up_others"):
            discs = rec.get(key, [])
            ok = ok and isinstance(discs, list) and all(_disc(d) for d in discs)
    if ok:  # the leg, its pass (a turn leads to pass 1 or later) and the passes done
        done = rec["passes_done"]
        ok = (
            rec["leg"] in ("pass", "turn")
            and _index(rec["pass"])
            and (rec["leg"] == "pass" or rec["pass"] >= 1)
            and isinstance(done, list)
            and all(_index(k) for k in done)
            and all(_number(rec[k]) for k in ("s_m", "turn_fraction") if k in rec)
            and ("pose" not in rec or _numbers(rec["pose"], 3))
        )
        if ok and passes is not None:
            ok = rec["pass"] < passes and all(k < passes for k in done)
    if not ok:
        raise ConfigError([f"{path}: not a block's progress record; delete it to start anew"])
    if rec["digest"] != digest:
        raise ConfigError(
            [
                f"{path}: the interrupted block was planned from another map or other "
                f"parameters (plan digest {rec['digest'][:12]}..., now {digest[:12]}...): "
                "refusing to resume; abort the mission (or delete the file) to start anew"
            ]
        )
    return rec


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _numbers(v, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_number(x) for x in v)


def _index(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _disc(d) -> bool:
    return _numbers(d, 3)


class ProgressWriter:
    """The record's writer thread; ``offer`` never blocks (a newer record replaces a waiting
    one), ``clear`` removes the record, ``close`` writes what waits and stops."""

    def __init__(self, path: Path):
        self.path = path
        self.errors = 0
        self.writes = 0
        path.parent.mkdir(parents=True, exist_ok=True)
        self._q: queue.Queue = queue.Queue(maxsize=1)
        self._thread = threading.Thread(target=self._run, name="mission-progress", daemon=True)
        self._thread.start()

    def offer(self, record: dict) -> None:
        self._put(record)

    def clear(self) -> None:
        self._put(_CLEAR)

    def _put(self, item) -> None:
        while True:
            try:
                self._q.put_nowait(item)
                return
            except queue.Full:
                try:
                    self._q.get_nowait()  # a newer record replaces the waiting one
                except queue.Empty:
                    pass

    def close(self) -> None:
        self._q.put(_STOP)
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is _STOP:
                return
            try:
                if item is _CLEAR:
                    self.path.unlink(missing_ok=True)
                else:
                    write_atomic(self.path, item)
                    self.writes += 1
            except OSError as exc:
                self.errors += 1
                if self.errors == 1:
                    log.error("cannot write the block's progress to %s: %s", self.path, exc)
