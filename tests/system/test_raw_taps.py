"""The raw taps (drivers/tap.py, app.attach_taps): each tick's ``Drained.raw`` holds exactly
what the transports read and wrote; without taps nothing is collected."""

from __future__ import annotations

from collections import Counter

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.app import attach_taps
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, SimRun

pytestmark = pytest.mark.timeout(300)
CFG = load_config(DEFAULT_CONFIG)


def sim(duration_s):
    return SimRun(load_scenario(paper_scenario_path("paper_field_1")), CFG, duration_s=duration_s)


def test_taps_hold_what_the_drivers_counted():
    r = sim(6.0)
    attach_taps(r.devices)
    count, size, late = Counter(), Counter(), 0
    times: dict[str, float] = {}

    def sink(f):
        nonlocal late
        for stream, items in f.drained.raw:
            count[stream] += len(items)
            for item in items:
                late += item[0] > f.t_s  # nothing is stamped after its tick
                if stream not in ("can_rx", "can_tx"):
                    size[stream] += len(item[1])
                if stream in ("lidar", "gnss_rx", "imu_rx"):
                    assert item[0] == f.t_s  # read in this tick's drain, at its time
                times[stream] = item[0]

    r.ctl.add_frame_sink("taps", sink)
    r.run()
    dev = r.devices
    assert late == 0
    assert count["lidar"] == dev.lidar.counters["datagrams"] > 700 * 5
    assert size["gnss_rx"] == dev.gnss.reader.counters["bytes"] > 0
    assert size["imu_rx"] == dev.imu.reader.counters["bytes"] > 0
    assert size["gnss_tx"] == dev.gnss.reader.tx_counters["tx_bytes"] > 0
    assert size["ntrip"] >= size["gnss_tx"]  # what was written came from the client
    # CAN: what the last tick's drain took (the shutdown's frames come after it)
    assert 0 < count["can_rx"] <= dev.drives.counters["frames_rx"]
    assert 0 < count["can_tx"] <= dev.drives.counters["tx_frames"]
    assert dev.drives.counters["frames_rx"] - count["can_rx"] < 20


def test_no_tap_without_a_recorder():
    r = sim(2.0)
    raw = []
    r.ctl.add_frame_sink("raw", lambda f: raw.append(f.drained.raw))
    r.run()
    assert len(raw) > 50 and not any(raw)
    assert r.devices.lidar.tap is None and r.devices.taps is None
    assert r.devices.gnss.reader.tap is None and r.devices.drives.link.rx_tap is None
