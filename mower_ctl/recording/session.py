"""Recording a controller's run: taps on its devices, the recorder as a frame sink, its log
lines, and the metadata a replay rebuilds the controller from (the effective configuration,
the site, the lane width, how the mission starts and ends)."""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

from mower_base.params_doc import dump
from mower_base.scenario import World
from mower_ctl import __version__
from mower_ctl.app import Controller, attach_taps, take_taps
from mower_ctl.recording.recorder import Recorder, RecorderOptions, config_hash
from mower_ctl.recording.ring import SegmentRing
from mower_ctl.version import build_commit

SINK_NAME = "recorder"
# while the writer thread works, the loop's thread waits at most this long for the GIL
# (Python's default is 5 ms: the scan-to-command latency's tail)
SWITCH_INTERVAL_S = 0.0005
log = logging.getLogger(__name__)


def run_metadata(
    ctl: Controller, site: World, mode: str, clock_base_ns: int, start_s: float
) -> dict[str, str]:
    """What the file says about its run (all strings, as MCAP metadata is): enough to build
    the same controller again (replay.py)."""
    config_text = dump(ctl.cfg, "the effective configuration of the recorded run")
    site_text = dump(site, "the recorded run's site")
    commit, _where = build_commit()
    return {
        "version": __version__,
        "commit": commit,
        "mode": mode,
        "robot_id": ctl.cfg.operator.robot_id,
        "start_time": datetime.now(timezone.utc).isoformat(timespec="milliseconds"),
        "clock_base_ns": str(clock_base_ns),
        "config_sha256": config_hash(config_text),
        "config_yaml": config_text,
        "site_sha256": config_hash(site_text),
        "site_yaml": site_text,
        "row_width_m": repr(float(ctl.row_width_m)),
        # the receiver as opened (a simulation's loopback overrides are not in the config)
        "lidar_yaml": dump(ctl.dev.lidar.config, "the LiDAR receiver as opened"),
        "start_clock_s": repr(start_s),
        # the drives' waits at start-up: the simulation steps its world in them
        "drive_waits": "stepped" if mode == "sim" else "blocking",
        "autostart": str(ctl.supervisor.autostart),
        "end_on_complete": str(ctl.end_on_complete),
    } | block_metadata(ctl.navigator)


def block_metadata(navigator) -> dict[str, str]:
    """A block's mission (mower_ctl/mission): its map as read, the map's and the plan's
    hashes, and the progress record it resumed from, for a replay to plan it again; nothing
    for a single lane."""
    plan = getattr(navigator, "plan", None)
    if plan is None:
        return {}
    return {
        "map_source": plan.map.source,
        "map_sha256": plan.map.digest,
        "map_geojson": plan.map.text,
        "plan_digest": plan.digest,
        "resume_json": json.dumps(navigator.resumed_from),
    }


def start_recording(
    ctl: Controller,
    path: str | Path,
    site: World,
    clock: Callable[[], float],
    *,
    mode: str,
    options: RecorderOptions | None = None,
    ring: SegmentRing | None = None,
) -> Recorder:
    """Record ``ctl`` from now on: call right before ``ctl.start(clock())`` (the drives'
    start-up is part of what a replay feeds back, from the same clock)."""
    start_s = clock()
    base_ns = time.time_ns() - round(start_s * 1e9)
    m = ctl.cfg.lidar.mount
    rec = Recorder(
        path,
        run_metadata(ctl, site, mode, base_ns, start_s),
        rows=ctl.rows,
        row_width_m=ctl.row_width_m,
        row_length_m=site.row_length_m,
        lidar_mount=(m.x_m, m.y_m, m.z_m, math.radians(m.yaw_deg)),
        clock_base_ns=base_ns,
        clock=clock,
        options=options,
        ring=ring,
    )
    attach_taps(ctl.dev)
    rec.switch_interval_before_s = sys.getswitchinterval()
    sys.setswitchinterval(min(rec.switch_interval_before_s, SWITCH_INTERVAL_S))
    ctl.add_frame_sink(SINK_NAME, rec.sink)
    logging.getLogger().addHandler(rec.log_handler)
    return rec


def start_vehicle_recording(
    ctl: Controller, site: World, clock: Callable[[], float]
) -> Recorder | None:
    """The vehicle's black box as ``cfg.recording`` says (None when off). A directory it
    cannot write is logged and the robot runs unrecorded: the recorder never stops it."""
    rc = ctl.cfg.recording
    if not rc.enabled:
        return None
    ring = SegmentRing(rc, Path(rc.directory))
    options = RecorderOptions(queue_frames=rc.queue_frames, cloud_decimate=rc.cloud_decimate)
    try:
        rec = start_recording(ctl, "", site, clock, mode="vehicle", options=options, ring=ring)
    except OSError as exc:
        log.error("recording: cannot write in %s (%s): this run is not recorded", rc.directory, exc)
        return None
    log.info(
        "recording: %s, segments of %.0f s, the last %.0f s kept",
        rec.path.parent,
        rc.segment_s,
        rc.ring_s,
    )
    return rec


def supervisor_input(
    rec: Recorder | None, ctl: Controller, now: float, what: str, reason: str = ""
) -> None:
    """An input to the supervisor from outside the inbox, given and (when recording) noted
    for a replay: ``start`` (the vehicle's autostart) or ``request_stop`` (a signal)."""
    if what == "start":
        ctl.supervisor.start()
    elif what == "request_stop":
        ctl.request_stop(reason)
    else:
        raise ValueError(f"supervisor input {what!r}")
    if rec is not None:
        rec.note(now, f"supervisor.{what}", reason)


def stop_recording(rec: Recorder, ctl: Controller):
    """The traffic after the last tick (the drives' shutdown) too; the file finished."""
    logging.getLogger().removeHandler(rec.log_handler)
    stats = rec.close(take_taps(ctl.dev))
    sys.setswitchinterval(rec.switch_interval_before_s)
    return stats
