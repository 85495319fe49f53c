"""The ``recording`` section: the vehicle's black box (a ring of rotated MCAP segments).

The simulation records only with ``--record FILE`` (one file, whatever this says).
"""

from __future__ import annotations

from dataclasses import dataclass

from mower_base.params import param


@dataclass(frozen=True, slots=True)
class RecordingConfig:
    enabled: bool = param(False, doc="record on the vehicle (config/mower.yaml turns it on)")
    directory: str = param(
        "/var/lib/mower-ctl/recordings", doc="where the segments go (the unit's StateDirectory)"
    )
    segment_s: float = param(60.0, ge=5, le=3600, doc="a new file every this long")
    ring_s: float = param(1200.0, ge=10, le=604800, doc="keep the newest this long of the run")
    disk_budget_mb: float = param(
        4096.0, gt=1, le=1e7, doc="the segments never take more (event ones last to go)"
    )
    whole_mission: bool = param(False, doc="keep every segment of the run (no ring)")
    event_neighbours: int = param(
        1, ge=0, le=10, doc="segments kept on each side of one holding an event"
    )
    queue_frames: int = param(250, ge=10, le=10000, doc="ticks the writer may lag behind")
    cloud_decimate: int = param(4, ge=1, le=100, doc="every n-th point into /lidar/points")

    def __post_init__(self) -> None:
        if self.ring_s < self.segment_s:
            raise ValueError("ring_s: must be >= segment_s (the ring holds whole segments)")
