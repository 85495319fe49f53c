"""The vehicle's black box: run_vehicle on its real-time clock with ``recording`` on, in
segments of 5 s and a ring of 10 s; a drive fault at 3 s. The fault's segment and its
neighbour stay, the ones between them and the ring's newest go; every file left is a
finished recording, and the first replays tick for tick (the vehicle's blocking start-up
waits, its wall clock, as recorded)."""

from __future__ import annotations

import pytest

from mower_ctl.recording import reading
from mower_ctl.recording.replay import replay
from tests.system.test_vehicle_entry import _vehicle_run


@pytest.mark.timeout(180)
def test_a_vehicle_run_leaves_its_ring_and_the_fault_segments(tmp_path):
    where = tmp_path / "recordings"
    rc, orchard = _vehicle_run(
        tmp_path,
        faults=("drive-fault@3",),
        sigterm_at_s=27.0,
        recording={
            "enabled": True,
            "directory": str(where),
            "segment_s": 5.0,
            "ring_s": 10.0,
            "event_neighbours": 1,
        },
    )
    assert rc == 1  # ended in FAULT
    files = sorted(where.glob("run-*.mcap"))
    index = [int(f.stem.rsplit("-", 1)[1]) for f in files]
    assert index[:2] == [0, 1]  # the fault's (at about 3 s) and its neighbour
    assert 2 not in index or 3 not in index  # the ring let go of the middle
    assert max(index) >= 4
    infos = [reading.info(f) for f in files]
    assert all(i.finished and i.replayable and i.ticks > 0 for i in infos)
    # each closed segment spans its 5 s of loop time (how many ticks fit in them is the host's
    # load: a starved process runs fewer, the segment still rotates on time)
    spans = [round(i.last_s - i.first_s, 2) for i in infos[:-1]]
    assert 1.0 < spans[0] <= 5.0, spans  # the first began before the loop's first tick
    assert all(4.0 <= s <= 5.0 for s in spans[1:]), spans
    assert all(i.ticks > 25 for i in infos[:-1])
    first = infos[0]
    states = [s for s in reading.scan(files[0]) if s.topic == "mower/tick"]
    assert states and first.metadata["mower-ctl"]["mode"] == "vehicle"
    rep = replay(files[0])
    assert rep.ticks == first.ticks
    assert rep.matched, rep.first_difference
    assert any(h["state"] == "FAULT" for h in rep.recorded.holds)
