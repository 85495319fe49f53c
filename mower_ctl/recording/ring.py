"""The vehicle's ring of recording segments: the newest ``ring_s`` of the run, in files of
``segment_s``, within ``disk_budget_mb``; a segment holding an event (a fault, an intrusion
stop) and its ``event_neighbours`` on each side are kept from rotation, so what led to it
and what followed survive. The disk budget holds for the whole directory: over it, what
earlier runs left goes first (oldest first), then this run's unkept segments, then even an
event's (the disk is finite; logged). The writer thread calls :meth:`closed` after each
finished segment.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from mower_ctl.recording.config import RecordingConfig

log = logging.getLogger(__name__)


@dataclass
class Segment:
    index: int
    path: Path
    start_s: float
    end_s: float = 0.0
    size_bytes: int = 0


@dataclass
class SegmentRing:
    cfg: RecordingConfig
    directory: Path
    run_name: str = field(
        default_factory=lambda: datetime.now(timezone.utc).strftime("run-%Y%m%dT%H%M%SZ")
    )
    segments: list[Segment] = field(default_factory=list)
    events: set[int] = field(default_factory=set)  # segment indices holding an event
    deleted: list[Path] = field(default_factory=list)
    # what earlier runs left in the directory, oldest first: inside the disk budget too
    earlier: list[Segment] = field(default_factory=list)
    _next: int = 0

    def __post_init__(self) -> None:
        if not self.directory.is_dir():
            return
        for path in sorted(self.directory.glob("run-*.mcap")):  # names sort by start time
            try:
                size = path.stat().st_size
            except OSError:
                continue
            self.earlier.append(Segment(-1, path, 0.0, 0.0, size))

    def next_path(self, start_s: float) -> Path:
        self.directory.mkdir(parents=True, exist_ok=True)
        seg = Segment(
            self._next, self.directory / f"{self.run_name}-{self._next:04d}.mcap", start_s
        )
        self._next += 1
        self.segments.append(seg)
        return seg.path

    @property
    def current(self) -> Segment:
        return self.segments[-1]

    def event(self) -> None:
        """An event in the segment being written."""
        if self.segments:
            self.events.add(self.current.index)

    def kept(self, seg: Segment) -> bool:
        """This run's segment near one of its events (an earlier run's never is)."""
        if seg.index < 0:
            return False
        n = self.cfg.event_neighbours
        return any(abs(seg.index - e) <= n for e in self.events)

    def closed(self, end_s: float) -> None:
        """The current segment is finished: note its size, rotate what is due."""
        seg = self.current
        seg.end_s = end_s
        try:
            seg.size_bytes = seg.path.stat().st_size
        except OSError:
            seg.size_bytes = 0
        self.rotate()

    def rotate(self) -> None:
        cfg = self.cfg
        done = [s for s in self.segments[:-1]]  # the one being written stays
        if not cfg.whole_mission:
            newest = self.current.start_s
            for s in done:
                # a later event may still want it: only segments too old for that go
                far = s.index < self.current.index - cfg.event_neighbours
                if newest - s.end_s >= cfg.ring_s and far and not self.kept(s):
                    self._delete(s, "older than the ring")
        # over the budget: earlier runs' files first (oldest first), then this run's unkept
        # segments, then even an event's (the disk is finite)
        budget = cfg.disk_budget_mb * 1e6
        order = [*self.earlier, *(s for s in self.segments[:-1] if not self.kept(s))]
        order += [s for s in self.segments[:-1] if self.kept(s)]
        for s in order:
            if self.used_bytes() <= budget:
                return
            why = "an earlier run's" if s.index < 0 else "an event's" if self.kept(s) else ""
            self._delete(s, "over the disk budget" + (f" ({why})" if why else ""))

    def used_bytes(self) -> int:
        return sum(
            x.size_bytes for x in (*self.earlier, *self.segments) if x.path not in self.deleted
        )

    def live(self) -> list[Segment]:
        return [s for s in self.segments if s.path not in self.deleted]

    def _delete(self, s: Segment, why: str) -> None:
        if s.path in self.deleted:
            return
        try:
            s.path.unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            log.warning("recording: cannot remove %s: %s", s.path, exc.strerror)
            return
        self.deleted.append(s.path)
        (log.warning if self.kept(s) else log.info)("recording: removed %s (%s)", s.path, why)
