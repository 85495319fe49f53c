"""The vehicle's ring of recording segments (mower_ctl/recording/ring.py) and the
recorder's rotation into it: every segment a finished MCAP file of its own."""

from __future__ import annotations

import pytest

from mower_ctl.frame import Frame
from mower_ctl.recording import reading
from mower_ctl.recording.config import RecordingConfig
from mower_ctl.recording.recorder import RecorderOptions
from mower_ctl.recording.ring import SegmentRing
from tests.bare_recorder import bare_recorder


def ring_of(tmp_path, **kw):
    return SegmentRing(RecordingConfig(enabled=True, directory=str(tmp_path), **kw), tmp_path)


def fill(ring, starts, size=1000, event_at=()):
    for i, t in enumerate(starts):
        if i:
            ring.closed(t)
        path = ring.next_path(t)
        path.write_bytes(b"x" * size)
        if i in event_at:
            ring.event()
    ring.closed(starts[-1] + (starts[1] - starts[0]))


def test_the_ring_keeps_the_newest_and_an_event_with_its_neighbours(tmp_path):
    ring = ring_of(tmp_path, segment_s=10, ring_s=30, event_neighbours=1)
    fill(ring, [10.0 * i for i in range(12)], event_at=(3,))
    live = sorted(s.index for s in ring.live())
    # newest start 110: segments ending at or before 80 go, except 2, 3, 4 (the event's)
    assert live == [2, 3, 4, 8, 9, 10, 11]
    assert all(not s.path.exists() for s in ring.segments if s.index not in live)
    assert all(s.path.exists() for s in ring.live())


def test_the_disk_budget_takes_unkept_segments_first(tmp_path):
    ring = ring_of(tmp_path, segment_s=10, ring_s=1000, disk_budget_mb=0.005 + 1e-9)
    fill(ring, [10.0 * i for i in range(8)], size=1000, event_at=(1,))
    live = sorted(s.index for s in ring.live())
    assert sum(s.size_bytes for s in ring.live()) <= 5000
    assert {0, 1, 2} <= set(live) and 7 in live and len(live) == 5


def test_whole_mission_keeps_every_segment(tmp_path):
    ring = ring_of(tmp_path, segment_s=10, ring_s=10, whole_mission=True)
    fill(ring, [10.0 * i for i in range(6)])
    assert len(ring.live()) == 6


def test_ring_shorter_than_a_segment_is_refused():
    with pytest.raises(ValueError, match="ring_s"):
        RecordingConfig(segment_s=60, ring_s=30)


def test_the_recorder_rotates_into_finished_files(tmp_path):
    ring = ring_of(tmp_path / "rec", segment_s=5, ring_s=10)
    t = {"now": 0.0}
    rec = bare_recorder("", lambda: t["now"], RecorderOptions(queue_frames=5000), ring=ring)
    for i in range(1, 1000):  # 20 s of ticks
        t["now"] = 0.02 * i
        rec.sink(Frame(t_s=t["now"], started_perf_s=0.0))
    rec.close()
    assert len(ring.segments) == 4
    live = ring.live()
    assert [s.index for s in live] == [1, 2, 3]  # the first ended 15 s before the newest began
    ticks = 0
    for s in live:
        info = reading.info(s.path)
        assert info.finished and info.replayable
        assert reading.run_metadata(info)["segment"] == str(s.index)
        assert info.first_s >= s.start_s - 1e-9 and info.last_s <= s.start_s + 5.0 + 1e-9
        ticks += info.ticks
    assert ticks == 999 - 249  # the first segment's ticks (0.02 .. 4.98 s) are gone


def test_an_operators_mark_keeps_its_segments(tmp_path):
    from mower_ctl.commands import Command, CommandRequest

    ring = ring_of(tmp_path / "rec", segment_s=5, ring_s=10, event_neighbours=0)
    t = {"now": 0.0}
    rec = bare_recorder("", lambda: t["now"], RecorderOptions(queue_frames=5000), ring=ring)
    for i in range(1, 1250):  # 25 s of ticks, a mark at 2 s
        t["now"] = 0.02 * i
        f = Frame(t_s=t["now"], started_perf_s=0.0)
        if i == 100:
            f.commands = (CommandRequest(Command.MARK, "m1", "test", t["now"]),)
        rec.sink(f)
    rec.close()
    assert [s.index for s in ring.live()] == [0, 2, 3, 4]  # the mark's, and the ring's newest
    marks = [i for i in reading.scan(ring.live()[0].path) if i.topic == "mower/commands"]
    assert len(marks) == 1 and b'"mark"' in marks[0].data


def test_earlier_runs_count_against_the_budget_and_go_first(tmp_path):
    old = [tmp_path / f"run-20270101T0{h}0000Z-0000.mcap" for h in range(3)]
    for p in old:
        p.write_bytes(b"x" * 2000)
    ring = ring_of(tmp_path, segment_s=10, ring_s=1000, disk_budget_mb=0.007)
    assert [s.path for s in ring.earlier] == old
    fill(ring, [10.0 * i for i in range(4)], size=1000, event_at=(0,))
    # 6000 + 4000 bytes: the two oldest earlier files go, the newest earlier one stays
    assert [p.exists() for p in old] == [False, False, True]
    assert len(ring.live()) == 4 and ring.used_bytes() <= 7000
