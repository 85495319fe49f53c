"""A recorder with no controller behind it (the default site's rows): for tests that feed it
frames of their own."""

from __future__ import annotations

from mower_base.scenario import World
from mower_ctl.geo import RowFrame
from mower_ctl.recording.recorder import Recorder, RecorderOptions


def bare_recorder(path, clock, options: RecorderOptions, **kw) -> Recorder:
    world = World()
    return Recorder(
        path,
        {"version": "test"},
        rows=RowFrame.from_world(world),
        row_width_m=3.0,
        row_length_m=world.row_length_m,
        lidar_mount=(0.4, 0.0, 0.9, 0.0),
        clock_base_ns=0,
        clock=clock,
        options=options,
        **kw,
    )
