"""The receiver's per-scan ring statistics: the evidence that a scan sees (mower_ctl/visibility).

Against the simulated sensor on loopback: what each laser fired and what came back, in single
and dual return mode, with the world in view and with a covered laser (every return zero).
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers import vlp16
from drivers.lidar import LidarReceiver
from mower_ctl.config.lidar import MountPose, PerceptionConfig
from mower_ctl.config.scenario import scenario_from_mapping
from mower_ctl.visibility import scan_visibility
from sim_hw.lidar_emitter import LidarEmitter, SensorPose
from sim_hw.world import OrchardWorld

LOOP = "127.0.0.1"


@pytest.fixture(scope="module")
def world() -> OrchardWorld:
    sc = scenario_from_mapping({"name": "rings", "planner": "paper_field", "obstacles": []})
    return OrchardWorld.from_scenario(sc)


def scans_of(world, mode, blind=False, seconds=0.45):
    rx = LidarReceiver(  # the emitter sends from an ephemeral port: any source port
        bind_address=LOOP, bind_port=0, source_address=LOOP, source_port=None, min_range_m=0.3
    )
    x, y = world.frame.to_enu(2.0, 0.0)
    pose = SensorPose(float(x), float(y), 0.9, 0.0, 0.0, world.frame.yaw_rad)
    scans = []
    try:
        with LidarEmitter(world, target=rx.address, source=(LOOP, 0), return_mode=mode) as em:
            em.blind = blind
            t = 0.0
            while t < seconds:
                em.step(t, t + 0.01, pose)
                t += 0.01
                scans += rx.poll(t)
    finally:
        rx.close()
    return scans


@pytest.mark.parametrize("mode", [vlp16.ReturnMode.STRONGEST, vlp16.ReturnMode.DUAL])
def test_firings_and_returns_per_ring(world, mode):
    scans = scans_of(world, mode)
    assert len(scans) >= 3
    elev = sorted(vlp16.beam_table("VLP16").elevation_deg)
    per_packet = 24 if mode == vlp16.ReturnMode.STRONGEST else 12
    for s in scans:
        assert s.ring_elevation_deg == tuple(elev)
        assert s.firings_per_ring == (s.packets - 1) * per_packet
        # one revolution at 600 rpm: 0.1 s / 55.296 us = 1808 firings of each laser
        assert s.firings_per_ring == pytest.approx(1808, rel=0.02)
        r = np.asarray(s.ring_returns)
        assert r.shape == (16,)
        # the lower rings meet the ground all round (nothing but trunks in the way); the
        # upper ones see the sky beyond the trees
        assert np.all(r[:8] >= 0.97 * s.firings_per_ring)
        assert np.all(r[:8] <= s.firings_per_ring * 1.01)
        assert r[8:].sum() < r[:8].sum()
        assert scan_visibility(s, MountPose(), 0.3, PerceptionConfig()).sees


def test_a_covered_laser_sends_scans_that_cannot_see(world):
    scans = scans_of(world, vlp16.ReturnMode.STRONGEST, blind=True)
    assert len(scans) >= 3
    for s in scans:
        assert len(s.points) == 0 and s.firings_per_ring > 1700
        assert not np.any(s.ring_returns)
        v = scan_visibility(s, MountPose(), 0.3, PerceptionConfig())
        assert not v.sees and v.share == 0.0
